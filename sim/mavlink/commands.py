"""COMMAND_LONG / COMMAND_INT handling with PX4 semantics (``docs/mavlink.md``, Commands).

Every command addressed to us (target system 1 or 0, component 1 or 0) gets exactly
one COMMAND_ACK to its sender; resends are idempotent (arming twice is fine). Unused
parameters arrive as NaN and mean "default". An unknown command is UNSUPPORTED.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2

from sim.modes import MODE_BY_PX4
from sim.vehicle import CommandResult, Result

FORCE_MAGIC = 21196

ACCEPTED = mavlink2.MAV_RESULT_ACCEPTED
TEMPORARILY_REJECTED = mavlink2.MAV_RESULT_TEMPORARILY_REJECTED
DENIED = mavlink2.MAV_RESULT_DENIED
UNSUPPORTED = mavlink2.MAV_RESULT_UNSUPPORTED
FAILED = mavlink2.MAV_RESULT_FAILED

_RESULT_CODES = {Result.ACCEPTED: ACCEPTED, Result.DENIED: DENIED,
                 Result.TEMPORARILY_REJECTED: TEMPORARILY_REJECTED, Result.FAILED: FAILED}


@dataclass(frozen=True)
class Command:
    """A command as received: id, the seven params (NaN if unused), who sent it."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    source_system: int
    source_component: int

    @staticmethod
    def from_long(msg) -> Command:
        return Command(msg.command, (msg.param1, msg.param2, msg.param3, msg.param4,
                                     msg.param5, msg.param6, msg.param7),
                       msg.get_srcSystem(), msg.get_srcComponent())

    @staticmethod
    def from_int(msg) -> Command:
        # COMMAND_INT carries x/y as scaled integers; as params they are plain numbers.
        return Command(msg.command, (msg.param1, msg.param2, msg.param3, msg.param4,
                                     float(msg.x), float(msg.y), msg.z),
                       msg.get_srcSystem(), msg.get_srcComponent())


def result_code(res: CommandResult) -> int:
    return _RESULT_CODES[res.result]


def handle_command(server, link, cmd: Command) -> tuple[int, str]:
    """Carry out ``cmd`` on the server's vehicle: (MAV_RESULT, reason for a refusal)."""
    vehicle = server.sim.vehicle
    p = cmd.params
    c = cmd.command
    if c == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:
        force = p[1] == FORCE_MAGIC
        if p[0] == 1.0:
            res = vehicle.arm(force=force)
        elif p[0] == 0.0:
            res = vehicle.disarm(force=force)
        else:
            return DENIED, f"arm/disarm: param1 must be 0 or 1, got {p[0]}"
        return result_code(res), res.reason
    if c == mavlink2.MAV_CMD_DO_SET_MODE:
        if not all(math.isfinite(x) for x in p[:3]):
            return DENIED, "DO_SET_MODE: mode parameters are not finite"
        # The SAFETY_ARMED bit MAVSDK puts in param1 is not an arm request: ignore it.
        if not int(p[0]) & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return DENIED, "DO_SET_MODE: only custom (PX4) modes are supported"
        mode = MODE_BY_PX4.get((int(p[1]), int(p[2])))
        if mode is None:
            return DENIED, f"DO_SET_MODE: unknown PX4 mode main {p[1]:g} sub {p[2]:g}"
        res = vehicle.set_mode(mode)
        return result_code(res), res.reason
    if c == mavlink2.MAV_CMD_NAV_TAKEOFF:
        alt = None
        if math.isfinite(p[6]):
            alt = p[6] - server.home.alt_m  # PX4: param7 is AMSL
        res = vehicle.takeoff(alt)
        return result_code(res), res.reason
    if c == mavlink2.MAV_CMD_NAV_LAND:
        return result_code(vehicle.land()), ""
    if c == mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH:
        res = vehicle.return_to_launch()
        return result_code(res), res.reason
    if c == mavlink2.MAV_CMD_MISSION_START:
        # param1 the first item (PX4 ignores param2, the last item: so does this vehicle).
        res = vehicle.start_mission(p[0])
        return result_code(res), res.reason
    if c == mavlink2.MAV_CMD_DO_SET_MISSION_CURRENT:
        if not math.isfinite(p[0]) or p[0] < 0 or p[0] != int(p[0]):
            return DENIED, f"DO_SET_MISSION_CURRENT: item {p[0]} is not a sequence number"
        res = vehicle.set_mission_current(int(p[0]))
        return result_code(res), res.reason
    if c == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL:
        return server.set_message_interval(link, p[0], p[1])
    if c == mavlink2.MAV_CMD_REQUEST_MESSAGE:
        return server.request_message(link, p[0])
    if c == mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
        return server.request_message(link, mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    return UNSUPPORTED, f"command {c} is not supported"
