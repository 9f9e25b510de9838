"""Fly a mission (planned on the spot) or a stored trajectory on a MAVLink vehicle.

Connects to the vehicle (default PX4's offboard API port, ``udpin:127.0.0.1:14540``),
streams SET_POSITION_TARGET_LOCAL_NED setpoints on the vehicle's clock, and logs
everything to an MCAP file. Exit status: ``bridge.exit_codes.ExitCode`` (0 flown, 2
refused or bad input, 3 the vehicle left OFFBOARD, 4 the vehicle was lost or never found,
5/6 a command or wait timed out, 7 the flight could not be flown correctly (tracking or
timing past the live limits; the vehicle is left in HOLD), 8 the vehicle's mission
changed while its plan was flown (left in HOLD), 130 interrupted (the vehicle is left
in HOLD, or LAND with ``--on-interrupt land``).

With a QGroundControl ``.plan`` / ``QGC WPL 110`` file, or ``--vehicle-mission`` (the
mission and fence stored on the vehicle), the plan is made once the vehicle is found,
around its home, and checked against the fence (``bridge.vehicle_mission``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("plan", nargs="?",
                        help="mission TOML / shipped mission name (planned now), a "
                             "QGroundControl .plan or QGC WPL 110 file (placed around the "
                             "vehicle's home and planned once it is found), or a "
                             "trajectory JSON from `mintime plan --out`")
    parser.add_argument("--vehicle-mission", action="store_true",
                        help="download the mission and fence stored on the vehicle (as a "
                             "ground station uploaded them), plan a minimum-time path "
                             "through its waypoints (headings and speeds free), check it "
                             "against the fence, fly it, then end as the mission does "
                             "(LAND, RTL, or hold)")
    parser.add_argument("--limits", metavar="MISSION",
                        help="plan a waypoint mission with the [limits] of this mission "
                             "TOML or shipped name (default: fast_2d's small-quadrotor "
                             "limits, 3 m/s, 2 m/s2)")
    parser.add_argument("--fence-margin", type=float, default=1.0, metavar="M",
                        help="refuse a plan that comes closer than M metres to the fence "
                             "(default 1)")
    parser.add_argument("--url", default="udpin:127.0.0.1:14540",
                        help="pymavlink URL of the vehicle (default udpin:127.0.0.1:14540, "
                             "PX4's offboard API port; udpout:127.0.0.1:14580 also works)")
    parser.add_argument("--instance", type=int,
                        help="PX4 SITL instance N: shorthand for udpin:127.0.0.1:14540+N "
                             "(above 9, where PX4 SITL sends every instance to 14549: "
                             "udpout:127.0.0.1:14580+N); its autopilot is system N+1, "
                             "found on the link")
    parser.add_argument("--system-id", type=int, default=None, metavar="ID",
                        help="fly the autopilot of this MAVLink system (default: the first "
                             "autopilot heard on the link, as MAVSDK does)")
    parser.add_argument("--method", choices=("accurate", "paper"), default="accurate")
    parser.add_argument("--rate", type=float, default=50.0,
                        help="setpoint rate in vehicle-clock Hz (default 50)")
    parser.add_argument("--log", type=Path, default=Path("flight.mcap"),
                        help="MCAP log file (default flight.mcap)")
    parser.add_argument("--signing-key", metavar="KEY",
                        help="MAVLink 2 signing: 64 hex digits or a passphrase (SHA-256)")
    parser.add_argument("--relative", action="store_true",
                        help="shift the plan horizontally to start where the vehicle is")
    parser.add_argument("--no-land", action="store_true", help="end in HOLD, do not land")
    parser.add_argument("--on-interrupt", choices=("hold", "land"), default="hold")
    parser.add_argument("--connect-timeout", type=float, default=20.0, metavar="S",
                        help="give up if no vehicle heartbeat within S wall seconds")
    add_monitor_arguments(parser)
    add_live_argument(parser)
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.add_argument("--quiet", "-q", action="store_true", help="no progress lines")


#: the live view's host when ``--live`` names only a port: this machine only
LIVE_HOST = "127.0.0.1"


def live_address(text: str) -> tuple[str, int]:
    """``--live [HOST:]PORT``: (host, port); the host defaults to ``LIVE_HOST``, port 0
    picks a free one. argparse's type: ArgumentTypeError on anything else."""
    host, sep, port = text.rpartition(":")
    host = host.strip("[]") if sep else LIVE_HOST
    try:
        number = int(port)
    except ValueError:
        number = -1
    if not host or not 0 <= number <= 65535:
        raise argparse.ArgumentTypeError(f"expected [HOST:]PORT with PORT in 0..65535, "
                                         f"got {text!r}")
    return host, number


