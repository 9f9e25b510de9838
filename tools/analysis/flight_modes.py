"""Flight modes in a log: the timeline, and which modes control position.

PX4 names a mode two ways. Inside the vehicle (ULog) it is ``vehicle_status.nav_state``,
named here as PX4's ``vehicle_status.msg`` names its ``NAVIGATION_STATE_*`` constants; on
the wire (tlogs, our MCAP) it is HEARTBEAT's ``custom_mode``, named by
``bridge.px4_modes`` as QGroundControl shows it.

Position tracking is computed only while the vehicle is armed, in the air (where the log
says: PX4's ``vehicle_land_detected.landed``, MAVLink's EXTENDED_SYS_STATE
``landed_state``: a landing's setpoint runs on into the ground after touch-down), and in a
mode whose controller follows a position setpoint (``POSITION_NAV_STATES`` /
``POSITION_MODES``): Position, Position Slow, the auto modes that fly to a point
(Mission, Hold, Return, Takeoff, Land, Follow Target, Precision Land, Orbit, VTOL
Takeoff) and Offboard. Manual, Altitude,
Stabilized, Acro, Descend and Termination do not hold a horizontal position and are left
out; inside the counted modes a setpoint axis that is not set (NaN, or ignored by a
MAVLink type mask: a velocity-only Offboard setpoint) is left out too.
"""

from __future__ import annotations

from dataclasses import dataclass

#: vehicle_status.nav_state -> PX4's name (NAVIGATION_STATE_<name>)
NAV_STATE_NAMES = {
    0: "MANUAL", 1: "ALTCTL", 2: "POSCTL", 3: "AUTO_MISSION", 4: "AUTO_LOITER",
    5: "AUTO_RTL", 6: "POSITION_SLOW", 8: "ALTITUDE_CRUISE", 10: "ACRO", 12: "DESCEND",
    13: "TERMINATION", 14: "OFFBOARD", 15: "STAB", 17: "AUTO_TAKEOFF", 18: "AUTO_LAND",
    19: "AUTO_FOLLOW_TARGET", 20: "AUTO_PRECLAND", 21: "ORBIT", 22: "AUTO_VTOL_TAKEOFF",
    **{22 + k: f"EXTERNAL{k}" for k in range(1, 9)},
}

#: nav_states whose controller follows a position setpoint
POSITION_NAV_STATES = frozenset({2, 3, 4, 5, 6, 14, 17, 18, 19, 20, 21, 22})

#: the same, by the HEARTBEAT mode names of ``bridge.px4_modes``
POSITION_MODES = frozenset({"POSCTL", "MISSION", "HOLD", "RTL", "RTGS", "TAKEOFF", "LAND",
                            "OFFBOARD", "FOLLOWME"})

#: vehicle_status.arming_state: ARMED
ARMING_STATE_ARMED = 2

#: the mode in which the vehicle flies a companion's setpoints: NAVIGATION_STATE_OFFBOARD
#: in a ULog, HEARTBEAT's OFFBOARD custom mode on the wire (both named so here)
OFFBOARD = "OFFBOARD"


def nav_state_name(nav_state: int) -> str:
    return NAV_STATE_NAMES.get(int(nav_state), f"nav_state {int(nav_state)}")


@dataclass(frozen=True)
class ModeChange:
    """From ``t_s`` (vehicle clock, s) on, the vehicle is in ``mode`` (armed or not)."""

    t_s: float
    mode: str
    armed: bool
    position_controlled: bool


def windows(changes: list[ModeChange], t_end_s: float, position_only: bool = True,
            modes: frozenset[str] | None = None) -> list[tuple[float, float]]:
    """The [from, to] spans (s) in which the vehicle was armed (and, with
    ``position_only``, in a position-controlled mode; with ``modes``, in one of those
    modes); the last runs to ``t_end_s``."""
    out: list[tuple[float, float]] = []
    for k, c in enumerate(changes):
        end = changes[k + 1].t_s if k + 1 < len(changes) else t_end_s
        if c.armed and (c.position_controlled or not position_only) and \
                (modes is None or c.mode in modes) and end > c.t_s:
            if out and abs(out[-1][1] - c.t_s) < 1e-9:
                out[-1] = (out[-1][0], end)
            else:
                out.append((c.t_s, end))
    return out


def timeline(changes: list[ModeChange], t_end_s: float) -> list[dict]:
    """The mode spans as rows: mode, armed, from, to, duration (s)."""
    rows = []
    for k, c in enumerate(changes):
        end = changes[k + 1].t_s if k + 1 < len(changes) else t_end_s
        rows.append({"mode": c.mode, "armed": c.armed, "from_s": c.t_s, "to_s": end,
                     "duration_s": max(0.0, end - c.t_s),
                     "position_controlled": c.position_controlled})
    return rows


def airborne(landed: list[tuple[float, bool]], t_end_s: float) -> list[tuple[float, float]]:
    """The spans (s) in which the vehicle was not landed, from (time, landed) changes."""
    out = []
    for k, (t, is_landed) in enumerate(landed):
        end = landed[k + 1][0] if k + 1 < len(landed) else t_end_s
        if not is_landed and end > t:
            out.append((t, end))
    return out


def intersect(a: list[tuple[float, float]],
              b: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """The spans in both lists (each sorted and non-overlapping)."""
    out, i, j = [], 0, 0
    while i < len(a) and j < len(b):
        lo, hi = max(a[i][0], b[j][0]), min(a[i][1], b[j][1])
        if hi > lo:
            out.append((lo, hi))
        if a[i][1] < b[j][1]:
            i += 1
        else:
            j += 1
    return out
