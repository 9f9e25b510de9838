"""The main job: plan the paper's 2D mission, fly it in the simulator over UDP, log it.

Starts a ``mintime sim`` vehicle in its own process on loopback (as a real SITL runs),
plans the mission (Table II by default), flies it through the bridge over UDP at a
speed-up, writes ``flight.mcap`` and the plots into ``--out``, prints the summary
(flight time against the planned time, tracking RMS and max, estimation RMS), and
stops the vehicle.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

#: The vehicle's offboard-loss timeout (``COM_OF_LOSS_T``, PX4's default 1 s) counts
#: simulated time, so at a speed-up of X a host that deschedules the bridge for 1/X wall
#: seconds fires it: at 5x, 0.2 s, which a shared 2-core CI machine does now and then.
#: The demo's own vehicle gets max(1 s, X * HICCUP_WALL_S), which rides out a hiccup of
#: that much wall time; ``mintime sim`` and ``mintime fly`` keep PX4's default.
HICCUP_WALL_S = 0.5


def offboard_loss_timeout_s(speedup: float) -> float:
    """``COM_OF_LOSS_T`` (s, simulated) for the demo's vehicle at ``speedup``."""
    return max(1.0, speedup * HICCUP_WALL_S)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--mission", default="paper_2d",
                        help="mission file or shipped name (default paper_2d, Table II)")
    parser.add_argument("--method", choices=("accurate", "paper"), default="accurate")
    parser.add_argument("--speedup", type=float, default=10.0,
                        help="simulated seconds per wall second (default 10: the 351 s "
                             "mission takes ~40 s)")
    parser.add_argument("--profile", default="mocap", help="sensor profile: mocap or gnss")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--rate", type=float, default=50.0, help="setpoint rate (Hz)")
    parser.add_argument("--out", type=Path, default=Path("."),
                        help="output folder for flight.mcap and plots (default .)")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")


def run(args: argparse.Namespace) -> int:
    from bridge.cli import load_plan, print_summary
    from bridge.flight import FlyConfig
    from bridge.flight_plot import write_flight_plots
    from bridge.session import fly_session
    from bridge.sitl_process import start_sitl
    from planner import PlannerError

    def progress(msg: str) -> None:
        print(f"[demo] {msg}", file=sys.stderr, flush=True)

    if not (math.isfinite(args.speedup) and 0.1 <= args.speedup <= 200):
        print("mintime demo: error: --speedup must be in 0.1..200", file=sys.stderr)
        return 2
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    progress(f"planning {args.mission} ({args.method})")
    try:
        traj, name, source, text, plan = load_plan(args.mission, args.method, None)
    except (PlannerError, OSError) as exc:
        print(f"mintime demo: error: {exc}", file=sys.stderr)
        return 2
    progress(f"planned {traj.duration_s:.1f} s in {len(traj.segments)} segments")
    try:
        from planner.plots import write_plan_plots

        if plan is not None:  # a stored trajectory has no Plan to draw
            write_plan_plots(plan, out / "plots")
    except Exception as exc:  # noqa: BLE001 - plots are a bonus; the flight still goes
        progress(f"warning: plan plots not written: {exc}")

    loss_t = offboard_loss_timeout_s(args.speedup)
    progress(f"starting the simulated vehicle (speedup {args.speedup:g}x, profile "
             f"{args.profile}, seed {args.seed}, COM_OF_LOSS_T {loss_t:g} s)")
    try:
        vehicle = start_sitl("--profile", args.profile, "--seed", str(args.seed),
                             "--param", f"COM_OF_LOSS_T={loss_t:g}", speedup=args.speedup)
    except RuntimeError as exc:
        print(f"mintime demo: error: {exc}", file=sys.stderr)
        return 4
    t0 = time.monotonic()
    try:
        progress(f"vehicle up ({vehicle.banner}); flying over {vehicle.url}")
        config = FlyConfig(rate_hz=args.rate, progress=progress)
        result = fly_session(traj, vehicle.url, out / "flight.mcap", config, name, source,
                             text, extra_metadata={"seed": args.seed, "profile": args.profile,
                                                   "speedup": args.speedup,
                                                   "com_of_loss_t_s": loss_t,
                                                   "vehicle": vehicle.banner})
    finally:
        vehicle.stop()
    wall = time.monotonic() - t0
    try:
        files = write_flight_plots(traj, result.stats, out / "plots", name)
        progress(f"{len(files)} flight plots written to {out / 'plots'}")
    except Exception as exc:  # noqa: BLE001
        progress(f"warning: flight plots not written: {exc}")
    if result.code not in (0,):
        print(f"mintime demo: error: {result.message}", file=sys.stderr)
    print_summary(result, args.json)
    if not args.json:
        print(f"  wall time {wall:.1f} s for {traj.duration_s:.0f} s of plan at "
              f"{args.speedup:g}x")
        print(f"  the whole analysis: mintime analyze {out / 'flight.mcap'} --report "
              f"{out / 'report.html'}")
    return result.code
