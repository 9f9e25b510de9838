"""One flight session: open the log, record the plan, connect, fly, close the log.

Shared by ``mintime fly`` (any vehicle) and ``mintime demo`` (the simulator). The log
is closed properly on every path out — success, refusal, link loss, Ctrl-C — so the
file always has its summary; only a killed process leaves a file without one (and even
then every flushed chunk is recoverable).
"""

from __future__ import annotations

import platform
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bridge.exit_codes import ExitCode
from bridge.flight import Flight, FlightStats
from bridge.flight_errors import FlightError
from bridge.flight_log import FlightLog
from bridge.fly_config import FlyConfig
from bridge.link_errors import LinkError
from bridge.schemas import foxglove_time, pose
from bridge.transport import Transport
from bridge.vehicle_link import VehicleLink

_TRAJ_SCHEMA = {"title": "mintime.trajectory", "type": "object",
                "description": "planner.Trajectory.to_dict(): segments of node states "
                               "[x y z theta psi V] (planner frame: x north, y east, z up) "
                               "and piecewise-constant controls"}
_MISSION_SCHEMA = {"title": "mintime.mission", "type": "object",
                   "properties": {"name": {"type": "string"}, "source": {"type": "string"},
                                  "toml": {"type": "string"}}}


@dataclass
class SessionResult:
    code: ExitCode
    message: str
    stats: FlightStats
    log_path: Path
    #: the live checks' figures (``FlightMonitor.summary``) and the start-up check's
    monitor: dict = field(default_factory=dict)
    startup: dict = field(default_factory=dict)
    #: where the flight was when it ended (``Flight.phase``: "pre-stream", "the plan", ...)
    phase: str = ""


