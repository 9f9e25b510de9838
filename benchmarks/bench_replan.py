"""Benchmark: the solve latency of one in-flight replan (``planner.replan``), warm-started
from the current plan, against the offline plan of the same mission (the baseline,
measured in the same run).

For each mission: plan it, then replan from ``--samples`` instants spread over the
flight, each from the plan's own state there displaced as a gust would (``--offset`` m
sideways, speed ``--speed-excess`` over the plan's). Prints the median and p95 of the
replan's wall time (ms), its iterations, the share that converged, and the offline
plan's wall time.

    python benchmarks/bench_replan.py [--missions paper_2d fast_2d] [--samples 60]
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time

import numpy as np


def _pct(xs, q):
    return float(np.percentile(np.asarray(xs, float), q)) if xs else math.nan


def bench(name: str, samples: int, offset_m: float, speed_excess: float) -> dict:
    from planner.mission import load_mission
    from planner.plan import plan_mission
    from planner.replan import Replanner

    mission = load_mission(name)
    t = time.perf_counter()
    plan = plan_mission(mission)
    offline_s = time.perf_counter() - t
    traj = plan.trajectory
    rp = Replanner(mission)
    build_s = rp.prepare()
    lat, iters, ok = [], [], 0
    for t_eff in np.linspace(0.05, 0.95, samples) * traj.duration_s:
        s = traj.sample(float(t_eff))
        yaw = float(s.yaw_rad)
        side = np.array([-math.sin(yaw), math.cos(yaw), 0.0]) * offset_m
        vel = s.vel_ned_m_s * (1.0 + speed_excess)
        t0 = time.perf_counter()
        r = rp.replan(traj, float(t_eff), s.pos_ned_m + side, vel)
        if r.status == "skipped":
            continue
        lat.append((time.perf_counter() - t0) * 1e3)
        iters.append(r.iterations)
        ok += r.success
    return {"mission": name, "offline_s": offline_s, "build_s": build_s,
            "replans": len(lat), "converged": ok, "p50_ms": _pct(lat, 50),
            "p95_ms": _pct(lat, 95), "max_ms": max(lat) if lat else math.nan,
            "iterations_median": statistics.median(iters) if iters else math.nan}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--missions", nargs="+", default=["paper_2d", "fast_2d"])
    ap.add_argument("--samples", type=int, default=60)
    ap.add_argument("--offset", type=float, default=0.05, help="sideways offset (m)")
    ap.add_argument("--speed-excess", type=float, default=0.05,
                    help="speed over the plan's, a share (0.05: 5 %%)")
    args = ap.parse_args(argv)
    print(f"{'mission':12s} {'offline plan':>12s} {'build':>7s} {'replans':>8s} "
          f"{'converged':>9s} {'p50':>8s} {'p95':>8s} {'max':>8s} {'iter':>5s}")
    for name in args.missions:
        r = bench(name, args.samples, args.offset, args.speed_excess)
        print(f"{r['mission']:12s} {r['offline_s']:10.2f} s {r['build_s']:5.2f} s "
              f"{r['replans']:8d} {r['converged']:9d} {r['p50_ms']:6.1f} ms "
              f"{r['p95_ms']:6.1f} ms {r['max_ms']:6.1f} ms {r['iterations_median']:5.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
