"""How to fly (``bridge.flight.Flight``): the flight's timings and checks, how the bridge
meets the vehicle's response, and replanning in flight. Times are vehicle seconds unless
they say wall.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field

from bridge.flight_monitor import MonitorLimits


@dataclass
class ReplanConfig:
    """Replanning the rest of the mission in flight (``bridge.replanning``)."""

    #: replans per vehicle second (None: never replan)
    rate_hz: float | None = None
    #: a replan later than this many periods is dropped (the plan being flown is kept)
    deadline_periods: float = 2.0
    #: in lockstep: the vehicle time each replan is charged instead of its measured wall
    #: time, for exactly repeatable flights (None: the measured time)
    latency_s: float | None = None
    #: a pause (HOLD while the plan is flown) may last this long (vehicle s) before the
    #: flight is ended as having left OFFBOARD
    pause_timeout_s: float = 600.0
    #: with a vehicle mission: makes the plan again on the vehicle's new mission, from
    #: where it is (``bridge.session``; a ``PreparedPlan``, or ``MissionRefused``), so
    #: that a mission changed in flight is flown, not an exit 8
    reprepare: Callable[[], object] | None = None


@dataclass
class ResponseConfig:
    """How the bridge meets the vehicle's response to the stream (``bridge.vehicle_response``,
    ``bridge.tracking_loop``, ``bridge.response_manoeuvres``)."""

    #: the drag feed-forward: "auto" identifies the vehicle's drag in a manoeuvre before
    #: the plan and adds it to the acceleration setpoints, "off" (the default) identifies
    #: it from the plan's motion and logs it only, a number (1/s) adds that drag from the
    #: start
    drag_ff: str = "off"
    #: start the plan only once the vehicle's own heading uncertainty (ODOMETRY's yaw
    #: variance) is at most this (degrees, 1 sigma; 0: do not wait), flying the
    #: out-and-back manoeuvre up to ``heading_manoeuvres`` times for it; a vehicle that
    #: does not report it is not waited for
    max_heading_std_deg: float = 3.0
    heading_manoeuvres: int = 6
    #: the companion's outer tracking loop on the plan: "KP,KV" (1/s², 1/s), "off", or
    #: None for its default gains
    track_gains: str | None = None


@dataclass
class FlyConfig:
    """How to fly. Times are vehicle seconds unless they say wall."""

    rate_hz: float = 50.0
    pre_stream_s: float = 1.0
    start_tolerance_m: float = 0.25
    settle_s: float = 2.0
    climb_timeout_s: float = 120.0
    hold_s: float = 2.0
    land: bool = True
    land_timeout_s: float = 120.0
    heartbeat_timeout_wall_s: float = 3.0
    connect_timeout_wall_s: float = 20.0
    ready_timeout_wall_s: float = 60.0
    max_start_offset_m: float = 1.0
    #: wall seconds the pre-arm stream lasts at least: the start-up check's window
    startup_window_wall_s: float = 1.0
    #: refuse to fly when the start-up window shows this machine cannot hold the pace
    startup_check: bool = True
    #: the share of one core the bridge may be busy at the start-up check (above it the
    #: check refuses), and of its loop the vehicle at the speed-up the check names
    startup_load_max: float = 0.75
    limits: MonitorLimits = field(default_factory=MonitorLimits)
    relative: bool = False
    #: end with RTL instead of LAND (a vehicle mission that ends in NAV_RETURN_TO_LAUNCH)
    return_to_launch: bool = False
    #: the vehicle's MISSION_CURRENT.mission_id the plan was made from: a change while
    #: flying (another client uploaded a mission) ends the flight in HOLD
    mission_id: int | None = None
    on_interrupt: str = "hold"
    #: telemetry rates to ask the vehicle for once it is found (``bridge.stream_rates``:
    #: message name -> Hz, 0 stops the stream); empty: the vehicle's own
    stream_rates: dict[str, float] = field(default_factory=dict)
    replan: ReplanConfig = field(default_factory=ReplanConfig)
    response: ResponseConfig = field(default_factory=ResponseConfig)
    progress: Callable[[str], None] | None = None
    #: set (by a SIGINT handler) to stop the flight at the next loop turn, cleanly
    interrupt: threading.Event | None = None