def _versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version()}
    for pkg in ("mintime", "pymavlink", "mcap", "numpy", "casadi"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = "unknown"
    return out


def redacted_argv(argv: list[str]) -> str:
    """The command line with any signing key replaced (keys never reach the log)."""
    out, hide = [], False
    for arg in argv:
        if hide:
            out.append("<redacted>")
            hide = False
        elif arg == "--signing-key":
            out.append(arg)
            hide = True
        elif arg.startswith("--signing-key="):
            out.append("--signing-key=<redacted>")
        else:
            out.append(arg)
    return " ".join(out)


def log_plan(log: FlightLog, trajectory, mission_name: str, mission_source: str,
             mission_text: str, now: int | None = None) -> None:
    """The plan, the mission file and the path, stamped ``now`` (ns; default: wall)."""
    now = time.time_ns() if now is None else now
    log.document("/plan/trajectory", "mintime.trajectory", _TRAJ_SCHEMA, trajectory.to_dict(),
                 now, None)
    log.document("/plan/mission", "mintime.mission", _MISSION_SCHEMA,
                 {"name": mission_name, "source": mission_source, "toml": mission_text}, now,
                 None)
    t = np.linspace(0.0, trajectory.duration_s, max(2, int(trajectory.duration_s) + 1))
    s = trajectory.sample(t)
    poses = []
    for k in range(len(t)):
        yaw = float(s.yaw_rad[k])
        poses.append(pose(*map(float, s.pos_ned_m[k]), (np.cos(yaw / 2), 0.0, 0.0,
                                                        np.sin(yaw / 2))))
    log.foxglove("/plan/path", "foxglove.PosesInFrame",
                 {"timestamp": foxglove_time(0), "frame_id": "ned", "poses": poses}, now, None)
    log.flush()


def _prepare(link: VehicleLink, log: FlightLog, config: FlyConfig, prepare):
    """Find the vehicle, make the plan on its data, log both: a PreparedPlan, or the
    SessionResult of a refusal (the log still gets what was downloaded)."""
    from bridge.vehicle_mission import MISSION_DOC_SCHEMA, MissionRefused

    def fail(code: ExitCode, message: str) -> SessionResult:
        log.event("error", message, link.time_ns(), link.publish_ns())
        return SessionResult(code, message, FlightStats(), Path(log.path), phase="planning")

    try:
        link.wait_heartbeat(config.connect_timeout_wall_s)
        prepared = prepare(link)
    except MissionRefused as exc:
        if exc.document is not None:
            log.document("/mission/vehicle", "mintime.vehicle_mission", MISSION_DOC_SCHEMA,
                         exc.document, link.time_ns(), link.publish_ns())
        return fail(exc.code, str(exc))
    except LinkError as exc:
        return fail(ExitCode.VEHICLE_LOST, str(exc))
    link.catch_up()
    log.document("/mission/vehicle", "mintime.vehicle_mission", MISSION_DOC_SCHEMA,
                 prepared.document, link.time_ns(), link.publish_ns())
    log_plan(log, prepared.trajectory, prepared.mission_name, prepared.source,
             "", link.time_ns())
    if prepared.end == "rtl":
        config.return_to_launch = True
    elif prepared.end == "hold":
        config.land = False
    config.mission_id = prepared.mission_id
    return prepared


def _reprepare(link: VehicleLink, log: FlightLog, config: FlyConfig, prepare):
    """The plan made again on the vehicle's (new) mission, from where it is, logged as
    the first was; MissionRefused (its document logged) when it cannot be flown."""
    from bridge.vehicle_mission import MISSION_DOC_SCHEMA, MissionRefused

    try:
        prepared = prepare(link)
    except MissionRefused as exc:
        if exc.document is not None:
            log.document("/mission/vehicle", "mintime.vehicle_mission", MISSION_DOC_SCHEMA,
                         exc.document, link.time_ns(), link.publish_ns())
        raise
    log.document("/mission/vehicle", "mintime.vehicle_mission", MISSION_DOC_SCHEMA,
                 prepared.document, link.time_ns(), link.publish_ns())
    log_plan(log, prepared.trajectory, prepared.mission_name, prepared.source, "",
             link.time_ns())
    config.return_to_launch = prepared.end == "rtl"
    config.land = prepared.end != "hold"
    config.mission_id = prepared.mission_id
    return prepared


def _watch_figures(live, link: VehicleLink, flight: Flight, trajectory) -> None:
    """The pilot's figures to the live view, from each estimate the vehicle sends: V_max
    the plan's limit where its metadata has it, else its top speed."""
    from bridge.live_view import LiveFigures

    limit = (trajectory.metadata.get("limits") or {}).get("speed_max_m_s")
    v_max = float(limit) if limit is not None else flight.monitor.plan_speed_m_s
    link.on_estimate = LiveFigures(live, link, flight.monitor, v_max)


def fly_session(trajectory, url: str, log_path: str | Path, config: FlyConfig,
                mission_name: str = "", mission_source: str = "", mission_text: str = "",
                signing_key: bytes | None = None, extra_metadata: dict | None = None,
                argv: list[str] | None = None,
                transport: Transport | None = None, prepare=None,
                target_system: int | None = None, live=None) -> SessionResult:
    """Fly ``trajectory`` on the vehicle at ``url`` (or through ``transport``: see
    ``bridge.transport``); the log is complete on return.

    ``prepare(link)``: with ``trajectory`` None, called once the vehicle is found to make
    the plan from the vehicle's own data (``bridge.vehicle_mission``): it returns a
    ``PreparedPlan`` or raises ``MissionRefused``. ``target_system``: the vehicle's
    system id; None flies the first autopilot on the link (``VehicleLink``).
    ``live``: a ``bridge.live_view.LiveView`` that every record of the log is published
    to, with the pilot's figures (``LiveFigures``); the caller closes it.
    """
    meta = {**_versions(), "command_line": redacted_argv(argv or sys.argv), "url": url,
            "setpoint_rate_hz": config.rate_hz, "mission": mission_name,
            "signing": "on" if signing_key else "off", **(extra_metadata or {})}
    if trajectory is not None:
        meta["planned_time_s"] = f"{trajectory.duration_s:.3f}"
    log = FlightLog(log_path, meta)
    log.live = live
    stats = FlightStats(planned_s=trajectory.duration_s if trajectory is not None else 0.0)
    # Ctrl-C becomes a flag the flight loop checks, so it never lands mid-write.
    if config.interrupt is None:
        config.interrupt = threading.Event()
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGINT, lambda *_: config.interrupt.set())
    try:
        if trajectory is not None:
            log_plan(log, trajectory, mission_name, mission_source, mission_text,
                     None if transport is None else transport.time_ns())
        try:
            link = VehicleLink(url, log=log, signing_key=signing_key, transport=transport,
                               target_system=target_system)
        except LinkError as exc:
            return SessionResult(ExitCode.REFUSED, str(exc), stats, Path(log_path))
        if trajectory is None:
            prepared = _prepare(link, log, config, prepare)
            if isinstance(prepared, SessionResult):
                link.close()
                return prepared
            trajectory = prepared.trajectory
            stats.planned_s = trajectory.duration_s
            if config.replan.rate_hz:
                config.replan.reprepare = lambda: _reprepare(link, log, config, prepare)
        flight = Flight(link, trajectory, config)
        stats = flight.stats
        if live is not None:
            _watch_figures(live, link, flight, trajectory)

        def result(code: ExitCode, message: str) -> SessionResult:
            return SessionResult(code, message, stats, Path(log_path),
                                 flight.monitor.summary(), flight.startup, flight.phase)

        try:
            flight.run()
        except FlightError as exc:
            return result(exc.code, str(exc))
        except KeyboardInterrupt:
            return result(ExitCode.INTERRUPTED, f"interrupted: vehicle sent to "
                                                f"{config.on_interrupt.upper()}")
        finally:
            link.close()
        mon = flight.monitor
        if mon.warnings:
            return result(ExitCode.OK, f"flight complete, with {mon.warnings} warning(s): "
                                       f"tracking worst {mon.tracking.worst:.3f} m, timing "
                                       f"worst {mon.timing.worst:.3f} s, backlog worst "
                                       f"{mon.backlog.worst:.3f} s (see the log's events)")
        return result(ExitCode.OK, "flight complete")
    finally:
        log.close()
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
