"""Fly a planned trajectory on a MAVLink vehicle, as a companion computer does with PX4:
the flight's sequence of phases, its events, and the link watch.

Sequence (``Flight.run``): wait for the vehicle → pre-flight checks (``bridge.preflight``:
ready to arm, position valid, the plan starts where the vehicle is, the plan within the
vehicle's limits) → stream setpoints at the start pose for at least 1 s (vehicle) and
1 s (wall), and check that this machine holds the pace (``bridge.startup_pace``) → arm
→ OFFBOARD (``bridge.offboard_entry``) → climb to and settle at the start pose (a 2D
plan is flown at its altitude) → the manoeuvres before the plan, where asked for
(``bridge.response_manoeuvres``) → fly the plan on the vehicle's clock (each setpoint:
``bridge.setpoint_corrections``; with replanning, a pilot's pause and a mission changed
on the vehicle: ``bridge.in_flight_switch``) → HOLD → LAND → disarmed
(``bridge.flight_endings``).

Holding a pose (the start, the end) streams the pose at rest
(``bridge.setpoint_stream.at_rest``): the plan's own t = 0 sample carries the
acceleration and yaw-rate feed-forward of its first instant, which would push the
vehicle off the very pose it is asked to settle at. The plan then starts from that rest
state: position and yaw continuous, velocity within the plan's start speed.

Setpoints go out at ``rate_hz`` of *vehicle* time, each indexed by the vehicle's clock
(``bridge.vehicle_clock``), so the flight is right at any simulator speed-up. The link
watch, every turn of a stream: a reboot or a lost heartbeat ends the flight; leaving
OFFBOARD (a failsafe, a GCS taking over) stops the stream; tracking or timing past the
limits of ``bridge.flight_monitor``, or a changed mission on the vehicle, end it in HOLD;
each is reported and raises FlightError with an ``ExitCode`` (``bridge.flight_errors``).
Ctrl-C sends HOLD (or LAND) and re-raises.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from bridge.exit_codes import ExitCode
from bridge.flight_endings import end_degraded, hold_and_land, interrupted
from bridge.flight_errors import FlightDegraded, FlightError, MissionChanged
from bridge.flight_monitor import FlightMonitor
from bridge.fly_config import FlyConfig
from bridge.in_flight_switch import hold_for_new_mission, pause
from bridge.link_errors import LinkError
from bridge.offboard_entry import enter_offboard, pre_stream
from bridge.preflight import LimitCheck, find_vehicle, plan_samples, start_offset, wait_ready
from bridge.px4_modes import HOLD
from bridge.replanning import REPLAN_SCHEMA, VERSION_SCHEMA, InFlightReplanner
from bridge.response_manoeuvres import ResponseManoeuvres
from bridge.setpoint_corrections import plan_setpoint
from bridge.setpoint_stream import SetpointStream, at_rest
from bridge.startup_pace import StartupCheck
from bridge.stream_rates import request_stream_rates
from bridge.tracking_loop import tracking_loop
from bridge.vehicle_link import VehicleLink
from bridge.vehicle_response import RESPONSE_SCHEMA, drag_compensation
from planner.replan import ReplanError
from planner.splice import SplicedReference

#: ``/plan/execution``: where the plan was flown in the vehicle's frame and clock, so a
#: log's reader can put the reference beside the telemetry (``mintime analyze``).
EXECUTION_SCHEMA = {
    "title": "mintime.plan_execution", "type": "object",
    "properties": {
        "t0_vehicle_s": {"type": "number",
                         "description": "vehicle-clock time (s) of the plan's t = 0"},
        "offset_ne_m": {"type": "array", "items": {"type": "number"},
                        "description": "plan position + (N, E) offset = vehicle local NED"},
        "rate_hz": {"type": "number", "description": "setpoint rate (vehicle time)"},
        "duration_s": {"type": "number", "description": "planned flight time"}}}


@dataclass
class FlightStats:
    """What the bridge itself counts of a flight (s). The flight's figures (tracking,
    estimation, limits, link) are not computed here: the log carries everything they
    need, and ``mintime analyze`` (``tools.analysis``) computes them from it."""

    planned_s: float = 0.0
    flown_s: float = 0.0
    setpoints: int = 0
    #: ``InFlightReplanner.summary()`` of a flight with --replan
    replan: dict | None = None

    def summary(self) -> dict:
        out = {"planned_time_s": self.planned_s, "flown_time_s": self.flown_s,
               "setpoints_sent": self.setpoints}
        if self.replan is not None:
            out.update(self.replan)
        return out


class Flight:
    """One flight of ``trajectory`` over ``link``."""

    def __init__(self, link: VehicleLink, trajectory, config: FlyConfig | None = None) -> None:
        self.link = link
        self.traj = trajectory
        self.cfg = config or FlyConfig()
        self.stats = FlightStats(planned_s=trajectory.duration_s)
        #: the plan at 10 Hz, for the pre-flight limit check and the monitor's thresholds
        samples = plan_samples(trajectory)
        self.limit_check = LimitCheck(samples)
        self.monitor = FlightMonitor(self.cfg.limits, float(np.max(np.linalg.norm(
            samples.vel_ned_m_s, axis=1))), wall=link.monotonic)
        self.pace = StartupCheck(self.cfg.startup_load_max, self.cfg.startup_check)
        self._next_watch = -math.inf
        #: every setpoint out, the flight's phase and the plan's offset (``offset_ne``)
        self.stream = SetpointStream(link, self.cfg.rate_hz, self.monitor, self._watch_link,
                                     self.event)
        self._t0_vehicle: float | None = None
        self._last_progress = 0.0
        #: the reference streamed while the plan is flown: the plan, and every replan
        #: spliced into it (``planner.splice``); set when the plan starts
        self.reference: SplicedReference | None = None
        self.replanner: InFlightReplanner | None = None
        #: no live tracking check of an estimate stamped before this vehicle time: none
        #: before the plan starts, then its start; in a pause, none until the rest
        #: replanned takes over
        self._measure_from_s = math.inf
        #: how the vehicle answers the stream, and the feed-forward that carries it
        self.response = drag_compensation(self.cfg.response.drag_ff)
        self.tracking = tracking_loop(self.cfg.response.track_gains)
        #: the manoeuvres before the plan: the drag identification, the heading settle
        self.manoeuvres = ResponseManoeuvres(
            self.stream, self.response, self.cfg.response, self.monitor.plan_speed_m_s,
            self.limit_check.infeasible, self.climb_to_start, self._log_response, self.event)

    @property
    def phase(self) -> str:
        """What the flight is doing ("pre-stream", "the plan", ...), for its messages."""
        return self.stream.phase

    @phase.setter
    def phase(self, text: str) -> None:
        self.stream.phase = text

    @property
    def startup(self) -> dict:
        """What the start-up check measured (``StartupCheck.figures``)."""
        return self.pace.figures

    @property
    def offset_ne(self) -> tuple[float, float]:
        """Plan position + offset = vehicle local NED (m)."""
        return self.stream.offset_ne

    @offset_ne.setter
    def offset_ne(self, offset: tuple[float, float]) -> None:
        self.stream.offset_ne = offset

    # -- the sequence -------------------------------------------------------------------

    def run(self) -> FlightStats:
        """The whole sequence; FlightError on anything that stops it."""
        self.link.interrupt = self.cfg.interrupt
        try:
            self._sequence()
        except FlightDegraded as exc:   # and MissionChanged
            try:
                end_degraded(self.stream, str(exc), exc.code, self.event)
            except FlightError as err:
                self.event(str(err), "error", echo=False)   # the caller says it, once
                raise
        except KeyboardInterrupt:
            interrupted(self.link, self.cfg.on_interrupt, self.phase, self.event)
            raise
        except FlightError as exc:
            self.event(str(exc), "error", echo=False)
            raise
        finally:
            self.stats.setpoints = self.stream.sent
        return self.stats

    def _sequence(self) -> None:
        """The phases of the flight, in order."""
        self.preflight()
        self.arm_and_offboard()
        self.climb_to_start()
        self.manoeuvres.identify_drag(self._start_sample())
        self.manoeuvres.settle_heading(self._start_sample())
        while True:
            try:
                self.fly_plan()
                break
            except MissionChanged as exc:
                if self.replanner is None or self.cfg.replan.reprepare is None:
                    raise
                self._switch_mission(str(exc))   # HOLD, plan the new one, OFFBOARD
        hold_and_land(self.stream, self._end_sample(), self.cfg, self.event)

    def _start_sample(self):
        """The start pose at rest: what the vehicle holds before the plan starts."""
        return at_rest(self.traj.sample(0.0))

    def _end_sample(self):
        """Where the reference ends (the last plan spliced in, with any blend still
        closing), so that the stream does not step at the hand-over to HOLD."""
        if self.reference is not None:
            return self.reference.sample_at(self.reference.end_s)
        return self.traj.sample(self.traj.duration_s)

    def preflight(self) -> None:
        """The vehicle found and ready, the plan within its limits and where it is
        (``bridge.preflight``); the replanner built. FlightError before arming."""
        link, cfg = self.link, self.cfg
        self.phase = "connecting"
        try:
            find_vehicle(link, cfg.connect_timeout_wall_s, self.event)
            if cfg.stream_rates:
                request_stream_rates(link, cfg.stream_rates, self.event)
            self.phase = "pre-flight checks"
            wait_ready(link, cfg.ready_timeout_wall_s)
        except LinkError as exc:
            raise FlightError(str(exc), ExitCode.VEHICLE_LOST) from None
        if link.state.armed:
            raise FlightError("the vehicle is already armed: refusing to take it over",
                              ExitCode.REFUSED)
        self.limit_check.check(link, self.response, self.monitor, self.event)
        self.offset_ne = start_offset(self._start_sample(), link.state.pos_ned_m, cfg.relative,
                                      cfg.max_start_offset_m, self.event)
        if cfg.replan.rate_hz:
            self._setup_replanning()

    def _setup_replanning(self) -> None:
        """Build the replanner and measure a replan before arming: a rate the solver
        cannot sustain is said here, and lowered (``bridge.replanning``)."""
        link, cfg = self.link, self.cfg
        try:
            self.replanner = InFlightReplanner(
                self.traj, cfg.replan.rate_hz, synchronous=not link.transport.paced,
                deadline_periods=cfg.replan.deadline_periods, offset_ne=self.offset_ne,
                record=self._record, fixed_latency_s=cfg.replan.latency_s,
                say=lambda text, level: self.event(text, level))
        except (ReplanError, ValueError) as exc:
            raise FlightError(f"--replan: {exc}", ExitCode.REFUSED) from None
        rate = 1.0
        if link.transport.paced:
            # a replan's wall time is charged at the vehicle's clock rate: fitted within a
            # second of telemetry; until then, the speed factor the vehicle announced
            try:
                link.wait_for(lambda: link.clock.rate_fitted, 3.0, "the vehicle's clock rate")
                rate = link.clock.rate
            except LinkError:
                rate = self.monitor.announced_speedup or 1.0
        text = self.replanner.start(rate)
        # What queued up while the transcriptions were built is not the flight's backlog.
        link.catch_up()
        self.event(text, "warning" if "cannot be sustained" in text else "info")

    def arm_and_offboard(self) -> None:
        """The pre-arm stream (the start-up check's window), then arm and OFFBOARD
        (``bridge.offboard_entry``)."""
        link, cfg = self.link, self.cfg
        start = self._start_sample()
        self.phase = "pre-stream"
        self.pace.begin(self.monitor)
        aborted = None
        try:
            # in lockstep there is no pace to measure: the stream lasts its vehicle time
            pre_stream(self.stream, start, cfg.pre_stream_s, "the pre-arm setpoint stream",
                       cfg.startup_window_wall_s if link.transport.paced else None)
        except FlightDegraded as exc:  # nothing is armed yet: this is the start-up check's
            aborted = str(exc)
        self.pace.judge(link, self.monitor, aborted, self.event)
        enter_offboard(self.stream, start, arm=True)

    def climb_to_start(self) -> None:
        """Stream the start pose until the vehicle has been within ``start_tolerance_m``
        of it for ``settle_s`` (vehicle s); FlightError after ``climb_timeout_s``."""
        link, cfg = self.link, self.cfg
        start = self._start_sample()
        target = (float(start.pos_ned_m[0]) + self.offset_ne[0],
                  float(start.pos_ned_m[1]) + self.offset_ne[1], float(start.pos_ned_m[2]))
        self.phase = "climb to the start pose"
        settled_since: list[float | None] = [None]

        def settled() -> bool:
            pos = link.state.pos_ned_m
            near = pos is not None and math.dist(pos, target) < cfg.start_tolerance_m
            now = link.clock.now()
            if not near:
                settled_since[0] = None
                return False
            if settled_since[0] is None:
                settled_since[0] = now
            return now - settled_since[0] >= cfg.settle_s

        self.stream.hold(start, settled, cfg.climb_timeout_s, "the start pose")
        self.event(f"at the start pose (N {target[0]:.2f} E {target[1]:.2f} "
                   f"alt {-target[2]:.2f} m)")

    def fly_plan(self) -> None:
        """Stream the reference (the plan, and every replan spliced in) on the vehicle's
        clock from now to its end, the live tracking check measuring."""
        link, cfg = self.link, self.cfg
        self.phase = "the plan"
        period = 1.0 / cfg.rate_hz
        t0 = link.clock.now()
        self._t0_vehicle = t0
        self._measure_from_s = t0
        self.monitor.tracking_resumed()   # after a mission switch: its hold is no tracking
        k = 0
        link.on_message = self._measure
        if link.log is not None:
            link.log.document("/plan/execution", "mintime.plan_execution", EXECUTION_SCHEMA,
                              {"t0_vehicle_s": t0, "offset_ne_m": list(self.offset_ne),
                               "rate_hz": cfg.rate_hz, "duration_s": self.traj.duration_s},
                              link.time_ns(), int(t0 * 1e9))
        self.event(f"flying the plan: {self.traj.duration_s:.1f} s, "
                   f"{len(self.traj.segments)} segments")
        rp = self.replanner
        reference = self.reference = rp.begin(t0) if rp is not None else \
            SplicedReference(self.traj, t0)
        try:
            while True:
                now = link.clock.now()
                t_plan = now - t0
                if now > reference.end_s:
                    break
                # one expression for "due" here and in the wait below: two that round
                # differently can leave a wait of 0 with nothing due, which in lockstep
                # (where only a wait moves the vehicle's clock) never ends
                if now >= t0 + k * period:
                    sample = plan_setpoint(reference, now, t0, self.response, self.tracking,
                                           link.state, self.offset_ne)
                    self.stream.send(sample, now)
                    k = max(k + 1, int(t_plan / period) + 1)
                    pos = link.state.pos_ned_m
                    if pos is not None:
                        ref = sample.pos_ned_m
                        self._progress_line(t_plan, math.dist(
                            pos, (float(ref[0]) + self.offset_ne[0],
                                  float(ref[1]) + self.offset_ne[1], float(ref[2]))))
                self._check_link()
                if rp is not None and link.state.custom_mode == HOLD:
                    self._pause(reference, rp)   # the pilot paused; resumes replanned
                    continue
                self.stream.check_offboard()
                self._watch()
                if rp is not None:
                    rp.tick(link.clock.now(), link.state, period, link.clock.now)
                link.poll(max(0.0, min(0.02, link.clock.wall_delay(
                    t0 + k * period - link.clock.now()))))
        finally:
            link.on_message = None
            if rp is not None:
                rp.close()
                self.stats.replan = rp.summary()
        self.stats.flown_s = link.clock.now() - t0
        self._log_response("the plan flown")
        extra = ""
        if rp is not None:
            extra = (f"; {rp.replans} replans, {rp.failures} kept the plan being flown, "
                     f"{len(reference.versions) - 1} spliced in")
        self.event(f"plan flown in {self.stats.flown_s:.1f} s (planned "
                   f"{self.traj.duration_s:.1f} s){extra}")

    def _pause(self, reference: SplicedReference, rp: InFlightReplanner) -> None:
        """The vehicle was put in HOLD while the plan was flown (a pilot's pause): hold,
        then the rest replanned (``bridge.in_flight_switch.pause``), with no live
        tracking check meanwhile: none of an estimate stamped before the replanned rest
        takes over, though it arrives after (an estimate is stamped up to a few ms before
        it is sent: against the first plan, which ran on through the pause, it would be
        metres off), and the pause's time is not counted as time past a threshold. When
        the pause raises, the flight ends with no further tracking check."""
        self._measure_from_s = math.inf
        pause(self.stream, reference, rp, self._t0_vehicle, self.cfg.replan.pause_timeout_s,
              self.event)
        self._measure_from_s = reference.current.from_s
        self.monitor.tracking_resumed()

    def _switch_mission(self, reason: str) -> None:
        """The vehicle's mission changed while its plan was flown (``--vehicle-mission
        --replan``): hold and plan the new mission from where the vehicle is
        (``bridge.in_flight_switch``), then fly it from there: OFFBOARD again, and the
        start pose of the new plan."""
        cfg = self.cfg
        prepared = hold_for_new_mission(self.stream, self.reference, cfg.replan.reprepare,
                                        reason, self.event)
        self.traj = prepared.trajectory
        self.offset_ne = (0.0, 0.0)   # a vehicle mission is planned in its local frame
        self.stats.planned_s += prepared.trajectory.duration_s
        self.event(f"the new mission ({len(self.traj.segments)} segments, "
                   f"{self.traj.duration_s:.1f} s) is flown from where the vehicle holds")
        self._setup_replanning()
        start = self._start_sample()
        self.phase = "pre-stream (the new mission)"
        pre_stream(self.stream, start, cfg.pre_stream_s, "the setpoint stream before OFFBOARD")
        enter_offboard(self.stream, start)
        self.climb_to_start()

    # -- the link watch -----------------------------------------------------------------

    def _watch_link(self, offboard: bool) -> None:
        """Every turn of a stream: what ends the flight (``_check_link``), the vehicle
        out of OFFBOARD (``offboard``: ``SetpointStream.check_offboard``), the monitor's
        verdict (``_watch``)."""
        self._check_link()
        if offboard:
            self.stream.check_offboard()
        self._watch()

    def _check_link(self) -> None:
        """Ctrl-C (``FlyConfig.interrupt``), a vehicle that rebooted, a lost heartbeat."""
        if self.cfg.interrupt is not None and self.cfg.interrupt.is_set():
            raise KeyboardInterrupt
        clock = self.link.clock
        if clock.reboots:
            before, after = clock.last_reboot
            raise FlightError(f"the vehicle rebooted during {self.phase}: its clock went "
                              f"back from {before:.1f} s to {after:.1f} s since boot; the "
                              f"flight is over (last seen before it: "
                              f"{self.link.state.describe()})", ExitCode.VEHICLE_LOST)
        if self.link.heartbeat_age_s() > self.cfg.heartbeat_timeout_wall_s:
            raise FlightError(f"lost the vehicle: no heartbeat for "
                              f"{self.link.heartbeat_age_s():.1f} s (during {self.phase})",
                              ExitCode.VEHICLE_LOST)

    def _watch(self) -> None:
        """The monitor's timing sample and verdict, every 20 ms of the link's clock (wall
        time; vehicle time in lockstep) at most; the vehicle's mission against the one
        planned for."""
        now_wall = self.link.monotonic()
        if now_wall < self._next_watch:
            return
        self._next_watch = now_wall + 0.02
        link, mon = self.link, self.monitor
        clock = link.clock
        t = clock.now()
        mon.link_timing(t, link.max_backlog_s, link.max_clock_lead_s, clock.rate)
        link.max_backlog_s = link.max_clock_lead_s = 0.0
        for line in mon.warnings_due():
            self.event(f"{line} during {self.phase}", "warning")
        if clock.rate_fitted:
            pace = mon.vehicle_pace(clock.rate, link.state.load)
            if pace:
                self.event(pace, "warning")
        reason = mon.abort_reason(t)
        if reason:
            raise FlightDegraded(reason)
        expected, now_id = self.cfg.mission_id, link.state.mission_id
        if expected is not None and now_id is not None and now_id != expected \
                and self.phase not in ("hold", "landing", "hold (flight degraded)"):
            raise MissionChanged(f"the mission on the vehicle changed (mission_id "
                                 f"{expected} -> {now_id}) during {self.phase}: the plan "
                                 "was made for the old one")

    def _measure(self, msg, _wall) -> None:
        """The live tracking check: the vehicle's estimate (LOCAL_POSITION_NED) against
        the plan at the estimate's own stamp; the drag identification's samples."""
        st = self.link.state
        if not self.response.observe(msg, st) or st.pos_stamp_s < self._measure_from_s:
            return
        t_plan = st.pos_stamp_s - self._t0_vehicle
        reference = self.reference
        if reference is not None and st.pos_stamp_s <= reference.end_s:
            ref = reference.sample_at(st.pos_stamp_s).pos_ned_m
            err = math.dist(st.pos_ned_m, (float(ref[0]) + self.offset_ne[0],
                                           float(ref[1]) + self.offset_ne[1],
                                           float(ref[2])))
            self.monitor.tracking_error(st.pos_stamp_s, err, t_plan)

    # -- reporting ----------------------------------------------------------------------

    def event(self, text: str, level: str = "info", echo: bool = True) -> None:
        """``text`` to the log's events, and (``echo``) to the progress lines."""
        link = self.link
        if link.log is not None:
            link.log.event(level, text, link.time_ns(), link.publish_ns())
        if self.cfg.progress and echo:
            self.cfg.progress(("" if level == "info" else f"{level}: ") + text)

    def _progress_line(self, t_plan: float, dist: float) -> None:
        # For a person: every half second of wall time, whatever clock the link keeps.
        if self.cfg.progress is None or time.monotonic() - self._last_progress < 0.5:
            return
        self._last_progress = time.monotonic()
        seg = int(self.traj.sample(min(t_plan, self.traj.duration_s)).segment)
        s = self.traj.segments[seg]
        link = self.link
        loss = link.lost_frames / max(1, link.lost_frames + link.received)
        rtt = f", rtt {1000 * link.rtt_s:.0f} ms" if link.rtt_s is not None else ""
        self.cfg.progress(f"segment {seg + 1}/{len(self.traj.segments)} {s.start}->{s.end}  "
                          f"t {t_plan:7.1f}/{self.traj.duration_s:.1f} s  "
                          f"distance to reference {dist:5.2f} m  link: heartbeat "
                          f"{link.heartbeat_age_s():.1f} s ago, loss {100 * loss:.1f} %{rtt}")

    def _record(self, topic: str, doc: dict) -> None:
        """A replanner's record (``/plan/replans``, ``/plan/versions``) to the log."""
        link = self.link
        if link.log is not None:
            name, schema = (("mintime.replan", REPLAN_SCHEMA) if topic == "/plan/replans"
                            else ("mintime.plan_version", VERSION_SCHEMA))
            link.log.document(topic, name, schema, doc, link.time_ns(), link.publish_ns())

    def _log_response(self, when: str) -> None:
        """``/vehicle/response``: the drag fit and the feed-forward flown, the tracking
        loop's gains, at the moment named ``when``."""
        link = self.link
        if link.log is not None:
            doc = {**self.response.summary(self._t0_vehicle, when),
                   "track_kp_per_s2": self.tracking.kp_per_s2,
                   "track_kv_per_s": self.tracking.kv_per_s}
            link.log.document("/vehicle/response", "mintime.vehicle_response",
                              RESPONSE_SCHEMA, doc, link.time_ns(), link.publish_ns())
