"""Benchmark: peak resident memory and wall time of ``mintime analyze``, against the log's
file size, each run in a child process of its own.

Logs (default): a short and a long flight of our vehicle, made by flying if missing
(``mintime demo --lockstep``: fast_2d, and paper_3d_v02, Table III, 17 minutes; with
``--hour`` also an hour: ``hour_mission``, Table III's loop flown on and on), and PX4's
ULogs in the test data. Made by flying on request: a long PX4 ULog (``--px4-ulog``: PX4
SITL's own log of Table II, ``paper_2d``, flown on it at 5x, at SITL's full logging
rates; needs PX4 SITL) and long tlogs (``--long-tlog``: the Table III flight again,
every frame each way recorded as a ground station's tlog would have it, stamped with the
vehicle's clock; ``--hour-tlog``: the hour, so); and any tlog given with ``--tlog``.
Each log is analysed as
``--json``, and as ``--json --plots --csv --report``. Prints per run: the file size,
the peak RSS of the child (``os.wait4``'s ``ru_maxrss``), their ratio and the wall
time (medians of ``--runs``).

``--baseline REV`` runs the same from a git revision of this repository (``git archive``
into a temporary folder) in the same session, the two taking turns run by run, and prints
beside it its peak, the speed ratio (baseline time / this time: > 1 is faster) and
whether ``--json`` is identical.

    python benchmarks/bench_analyze_memory.py [--runs 3] [--baseline REV] [--long-tlog]
        [--hour] [--hour-tlog] [--px4-ulog] [--tlog F]
        [--variants json,plots,csv,report,all] [LOG...]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: the flights flown for the benchmark: folder name -> mission
FLIGHTS = {"short": "fast_2d", "long": "paper_3d_v02"}
ULOGS = sorted((ROOT / "tests" / "data" / "ulog").glob("*.ulg")) + [
    ROOT / "tests" / "data" / "px4_sitl" / "px4.ulg"]


def hour_mission(path: Path, plan_s: float = 3600.0) -> Path:
    """Write ``path``: Table III (``paper_3d_v02``) with its loop of q1..q11 flown again
    and again, the heading going on turning, for at least ``plan_s`` of plan (Table III
    itself plans 1,044 s; four laps plan 4,264 s), then its final configuration: more than
    an hour of our vehicle's telemetry from a real flight, for the bound of 1 GB."""
    import math
    import tomllib

    base = tomllib.loads((ROOT / "planner" / "missions" / "paper_3d_v02.toml").read_text())
    configs = base["configurations"]
    first, loop, final = configs[0], configs[1:-1], configs[-1]
    laps = max(1, math.ceil(plan_s / 1044.0 * len(configs[1:]) / len(loop)))
    out = [first]
    turn = loop[-1]["heading_deg"] - loop[0]["heading_deg"] + 90.0
    for lap in range(laps):
        out += [{**c, "name": f"{c['name']}_{lap}",
                 "heading_deg": c["heading_deg"] + lap * turn} for c in loop]
    out.append({**final, "heading_deg": out[-1]["heading_deg"] + 90.0})
    lines = ["[mission]", 'name = "paper_3d_v02_hour"',
             'description = "Table III\'s loop flown for more than an hour"',
             'model = "3d"', f"nodes_per_segment = {base['mission']['nodes_per_segment']}",
             "", "[limits]", *(f"{k} = {v!r}" for k, v in base["limits"].items())]
    for c in out:
        lines += ["", "[[configurations]]",
                  *(f"{k} = {v!r}" if not isinstance(v, str) else f'{k} = "{v}"'
                    for k, v in c.items())]
    path.write_text("\n".join(lines) + "\n")
    return path


def _mission(name: str, folder: Path) -> str:
    """The mission flight ``name`` flies: a shipped one (``FLIGHTS``), or for ``hour`` the
    ``hour_mission`` file, written into ``folder``."""
    if name in FLIGHTS:
        return FLIGHTS[name]
    folder.mkdir(parents=True, exist_ok=True)
    return str(hour_mission(folder / "mission.toml"))