def add_live_argument(parser: argparse.ArgumentParser, what: str = "the flight") -> None:
    """``--live [HOST:]PORT``, shared by fly, demo and sim."""
    parser.add_argument("--live", type=live_address, default=None, metavar="[HOST:]PORT",
                        help=f"serve {what} live to Foxglove (Open connection, Foxglove "
                             f"WebSocket, ws://HOST:PORT) while it flies; HOST defaults to "
                             f"{LIVE_HOST} (this machine only), PORT 0 picks a free one; "
                             "layout: tools/foxglove/mintime-layout.json")


def open_live_view(address: tuple[str, int] | None, prog: str):
    """The live view at ``address`` (``live_address``), its URL said on stderr; None when
    not asked for. ``bridge.live_view.LiveViewError`` (an OSError) when it cannot listen
    there: one line naming host and port, to print."""
    if address is None:
        return None
    from bridge.live_view import LiveView

    view = LiveView.start(*address)
    print(f"{prog}: live view on {view.url}", file=sys.stderr, flush=True)
    return view


def stream_rates_argument(text: str) -> dict[str, float]:
    """``--stream-rates``: ``bridge.stream_rates.parse_stream_rates``, for argparse."""
    from bridge.stream_rates import parse_stream_rates

    try:
        return parse_stream_rates(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_monitor_arguments(parser: argparse.ArgumentParser) -> None:
    """The live checks' limits (``bridge.flight_monitor``), shared by fly and demo."""
    from bridge.exit_codes import describe
    from bridge.flight_monitor import MonitorLimits
    from bridge.tracking_loop import DEFAULT_GAINS

    d = MonitorLimits()
    parser.add_argument("--max-tracking-error", type=float, default=d.tracking_abort_m,
                        metavar="M", help="end the flight in HOLD (exit 7) when the "
                        "vehicle's estimate stays farther than M metres from the plan for "
                        f"{d.sustain_s:g} s (default {d.tracking_abort_m:g}; warns past "
                        f"{d.tracking_warn_m:g})")
    parser.add_argument("--max-timing-error", type=float, default=None, metavar="S",
                        help="end the flight in HOLD (exit 7) when the clock lead or "
                        "setpoint gaps stay above S vehicle seconds for "
                        f"{d.sustain_s:g} s (default: the time in which the plan moves the "
                        "--max-tracking-error, within 0.1..5 s; warns at a quarter of it)")
    parser.add_argument("--stream-rates", type=stream_rates_argument, default={},
                        metavar="SPEC",
                        help="ask the vehicle for these telemetry rates once it is found "
                             "(MAV_CMD_SET_MESSAGE_INTERVAL): NAME=HZ,... (0 stops a "
                             "stream) or 'lean' (stops the streams neither the bridge nor "
                             "the analysis reads); the log says what was asked "
                             "(default: the vehicle's own rates)")
    parser.add_argument("--no-startup-check", action="store_true",
                        help="fly even when the start-up check finds this machine cannot "
                             "hold the pace (it then only warns)")
    parser.add_argument("--replan", type=float, default=None, metavar="HZ",
                        help="replan the rest of the mission in flight, HZ times a vehicle "
                             "second, from the vehicle's estimate (warm-started IPOPT), and "
                             "splice it into the setpoint stream (bridge.replanning)")
    parser.add_argument("--drag-ff", default="off", metavar="auto|off|C",
                        help="the drag feed-forward on the acceleration setpoints "
                             "(bridge.vehicle_response): auto identifies the vehicle's drag "
                             "in a 4 s manoeuvre before the plan (out along its first "
                             "heading and back) and adds it: fly PX4 with auto (docs/px4.md); off "
                             "(default) identifies it from the plan's motion and logs it "
                             "only; C adds C m/s2 per m/s from the start")
    parser.add_argument("--max-heading-std", type=float, default=3.0, metavar="DEG",
                        help="start the plan only once the vehicle's own heading "
                             "uncertainty (ODOMETRY's yaw variance, 1 sigma) is at most DEG, "
                             "flying out-and-back manoeuvres until it is (PX4 arms at about "
                             "11 deg and learns its heading only in flight); 0: do not wait")
    parser.add_argument("--track-gains", default=None, metavar="KP,KV|off",
                        help="the companion's outer tracking loop (bridge.tracking_loop): "
                             "adds KP (1/s2) times the estimate's position error and KV "
                             "(1/s) times its velocity error to the acceleration setpoints "
                             f"(default {','.join(f'{g:g}' for g in DEFAULT_GAINS)}; off: "
                             "the autopilot's own loops alone)")
    parser.add_argument("--replan-latency", type=float, default=None, metavar="S",
                        help="lockstep only: charge each replan S vehicle seconds instead of "
                             "its measured solve time, so the flight repeats exactly")
    parser.epilog = f"exit status: {describe()}"


def response_options(args: argparse.Namespace):
    """``FlyConfig.response``: how the bridge meets the vehicle's response (the drag
    feed-forward, the heading to start on, the outer tracking loop), shared by fly and
    demo; checked by ``monitor_limits``."""
    from bridge.fly_config import ResponseConfig

    return ResponseConfig(drag_ff=args.drag_ff, max_heading_std_deg=args.max_heading_std,
                          track_gains=args.track_gains)


def monitor_limits(args: argparse.Namespace):
    """``MonitorLimits`` from the command line (ValueError on a bad value)."""
    from bridge.flight_monitor import MonitorLimits
    from bridge.tracking_loop import tracking_loop
    from bridge.vehicle_response import drag_compensation

    d = MonitorLimits()
    timing = args.max_timing_error
    drag_compensation(getattr(args, "drag_ff", None))   # ValueError for a bad one
    tracking_loop(getattr(args, "track_gains", None))
    heading = getattr(args, "max_heading_std", 3.0)
    if not (math.isfinite(heading) and 0.0 <= heading <= 90.0):
        raise ValueError(f"--max-heading-std must be in 0..90 deg, got {heading:g}")
    replan = getattr(args, "replan", None)
    if replan is not None and not (0.05 <= replan <= 100.0):
        raise ValueError(f"--replan must be in 0.05..100 Hz, got {replan:g}")
    fixed = getattr(args, "replan_latency", None)
    if fixed is not None and (replan is None or not getattr(args, "lockstep", False)
                              or not 0.0 <= fixed <= 10.0):
        raise ValueError("--replan-latency (0..10 s) goes with --replan in a lockstep flight "
                         "(mintime demo --lockstep): over UDP a replan costs what it takes")
    return MonitorLimits(tracking_warn_m=min(d.tracking_warn_m, args.max_tracking_error),
                         tracking_abort_m=args.max_tracking_error,
                         timing_warn_s=None if timing is None else timing / 4,
                         timing_abort_s=timing)


def load_plan(spec: str, method: str, progress):
    """(trajectory, mission name, source path, mission text, plan) for a mission or a
    JSON file; ``plan`` is the ``planner.Plan`` when one was solved here, else None."""
    from planner import PlannerError, Trajectory, load_mission, plan_mission

    path = Path(spec)
    if path.suffix == ".json":
        traj = Trajectory.load(path)
        return traj, str(traj.metadata.get("mission", path.stem)), str(path), "", None
    mission = load_mission(spec)
    plan = plan_mission(mission, method, progress=progress)
    failed = [f"{s.start}->{s.end}" for s in plan.segments if not s.success]
    if failed:
        raise PlannerError(f"the planner did not converge on {', '.join(failed)}")
    return plan.trajectory, mission.name, mission.source, mission.source_text, plan


def vehicle_plan_preparer(args: argparse.Namespace, progress):
    """The ``prepare`` of a session that plans on the vehicle's data: its own mission
    (``--vehicle-mission``) or a ground-station file around its home. Raises
    PlannerError / ValueError for bad arguments, before any vehicle is contacted."""
    from planner import PlannerError, load_mission
    from planner.limits import SMALL_QUADROTOR
    from planner.qgc_files import read_waypoint_file

    if args.vehicle_mission and args.plan:
        raise ValueError("--vehicle-mission plans the vehicle's own mission: give no "
                         f"mission file (got {args.plan!r})")
    if not (0.0 <= args.fence_margin <= 100.0):
        raise ValueError("--fence-margin must be in 0..100 m")
    limits = load_mission(args.limits).limits if args.limits else SMALL_QUADROTOR
    waypoint_file = None if args.vehicle_mission else read_waypoint_file(args.plan)
    if args.relative:
        raise PlannerError("--relative does not apply to a waypoint mission: its "
                           "positions are geodetic")

    def prepare(link):
        from bridge.vehicle_mission import prepare_vehicle_plan

        return prepare_vehicle_plan(link, limits, args.method, waypoint_file,
                                    args.fence_margin, progress)

    return prepare


def instance_url(instance: int) -> str:
    """The companion's URL of PX4 SITL instance ``instance``, as PX4 SITL plans its ports
    (``px4-rc.mavlink``): it sends its onboard link to 14540+N, but every instance above
    9 to 14549, so those are reached by sending to them first (14580+N: PX4 answers the
    sender)."""
    if not 0 <= instance <= 99:
        raise ValueError(f"--instance must be in 0..99, got {instance}")
    return f"udpin:127.0.0.1:{14540 + instance}" if instance <= 9 else \
        f"udpout:127.0.0.1:{14580 + instance}"


def parse_key(text: str | None) -> bytes | None:
    """``--signing-key``: 64 hex digits (the secret), or a passphrase hashed with SHA-256
    as MAVProxy's ``signing setup`` and ``mintime sim`` hash it; None when not given (or
    given empty). ValueError for a key of whitespace only, as the vehicle says of it."""
    if not text:
        return None
    from planner.signing_key import parse_signing_key

    try:
        return parse_signing_key(text)
    except ValueError as exc:
        raise ValueError(f"--signing-key: {exc}") from None


def print_summary(result, as_json: bool) -> None:
    """What the bridge itself knows of the flight: how it ended, the plan's and the
    flown time, the setpoints sent, the live checks. The figures of the flight
    (tracking, estimation, limits, link) are ``mintime analyze``'s, from the log."""
    summary = {"exit_code": int(result.code), "message": result.message,
               "log": str(result.log_path), **result.stats.summary(),
               "live_checks": result.monitor, "startup_check": result.startup}
    if as_json:
        print(json.dumps(summary, indent=2, allow_nan=False))
        return
    s = summary
    print(f"{result.message}; log: {result.log_path}")
    print(f"  planned {s['planned_time_s']:.1f} s, flown {s['flown_time_s']:.1f} s; "
          f"{s['setpoints_sent']} setpoints sent")
    print(live_checks_line(result.monitor))
    print(f"  the flight's figures: mintime analyze {result.log_path}")


def live_checks_line(live: dict) -> str:
    """The live checks' worst figures (``FlightMonitor.summary``), one line."""
    if not live:
        return "  live checks: none ran (the flight did not start)"
    return (f"  live checks: tracking worst {100 * live['tracking_worst_m']:.1f} cm, timing "
            f"worst {1000 * live['timing_worst_s']:.0f} ms, telemetry backlog worst "
            f"{1000 * live['backlog_worst_s']:.0f} ms (vehicle time); "
            f"{live['warnings']} warning(s)")


def run(args: argparse.Namespace) -> int:
    from bridge.fly_config import FlyConfig, ReplanConfig
    from bridge.session import fly_session
    from planner import PlannerError

    def progress(msg: str) -> None:
        if not args.quiet:
            print(f"[fly] {msg}", file=sys.stderr, flush=True)

    if not args.plan and not args.vehicle_mission:
        print("mintime fly: error: give a mission (file or shipped name) or "
              "--vehicle-mission", file=sys.stderr)
        return 2
    if not (0.5 <= args.rate <= 1000.0):
        print("mintime fly: error: --rate must be in 0.5..1000 Hz", file=sys.stderr)
        return 2
    try:
        limits = monitor_limits(args)
    except ValueError as exc:
        print(f"mintime fly: error: {exc}", file=sys.stderr)
        return 2
    try:
        url = instance_url(args.instance) if args.instance is not None else args.url
        key = parse_key(args.signing_key)
    except ValueError as exc:
        print(f"mintime fly: error: {exc}", file=sys.stderr)
        return 2
    prepare = None
    traj, name, source, text = None, "vehicle_mission", "", ""
    try:
        from planner.qgc_files import is_waypoint_path

        if args.vehicle_mission or is_waypoint_path(args.plan):
            prepare = vehicle_plan_preparer(args, progress)
            if args.plan:
                name = Path(args.plan).stem
        else:
            traj, name, source, text, _ = load_plan(args.plan, args.method, progress)
    except (PlannerError, OSError, ValueError) as exc:
        print(f"mintime fly: error: {exc}", file=sys.stderr)
        return 2
    config = FlyConfig(rate_hz=args.rate, relative=args.relative, land=not args.no_land,
                       on_interrupt=args.on_interrupt, progress=progress,
                       connect_timeout_wall_s=args.connect_timeout, limits=limits,
                       startup_check=not args.no_startup_check,
                       replan=ReplanConfig(rate_hz=args.replan),
                       response=response_options(args), stream_rates=args.stream_rates)
    if args.system_id is not None and not 1 <= args.system_id <= 255:
        print("mintime fly: error: --system-id must be in 1..255", file=sys.stderr)
        return 2
    try:   # before the vehicle is contacted: a port in use refuses the flight
        live = open_live_view(args.live, "mintime fly")
    except OSError as exc:   # LiveViewError: the port is taken
        print(f"mintime fly: error: {exc}", file=sys.stderr)
        return 2
    try:
        result = fly_session(traj, url, args.log, config, name, source, text, key,
                             prepare=prepare, target_system=args.system_id, live=live)
    finally:
        if live is not None:
            live.close()
    if result.code not in (0, 130):
        print(f"mintime fly: error: {result.message}", file=sys.stderr)
    print_summary(result, args.json)
    return result.code
