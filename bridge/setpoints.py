"""Trajectory samples → SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED).

Position, velocity, acceleration feed-forward, yaw and yaw rate are all used, so the
type_mask ignores nothing (0); the yaw goes out wrapped to [−π, π) (``planner.angles``;
the plan's heading is unwrapped: Table III turns through 1080°).
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as m

from planner.angles import wrap_pi

TYPE_MASK_FULL = 0          # x y z vx vy vz afx afy afz yaw yaw_rate all used


def setpoint_message(sample, time_boot_ms: int, offset_ne=(0.0, 0.0), target_system: int = 1,
                     target_component: int = 1):
    """The SET_POSITION_TARGET_LOCAL_NED of one ``planner.TrajectorySample`` (scalar)."""
    n, e, d = (float(v) for v in sample.pos_ned_m)
    vn, ve, vd = (float(v) for v in sample.vel_ned_m_s)
    an, ae, ad = (float(v) for v in sample.acc_ned_m_s2)
    return m.MAVLink_set_position_target_local_ned_message(
        int(time_boot_ms) & 0xFFFFFFFF, target_system, target_component, m.MAV_FRAME_LOCAL_NED,
        TYPE_MASK_FULL, n + offset_ne[0], e + offset_ne[1], d, vn, ve, vd, an, ae, ad,
        wrap_pi(float(sample.yaw_rad)), float(sample.yaw_rate_rad_s))
