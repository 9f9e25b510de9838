"""The main job: plan the paper's 2D mission, fly it in the simulator over UDP, log it,
analyse the log.

Starts a ``mintime sim`` vehicle in its own process on loopback (as a real SITL runs),
plans the mission (Table II by default), flies it through the bridge over UDP at a
speed-up, writes ``flight.mcap`` into ``--out``, stops the vehicle, and then analyses
the log it just wrote with ``mintime analyze`` (``tools.analysis``): the summary it
prints (flight time against the planned time, tracking RMS and max, estimation RMS,
the setpoint rate, the limit checks) and the plots in ``--out/plots`` are exactly what
``mintime analyze flight.mcap`` gives on that file. The bridge only logs; the live
checks it ran during the flight are printed beside them.

The speed-up is one this machine holds: by default (``--speedup auto``) the demo asks
for 10x (``max``: 20x), and when the flight's start-up check (``bridge.startup_pace``: the
bridge's and the vehicle's load and the vehicle's clock, over the pre-arm stream) finds
the machine cannot hold it, the vehicle is restarted at the speed-up the check names. A
speed-up given explicitly is refused, not lowered (exit 7).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

from bridge.cli import add_live_argument, add_monitor_arguments, live_checks_line, response_options
from sim.cli import param_arg, triple_arg

#: what ``--speedup auto`` and ``--speedup max`` ask for first
AUTO_SPEEDUP = {"auto": 10.0, "max": 20.0}
AUTO_TRIES = 3


def _speedup(text: str) -> float | str:
    """``--speedup``: a number in 0.1..200, ``auto`` or ``max``."""
    if text in AUTO_SPEEDUP:
        return text
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number, auto or max: {text!r}") from None
    if not (math.isfinite(value) and 0.1 <= value <= 200):
        raise argparse.ArgumentTypeError("must be in 0.1..200, auto or max")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--mission", default="paper_2d",
                        help="mission file or shipped name (default paper_2d, Table II)")
    parser.add_argument("--method", choices=("accurate", "paper"), default="accurate")
    parser.add_argument("--speedup", type=_speedup, default="auto", metavar="X|auto|max",
                        help="simulated seconds per wall second; auto (default): 10x, or "
                             "what the start-up check finds this machine holds if less "
                             "(the 351 s mission takes ~40 s at 10x); max: the same from "
                             "20x")
    parser.add_argument("--lockstep", action="store_true",
                        help="fly in lockstep: the vehicle in this process, on the "
                             "vehicle's clock, as fast as the CPU goes and exactly "
                             "repeatable for a --seed (--speedup does not apply)")
    parser.add_argument("--profile", default="mocap", help="sensor profile: mocap or gnss")
    parser.add_argument("--airframe", default="iris",
                        help="the vehicle's airframe and tuning (sim.airframe): iris, or "
                             "px4_sih (PX4 SIH's quadrotor flown with PX4's default tuning)")
    parser.add_argument("--wind", type=triple_arg, metavar="N,E,D",
                        help="steady wind on the vehicle (m/s)")
    parser.add_argument("--gusts", type=float, default=0.0, metavar="STD",
                        help="gust standard deviation (m/s)")
    parser.add_argument("--param", "-p", action="append", default=[], type=param_arg,
                        metavar="NAME=VALUE",
                        help="set a vehicle parameter at start-up (repeatable)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--rate", type=float, default=50.0, help="setpoint rate (Hz)")
    parser.add_argument("--out", type=Path, default=Path("."),
                        help="output folder for flight.mcap and plots (default .)")
    add_monitor_arguments(parser)
    add_live_argument(parser)
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")


#: The analysis figures the demo's summary carries (``mintime analyze --json`` keys, the
#: same values: they are read from its result, not recomputed).
SUMMARY_KEYS = ("mission", "complete", "planned_time_s", "flown_time_s", "tracking_rms_m",
                "tracking_max_m", "tracking_max_at_s", "vertical_rms_m", "heading_rms_deg",
                "estimate_tracking_rms_m", "estimation_rms_m", "estimation_inside_2sigma",
                "setpoint_rate_hz", "setpoint_jitter_ms", "link_loss_fraction", "violations",
                "missing")


def run(args: argparse.Namespace) -> int:
    from bridge.cli import monitor_limits, open_live_view
    from bridge.exit_codes import ExitCode

    try:
        limits = monitor_limits(args)
    except ValueError as exc:
        print(f"mintime demo: error: {exc}", file=sys.stderr)
        return ExitCode.REFUSED
    try:   # before the vehicle starts: a port in use refuses the demo
        live = open_live_view(args.live, "mintime demo")
    except OSError as exc:   # bridge.live_view.LiveViewError: the port is taken
        print(f"mintime demo: error: {exc}", file=sys.stderr)
        return ExitCode.REFUSED
    try:
        return _run(args, limits, live)
    finally:
        if live is not None:
            live.close()


def _run(args: argparse.Namespace, limits, live) -> int:
    """The demo with its limits checked and its live view (or None) open."""
    from bridge.cli import load_plan
    from bridge.exit_codes import ExitCode
    from planner import PlannerError

    def progress(msg: str) -> None:
        print(f"[demo] {msg}", file=sys.stderr, flush=True)

    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    progress(f"planning {args.mission} ({args.method})")
    try:
        traj, name, source, text, plan = load_plan(args.mission, args.method, None)
    except (PlannerError, OSError) as exc:
        print(f"mintime demo: error: {exc}", file=sys.stderr)
        return ExitCode.REFUSED
    progress(f"planned {traj.duration_s:.1f} s in {len(traj.segments)} segments")
    try:
        from planner.plots import write_plan_plots

        if plan is not None:  # a stored trajectory has no Plan to draw
            write_plan_plots(plan, out / "plots")
    except Exception as exc:  # noqa: BLE001 - plots are a bonus; the flight still goes
        progress(f"warning: plan plots not written: {exc}")

    t0 = time.monotonic()
    if args.lockstep:
        speedup = None
        result = _fly_lockstep(args, traj, name, source, text, limits, progress, live)
        if result is None:
            return ExitCode.REFUSED
    else:
        result, speedup = _fly_at_a_holdable_speedup(args, traj, name, source, text, limits,
                                                     progress, live)
        if result is None:
            return ExitCode.VEHICLE_LOST
    wall = time.monotonic() - t0
    if result.code != ExitCode.OK:
        print(f"mintime demo: error: {result.message}", file=sys.stderr)
    analysis = _analyse(result.log_path, out / "plots", progress)
    summary = {"exit_code": int(result.code), "message": result.message,
               "log": str(result.log_path), "speedup": speedup, "lockstep": args.lockstep,
               "wall_time_s": wall,
               "setpoints_sent": result.stats.setpoints,
               **({k: analysis.result[k] for k in SUMMARY_KEYS} if analysis else {}),
               "live_checks": result.monitor, "startup_check": result.startup}
    if args.json:
        print(json.dumps(summary, indent=2, allow_nan=False))
        return result.code
    from tools.analysis.summary import text_summary

    print(f"{result.message}; log: {result.log_path}")
    if analysis is not None:
        print(text_summary(analysis.result))
    print(live_checks_line(result.monitor))
    pace = "in lockstep" if args.lockstep else f"at {speedup:g}x"
    print(f"  wall time {wall:.1f} s for {traj.duration_s:.0f} s of plan {pace}")
    print(f"  the same figures, and more: mintime analyze {out / 'flight.mcap'} --report "
          f"{out / 'report.html'}")
    return result.code


def _fly_at_a_holdable_speedup(args, traj, name, source, text, limits, progress,
                               live=None):
    """The flight over UDP: (SessionResult or None, the speed-up flown at). With
    ``--speedup auto``/``max``, a start-up check that finds the machine cannot hold the
    pace restarts the vehicle at the speed-up it measured (up to ``AUTO_TRIES``); an
    explicit speed-up is refused, not lowered, and the message says what would hold."""
    from bridge.exit_codes import ExitCode

    auto = isinstance(args.speedup, str)
    speedup = AUTO_SPEEDUP[args.speedup] if auto else args.speedup
    for attempt in range(AUTO_TRIES if auto else 1):
        result = _fly(args, traj, name, source, text, speedup, limits, progress, live)
        if result is None:
            return None, speedup
        holdable = result.startup.get("holdable_speedup")
        refused = result.code == ExitCode.DEGRADED and result.phase == "pre-stream"
        if not (auto and refused and holdable and holdable < speedup
                and attempt + 1 < AUTO_TRIES):
            break
        progress(f"{result.message}: flying at {holdable:g}x instead")
        speedup = holdable
    if refused and not auto and holdable:
        result.message += f" (run with --speedup auto, or --speedup {holdable:g})"
    return result, speedup


def _analyse(log_path: Path, plots: Path, progress):
    """``tools.analysis.summary.analyze`` on the flight's log, and its plots; None when
    the log cannot be read (the reason is printed)."""
    from tools.analysis.heap import map_large_blocks
    from tools.analysis.log_reader import LogFileError
    from tools.analysis.plots import write_flight_plots
    from tools.analysis.summary import analyze

    map_large_blocks()   # the flight is over: what the analysis frees goes back at once
    try:
        analysis = analyze(log_path)
    except LogFileError as exc:
        print(f"mintime demo: error: the log cannot be analysed: {exc}", file=sys.stderr)
        return None
    try:
        files = write_flight_plots(analysis.data, plots)
        progress(f"{len(files)} flight plots written to {plots}")
    except Exception as exc:  # noqa: BLE001 - plots are a bonus; the figures still print
        progress(f"warning: flight plots not written: {exc}")
    return analysis


def vehicle_arguments(args) -> list[str]:
    """``mintime sim`` options for the demo's --airframe, --wind, --gusts and --param."""
    out = ["--airframe", args.airframe] if args.airframe != "iris" else []
    if args.wind:
        out += ["--wind", ",".join(f"{c:g}" for c in args.wind)]
    if args.gusts:
        out += ["--gusts", f"{args.gusts:g}"]
    for name, value in args.param:
        out += ["--param", f"{name}={value:g}"]
    return out


