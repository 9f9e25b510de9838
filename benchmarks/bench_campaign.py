"""Benchmark campaigns: flights per hour on 2 Dask workers against 1; run by hand,
outside the test suite.

Usage (from the repo root)::

    python benchmarks/bench_campaign.py                   # 8 flights of fast_2d, 2 rounds
    python benchmarks/bench_campaign.py --flights 16 --rounds 3 --mission paper_2d
    python benchmarks/bench_campaign.py --stream-rates lean   # 2 workers, without and with

Each round runs the same campaign (``--flights`` seeds of ``--mission``, mocap, calm)
on an embedded cluster of 1 worker and of 2 workers, alternating which goes first, each
in a fresh folder. A run's rate is its flights over its wall time from the first
submission to the last result (``run_campaign`` less the planning and the cluster's
start-up, which are printed apart). The goal: 2 workers give at least 1.7x
the flights per hour of 1 on 2 cores. Prints one JSON line per run and a summary of the
medians and their ratio.

With ``--stream-rates SPEC`` each round instead runs the campaign on 2 workers as it is
and with ``stream_rates = SPEC`` (``mintime fly --stream-rates``), alternating which goes
first: the flights per hour the rates buy.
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


def _write_spec(path: Path, args, stream_rates: str | None = None) -> Path:
    text = f'mission = "{args.mission}"\nseeds = {{ from = 1, count = {args.flights} }}\n'
    if stream_rates:
        text += f"stream_rates = {json.dumps(stream_rates)}\n"
    path.write_text(text)
    return path


def compare_rates(args) -> int:
    """Flights per hour on 2 workers, the campaign as it is against with the rates."""
    rates: dict[str, list[float]] = {"as_is": [], "with_rates": []}
    with tempfile.TemporaryDirectory() as d:
        specs = {"as_is": _write_spec(Path(d) / "as_is.toml", args),
                 "with_rates": _write_spec(Path(d) / "rates.toml", args, args.stream_rates)}
        for rnd in range(args.rounds):
            order = ("as_is", "with_rates") if rnd % 2 == 0 else ("with_rates", "as_is")
            for case in order:
                r = one_run(specs[case], Path(d) / f"r{rnd}{case}", 2)
                r.update(round=rnd, spec=case)
                print(json.dumps(r), flush=True)
                rates[case].append(r["flights_per_hour"])
    as_is, with_rates = (statistics.median(rates[k]) for k in ("as_is", "with_rates"))
    print(json.dumps({"case": "campaign_rates_summary", "mission": args.mission,
                      "flights": args.flights, "rounds": args.rounds, "workers": 2,
                      "stream_rates": args.stream_rates,
                      "flights_per_hour_as_is": as_is,
                      "flights_per_hour_with_rates": with_rates,
                      "ratio": round(with_rates / as_is, 2)}))
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flights", type=int, default=8)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--mission", default="fast_2d")
    ap.add_argument("--stream-rates", metavar="SPEC",
                    help="compare 2 workers without and with these rates asked for")
    args = ap.parse_args(argv)
    if args.stream_rates:
        return compare_rates(args)
    rates: dict[int, list[float]] = {1: [], 2: []}
    with tempfile.TemporaryDirectory() as d:
        spec = _write_spec(Path(d) / "spec.toml", args)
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
