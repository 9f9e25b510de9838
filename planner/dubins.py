"""Dubins paths (Dubins 1957, cited by the paper as the 2D minimum-length problem).

The shortest planar path between two poses for a vehicle with a minimum turn radius R
is one of six words (LSL, RSR, LSR, RSL, RLR, LRL). With R = V_max / ψ̇_max every such
path is flyable at any speed up to V_max, so it is a feasible, heading-correct
skeleton for the minimum-time guess (``planner.initial_guess``).

Turns: L increases ψ, R decreases it (ψ is measured from x toward y). Headings are not
wrapped, so a word whose net turn differs from ψf − ψ0 by 2πk gets |k| full circles
prepended (one more way the start configuration can be left).
Formulas after Shkel and Lumelsky (2001); every candidate is re-integrated and kept only
if it lands on the goal pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

TWO_PI = 2.0 * math.pi


def _mod(a: float) -> float:
    return a % TWO_PI


@dataclass(frozen=True)
class DubinsPath:
    """A path as pieces (kind, length in m): kind 'L', 'R' or 'S'; radius in m."""

    start: tuple[float, float, float]
    pieces: tuple[tuple[str, float], ...]
    radius: float

    @property
    def length_m(self) -> float:
        return float(sum(length for _, length in self.pieces))

    @property
    def net_turn_rad(self) -> float:
        sign = {"L": 1.0, "R": -1.0, "S": 0.0}
        return float(sum(sign[k] * length / self.radius for k, length in self.pieces))

    def poses(self, s: np.ndarray) -> np.ndarray:
        """Poses [x, y, ψ] (ψ unwrapped) at arc lengths ``s`` (m)."""
        s = np.clip(np.asarray(s, dtype=float), 0.0, self.length_m)
        out = np.empty((s.size, 3))
        x, y, psi = self.start
        s0 = 0.0
        done = np.zeros(s.size, dtype=bool)
        for kind, length in self.pieces:
            sel = ~done & (s <= s0 + length + 1e-12)
            ds = s[sel] - s0
            out[sel] = _advance(x, y, psi, kind, ds, self.radius)
            x, y, psi = _advance(x, y, psi, kind, np.array([length]), self.radius)[0]
            done |= sel
            s0 += length
        out[~done] = (x, y, psi)
        return out

    @property
    def end(self) -> np.ndarray:
        return self.poses(np.array([self.length_m]))[0]


def _advance(x: float, y: float, psi: float, kind: str, ds: np.ndarray,
             radius: float) -> np.ndarray:
    if kind == "S":
        return np.column_stack([x + ds * math.cos(psi), y + ds * math.sin(psi),
                                np.full(ds.shape, psi)])
    sign = 1.0 if kind == "L" else -1.0
    dpsi = sign * ds / radius
    p = psi + dpsi
    return np.column_stack([x + sign * radius * (np.sin(p) - math.sin(psi)),
                            y - sign * radius * (np.cos(p) - math.cos(psi)), p])


def _words(alpha: float, beta: float, d: float) -> dict[str, tuple[float, float, float]]:
    """Normalised (t, p, q) per word, Shkel & Lumelsky; words that do not exist omitted."""
    sa, sb, ca, cb = math.sin(alpha), math.sin(beta), math.cos(alpha), math.cos(beta)
    cab = math.cos(alpha - beta)
    out = {}
    p2 = 2 + d * d - 2 * cab + 2 * d * (sa - sb)
    if p2 >= 0:
        tmp = math.atan2(cb - ca, d + sa - sb)
        out["LSL"] = (_mod(-alpha + tmp), math.sqrt(p2), _mod(beta - tmp))
    p2 = 2 + d * d - 2 * cab + 2 * d * (sb - sa)
    if p2 >= 0:
        tmp = math.atan2(ca - cb, d - sa + sb)
        out["RSR"] = (_mod(alpha - tmp), math.sqrt(p2), _mod(-beta + tmp))
    p2 = -2 + d * d + 2 * cab + 2 * d * (sa + sb)
    if p2 >= 0:
        p = math.sqrt(p2)
        tmp = math.atan2(-ca - cb, d + sa + sb) - math.atan2(-2.0, p)
        out["LSR"] = (_mod(-alpha + tmp), p, _mod(-_mod(beta) + tmp))
    p2 = -2 + d * d + 2 * cab - 2 * d * (sa + sb)
    if p2 >= 0:
        p = math.sqrt(p2)
        tmp = math.atan2(ca + cb, d - sa - sb) - math.atan2(2.0, p)
        out["RSL"] = (_mod(alpha - tmp), p, _mod(beta - tmp))
    tmp = (6 - d * d + 2 * cab + 2 * d * (sa - sb)) / 8
    if abs(tmp) <= 1:
        p = _mod(TWO_PI - math.acos(tmp))
        t = _mod(alpha - math.atan2(ca - cb, d - sa + sb) + p / 2)
        out["RLR"] = (t, p, _mod(alpha - beta - t + p))
    tmp = (6 - d * d + 2 * cab + 2 * d * (sb - sa)) / 8
    if abs(tmp) <= 1:
        p = _mod(TWO_PI - math.acos(tmp))
        t = _mod(-alpha + math.atan2(-ca + cb, d + sa - sb) + p / 2)
        out["LRL"] = (t, p, _mod(beta - alpha - t + p))
    return out


def dubins_candidates(start: tuple[float, float, float], goal: tuple[float, float, float],
                      radius: float) -> list[DubinsPath]:
    """Every Dubins word from ``start`` to ``goal`` (x, y, ψ unwrapped), shortest first.

    Each path's net turn equals goal ψ − start ψ exactly (full circles prepended).
    """
    x0, y0, psi0 = start
    x1, y1, psi1 = goal
    dx, dy = x1 - x0, y1 - y0
    d = math.hypot(dx, dy) / radius
    theta = math.atan2(dy, dx) if d > 0 else 0.0
    alpha, beta = _mod(psi0 - theta), _mod(psi1 - theta)
    out = []
    for word, (t, p, q) in _words(alpha, beta, d).items():
        pieces = [(word[0], t * radius), (word[1], p * radius), (word[2], q * radius)]
        path = DubinsPath(start, tuple(pc for pc in pieces if pc[1] > 1e-9), radius)
        end = path.end
        if math.hypot(end[0] - x1, end[1] - y1) > 1e-6 * max(1.0, radius * (1 + d)):
            continue
        loops = round((psi1 - psi0 - path.net_turn_rad) / TWO_PI)
        if loops:
            circle = ("L" if loops > 0 else "R", abs(loops) * TWO_PI * radius)
            path = DubinsPath(start, (circle, *path.pieces), radius)
        out.append(path)
    return sorted(out, key=lambda p: p.length_m)
