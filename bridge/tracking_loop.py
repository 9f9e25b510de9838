"""The companion's outer tracking loop: a correction on the streamed acceleration from
the vehicle's own estimate against the plan.

The setpoints carry the plan's position, velocity and acceleration, and the autopilot's
own position and velocity loops close on them. Those loops are tuned soft, for flying
from a stick or a mission (PX4: a position gain of 0.95 /s into a velocity gain of
1.8 /s), and they leave a lag that no feed-forward removes (PX4 SITL follows its own
mission setpoints no closer than it follows ours: ``docs/px4.md``). The bridge adds

    Δa = K_p · (p_ref − p̂) + K_v · (v_ref − v̂)        (horizontal, NED)

to the acceleration setpoint, ``p̂, v̂`` the estimate (LOCAL_POSITION_NED) and
``p_ref, v_ref`` the plan at the estimate's own stamp, so that the link's delay does not
read as an error. With the autopilot's loops inside it this is a stiffer, still damped,
second order.

Safety: an estimate older than ``MAX_AGE_S`` (vehicle time) against the setpoint adds
nothing, and the correction is limited to ``MAX_CORRECTION_M_S2``, so that an estimate
that jumps (a GNSS reset) moves the vehicle no harder than that.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: an estimate older than this (vehicle s) against the setpoint's time adds no correction
MAX_AGE_S = 0.25
#: the largest correction (m/s², horizontal norm)
MAX_CORRECTION_M_S2 = 3.0
#: the default gains: K_p (1/s²), K_v (1/s)
DEFAULT_GAINS = (5.0, 2.5)


@dataclass(frozen=True)
class TrackingLoop:
    """``K_p`` (1/s²) on the position error and ``K_v`` (1/s) on the velocity error;
    (0, 0) is off."""

    kp_per_s2: float = DEFAULT_GAINS[0]
    kv_per_s: float = DEFAULT_GAINS[1]

    def __post_init__(self) -> None:
        for name, value, hi in (("K_p", self.kp_per_s2, 20.0), ("K_v", self.kv_per_s, 10.0)):
            if not (isinstance(value, (int, float)) and math.isfinite(value)
                    and 0.0 <= value <= hi):
                raise ValueError(f"--track-gains: {name} must be in 0..{hi:g}, got {value!r}")

    @property
    def on(self) -> bool:
        return self.kp_per_s2 > 0.0 or self.kv_per_s > 0.0

    def correction(self, ref_pos_ne, ref_vel_ne, est_pos_ne, est_vel_ne, age_s: float
                   ) -> tuple[float, float]:
        """The (north, east) acceleration correction (m/s²) for the plan at the
        estimate's stamp (``ref_*``, m and m/s) against the estimate (``est_*``), the
        estimate ``age_s`` old against the setpoint being sent; (0, 0) when off or stale."""
        if not self.on or not (0.0 <= age_s <= MAX_AGE_S):
            return 0.0, 0.0
        kp, kv = self.kp_per_s2, self.kv_per_s
        cn = kp * (ref_pos_ne[0] - est_pos_ne[0]) + kv * (ref_vel_ne[0] - est_vel_ne[0])
        ce = kp * (ref_pos_ne[1] - est_pos_ne[1]) + kv * (ref_vel_ne[1] - est_vel_ne[1])
        norm = math.hypot(cn, ce)
        if not math.isfinite(norm):
            return 0.0, 0.0
        if norm > MAX_CORRECTION_M_S2:
            cn, ce = cn * MAX_CORRECTION_M_S2 / norm, ce * MAX_CORRECTION_M_S2 / norm
        return cn, ce


def tracking_loop(spec: str | None) -> TrackingLoop:
    """``--track-gains``: "KP,KV" (1/s², 1/s), "off" (or "0,0"), or None for the
    default; ValueError for anything else."""
    if spec is None:
        return TrackingLoop()
    text = str(spec).strip().lower()
    if text == "off":
        return TrackingLoop(0.0, 0.0)
    parts = text.split(",")
    try:
        kp, kv = (float(p) for p in parts)
    except ValueError:
        raise ValueError(f"--track-gains must be KP,KV (1/s2, 1/s) or off, got {spec!r}") \
            from None
    return TrackingLoop(kp, kv)
