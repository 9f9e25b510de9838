"""Benchmark campaigns: flights per hour on 2 Dask workers against 1; run by hand,
outside the test suite.

Usage (from the repo root)::

    python benchmarks/bench_campaign.py                   # 8 flights of fast_2d, 2 rounds
    python benchmarks/bench_campaign.py --flights 16 --rounds 3 --mission paper_2d

Each round runs the same campaign (``--flights`` seeds of ``--mission``, mocap, calm)
on an embedded cluster of 1 worker and of 2 workers, alternating which goes first, each
in a fresh folder. A run's rate is its flights over its wall time from the first
submission to the last result (``run_campaign`` less the planning and the cluster's
start-up, which are printed apart). The goal: 2 workers give at least 1.7x
the flights per hour of 1 on 2 cores. Prints one JSON line per run and a summary of the
medians and their ratio.
"""

from __future__ import annotations

import argparse
import io
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tools.campaign.runner import Progress, run_campaign  # noqa: E402
from tools.campaign.spec import load_spec  # noqa: E402


class _Timed(Progress):
    """Progress that keeps the wall time of the first and the last result."""

    def __init__(self) -> None:
        super().__init__(stream=io.StringIO())
        self.first = self.last = None

    def start(self, total: int, done: int) -> None:
        super().start(total, done)
        self.started = time.monotonic()

    def flight(self, row: dict) -> None:
        now = time.monotonic()
        self.first = self.first or now
        self.last = now
        super().flight(row)


def one_run(spec_path: Path, out: Path, workers: int) -> dict:
    spec = load_spec(spec_path)
    progress = _Timed()
    t0 = time.monotonic()
    rows, _ = run_campaign(spec, out, workers, None, False, progress)
    wall = time.monotonic() - t0
    ok = sum(r["status"] == "ok" for r in rows)
    flight_wall = sum(r["wall_s"] for r in rows)
    # From the start of the campaign to its last result: the planning and the cluster's
    # start-up are included once; per flight they are what a user waits.
    return {"case": "campaign", "workers": workers, "flights": len(rows), "ok": ok,
            "wall_s": round(wall, 1), "to_last_result_s": round(progress.last - t0, 1),
            "flights_per_hour": round(3600 * len(rows) / (progress.last - t0), 0),
            "mean_flight_wall_s": round(flight_wall / len(rows), 2)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flights", type=int, default=8)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--mission", default="fast_2d")
    args = ap.parse_args(argv)
    rates: dict[int, list[float]] = {1: [], 2: []}
    with tempfile.TemporaryDirectory() as d:
        spec = Path(d) / "spec.toml"
        spec.write_text(f'mission = "{args.mission}"\n'
                        f'seeds = {{ from = 1, count = {args.flights} }}\n')
        for rnd in range(args.rounds):
            for workers in ((1, 2) if rnd % 2 == 0 else (2, 1)):
                r = one_run(spec, Path(d) / f"r{rnd}w{workers}", workers)
                r["round"] = rnd
                print(json.dumps(r), flush=True)
                rates[workers].append(r["flights_per_hour"])
    one, two = statistics.median(rates[1]), statistics.median(rates[2])
    print(json.dumps({"case": "campaign_summary", "mission": args.mission,
                      "flights": args.flights, "rounds": args.rounds,
                      "flights_per_hour_1_worker": one, "flights_per_hour_2_workers": two,
                      "ratio_2_over_1": round(two / one, 2), "target": 1.7}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
