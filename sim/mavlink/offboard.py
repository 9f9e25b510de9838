"""SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT → ``sim.setpoint.Setpoint``.

The type_mask's ignore bits (POSITION_TARGET_TYPEMASK) select the fields used, per
group as PX4 does: position (x y z), velocity (vx vy vz), acceleration (afx afy afz),
yaw, yaw rate. A group is used only if none of its bits is set; a group that is partly
masked is refused (PX4 does not fly a half-specified group either), as is FORCE_SET.

Frames: LOCAL_NED (1) as is; LOCAL_OFFSET_NED (7) adds the position to the current
one; BODY_NED (8) and BODY_OFFSET_NED (9) rotate velocity and acceleration by the
current yaw, and a position as an offset from the current position in the yaw frame.
GLOBAL_INT (5) / GLOBAL_RELATIVE_ALT_INT (6) positions go through the home (PX4's map projection).
Non-finite used fields make ``decode_*`` raise SetpointError; nothing is adopted.
"""

from __future__ import annotations

import math

from planner.geodetic import Home
from sim.setpoint import Setpoint

X, Y, Z, VX, VY, VZ, AX, AY, AZ, FORCE, YAW, YAW_RATE = (1 << i for i in range(12))
POS, VEL, ACC = X | Y | Z, VX | VY | VZ, AX | AY | AZ

FRAME_LOCAL_NED, FRAME_LOCAL_OFFSET_NED, FRAME_BODY_NED, FRAME_BODY_OFFSET_NED = 1, 7, 8, 9
FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT_INT = 5, 6


class SetpointError(ValueError):
    """A setpoint that cannot be used; the message says why."""


def _groups(type_mask: int) -> tuple[bool, bool, bool, bool, bool]:
    if type_mask & FORCE:
        raise SetpointError("type_mask FORCE_SET (force setpoints) is not supported")
    used = []
    for bits, name in ((POS, "position"), (VEL, "velocity"), (ACC, "acceleration")):
        masked = type_mask & bits
        if masked not in (0, bits):
            raise SetpointError(f"type_mask masks only part of the {name} group")
        used.append(masked == 0)
    used.append(not type_mask & YAW)
    used.append(not type_mask & YAW_RATE)
    return tuple(used)  # type: ignore[return-value]


def _finite(name: str, *values: float) -> None:
    if not all(math.isfinite(v) for v in values):
        raise SetpointError(f"{name} is not finite: {values}")


def _rotate(yaw: float, x: float, y: float) -> tuple[float, float]:
    c, s = math.cos(yaw), math.sin(yaw)
    return c * x - s * y, s * x + c * y


def _assemble(msg, groups, pos, rotate_yaw: float | None) -> Setpoint:
    """Velocity, acceleration, yaw and yaw rate of ``msg`` (rotated by ``rotate_yaw``)."""
    _, use_vel, use_acc, use_yaw, use_rate = groups
    vel = acc = yaw = rate = None
    if use_vel:
        _finite("velocity", msg.vx, msg.vy, msg.vz)
        vx, vy = (msg.vx, msg.vy) if rotate_yaw is None else _rotate(rotate_yaw, msg.vx, msg.vy)
        vel = (vx, vy, msg.vz)
    if use_acc:
        _finite("acceleration", msg.afx, msg.afy, msg.afz)
        ax, ay = (msg.afx, msg.afy) if rotate_yaw is None else _rotate(rotate_yaw, msg.afx,
                                                                        msg.afy)
        acc = (ax, ay, msg.afz)
    if use_yaw:
        _finite("yaw", msg.yaw)
        yaw = msg.yaw
    if use_rate:
        _finite("yaw_rate", msg.yaw_rate)
        rate = msg.yaw_rate
    if pos is None and vel is None and acc is None and yaw is None and rate is None:
        raise SetpointError("type_mask ignores every field")
    return Setpoint(pos, vel, acc, yaw, rate)


def decode_local(msg, current_pos: tuple[float, float, float], current_yaw: float) -> Setpoint:
    """Setpoint of a SET_POSITION_TARGET_LOCAL_NED message (SetpointError if unusable)."""
    groups = _groups(msg.type_mask)
    frame = msg.coordinate_frame
    if frame not in (FRAME_LOCAL_NED, FRAME_LOCAL_OFFSET_NED, FRAME_BODY_NED,
                     FRAME_BODY_OFFSET_NED):
        raise SetpointError(f"coordinate_frame {frame} is not supported (use LOCAL_NED 1, "
                            "LOCAL_OFFSET_NED 7, BODY_NED 8 or BODY_OFFSET_NED 9)")
    body = frame in (FRAME_BODY_NED, FRAME_BODY_OFFSET_NED)
    pos = None
    if groups[0]:
        _finite("position", msg.x, msg.y, msg.z)
        if frame == FRAME_LOCAL_NED:
            pos = (msg.x, msg.y, msg.z)
        else:
            dx, dy = _rotate(current_yaw, msg.x, msg.y) if body else (msg.x, msg.y)
            pos = (current_pos[0] + dx, current_pos[1] + dy, current_pos[2] + msg.z)
    return _assemble(msg, groups, pos, current_yaw if body else None)


def decode_global(msg, home: Home) -> Setpoint:
    """Setpoint of a SET_POSITION_TARGET_GLOBAL_INT message (SetpointError if unusable)."""
    groups = _groups(msg.type_mask)
    frame = msg.coordinate_frame
    if frame not in (FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT_INT):
        raise SetpointError(f"coordinate_frame {frame} is not supported for GLOBAL_INT "
                            "(use GLOBAL_INT 5 or GLOBAL_RELATIVE_ALT_INT 6)")
    pos = None
    if groups[0]:
        _finite("altitude", msg.alt)
        alt_amsl = msg.alt if frame == FRAME_GLOBAL_INT else home.alt_m + msg.alt
        pos = home.to_local(msg.lat_int * 1e-7, msg.lon_int * 1e-7, alt_amsl)
    return _assemble(msg, groups, pos, None)


def type_mask_of(sp: Setpoint) -> int:
    """The type_mask describing which fields of ``sp`` are used (for POSITION_TARGET)."""
    mask = 0
    if sp.pos_ned_m is None:
        mask |= POS
    if sp.vel_ned_m_s is None:
        mask |= VEL
    if sp.acc_ned_m_s2 is None:
        mask |= ACC
    if sp.yaw_rad is None:
        mask |= YAW
    if sp.yaw_rate_rad_s is None:
        mask |= YAW_RATE
    return mask
