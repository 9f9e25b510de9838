"""Heading-aware initial guesses for a minimum-time segment.

Fixed end headings with a low minimum speed admit "slow down and pirouette" local
minima that IPOPT reports as converged (Table II's q3 → q4, from a straight-line
guess, is one). A guess that already leaves and
arrives along the configured headings starts IPOPT in the right basin.

The guess is a cubic Hermite curve whose end tangents point along the configured
headings (and pitch), scaled by ``tangent_scale`` × chord length, flown with the
time-optimal speed law of ``planner.speed_profile`` along its arc length. Heading is
the curve's tangent direction, unwrapped from ψ0 and shifted linearly so it ends on
ψf exactly (headings are never wrapped: Table III turns through 1080°).
"""

from __future__ import annotations

import numpy as np

from planner.limits import Limits
from planner.model import PointMassModel
from planner.speed_profile import fastest_profile
from planner.transcription import Guess

_CURVE_SAMPLES = 600


def _direction(psi: float, theta: float) -> np.ndarray:
    return np.array([np.cos(psi) * np.cos(theta), np.sin(psi) * np.cos(theta), np.sin(theta)])


def hermite_guess(model: PointMassModel, x0: np.ndarray, xf: np.ndarray, limits: Limits,
                  n_nodes: int, tangent_scale: float = 1.0) -> Guess:
    """A guess along a Hermite curve leaving and arriving along the end headings.

    Args:
        model: the point-mass model (2D or 3D). x0, xf: end states in its layout.
        limits: bounds (the guess's controls are clipped to them).
        n_nodes: N. tangent_scale: end-tangent length in chord lengths.
    """
    s0 = model.to_3d_states(x0, 0.0)[0]
    sf = model.to_3d_states(xf, 0.0)[0]
    p0, p1 = s0[:3], sf[:3]
    chord = max(float(np.linalg.norm(p1 - p0)), 1e-3)
    d0 = tangent_scale * chord * _direction(s0[4], s0[3])
    d1 = tangent_scale * chord * _direction(sf[4], sf[3])
    s = np.linspace(0.0, 1.0, _CURVE_SAMPLES)[:, None]
    h00, h10 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s
    h01, h11 = -2 * s**3 + 3 * s**2, s**3 - s**2
    curve = h00 * p0 + h10 * d0 + h01 * p1 + h11 * d1
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(curve, axis=0), axis=1))])

    profile = fastest_profile(arc[-1], s0[5], sf[5], limits.accel_max_m_s2,
                              limits.speed_max_m_s)
    tf = max(profile.duration_s, 1e-2)
    t = np.linspace(0.0, tf, n_nodes)
    dist, speed = profile.at(t)
    dist *= arc[-1] / max(profile.length_m, 1e-12)
    pos = np.column_stack([np.interp(dist, arc, curve[:, i]) for i in range(3)])

    tangent = np.gradient(curve, axis=0)
    heading_curve = np.unwrap(np.arctan2(tangent[:, 1], tangent[:, 0]))
    heading_curve += s0[4] - heading_curve[0] + 2 * np.pi * np.round(
        (heading_curve[0] - s0[4]) / (2 * np.pi))
    heading_curve -= heading_curve[0] - s0[4]
    heading = np.interp(dist, arc, heading_curve)
    heading += (sf[4] - heading[-1]) * t / tf
    pitch_curve = np.arctan2(tangent[:, 2], np.linalg.norm(tangent[:, :2], axis=1))
    pitch = np.clip(np.interp(dist, arc, pitch_curve), -limits.pitch_max_rad,
                    limits.pitch_max_rad)
    pitch[0], pitch[-1] = s0[3], sf[3]
    speed = np.clip(speed, limits.speed_min_m_s, limits.speed_max_m_s)

    states3 = np.column_stack([pos, pitch, heading, speed])
    h = tf / (n_nodes - 1)
    controls3 = np.diff(states3[:, 3:6], axis=0) / h
    if model.dim == 2:
        states = states3[:, [0, 1, 4, 5]]
        controls = controls3[:, 1:3]
    else:
        states, controls = states3, controls3
    ulb, uub = model.control_bounds(limits)
    return Guess(tf, states, np.clip(controls, ulb, uub))


def dubins_guess(model: PointMassModel, x0: np.ndarray, xf: np.ndarray, limits: Limits,
                 n_nodes: int, path) -> Guess:
    """A guess along a planar Dubins path (``planner.dubins``), altitude linear in length.

    With the path's radius V_max/ψ̇_max and the time-optimal speed law along it, the 2D
    guess satisfies every bound; in 3D the climb is spread over the whole length and
    the pitch clipped to θ_max.
    """
    s0 = model.to_3d_states(x0, 0.0)[0]
    sf = model.to_3d_states(xf, 0.0)[0]
    length = max(path.length_m, 1e-6)
    profile = fastest_profile(length, s0[5], sf[5], limits.accel_max_m_s2,
                              limits.speed_max_m_s)
    tf = max(profile.duration_s, 1e-2)
    t = np.linspace(0.0, tf, n_nodes)
    dist, speed = profile.at(t)
    dist *= length / max(profile.length_m, 1e-12)
    poses = path.poses(dist)
    z = s0[2] + (sf[2] - s0[2]) * dist / length
    pitch = np.full(n_nodes, np.clip(np.arctan2(sf[2] - s0[2], length), -limits.pitch_max_rad,
                                     limits.pitch_max_rad))
    pitch[0], pitch[-1] = s0[3], sf[3]
    speed = np.clip(speed, limits.speed_min_m_s, limits.speed_max_m_s)
    states3 = np.column_stack([poses[:, 0], poses[:, 1], z, pitch, poses[:, 2], speed])
    h = tf / (n_nodes - 1)
    controls3 = np.diff(states3[:, 3:6], axis=0) / h
    if model.dim == 2:
        states, controls = states3[:, [0, 1, 4, 5]], controls3[:, 1:3]
    else:
        states, controls = states3, controls3
    ulb, uub = model.control_bounds(limits)
    return Guess(tf, states, np.clip(controls, ulb, uub))
