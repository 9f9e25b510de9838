"""Benchmark the simulator's real-time factor; run by hand, outside the test suite.

Usage (from the repo root)::

    python benchmarks/bench_sim.py                 # both profiles, 5 runs of 60 s simulated
    python benchmarks/bench_sim.py --runs 9 --seconds 120
    python benchmarks/bench_sim.py --udp           # also the MAVLink server case (see below)
    python benchmarks/bench_sim.py --breakdown     # also where the time goes, per component
    python benchmarks/bench_sim.py --micro         # also the micro-costs the code's comments cite

Headless case: the full loop — physics at 500 Hz (RK4), sensors, EKF, autopilot at
250 Hz, vehicle modes — hovering in HOLD after take-off, as fast as one core runs it.
Prints one JSON line per sensor profile: ``profile``, ``real_time_factor`` (simulated
seconds per wall second, the median of the runs), the runs themselves, and the EKF's
share of the wall time (IMU propagation in ``Ekf.process`` and the filter update, which
runs lazily when the control tick reads the estimate). Figures are medians on a shared,
noisy machine.

``--breakdown`` adds one line per profile with the exclusive time of each component in
ms per simulated second, from an instrumented run; each timed call costs more, by the
line's ``timer_overhead_us_per_call`` (measured in the same run).

``--micro`` adds one line per small design choice whose reason a comment in ``sim/``
gives (records, written-out hot code, module constants, the gate's branches, MAVLink
framing, sendto and sleep costs): the microseconds of the choice and of its alternative,
measured with ``timeit`` in this run (``benchmarks/bench_sim_micro.py``).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
import timeit
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.hover import airborne  # noqa: E402


class _Timers:
    """Exclusive wall time per label of wrapped methods (a nested call pauses its caller)."""

    def __init__(self) -> None:
        self.s: dict[str, float] = {}
        self._stack: list[str] = []
        self._t = 0.0

    def wrap(self, obj, name: str, label: str) -> None:
        fn = getattr(obj, name)
        self.s.setdefault(label, 0.0)

        def timed(*args):
            now = time.perf_counter()
            if self._stack:
                self.s[self._stack[-1]] += now - self._t
            self._stack.append(label)
            self._t = now
            try:
                return fn(*args)
            finally:
                now = time.perf_counter()
                self.s[self._stack.pop()] += now - self._t
                self._t = now

        setattr(obj, name, timed)  # an instance attribute: shadows the method


def headless(profile: str, seconds: float, runs: int) -> dict:
    rtf, ekf_share = [], []
    for run in range(runs):
        sim = airborne(profile, seed=run)
        t0 = time.perf_counter()
        sim.run_for(seconds)
        wall = time.perf_counter() - t0
        rtf.append(seconds / wall)
        # A second, instrumented pass for the EKF's share (instrumenting costs time).
        timers = _Timers()
        timers.wrap(sim.ekf, "process", "ekf")
        timers.wrap(sim.ekf, "_update", "ekf")  # the filter update, run lazily
        t0 = time.perf_counter()
        sim.run_for(seconds / 4)
        ekf_share.append(timers.s["ekf"] / (time.perf_counter() - t0))
    return {"case": "headless", "profile": profile,
            "real_time_factor": round(statistics.median(rtf), 1),
            "runs": [round(r, 1) for r in rtf],
            "ekf_share_of_wall": round(statistics.median(ekf_share), 3),
            "simulated_s_per_run": seconds}


def breakdown(profile: str, seconds: float) -> dict:
    """Exclusive time per component, in ms per simulated second (one instrumented run)."""
    sim = airborne(profile, seed=0)
    timers = _Timers()
    for obj, name, label in ((sim.body, "step", "physics"), (sim.body, "truth", "truth"),
                             (sim.sensors, "step", "sensors"),
                             (sim.ekf, "process", "ekf_propagation"),
                             (sim.ekf, "_update", "ekf_update"),
                             (sim, "_control", "control")):
        timers.wrap(obj, name, label)
    t0 = time.perf_counter()
    sim.run_for(seconds)
    wall = time.perf_counter() - t0
    ms = {k: round(v / seconds * 1e3, 2) for k, v in timers.s.items()}
    ms["loop_other"] = round((wall - sum(timers.s.values())) / seconds * 1e3, 2)
    return {"case": "breakdown", "profile": profile, "ms_per_simulated_s": ms,
            "total_ms_per_simulated_s": round(wall / seconds * 1e3, 2),
            "timer_overhead_us_per_call": _timer_overhead_us(),
            "note": "control excludes the EKF update it triggers; instrumented run"}


def _timer_overhead_us(calls: int = 100_000) -> float:
    """What ``_Timers.wrap`` adds to one call (µs): a no-op, timed and not."""

    class Probe:
        def noop(self) -> None:
            pass

    probe = Probe()
    plain = min(timeit.repeat(probe.noop, number=calls, repeat=5))
    _Timers().wrap(probe, "noop", "probe")
    timed = min(timeit.repeat(probe.noop, number=calls, repeat=5))
    return round((timed - plain) / calls * 1e6, 3)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--profiles", default="mocap,gnss")
    ap.add_argument("--udp", action="store_true", help="also benchmark the UDP server")
    ap.add_argument("--breakdown", action="store_true",
                    help="also print the time per component (instrumented run)")
    ap.add_argument("--micro", action="store_true",
                    help="also print the micro-costs the code's comments cite (timeit)")
    args = ap.parse_args(argv)
    print(f"# python {sys.version.split()[0]}; medians of {args.runs} runs; shared machine",
          file=sys.stderr)
    for profile in args.profiles.split(","):
        print(json.dumps(headless(profile, args.seconds, args.runs)), flush=True)
        if args.breakdown:
            print(json.dumps(breakdown(profile, args.seconds)), flush=True)
    if args.micro:
        from benchmarks.bench_sim_micro import micro_cases

        for line in micro_cases():
            print(json.dumps(line), flush=True)
    if args.udp:
        from benchmarks.bench_sim_udp import udp_cases

        for line in udp_cases(args.runs):
            print(json.dumps(line), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
