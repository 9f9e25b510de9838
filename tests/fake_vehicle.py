"""A deliberately uncooperative MAVLink vehicle for the bridge's failure tests.

It speaks real MAVLink 2 over UDP on 127.0.0.1 (as PX4 does: heartbeat from 1/1,
SYS_STATUS with the pre-arm bit, LOCAL_POSITION_NED, COMMAND_ACK), but can refuse
arming, refuse OFFBOARD, drop out of OFFBOARD, or go silent — the misbehaviours a real
vehicle shows and the simulator does not on demand.
"""

from __future__ import annotations

import socket
import threading
import time

from pymavlink.dialects.v20 import common as m

from bridge.px4_modes import HOLD, OFFBOARD


class FakeVehicle(threading.Thread):
    def __init__(self, client_port: int, refuse_arm: bool = False,
                 refuse_offboard: bool = False, drop_offboard_after_s: float | None = None,
                 silent_after_arm: bool = False,
                 params: dict[str, float] | None = None,
                 position_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        super().__init__(daemon=True)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.01)
        self.remote = ("127.0.0.1", client_port)
        self.mav = m.MAVLink(None, srcSystem=1, srcComponent=1)
        self.parser = m.MAVLink(None)
        self.parser.robust_parsing = True
        self.refuse_arm, self.refuse_offboard = refuse_arm, refuse_offboard
        self.drop_after = drop_offboard_after_s
        self.silent_after_arm = silent_after_arm
        self.params = dict(params or {})
        self.position = position_ned_m
        self.mode, self.armed, self.silent = HOLD, False, False
        self.offboard_since: float | None = None
        self.setpoints = 0
        self._halt = threading.Event()
        self.t0 = time.monotonic()

    def _send(self, msg) -> None:
        if not self.silent:
            self.sock.sendto(msg.pack(self.mav), self.remote)
            self.mav.seq = (self.mav.seq + 1) % 256

    def _ms(self) -> int:
        return int((time.monotonic() - self.t0) * 1000)

    def _ack(self, msg, result: int, text: str = "") -> None:
        if text:
            self._send(m.MAVLink_statustext_message(m.MAV_SEVERITY_WARNING, text.encode()))
        self._send(m.MAVLink_command_ack_message(msg.command, result, 0, 0,
                                                msg.get_srcSystem(), msg.get_srcComponent()))

    def _command(self, msg) -> None:
        if msg.command == m.MAV_CMD_COMPONENT_ARM_DISARM and msg.param1 == 1:
            if self.refuse_arm:
                self._ack(msg, m.MAV_RESULT_TEMPORARILY_REJECTED,
                          "Arming denied: battery too low")
                return
            self.armed = True
            self.silent = self.silent_after_arm
        elif msg.command == m.MAV_CMD_DO_SET_MODE and int(msg.param2) == 6:
            if self.refuse_offboard:
                self._ack(msg, m.MAV_RESULT_TEMPORARILY_REJECTED, "Offboard denied: RC lost")
                return
            self.mode, self.offboard_since = OFFBOARD, time.monotonic()
        elif msg.command == m.MAV_CMD_DO_SET_MODE:
            self.mode = HOLD
        self._ack(msg, m.MAV_RESULT_ACCEPTED)

    def run(self) -> None:
        next_beat = 0.0
        while not self._halt.is_set():
            now = time.monotonic()
            if now >= next_beat:
                next_beat = now + 0.05
                base = 1 | (128 if self.armed else 0)
                self._send(m.MAVLink_heartbeat_message(2, 12, base, self.mode, 3, 3))
                self._send(m.MAVLink_sys_status_message(
                    0, 0, m.MAV_SYS_STATUS_PREARM_CHECK, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0))
                self._send(m.MAVLink_local_position_ned_message(self._ms(), *self.position,
                                                                0, 0, 0))
                if (self.drop_after is not None and self.offboard_since is not None
                        and now - self.offboard_since > self.drop_after):
                    self.mode, self.offboard_since = HOLD, None
                    self._send(m.MAVLink_statustext_message(
                        m.MAV_SEVERITY_WARNING, b"Failsafe: RC override, Hold"))
            try:
                data, addr = self.sock.recvfrom(65535)
            except (TimeoutError, OSError):
                continue
            self.remote = addr
            for msg in self.parser.parse_buffer(data) or []:
                if msg.get_type() == "COMMAND_LONG":
                    self._command(msg)
                elif msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                    self.setpoints += 1
                elif msg.get_type() == "PARAM_REQUEST_READ":
                    name = msg.param_id if isinstance(msg.param_id, str) else \
                        msg.param_id.decode()
                    if name in self.params:  # unknown names get no answer, as PX4
                        names = sorted(self.params)
                        self._send(m.MAVLink_param_value_message(
                            name.encode(), self.params[name], m.MAV_PARAM_TYPE_REAL32,
                            len(names), names.index(name)))

    def stop(self) -> None:
        self._halt.set()
        self.join(timeout=5)
        self.sock.close()

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]


__all__ = ["FakeVehicle"]