def flown(folder: Path, name: str) -> Path:
    """``folder/name/flight.mcap``, flying its mission first (``mintime demo
    --lockstep``) if it is missing."""
    path = folder / name / "flight.mcap"
    if not path.exists():
        mission = _mission(name, path.parent)
        print(f"flying {mission} for {path} ...", file=sys.stderr)
        subprocess.run([sys.executable, "-m", "tools.cli", "demo", "--lockstep", "--mission",
                        mission, "--out", str(path.parent)], cwd=ROOT, check=True,
                       stdout=subprocess.DEVNULL)
    return path


def flown_tlog(folder: Path, name: str = "long") -> Path:
    """``folder/NAME_tlog/flight.tlog``: the Table III flight (``long``) or the hour
    (``hour``, ``hour_mission``) flown in lockstep and recorded as a tlog, flown first
    (``tools.lockstep_tlog.record_tlog``, in a child: the children measured after it would
    count this process's memory in their peak) if it is missing."""
    path = folder / f"{name}_tlog" / "flight.tlog"
    if not path.exists():
        mission = _mission(name, path.parent)
        print(f"flying {mission} for {path} ...", file=sys.stderr)
        subprocess.run([sys.executable, "-c", "import sys; from tools.lockstep_tlog import "
                        "record_tlog; record_tlog(sys.argv[1], sys.argv[2])",
                        str(path), mission],
                       cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
    return path


def flown_px4_ulog(folder: Path, instance: int = 7, mission: str = "paper_2d") -> Path:
    """``folder/px4_ulog/px4.ulg``: the ULog PX4 SITL wrote of ``mintime fly MISSION
    --drag-ff auto`` flown on it at speed factor 5 (instance ``instance``; Table II plans
    351 s), flown first if it is missing (tools.px4_sitl; PX4 is stopped with SIGTERM,
    which closes its log). A refusal of the bridge's start-up check (exit 7: PX4's clock
    lagged in the check's window, as it did in one flight of nine right after a boot
    here) ends the benchmark: run it again."""
    path = folder / "px4_ulog" / "px4.ulg"
    if path.exists():
        return path
    from tools.px4_sitl import start_px4

    print(f"flying {mission} on PX4 SITL for {path} ...", file=sys.stderr)
    with start_px4(instance, 5.0, workdir=path.parent / "px4") as px4:
        code = subprocess.run([sys.executable, "-m", "tools.cli", "fly", mission, "--instance",
                               str(instance), "--drag-ff", "auto", "--log",
                               str(path.parent / "flight.mcap")], cwd=ROOT,
                              stdout=subprocess.DEVNULL, timeout=600).returncode
    if code != 0:
        raise SystemExit(f"mintime fly {mission} on PX4 SITL exited {code} (7: refused by "
                         "the start-up check, PX4's clock lagging): run the benchmark again")
    ulogs = px4.ulogs()
    if not ulogs:
        raise SystemExit(f"PX4 wrote no ULog (console {px4.console})")
    shutil.copyfile(max(ulogs, key=lambda u: u.stat().st_size), path)
    return path


def run_child(cwd: Path, args: list[str]) -> tuple[float, float, bytes]:
    """(wall s, peak RSS MB, stdout) of ``mintime analyze ARGS`` run from ``cwd``."""
    t = time.perf_counter()
    with tempfile.TemporaryFile() as out:
        proc = subprocess.Popen([sys.executable, "-m", "tools.cli", "analyze", *args],
                                cwd=cwd, stdout=out, stderr=subprocess.DEVNULL)
        _, status, usage = os.wait4(proc.pid, 0)
        proc.returncode = os.waitstatus_to_exitcode(status)
        wall = time.perf_counter() - t
        out.seek(0)
        stdout = out.read()
    if proc.returncode != 0:
        raise SystemExit(f"mintime analyze {' '.join(args)} exited {proc.returncode}")
    return wall, usage.ru_maxrss / 1024, stdout   # ru_maxrss: KiB on Linux


def measure(cwds: list[Path], log: Path, variant: str, runs: int, tmp: Path):
    """Per folder of ``cwds``: (median wall s, max peak MB, the --json text) of ``runs``
    runs, the folders taking turns run by run, so that drift in the machine's speed falls
    on each alike."""
    walls = [[] for _ in cwds]
    peaks = [[] for _ in cwds]
    texts = [b""] * len(cwds)
    for k in range(runs):
        args = ["--json", str(log)]
        out = tmp / f"out{k}"
        options = {"plots": ["--plots", str(out / "plots")], "csv": ["--csv", str(out / "csv")],
                   "report": ["--report", str(out / "report.html")]}
        if variant == "all":
            args += [a for option in options.values() for a in option]
        elif variant != "json":
            args += options[variant]
        for c, cwd in enumerate(cwds):
            wall, peak, texts[c] = run_child(cwd, args)
            walls[c].append(wall)
            peaks[c].append(peak)
    return [(statistics.median(w), max(p), t) for w, p, t in zip(walls, peaks, texts,
                                                                  strict=True)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("logs", nargs="*", type=Path, help="logs (default: see above)")
    ap.add_argument("--tlog", type=Path, action="append", default=[],
                    help="a MAVLink tlog to measure as well")
    ap.add_argument("--long-tlog", action="store_true",
                    help="also the Table III flight as a tlog (flown if missing)")
    ap.add_argument("--px4-ulog", action="store_true",
                    help="also PX4 SITL's ULog of Table II flown on it (flown if missing)")
    ap.add_argument("--hour", action="store_true",
                    help="also an hour's flight of our vehicle (hour_mission, flown if missing)")
    ap.add_argument("--hour-tlog", action="store_true",
                    help="also the hour's flight as a tlog (flown if missing)")
    ap.add_argument("--flights", type=Path,
                    default=Path(tempfile.gettempdir()) / "mintime-bench-flights",
                    help="where the default flights are (flown there if missing)")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--baseline", metavar="REV",
                    help="also run this git revision's analysis, in the same session")
    ap.add_argument("--variants", default="json,all",
                    help="json (--json), plots, csv, report (--json and that one), "
                         "all (--json --plots --csv --report); comma-separated")
    args = ap.parse_args(argv)
    logs = args.logs or [*(flown(args.flights, name) for name in FLIGHTS),
                         *(p for p in ULOGS if p.exists())]
    if args.px4_ulog:
        logs.append(flown_px4_ulog(args.flights))
    if args.hour:
        logs.append(flown(args.flights, "hour"))
    logs += args.tlog
    if args.long_tlog:
        logs.append(flown_tlog(args.flights))
    if args.hour_tlog:
        logs.append(flown_tlog(args.flights, "hour"))
    with tempfile.TemporaryDirectory(prefix="mintime-bench-memory-") as tmp_name:
        tmp = Path(tmp_name)
        base = None
        if args.baseline:
            base = tmp / "baseline"
            base.mkdir()
            archive = subprocess.run(["git", "archive", args.baseline], cwd=ROOT,
                                     capture_output=True, check=True).stdout
            subprocess.run(["tar", "-x", "-C", str(base)], input=archive, check=True)
        head = (f"{'log':28s} {'size':>8s} {'variant':>7s} {'peak':>8s} {'x size':>7s} "
                f"{'wall':>7s}")
        if base:
            head += f" {'base peak':>9s} {'base wall':>9s} {'speed':>6s} {'json':>5s}"
        print(head + f"   (medians of {args.runs}; peak: max)")
        for log in logs:
            size = log.stat().st_size / 2**20
            for variant in args.variants.split(","):
                measured = measure([ROOT, *([base] if base else [])], log, variant,
                                   args.runs, tmp)
                wall, peak, text = measured[0]
                line = (f"{log.parent.name + '/' + log.name:28.28s} {size:6.1f}MB "
                        f"{variant:>7s} {peak:6.0f}MB {peak / size:6.2f}x {wall:6.2f}s")
                if base:
                    b_wall, b_peak, b_text = measured[1]
                    line += (f" {b_peak:7.0f}MB {b_wall:8.2f}s {b_wall / wall:5.2f}x "
                             f"{'same' if b_text == text else 'DIFF':>5s}")
                print(line, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
