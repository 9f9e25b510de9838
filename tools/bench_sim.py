"""Benchmark the simulator's real-time factor; run by hand, outside the test suite.

Usage (from the repo root)::

    python tools/bench_sim.py                 # both profiles, 5 runs of 60 s simulated
    python tools/bench_sim.py --runs 9 --seconds 120
    python tools/bench_sim.py --udp           # also the MAVLink server case (see below)

Headless case: the full loop — physics at 500 Hz (RK4), sensors, EKF, autopilot at
250 Hz, vehicle modes — hovering in HOLD after take-off, as fast as one core runs it.
Prints one JSON line per sensor profile: ``profile``, ``real_time_factor`` (simulated
seconds per wall second, the median of the runs), the runs themselves, and the EKF's
share of the wall time. Figures are medians on a shared, noisy machine.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sim.modes import FlightMode  # noqa: E402
from sim.simulation import SimConfig, Simulation  # noqa: E402


def _airborne(profile: str, seed: int) -> Simulation:
    sim = Simulation(SimConfig(sensor_profile=profile, seed=seed))
    if not sim.run_until(lambda s: s.estimate().healthy, 30.0):
        raise RuntimeError("EKF did not converge")
    sim.vehicle.arm()
    sim.vehicle.takeoff(2.5)
    sim.run_until(lambda s: s.vehicle.status.mode is FlightMode.HOLD, 20.0)
    return sim


def headless(profile: str, seconds: float, runs: int) -> dict:
    rtf, ekf_share = [], []
    for run in range(runs):
        sim = _airborne(profile, seed=run)
        ekf_time = [0.0]
        process = sim.ekf.process

        def timed(m, _p=process, _acc=ekf_time):
            t = time.perf_counter()
            _p(m)
            _acc[0] += time.perf_counter() - t

        t0 = time.perf_counter()
        sim.run_for(seconds)
        wall = time.perf_counter() - t0
        rtf.append(seconds / wall)
        # A second, instrumented pass for the EKF's share (instrumenting costs time).
        sim.ekf.process = timed
        t0 = time.perf_counter()
        sim.run_for(seconds / 4)
        ekf_share.append(ekf_time[0] / (time.perf_counter() - t0))
    return {"case": "headless", "profile": profile,
            "real_time_factor": round(statistics.median(rtf), 1),
            "runs": [round(r, 1) for r in rtf],
            "ekf_share_of_wall": round(statistics.median(ekf_share), 3),
            "simulated_s_per_run": seconds}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--profiles", default="mocap,gnss")
    ap.add_argument("--udp", action="store_true", help="also benchmark the UDP server")
    args = ap.parse_args(argv)
    print(f"# python {sys.version.split()[0]}; medians of {args.runs} runs; shared machine",
          file=sys.stderr)
    for profile in args.profiles.split(","):
        print(json.dumps(headless(profile, args.seconds, args.runs)), flush=True)
    if args.udp:
        from tools.bench_sim_udp import udp_cases

        for line in udp_cases(args.runs):
            print(json.dumps(line), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
