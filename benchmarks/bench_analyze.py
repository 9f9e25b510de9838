"""Benchmark: `mintime analyze` on PX4 ULogs of a 20-minute flight, against pyulog's own
parse of the same file (the baseline, measured in the same run).

No 20-minute PX4 log ships with the test data, so one is made from PX4's SITL sample
(``tests/data/ulog/sample_px4_events.ulg``, 31 s): its data tiled end to end with
shifted stamps up to 20 minutes and written with pyulog's ULog writer, at two sizes:

- ``full``: every sample of the SITL log's rates (~60 MB);
- ``decimated``: every topic kept every k-th sample, aiming at 1 MB (the small topics stay
  whole, so it comes out at a few MB), the size of a real vehicle's
  20-minute log at a low logging rate.

Prints, per file: its size, pyulog's parse time, the analysis time (``analyze``: read,
series, every figure; no plots) and their ratio; medians of ``--runs``.

    python benchmarks/bench_analyze.py [--runs 3] [--minutes 20]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "tests" / "data" / "ulog" / "sample_px4_events.ulg"


def tiled(src: Path, minutes: float, target_bytes: int | None, out: Path) -> Path:
    """Write ``out``: ``src``'s data repeated with shifted stamps for ``minutes``, each
    topic kept every k-th sample so the file is about ``target_bytes`` (None: all)."""
    from pyulog import ULog

    ulog = ULog(str(src))
    span = ulog.last_timestamp - ulog.start_timestamp + 1000
    copies = max(1, int(np.ceil(minutes * 60e6 / span)))
    step = 1
    if target_bytes:
        step = max(1, int(round(src.stat().st_size * copies / target_bytes)))
    for d in ulog.data_list:
        n = len(d.data["timestamp"])
        cols = {}
        for key, col in d.data.items():
            parts = []
            for c in range(copies):
                part = col.copy()
                if key in ("timestamp", "timestamp_sample") and np.any(part):
                    part = part + np.asarray(c * span, dtype=part.dtype)
                parts.append(part)
            cols[key] = np.concatenate(parts)[::step] if n > step else np.concatenate(parts)
        d.data = cols
    ulog.write_ulog(str(out))
    return out


def median_time(fn, runs: int) -> float:
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--minutes", type=float, default=20.0)
    args = ap.parse_args(argv)
    if not SAMPLE.exists():
        print(f"bench_analyze: the PX4 sample log is not at {SAMPLE}", file=sys.stderr)
        return 2
    from pyulog import ULog

    from tools.analysis.summary import analyze

    with tempfile.TemporaryDirectory(prefix="mintime-bench-analyze-") as tmp:
        files = {"sample (31 s)": SAMPLE,
                 f"{args.minutes:g} min, decimated": tiled(SAMPLE, args.minutes, 1_000_000,
                                                       Path(tmp) / "small.ulg"),
                 f"{args.minutes:g} min, full rate": tiled(SAMPLE, args.minutes, None,
                                                           Path(tmp) / "full.ulg")}
        print(f"{'log':24s} {'size':>9s} {'duration':>9s} {'pyulog':>9s} {'analyze':>9s} "
              f"{'ratio':>6s}   (medians of {args.runs})")
        for label, path in files.items():
            r = analyze(path).result
            parse = median_time(lambda p=path: ULog(str(p)), args.runs)
            full = median_time(lambda p=path: analyze(p), args.runs)
            print(f"{label:24s} {path.stat().st_size / 1e6:7.2f} MB "
                  f"{r['flight']['log_duration_s'] / 60:7.1f} min {parse:8.2f} s "
                  f"{full:8.2f} s {full / parse:6.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
