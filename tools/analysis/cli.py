"""Analyse flight logs: our MCAP (``mintime fly`` / ``mintime demo``), PX4's ULog (``.ulg``,
read with pyulog) and MAVLink telemetry logs (``.tlog`` from QGroundControl or MAVProxy,
read with pymavlink), the reader picked by the file's content. For every kind: the
flight summary as Flight Review shows it, tracking against the vehicle's own setpoints,
estimation against the truth where the log has one (our SIM_STATE, PX4 SITL's ground
truth), the link (MAVLink logs); for our MCAP also tracking against the plan, planned
against flown time per segment and the mission's limits. One log: its figures; several
(``A.mcap B.ulg``): side by side. A log cut short (a killed process) is read as far as
it goes and the share recovered is reported (``recovered_fraction``: of the plan, or of
the file for a log without one).

Exit status: 0 analysed (even a partial log), 2 a file that is not a readable log.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("logs", nargs="+", type=Path, metavar="LOG",
                        help="flight log(s): MCAP, PX4 ULog or MAVLink tlog; two or more "
                             "are compared side by side")
    parser.add_argument("--json", action="store_true",
                        help="print the figures as JSON (a list when comparing)")
    parser.add_argument("--plots", type=Path, metavar="DIR", help="write PNG figures here")
    parser.add_argument("--csv", type=Path, metavar="DIR",
                        help="export every channel as CSV here (one file per channel; "
                             "a ULog: per topic)")
    parser.add_argument("--report", type=Path, metavar="FILE",
                        help="write a self-contained HTML report")
    parser.add_argument("--window", type=float, default=1.0, metavar="S",
                        help="window (s) of the mean slopes for rate/acceleration checks")
    parser.add_argument("--tolerance", type=float, default=0.01, metavar="F",
                        help="a limit is violated beyond (1 + F) x bound (default 0.01)")


def _labels(paths: list[Path]) -> list[str]:
    names = [p.name for p in paths]
    if len(set(names)) == len(names):
        return names
    return [str(p) for p in paths]


def out_names(paths: list[Path]) -> list[str]:
    """One folder name per log for --plots / --csv when comparing, never shared: the file
    stem, with its parent folder when stems repeat (run1/flight.mcap, run2/flight.mcap),
    and an index when even that repeats."""
    names = [p.stem for p in paths]
    if len(set(names)) < len(names):
        names = [f"{p.resolve().parent.name}_{p.stem}" for p in paths]
    if len(set(names)) < len(names):
        names = [f"{k + 1}_{n}" for k, n in enumerate(names)]
    return names


def run(args) -> int:
    from tools.analysis.heap import map_large_blocks
    from tools.analysis.log_reader import LogFileError
    from tools.analysis.summary import analyze, text_summary

    map_large_blocks()

    if not args.window > 0 or not args.tolerance >= 0:
        print("mintime analyze: error: --window must be > 0 and --tolerance >= 0",
              file=sys.stderr)
        return 2
    analyses = []
    multi = len(args.logs) > 1
    csv_dirs = [(args.csv / name if multi else args.csv) if args.csv else None
                for name in out_names(args.logs)]
    for path, csv_dir in zip(args.logs, csv_dirs, strict=True):
        try:
            analyses.append(analyze(path, args.window, args.tolerance, csv_dir=csv_dir))
        except LogFileError as exc:
            print(f"mintime analyze: error: {exc}", file=sys.stderr)
            return 2
    labels = _labels(args.logs)
    if multi:
        from tools.analysis.summary import lend_plan_window

        lend_plan_window(analyses, labels)
    written: list[Path] = []
    if args.csv:   # first: it reads every channel, which then goes before any figure
        from tools.analysis.csv_export import write_csv
        from tools.analysis.heap import give_back

        for a, csv_dir in zip(analyses, csv_dirs, strict=True):
            written += a.csv_streamed + write_csv(a.data, csv_dir,
                                                  channels=not a.csv_streamed)
            a.data.log.release()
        give_back()
    if args.plots:
        from tools.analysis.plots import write_comparison_plots, write_flight_plots

        for a, name in zip(analyses, out_names(args.logs), strict=True):
            written += write_flight_plots(a.data, args.plots / name if multi else args.plots)
        if multi:
            written += write_comparison_plots([a.data for a in analyses], labels, args.plots)
    if args.report:
        from tools.analysis.html_report import write_report

        written.append(write_report(analyses, labels, args.report))
    if args.json:
        results = [a.result for a in analyses]
        print(json.dumps(results if multi else results[0], indent=2, allow_nan=False))
    else:
        if multi:
            print(_side_by_side(analyses, labels))
        else:
            print(text_summary(analyses[0].result))
        for w in (args.plots, args.csv, args.report):
            if w:
                print(f"wrote {w}")
    if not all(a.result["complete"] for a in analyses):
        for a in analyses:
            if not a.result["complete"]:
                print(f"mintime analyze: {a.result['log']}: partial log: {a.result['stopped_at']}"
                      f"; recovered {a.result['messages']} messages", file=sys.stderr)
    return 0


def _side_by_side(analyses, labels) -> str:
    from tools.analysis.summary import headline_rows

    table = headline_rows([a.result for a in analyses])
    width = max(12, *(len(label) for label in labels),
                *(len(c) for _, cells in table for c in cells))
    lines = [f"{'':30s}" + "".join(f"{label:>{width + 2}s}" for label in labels)]
    lines += [f"{label:30s}" + "".join(f"{c:>{width + 2}s}" for c in cells)
              for label, cells in table]
    for a, label in zip(analyses, labels, strict=True):
        for c in a.result["violations"]:
            lines.append(f"{label}: {c['quantity']} {c['worst']:.4g} {c['unit']} > bound "
                         f"{c['bound']:.4g} at plan time {c['at_s']:.1f} s")
        for what, why in a.result["missing"].items():
            lines.append(f"{label}: not computed: {what}: {why}")
    return "\n".join(lines)