def _fly(args, traj, name, source, text, speedup: float, limits, progress, live=None):
    """One vehicle, one flight at ``speedup`` (served to ``live``, a LiveView, if not
    None): the SessionResult, or None when the vehicle did not start."""
    from bridge.fly_config import FlyConfig, ReplanConfig
    from bridge.session import fly_session
    from bridge.sitl_process import offboard_loss_timeout_s, start_sitl

    loss_t = offboard_loss_timeout_s(speedup)
    progress(f"starting the simulated vehicle (speedup {speedup:g}x, profile "
             f"{args.profile}, seed {args.seed}, COM_OF_LOSS_T {loss_t:g} s)")
    try:
        vehicle = start_sitl("--profile", args.profile, "--seed", str(args.seed),
                             *vehicle_arguments(args), speedup=speedup)
    except RuntimeError as exc:
        print(f"mintime demo: error: {exc}", file=sys.stderr)
        return None
    try:
        progress(f"vehicle up ({vehicle.banner}); flying over {vehicle.url}")
        config = FlyConfig(rate_hz=args.rate, progress=progress, limits=limits,
                           startup_check=not args.no_startup_check,
                           replan=ReplanConfig(rate_hz=args.replan),
                           response=response_options(args), stream_rates=args.stream_rates)
        return fly_session(traj, vehicle.url, args.out / "flight.mcap", config, name, source,
                           text, extra_metadata={"seed": args.seed, "profile": args.profile,
                                                 "speedup": speedup,
                                                 "com_of_loss_t_s": loss_t,
                                                 "vehicle": vehicle.banner}, live=live)
    finally:
        vehicle.stop()


def _fly_lockstep(args, traj, name, source, text, limits, progress, live=None):
    """The flight in lockstep (``tools.lockstep``, served to ``live`` if not None): the
    SessionResult, or None when the vehicle could not be built (the reason is printed)."""
    from bridge.fly_config import FlyConfig, ReplanConfig
    from tools.lockstep import LockstepVehicle, fly_lockstep

    try:
        vehicle = LockstepVehicle(profile=args.profile, seed=args.seed, params=args.param,
                                  airframe=args.airframe,
                                  wind_ned_m_s=args.wind or (0.0, 0.0, 0.0),
                                  gust_std_m_s=args.gusts)
    except (ValueError, KeyError) as exc:
        print(f"mintime demo: error: {exc}", file=sys.stderr)
        return None
    progress(f"flying in lockstep (profile {args.profile}, seed {args.seed}): the vehicle "
             "in this process, on its own clock")
    config = FlyConfig(rate_hz=args.rate, progress=progress, limits=limits,
                       replan=ReplanConfig(rate_hz=args.replan, latency_s=args.replan_latency),
                       response=response_options(args), stream_rates=args.stream_rates)
    return fly_lockstep(traj, args.out / "flight.mcap", vehicle, config, name, source, text,
                        live=live)
