"""Benchmark the bridge; run by hand, outside the test suite.

Usage (from the repo root)::

    python benchmarks/bench_bridge.py               # one demo-like flight + micro-benchmarks
    python benchmarks/bench_bridge.py --runs 5 --speedup 10

Reports, at the default setpoint rate (50 Hz of vehicle time):

- ``cpu_us_per_setpoint``: building, sending and logging one SET_POSITION_TARGET
  (trajectory sample, pymavlink pack, sendto, MCAP JSON), median of micro-runs;
- ``cpu_us_per_logged_message``: receiving, parsing, tracking and logging one
  telemetry message (pymavlink over a loopback socket, then MCAP JSON), median;
- ``trajectory_sample_us``: one plan sample for one time, the scalar path the bridge
  uses per setpoint (``Trajectory.sample(t)`` with a float) against the array path
  with a one-element array, and their ratio;
- ``flight``: a whole flight of the paper's 2D mission against ``mintime sim`` at
  ``--speedup``: bridge CPU seconds (getrusage of this process) per flight minute,
  messages logged, and the log's bytes per flight minute (vehicle clock).
Figures are medians on a shared, noisy machine.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import socket
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("MAVLINK20", "1")

import numpy as np  # noqa: E402
from pymavlink.dialects.v20 import common as m  # noqa: E402

from bridge.flight_log import FlightLog  # noqa: E402
from bridge.fly_config import FlyConfig  # noqa: E402
from bridge.session import fly_session  # noqa: E402
from bridge.setpoints import setpoint_message  # noqa: E402
from bridge.sitl_process import start_sitl  # noqa: E402
from bridge.vehicle_link import VehicleLink  # noqa: E402
from planner import load_mission, plan_mission  # noqa: E402


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def setpoint_cost(traj, n: int, tmp: Path) -> float:
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    link = VehicleLink(f"udpout:127.0.0.1:{sink.getsockname()[1]}",
                       log=FlightLog(tmp / "sp.mcap"))
    t0 = time.perf_counter()
    for k in range(n):
        t = (k * 0.02) % traj.duration_s
        link.send(setpoint_message(traj.sample(t), int(t * 1000)))
    dt = time.perf_counter() - t0
    link.log.close()
    link.close()
    sink.close()
    return dt / n * 1e6


def sample_cost(traj, n: int = 3000) -> dict:
    """µs per plan sample: the scalar path (a float time) and the array path (one time)."""
    times = [(k * 0.02) % traj.duration_s for k in range(n)]
    t0 = time.perf_counter()
    for t in times:
        traj.sample(t)
    scalar = (time.perf_counter() - t0) / n * 1e6
    arrays = [np.array([t]) for t in times]
    t0 = time.perf_counter()
    for t in arrays:
        traj.sample(t)
    array = (time.perf_counter() - t0) / n * 1e6
    return {"scalar": scalar, "array": array}


def receive_cost(n: int, tmp: Path) -> float:
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    port = rx.getsockname()[1]
    rx.close()
    link = VehicleLink(f"udpin:127.0.0.1:{port}", log=FlightLog(tmp / "rx.mcap"))
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    mav = m.MAVLink(None, srcSystem=1, srcComponent=1)
    kinds = [lambda i: m.MAVLink_attitude_message(i, .1, .2, .3, .4, .5, .6),
             lambda i: m.MAVLink_local_position_ned_message(i, 1, 2, 3, .1, .2, .3),
             lambda i: m.MAVLink_highres_imu_message(i * 1000, *([0.1] * 13), 0x1FFF, 0)]
    frames = [kinds[i % 3](i).pack(mav) for i in range(n)]
    got, t_busy = 0, 0.0
    for start in range(0, n, 200):  # batches the socket buffer holds
        for f in frames[start:start + 200]:
            tx.sendto(f, ("127.0.0.1", port))
        t0 = time.perf_counter()
        while got < min(n, start + 200):
            got += link.poll(0.05, max_messages=200)
        t_busy += time.perf_counter() - t0
    link.log.close()
    link.close()
    return t_busy / got * 1e6


def flight(traj, speedup: float, tmp: Path) -> dict:
    vehicle = start_sitl(speedup=speedup)
    log = tmp / "flight.mcap"
    try:
        c0, w0 = _cpu(), time.monotonic()
        result = fly_session(traj, vehicle.url, log, FlyConfig())
        cpu, wall = _cpu() - c0, time.monotonic() - w0
    finally:
        vehicle.stop()
    from tools.analysis.summary import analyze

    figures = analyze(log).result
    minutes = result.stats.flown_s / 60.0
    return {"exit_code": result.code, "flown_s": round(result.stats.flown_s, 1),
            "wall_s": round(wall, 1), "bridge_cpu_s": round(cpu, 2),
            "bridge_cpu_s_per_flight_minute": round(cpu / minutes, 2),
            "log_bytes": log.stat().st_size,
            "log_bytes_per_flight_minute": int(log.stat().st_size / minutes),
            "setpoint_rate_hz": round(figures["setpoint_rate_hz"], 2),
            "tracking_rms_m": round(figures["tracking_rms_m"], 4)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--speedup", type=float, default=10.0)
    ap.add_argument("--no-flight", action="store_true")
    args = ap.parse_args(argv)
    traj = plan_mission(load_mission("paper_2d")).trajectory
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        sp = statistics.median(setpoint_cost(traj, 3000, tmp) for _ in range(args.runs))
        rx = statistics.median(receive_cost(3000, tmp) for _ in range(args.runs))
        samples = [sample_cost(traj) for _ in range(args.runs)]
        scalar = statistics.median(s["scalar"] for s in samples)
        array = statistics.median(s["array"] for s in samples)
        out = {"case": "bridge", "cpu_us_per_setpoint": round(sp, 1),
               "cpu_us_per_logged_message": round(rx, 1),
               "trajectory_sample_us": {"scalar": round(scalar, 2), "array": round(array, 2),
                                        "array_over_scalar": round(array / scalar, 1)},
               "runs": args.runs}
        if not args.no_flight:
            out["flight"] = flight(traj, args.speedup, tmp)
            out["flight"]["speedup"] = args.speedup
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
