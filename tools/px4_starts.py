"""Fly ``mintime fly`` against real PX4 SITL again and again, each on a fresh PX4, and
count how the starts end: armed and flown, refused, timed out; timing warnings.

    python -m tools.px4_starts --runs 20                 # real time, fast_2d
    python -m tools.px4_starts --runs 20 --speed-factor 5 --instance 7

Each run starts PX4 SITL (``tools.px4_sitl``) at its default parameters, flies the
mission through the product's command line as a user does, reads the summary it prints
(``--json``) and the warnings its log holds, stops PX4, and prints one line; then a
table. Exit status 0 when every run armed and flew with no timing warning (a flight the live
checks end for its tracking, exit 7, still armed and flew: how closely PX4 follows the
plan is not what this counts).
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

from tools.px4_sitl import Px4SitlError, start_px4


def _events(log: Path) -> list[tuple[int, str]]:
    """The bridge's events in a flight log: (foxglove.Log level, text)."""
    from mcap.reader import make_reader

    out = []
    try:
        with open(log, "rb") as f:
            for _s, _c, msg in make_reader(f).iter_messages(topics=["/bridge/events"]):
                event = json.loads(msg.data)
                out.append((event.get("level", 0), event.get("message", "")))
    except Exception as exc:  # noqa: BLE001 - a cut log is reported, not fatal
        out.append((4, f"(log unreadable: {exc})"))
    return out


def one_run(k: int, args, folder: Path) -> dict:
    work = folder / f"run{k:02d}"
    px4 = start_px4(args.instance, args.speed_factor, workdir=work / "px4")
    try:
        log = work / "flight.mcap"
        cmd = [sys.executable, "-m", "tools.cli", "fly", args.mission, "--instance",
               str(args.instance), "--log", str(log), "--json", "--quiet"]
        try:
            done = subprocess.run(cmd, capture_output=True, text=True, timeout=args.timeout)
            code, out, err = done.returncode, done.stdout, done.stderr
        except subprocess.TimeoutExpired:
            code, out, err = None, "", "timed out"
    finally:
        px4.stop()
    try:
        summary = json.loads(out)
    except json.JSONDecodeError:
        summary = {}
    events = _events(log) if log.exists() else []
    warnings = [text for level, text in events if level == 3]
    timing = [w for w in warnings if "timing" in w or "backlog" in w or "clock" in w]
    return {"run": k, "exit": code, "message": summary.get("message", err.strip()[-200:]),
            "armed": any(text == "arm: accepted" for _, text in events),
            "flew": any(text.startswith("flying the plan") for _, text in events),
            "warnings": len(warnings), "timing_warnings": timing,
            "startup": summary.get("startup_check", {})}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.px4_starts",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--instance", type=int, default=6)
    parser.add_argument("--speed-factor", type=float, default=None)
    parser.add_argument("--mission", default="fast_2d")
    parser.add_argument("--timeout", type=float, default=300.0, help="wall s per flight")
    parser.add_argument("--keep", type=Path, default=None, help="keep the runs here")
    args = parser.parse_args(argv)
    folder = args.keep or Path(tempfile.mkdtemp(prefix="px4-starts."))
    # SIGTERM as Ctrl-C, so that the PX4 of the run in progress is stopped (one_run)
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    rows = []
    for k in range(args.runs):
        try:
            row = one_run(k, args, folder)
        except Px4SitlError as exc:
            print(f"px4_starts: {exc}", file=sys.stderr)
            return 2
        rows.append(row)
        st = row["startup"]
        print(f"run {k:2d}: exit {row['exit']}  armed {row['armed']}  flew {row['flew']}  warnings "
              f"{row['warnings']} (timing {len(row['timing_warnings'])})  start-up: bridge "
              f"{100 * st.get('bridge_load', 0):.0f} %, vehicle "
              f"{100 * (st.get('vehicle_load') or 0):.0f} %, clock "
              f"{st.get('clock_rate') or 0:.2f}x of {st.get('announced_speedup')}  "
              f"{row['message'][:90]}", flush=True)
    flown = sum(r["armed"] and r["flew"] for r in rows)
    refused = sum(1 for r in rows if "start-up check" in r["message"])
    timing = sum(1 for r in rows if r["timing_warnings"])
    print(f"\n{args.mission} on PX4 SITL (speed factor {args.speed_factor or 1:g}): "
          f"{flown}/{len(rows)} armed and flew, {refused} refused by the start-up check, "
          f"{timing} with a timing warning; exit codes "
          f"{sorted({r['exit'] for r in rows}, key=str)}; runs in {folder}")
    return 0 if flown == len(rows) and timing == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
