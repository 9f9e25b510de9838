"""A reference made of plan versions, each spliced in at its own time (issue #14).

The first version is the offline plan; every replan (``planner.replan``) adds one whose
t = 0 is the vehicle-clock time it takes effect. ``sample_at(t)`` is the newest version
in effect at vehicle time ``t``, except during its blend: from its effect time on, for
``blend_s``, the reference moves from the previous version (itself possibly blending)
to the new one with the quintic smoothstep w(s) = 10s³ − 15s⁴ + 6s⁵ (s = elapsed /
blend_s), whose first and second derivatives vanish at both ends:

    p = p₀ + w Δp,   v = v₀ + w Δv + ẇ Δp,   a = a₀ + w Δa + 2ẇ Δv + ẅ Δp

(Δ = new − old; heading and pitch the same way on their wrapped difference). So the
setpoint stream is continuous in position, velocity, acceleration and yaw at the splice
and at the blend's end, while the new plan, which starts where the vehicle is, takes
over. ``blend_time_s`` picks the blend so that its extra acceleration (at most
5.77 |Δp| / T²) stays within a share of the mission's acceleration bound.

Times: vehicle seconds (``sample_at``); each version's own plan time is ``t − t0_s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planner.model import wrap_angle
from planner.trajectory import Trajectory, TrajectorySample

#: the blend's acceleration may use this share of the mission's bound
BLEND_ACCEL_SHARE = 0.25
#: max |ẅ| of the quintic smoothstep, times T²
_W2_MAX = 10.0 / math.sqrt(3.0)


@dataclass(frozen=True)
class PlanVersion:
    """A plan whose t = 0 is vehicle time ``t0_s``, in effect from ``start_s`` (its
    splice; at or after ``t0_s`` when it arrived late), blending in over ``blend_s``
    from the version before it."""

    trajectory: Trajectory
    t0_s: float
    blend_s: float = 0.0
    start_s: float | None = None

    @property
    def from_s(self) -> float:
        return self.t0_s if self.start_s is None else self.start_s

    @property
    def end_s(self) -> float:
        return self.t0_s + self.trajectory.duration_s


def blend_time_s(jump_m: float, accel_max_m_s2: float, floor_s: float,
                 cap_s: float = 5.0) -> float:
    """The blend (s) that moves the reference by ``jump_m`` with at most
    ``BLEND_ACCEL_SHARE`` of the acceleration bound, within [floor_s, cap_s]."""
    need = math.sqrt(_W2_MAX * max(jump_m, 0.0) / (BLEND_ACCEL_SHARE * accel_max_m_s2))
    return float(min(cap_s, max(floor_s, need)))


def _smoothstep(s: float, blend_s: float) -> tuple[float, float, float]:
    s = min(max(s, 0.0), 1.0)
    w = s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
    w1 = 30.0 * s * s * (1.0 - s) ** 2 / blend_s
    w2 = 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s) / blend_s ** 2
    return w, w1, w2


class SplicedReference:
    """The versions of a plan as one reference on the vehicle clock."""

    def __init__(self, first: Trajectory, t0_s: float) -> None:
        self.versions: list[PlanVersion] = [PlanVersion(first, t0_s)]

    @property
    def current(self) -> PlanVersion:
        return self.versions[-1]

    @property
    def end_s(self) -> float:
        """Vehicle time the newest version ends."""
        return self.versions[-1].end_s

    def add(self, trajectory: Trajectory, t0_s: float, blend_s: float,
            start_s: float | None = None) -> PlanVersion:
        """Splice ``trajectory`` (its t = 0 at vehicle time ``t0_s``) in from ``start_s``
        (default ``t0_s``), at or after the newest version's splice."""
        start = max(t0_s if start_s is None else start_s, self.versions[-1].from_s)
        v = PlanVersion(trajectory, t0_s, blend_s, start)
        self.versions.append(v)
        return v

    def version_at(self, t: float) -> int:
        k = len(self.versions) - 1
        while k > 0 and t < self.versions[k].from_s:
            k -= 1
        return k

    def sample_at(self, t: float) -> TrajectorySample:
        """The reference at vehicle time ``t`` (a scalar sample)."""
        return self._sample(self.version_at(t), t)

    def _sample(self, k: int, t: float) -> TrajectorySample:
        v = self.versions[k]
        new = v.trajectory.sample(t - v.t0_s)
        if k == 0 or v.blend_s <= 0.0 or t >= v.from_s + v.blend_s:
            return new
        old = self._sample(k - 1, t)
        w, w1, w2 = _smoothstep((t - v.from_s) / v.blend_s, v.blend_s)
        dp = new.pos_m - old.pos_m
        dv = new.vel_m_s - old.vel_m_s
        da = new.acc_m_s2 - old.acc_m_s2
        pos = old.pos_m + w * dp
        vel = old.vel_m_s + w * dv + w1 * dp
        acc = old.acc_m_s2 + w * da + 2.0 * w1 * dv + w2 * dp
        dyaw = wrap_angle(float(new.yaw_rad) - float(old.yaw_rad))
        dyaw_rate = float(new.yaw_rate_rad_s) - float(old.yaw_rate_rad_s)
        dpitch = float(new.pitch_rad) - float(old.pitch_rad)
        speed = float(np.linalg.norm(vel))
        return TrajectorySample(
            t_s=t, pos_m=pos, vel_m_s=vel, acc_m_s2=acc,
            yaw_rad=float(old.yaw_rad) + w * dyaw,
            yaw_rate_rad_s=float(old.yaw_rate_rad_s) + w * dyaw_rate + w1 * dyaw,
            pitch_rad=float(old.pitch_rad) + w * dpitch,
            pitch_rate_rad_s=float(old.pitch_rate_rad_s) + w * (
                float(new.pitch_rate_rad_s) - float(old.pitch_rate_rad_s)) + w1 * dpitch,
            speed_m_s=speed,
            accel_m_s2=float(np.dot(vel, acc) / speed) if speed > 1e-9 else 0.0,
            segment=new.segment)
