"""Run a Monte-Carlo campaign of lockstep flights on Dask.

SPEC is a TOML file: a mission and the lists whose Cartesian product is the campaign
(every flight a lockstep flight of the same plan, then the analysis of its log). The
results go to --out: flights.csv and flights.jsonl (a row per flight), summary.json,
report.html, and the logs of the flights that were not ok (every log with --keep-logs)
under flights/ID/. Run the same command again to resume a campaign that was stopped:
only the missing flights fly. Each row's flight is reproduced exactly by
`mintime demo --lockstep` with its seed and grid values (the report lists the command).

Exit status: 0 every flight ran (whatever its outcome: see the table), 1 some flights
raised an error, 2 a bad spec or an unreachable scheduler, 130 interrupted (Ctrl-C or
SIGTERM; what was done is written).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from tools.campaign.runner import CONNECT_TIMEOUT_S
    from tools.campaign.spec import EXAMPLE

    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = "example spec:\n" + EXAMPLE
    parser.add_argument("spec", type=Path, metavar="SPEC.toml", help="the campaign file")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR",
                        help="the campaign's folder (created; reused to resume)")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1, metavar="N",
                        help="worker processes of the embedded Dask cluster (default: the "
                             "core count)")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="run on an existing Dask cluster (tcp://host:8786) instead")
    parser.add_argument("--connect-timeout", type=float, default=CONNECT_TIMEOUT_S,
                        metavar="S", help="give up on --scheduler if it does not answer "
                        f"within S seconds (default {CONNECT_TIMEOUT_S:g})")
    parser.add_argument("--keep-logs", action="store_true",
                        help="keep every flight's MCAP log (those not ok are always kept)")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")


def run(args: argparse.Namespace) -> int:
    from tools.campaign.results import summarise, text_table, write_summary, write_tables
    from tools.campaign.runner import Progress, SchedulerError, run_campaign
    from tools.campaign.spec import SpecError, load_spec

    if args.workers < 1:
        print("mintime campaign: error: --workers must be at least 1", file=sys.stderr)
        return 2
    if not 0.1 <= args.connect_timeout <= 600:
        print("mintime campaign: error: --connect-timeout must be in 0.1..600 s",
              file=sys.stderr)
        return 2
    try:
        spec = load_spec(args.spec)
        with _stopped_by_signals():
            rows, interrupted = run_campaign(spec, args.out, args.workers, args.scheduler,
                                             args.keep_logs, Progress(), args.connect_timeout)
    except (SpecError, SchedulerError) as exc:
        print(f"mintime campaign: error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # noqa: BLE001 - e.g. the mission cannot be planned
        from planner import PlannerError

        if isinstance(exc, (PlannerError, OSError)):
            print(f"mintime campaign: error: {exc}", file=sys.stderr)
            return 2
        raise
    from tools.campaign.report import write_report

    summary = summarise(rows, spec.size)
    write_tables(rows, args.out)
    write_summary(summary, args.out)
    write_report(spec, rows, summary, args.out / "report.html")
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(text_table(summary))
        print(f"  results in {args.out}: flights.csv, flights.jsonl, summary.json, "
              f"report.html")
    if interrupted:
        print(f"mintime campaign: interrupted: {summary['done']} of {summary['flights']} "
              f"flights done; run the same command to resume", file=sys.stderr)
        return 130
    return 1 if summary["error"] else 0


@contextlib.contextmanager
def _stopped_by_signals():
    """Ctrl-C and SIGTERM stop the campaign as an interrupt (the flights done are kept),
    Ctrl-C also where the shell that started it in the background had it ignored."""
    def stop(_signum, _frame):
        raise KeyboardInterrupt

    previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
