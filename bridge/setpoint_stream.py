"""The setpoint stream to the vehicle: every setpoint the flight sends, a pose streamed
until a condition holds, and commands awaited with the stream kept alive.

Setpoints go out as SET_POSITION_TARGET_LOCAL_NED (``bridge.setpoints``) at ``rate_hz``
of *vehicle* time, stamped with the vehicle's clock (ms since its boot), in plan frame
shifted by ``offset_ne`` (plan position + offset = vehicle local NED). PX4 leaves
OFFBOARD when the stream stops for COM_OF_LOSS_T, so while a command is awaited in
OFFBOARD the pose being held (``holding``) goes on streaming between the reads of its
ACK. Holding a pose streams it at rest (``at_rest``): zero velocity, acceleration and yaw
rate, so that the plan's first-instant feed-forward does not push the vehicle off the
pose it is asked to settle at.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np
from pymavlink.dialects.v20 import common as m

from bridge.command_results import RESULT_NAMES
from bridge.exit_codes import ExitCode
from bridge.flight_errors import FlightError
from bridge.link_errors import LinkError
from bridge.px4_modes import HOLD, OFFBOARD, set_mode_params
from bridge.setpoints import setpoint_message


def at_rest(sample):
    """``sample``'s pose at rest: its position and yaw, zero velocity, acceleration and
    yaw rate (what holding a pose streams)."""
    zero = np.zeros(3)
    return dataclasses.replace(sample, vel_m_s=zero, acc_m_s2=zero, yaw_rate_rad_s=0.0,
                               pitch_rate_rad_s=0.0, speed_m_s=0.0, accel_m_s2=0.0)


class SetpointStream:
    """The flight's stream of setpoints over ``link`` (a ``VehicleLink``).

    Args:
        rate_hz: setpoints per vehicle second.
        monitor: the flight's ``FlightMonitor`` (told of every setpoint sent).
        watch: the flight's link watch, called every turn of a stream with whether the
            vehicle must be in OFFBOARD; it raises what ends the flight.
        say: an event line for the flight's log (a command accepted).
    """

    def __init__(self, link, rate_hz: float, monitor, watch: Callable[[bool], None],
                 say: Callable[[str], None]) -> None:
        self.link = link
        self.rate_hz = rate_hz
        self.monitor = monitor
        self._watch = watch
        self._say = say
        #: plan position + offset = vehicle local NED (m)
        self.offset_ne = (0.0, 0.0)
        #: what the flight is doing, for the messages of whatever ends it
        self.phase = "connecting"
        #: setpoints sent
        self.sent = 0
        #: the setpoint streamed while a command is awaited (None: none)
        self.holding = None
        self._keepalive_next = -math.inf

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    def send(self, sample, t_vehicle: float) -> None:
        """One setpoint: ``sample`` (plan frame) stamped at vehicle time ``t_vehicle``."""
        link = self.link
        link.send(setpoint_message(sample, int(t_vehicle * 1000), self.offset_ne,
                                   link.target))
        self.sent += 1
        self.monitor.setpoint_sent(t_vehicle, self.period_s)

    def hold(self, sample, until: Callable[[], bool], timeout_s: float, what: str,
             watch_offboard: bool = True, min_wall_s: float = 0.0) -> None:
        """Stream ``sample`` at the rate until ``until()``; FlightError (WAIT_TIMEOUT)
        after ``timeout_s`` of vehicle time, and not before ``min_wall_s`` of the link's
        clock. ``sample`` may be a function giving the pose to send each time (one that
        moves)."""
        link, period = self.link, self.period_s
        t_end = link.clock.now() + timeout_s
        wall_end = link.monotonic() + min_wall_s
        next_t = link.clock.now()
        while not until():
            now = link.clock.now()
            if now > t_end and link.monotonic() > wall_end:
                raise FlightError(f"timed out after {timeout_s:g} s (vehicle time) "
                                  f"waiting for {what}", ExitCode.WAIT_TIMEOUT)
            if now >= next_t:
                self.send(sample() if callable(sample) else sample, now)
                next_t += period
                if next_t < now:
                    next_t = now + period
            self._watch(watch_offboard)
            link.poll(max(0.0, min(0.02, link.clock.wall_delay(next_t - link.clock.now()))))

    def check_offboard(self) -> None:
        """FlightError (LEFT_OFFBOARD) when the vehicle is no longer in OFFBOARD (a
        failsafe, a pilot, a ground station): the stream stops."""
        st = self.link.state
        if st.custom_mode != OFFBOARD:
            texts = "; ".join(t for _, _, t in list(st.statustexts)[-3:])
            raise FlightError(f"the vehicle left OFFBOARD (now {st.mode_name}) during "
                              f"{self.phase}; setpoint stream stopped"
                              + (f" (vehicle says: {texts})" if texts else ""),
                              ExitCode.LEFT_OFFBOARD)

    def command(self, what: str, command: int, *params: float, done=None) -> None:
        """``command``, its ACK awaited with ``holding`` streamed; FlightError when it is
        refused or never acknowledged. ``done()``: its effect in the vehicle's heartbeat,
        which stands for a lost ACK (``VehicleLink.command``)."""
        try:
            result, reason = self.link.command(command, *params,
                                               while_waiting=self._keepalive, done=done)
        except LinkError as exc:
            raise FlightError(f"{what}: {exc}", ExitCode.COMMAND_TIMEOUT) from None
        if result != m.MAV_RESULT_ACCEPTED:
            raise FlightError(f"{what} refused by the vehicle: {RESULT_NAMES.get(result, result)}"
                              + (f" ({reason})" if reason else ""), ExitCode.REFUSED)
        self._say(f"{what}: accepted" + (f" ({reason})" if reason else ""))

    def hold_mode(self, pose) -> None:
        """HOLD, streaming ``pose`` (at rest) until it is acknowledged: a HOLD lost on the
        link must not leave the vehicle to its offboard-loss failsafe. The stream ends
        there: HOLD is the vehicle's own."""
        self.holding = pose
        self._keepalive_next = -math.inf
        try:
            self.command("HOLD", m.MAV_CMD_DO_SET_MODE, *set_mode_params("LOITER"),
                         done=lambda: self.link.state.custom_mode == HOLD)
        finally:
            self.holding = None
            self.monitor.stream_paused()

    def _keepalive(self) -> None:
        """Between the reads of a command's wait: the stream of ``holding`` goes on."""
        sample = self.holding
        if sample is None or not self.link.clock.valid:
            return
        now = self.link.clock.now()
        if now >= self._keepalive_next:
            self.send(sample, now)
            self._keepalive_next = now + self.period_s
