"""A reference made of plan versions, each spliced in at its own time.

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
5.77 |Δp| / T²) stays within a share of the mission's acceleration bound, and its extra
speed (at most 1.875 |Δp| / T) within a share of the speed bound.

Replanned at 10 Hz with blends of seconds, tens of versions blend at once, and a sample
recurses through them all. The recursion stops where the older versions no longer
matter: a change (δp, δv, δa) of the older part moves a blended sample by
M·(δp, δv, δa), |M| = [[1−w, 0, 0], [|ẇ|, 1−w, 0], [|ẅ|, 2|ẇ|, 1−w]] in magnitude
(from the formulas above; the angles the same way), so the sample asked for moves by
the product of the |M| of the levels between, at most. Once that product's norm (rows
summed, 1 s as the unit of time) is below ``NEGLIGIBLE`` = 1e-9, older versions, which
differ from the one reached by centimetres, would move the sample by nanometres: the
version reached is taken as its own plan. (Its yaw then may differ from the full
recursion's by a whole turn, as a version's own yaw does from a blend's; the stream
wraps yaw.)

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
#: the blend's speed may use this share of the mission's bound
BLEND_SPEED_SHARE = 0.1
#: max |ẅ| of the quintic smoothstep, times T²
_W2_MAX = 10.0 / math.sqrt(3.0)
#: max |ẇ| of the quintic smoothstep, times T
_W1_MAX = 1.875
#: older versions weighing less than this in a sample are left out of it
NEGLIGIBLE = 1e-9
#: samples kept per reference (the flight asks the same instant more than once)
_CACHE = 8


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
                 cap_s: float = 5.0, speed_max_m_s: float | None = None,
                 speed_gap_m_s: float = 0.0) -> float:
    """The blend (s) that moves the reference by ``jump_m`` with at most
    ``BLEND_ACCEL_SHARE`` of the acceleration bound (and ``BLEND_SPEED_SHARE`` of the
    speed bound, when given), within [floor_s, cap_s]. ``speed_gap_m_s``: the two
    plans' velocity difference at the splice, whose own term (2ẇΔv, at most
    3.75 |Δv| / T) is held to the same share of the acceleration bound."""
    jump = max(jump_m, 0.0)
    need = math.sqrt(_W2_MAX * jump / (BLEND_ACCEL_SHARE * accel_max_m_s2))
    need = max(need, 2.0 * _W1_MAX * max(speed_gap_m_s, 0.0)
               / (BLEND_ACCEL_SHARE * accel_max_m_s2))
    if speed_max_m_s:
        need = max(need, _W1_MAX * jump / (BLEND_SPEED_SHARE * speed_max_m_s))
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
        self._cache: dict[float, TrajectorySample] = {}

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
        self._cache.clear()
        return v

    def version_at(self, t: float) -> int:
        k = len(self.versions) - 1
        while k > 0 and t < self.versions[k].from_s:
            k -= 1
        return k

    def sample_at(self, t: float) -> TrajectorySample:
        """The reference at vehicle time ``t`` (a scalar sample)."""
        t = float(t)
        hit = self._cache.get(t)
        if hit is None:
            if len(self._cache) >= _CACHE:
                self._cache.pop(next(iter(self._cache)))
            pos, vel, acc, yaw, yaw_rate, pitch, pitch_rate, seg = self._sample(
                self.version_at(t), t, (1.0, 0.0, 1.0, 0.0, 0.0, 1.0))
            speed = math.sqrt(vel[0] ** 2 + vel[1] ** 2 + vel[2] ** 2)
            accel = (vel[0] * acc[0] + vel[1] * acc[1] + vel[2] * acc[2]) / speed \
                if speed > 1e-9 else 0.0
            arrays = [np.array(x) for x in (pos, vel, acc)]
            for a in arrays:
                a.flags.writeable = False   # shared by every caller of this instant
            hit = self._cache[t] = TrajectorySample(
                t_s=t, pos_m=arrays[0], vel_m_s=arrays[1], acc_m_s2=arrays[2], yaw_rad=yaw,
                yaw_rate_rad_s=yaw_rate, pitch_rad=pitch, pitch_rate_rad_s=pitch_rate,
                speed_m_s=speed, accel_m_s2=accel, segment=seg)
        return hit

    def position_at(self, t: float) -> np.ndarray:
        """``sample_at(t).pos_m`` alone (plan frame, m), for less: a position depends on
        the older versions' positions only, by the product of their (1 − w)."""
        t = float(t)
        hit = self._cache.get(t)
        if hit is not None:
            return hit.pos_m
        k, gain = self.version_at(t), 1.0
        v = self.versions[k]
        pos = v.trajectory.sample_floats(t - v.t0_s)[0]
        chain = []   # (w, the version's own position), newest first
        while k > 0 and v.blend_s > 0.0 and t < v.from_s + v.blend_s:
            w = _smoothstep((t - v.from_s) / v.blend_s, v.blend_s)[0]
            gain *= 1.0 - w
            if gain < NEGLIGIBLE:
                break
            chain.append((w, pos))
            k -= 1
            v = self.versions[k]
            pos = v.trajectory.sample_floats(t - v.t0_s)[0]
        for w, new in reversed(chain):
            pos = tuple(o + w * (n - o) for o, n in zip(pos, new, strict=False))
        out = np.array(pos)
        out.flags.writeable = False   # as a cached sample's
        return out

    def _sample(self, k: int, t: float, gain: tuple) -> tuple:
        """Version ``k`` at ``t``, blended with the older ones, in plain floats: (pos, vel,
        acc) 3-tuples, yaw, yaw rate, pitch, pitch rate, segment. ``gain``: how much a
        change of this sample moves the one asked for, the lower triangle (a, b, c, d, e,
        f) of [[a, 0, 0], [b, c, 0], [d, e, f]] acting on (δp, δv, δa), in magnitude."""
        v = self.versions[k]
        pos, vel, acc, yaw, yaw_rate, pitch, pitch_rate, _, _, seg = \
            v.trajectory.sample_floats(t - v.t0_s)
        new = (pos, vel, acc, yaw, yaw_rate, pitch, pitch_rate, seg)
        if k == 0 or v.blend_s <= 0.0 or t >= v.from_s + v.blend_s:
            return new
        w, w1, w2 = _smoothstep((t - v.from_s) / v.blend_s, v.blend_s)
        m, w1a, w2a = 1.0 - w, abs(w1), abs(w2)
        a, b, c, d, e, f = gain
        gain = (a * m, b * m + c * w1a, c * m, d * m + e * w1a + f * w2a, e * m + 2.0 * f * w1a,
                f * m)
        if max(gain[0], gain[1] + gain[2], gain[3] + gain[4] + gain[5]) < NEGLIGIBLE:
            return new
        o_pos, o_vel, o_acc, o_yaw, o_yaw_rate, o_pitch, o_pitch_rate, _ = \
            self._sample(k - 1, t, gain)
        dp = [n - o for n, o in zip(pos, o_pos, strict=False)]
        dv = [n - o for n, o in zip(vel, o_vel, strict=False)]
        out_pos = tuple(o + w * x for o, x in zip(o_pos, dp, strict=False))
        out_vel = tuple(o + w * x + w1 * y for o, x, y in zip(o_vel, dv, dp, strict=False))
        out_acc = tuple(o + w * (n - o) + 2.0 * w1 * x + w2 * y
                        for o, n, x, y in zip(o_acc, acc, dv, dp, strict=False))
        dyaw = wrap_angle(yaw - o_yaw)
        dpitch = pitch - o_pitch
        return (out_pos, out_vel, out_acc, o_yaw + w * dyaw,
                o_yaw_rate + w * (yaw_rate - o_yaw_rate) + w1 * dyaw,
                o_pitch + w * dpitch,
                o_pitch_rate + w * (pitch_rate - o_pitch_rate) + w1 * dpitch, seg)
