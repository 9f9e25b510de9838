"""Record this folder's flight again: PX4 SITL (SIH quadrotor) flown by ``mintime fly``,
our MCAP and PX4's own ULog of it (README.md says what and why).

    .venv/bin/python tests/data/px4_sitl/record.py --instance 22 --out /tmp/px4_flight

PX4 logs the topics of ``logger_topics.txt`` (its ``etc/logging/logger_topics.txt``
replaces the default list): the PX4 tree is run from a folder beside ``--out`` whose
``bin/`` links to the shared firmware and whose ``etc/`` is the shared one plus that
file. The firmware is not changed. The bridge is started as soon as PX4 is up (as this
folder's flight was), or once PX4 has run ``--settle`` seconds: 15 gives EKF2 the time
to learn the magnetic declination on the ground (armed sooner, PX4's heading estimate
drifts and the vehicle wanders while it holds: ``tests/test_px4_flights.py``), and a
longer ULog.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[2]
sys.path.insert(0, str(ROOT))

from tools.px4_sitl import find_px4_sitl, start_px4  # noqa: E402


def px4_tree(source: Path, tree: Path) -> Path:
    """A runnable PX4 tree at ``tree``: ``source``'s binary and start-up scripts, and
    ``logger_topics.txt`` as its ``etc/logging/logger_topics.txt``."""
    (tree / "bin").mkdir(parents=True, exist_ok=True)
    (tree / "etc" / "logging").mkdir(parents=True, exist_ok=True)
    for path in (source / "bin").iterdir():
        link = tree / "bin" / path.name
        if link.is_symlink() or link.exists():
            link.unlink()
        flattened = path.name.startswith("px4-") and path.stat().st_size <= 16 and \
            path.read_bytes().strip() == b"px4"   # a module link copied as a file
        link.symlink_to("px4" if flattened else path.resolve())
    for path in (source / "etc").iterdir():
        link = tree / "etc" / path.name
        if not (link.is_symlink() or link.exists()):
            link.symlink_to(path.resolve())
    shutil.copy(HERE / "logger_topics.txt", tree / "etc" / "logging" / "logger_topics.txt")
    return tree


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--instance", type=int, default=22)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--replan", default="10", help="mintime fly --replan HZ ('' for none)")
    parser.add_argument("--settle", type=float, default=0.0,
                        help="seconds PX4 runs (1x) before the bridge is started")
    args = parser.parse_args()
    source = find_px4_sitl()
    if source is None:
        print("record.py: no PX4 SITL (set MINTIME_PX4_SITL)", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    tree = px4_tree(source, args.out / "px4-tree")
    px4 = start_px4(instance=args.instance, source=tree)
    try:
        time.sleep(args.settle)   # PX4 runs at 1x: its clock is the wall's
        cmd = [str(ROOT / ".venv" / "bin" / "mintime"), "fly", str(HERE / "mission.toml"),
               "--instance", str(args.instance), "--log", str(args.out / "flight.mcap")]
        if args.replan:
            cmd += ["--replan", args.replan]
        rc = subprocess.run(cmd, cwd=ROOT, env=dict(os.environ)).returncode
    finally:
        px4.stop()
    ulogs = px4.ulogs()
    if ulogs:
        shutil.copy(ulogs[-1], args.out / "px4.ulg")
    print(f"mintime fly: exit {rc}; {args.out / 'flight.mcap'}, "
          f"{args.out / 'px4.ulg' if ulogs else 'no ULog'}")
    return rc


if __name__ == "__main__":
    sys.exit(main())
