"""Time-optimal 1-D speed profiles along a path of given length (|V̇| ≤ a, V ≤ V_max).

Used twice: as the speed law of the initial guesses, and for a rigorous lower bound on
any segment's minimum time (no path between two points is shorter than their chord,
and no speed law along it is faster than the bang-cruise-bang profile).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SpeedProfile:
    """Accelerate at ``accel`` from v0 to ``v_peak``, cruise, decelerate to v1.

    All in SI units; ``length_m`` is the distance actually covered (it may exceed the
    asked distance when v0 → v1 cannot be done in that distance).
    """

    v0: float
    v1: float
    v_peak: float
    accel: float
    length_m: float

    @property
    def t_up(self) -> float:
        return (self.v_peak - self.v0) / self.accel

    @property
    def t_down(self) -> float:
        return (self.v_peak - self.v1) / self.accel

    @property
    def t_cruise(self) -> float:
        d_ramps = (2 * self.v_peak**2 - self.v0**2 - self.v1**2) / (2 * self.accel)
        return max(0.0, self.length_m - d_ramps) / self.v_peak

    @property
    def duration_s(self) -> float:
        return self.t_up + self.t_cruise + self.t_down

    def at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance (m) and speed (m/s) at times ``t`` (s)."""
        t = np.clip(np.asarray(t, dtype=float), 0.0, self.duration_s)
        a, v0, vp = self.accel, self.v0, self.v_peak
        t1, t2 = self.t_up, self.t_up + self.t_cruise
        s1 = v0 * t1 + 0.5 * a * t1**2
        s2 = s1 + vp * (t2 - t1)
        td = t - t2
        dist = np.where(t < t1, v0 * t + 0.5 * a * t**2,
                        np.where(t < t2, s1 + vp * (t - t1), s2 + vp * td - 0.5 * a * td**2))
        speed = np.where(t < t1, v0 + a * t, np.where(t < t2, vp, vp - a * td))
        return dist, speed


def fastest_profile(length_m: float, v0: float, v1: float, accel: float,
                    v_max: float) -> SpeedProfile:
    """The time-optimal profile over at least ``length_m`` metres from v0 to v1."""
    need = abs(v1**2 - v0**2) / (2 * accel)
    length = max(length_m, need)
    v_peak = min(v_max, math.sqrt((2 * accel * length + v0**2 + v1**2) / 2))
    v_peak = max(v_peak, v0, v1)
    return SpeedProfile(v0, v1, v_peak, accel, length)


def chord_lower_bound_s(p0: np.ndarray, p1: np.ndarray, v0: float, v1: float, accel: float,
                        v_max: float) -> float:
    """A lower bound on the minimum time between two configurations (s).

    The fastest 1-D profile along the straight chord; the turn-rate and pitch limits
    only add to it.
    """
    chord = float(np.linalg.norm(np.asarray(p1, float) - np.asarray(p0, float)))
    return fastest_profile(chord, v0, v1, accel, v_max).duration_s
