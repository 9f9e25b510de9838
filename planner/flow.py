"""Exact flow of the point-mass model (Eq. 8, 11) under a constant control.

With U constant over an interval, θ, ψ and V are affine in time and the position is
an integral of (V0 + a s)·trig(φ0 + ω s), which has a closed form. This is the
"high-accuracy integrator" every plan is replayed through, and what
``Trajectory.sample`` evaluates between nodes: no interpolation, no step size.

Using cos ψ cos θ = ½[cos(ψ−θ) + cos(ψ+θ)] and sin ψ cos θ = ½[sin(ψ+θ) + sin(ψ−θ)],
every term is the real or imaginary part of

    I(φ0, ω, τ) = ∫₀^τ (V0 + a s) e^{i(φ0 + ω s)} ds
                = e^{iφ0} τ [V0 φ1(iωτ) + a τ (φ1(iωτ) − φ2(iωτ))],

with φ1(z) = (e^z − 1)/z and φ2(z) = (e^z − 1 − z)/z² (series near z = 0).
All arrays are in the 3D layout: state [x y z θ ψ V], control [θ̇ ψ̇ V̇].
"""

from __future__ import annotations

import cmath
import math

import numpy as np

_SERIES_RADIUS = 0.1
_SERIES_TERMS = 12


def _phi12(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """φ1(z), φ2(z) for complex z, accurate to ~1e-14 everywhere."""
    z = np.asarray(z, dtype=complex)
    small = np.abs(z) < _SERIES_RADIUS
    phi1 = np.empty_like(z)
    phi2 = np.empty_like(z)
    if np.any(~small):
        zl = z[~small]
        ez = np.exp(zl)
        phi1[~small] = (ez - 1.0) / zl
        phi2[~small] = (ez - 1.0 - zl) / (zl * zl)
    if np.any(small):
        zs = z[small]
        p1 = np.zeros_like(zs)
        p2 = np.zeros_like(zs)
        term = np.ones_like(zs)  # z^k / k!
        for k in range(_SERIES_TERMS):
            p1 += term / (k + 1)
            p2 += term / ((k + 1) * (k + 2))
            term = term * zs / (k + 1)
        phi1[small], phi2[small] = p1, p2
    return phi1, phi2


def _integral(v0, accel, phase0, rate, tau) -> np.ndarray:
    """I(φ0, ω, τ) = ∫₀^τ (v0 + accel·s)·exp(i(φ0 + ω s)) ds, elementwise."""
    phi1, phi2 = _phi12(1j * rate * tau)
    return np.exp(1j * phase0) * tau * (v0 * phi1 + accel * tau * (phi1 - phi2))


def propagate(state: np.ndarray, control: np.ndarray, tau: np.ndarray | float) -> np.ndarray:
    """State after holding ``control`` for ``tau`` seconds from ``state`` (exactly).

    Args:
        state: [..., 6] states [x y z θ ψ V] (m, rad, m/s).
        control: [..., 6]-broadcastable [..., 3] controls [θ̇ ψ̇ V̇] (rad/s, m/s²).
        tau: elapsed time(s) in seconds, broadcastable against the leading axes.

    Returns:
        [..., 6] states at ``tau``.
    """
    state = np.asarray(state, dtype=float)
    control = np.asarray(control, dtype=float)
    tau = np.asarray(tau, dtype=float)
    x0, y0, z0, th0, ps0, v0 = np.moveaxis(state, -1, 0)
    dth, dps, acc = np.moveaxis(control, -1, 0)
    plus = _integral(v0, acc, ps0 + th0, dps + dth, tau)
    minus = _integral(v0, acc, ps0 - th0, dps - dth, tau)
    climb = _integral(v0, acc, th0, dth, tau)
    out = np.stack(
        np.broadcast_arrays(
            x0 + 0.5 * (plus.real + minus.real),
            y0 + 0.5 * (plus.imag + minus.imag),
            z0 + climb.imag,
            th0 + dth * tau,
            ps0 + dps * tau,
            v0 + acc * tau,
        ),
        axis=-1,
    )
    return out


def rates(state: np.ndarray, control: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Velocity and acceleration (paper frame, m/s and m/s²) of the flow at ``state``.

    The velocity is Eq. 8; the acceleration is its time derivative under ``control``.
    """
    state = np.asarray(state, dtype=float)
    control = np.asarray(control, dtype=float)
    th, ps, v = state[..., 3], state[..., 4], state[..., 5]
    dth, dps, acc = control[..., 0], control[..., 1], control[..., 2]
    cth, sth, cps, sps = np.cos(th), np.sin(th), np.cos(ps), np.sin(ps)
    vel = np.stack([v * cps * cth, v * sps * cth, v * sth], axis=-1)
    accel = np.stack(
        [
            acc * cps * cth - v * (sps * cth * dps + cps * sth * dth),
            acc * sps * cth + v * (cps * cth * dps - sps * sth * dth),
            acc * sth + v * cth * dth,
        ],
        axis=-1,
    )
    return vel, accel


def replay(x0: np.ndarray, controls: np.ndarray, h: float) -> np.ndarray:
    """Node states from ``x0`` holding each control row for ``h`` seconds (exact flow).

    Args:
        x0: [6] initial state. controls: [K, 3]. h: interval length (s).

    Returns:
        [K + 1, 6] states at the nodes 0, h, ..., K·h.
    """
    controls = np.atleast_2d(np.asarray(controls, dtype=float))
    out = np.empty((controls.shape[0] + 1, 6))
    out[0] = x0
    for k, u in enumerate(controls):
        out[k + 1] = propagate(out[k], u, h)
    return out


# -- one state at a time, in plain floats (the bridge samples at 50 Hz × speed-up) -------

def _phi12_scalar(z: complex) -> tuple[complex, complex]:
    if abs(z) >= _SERIES_RADIUS:
        ez = cmath.exp(z)
        return (ez - 1.0) / z, (ez - 1.0 - z) / (z * z)
    p1 = p2 = 0j
    term = 1.0 + 0j
    for k in range(_SERIES_TERMS):
        p1 += term / (k + 1)
        p2 += term / ((k + 1) * (k + 2))
        term = term * z / (k + 1)
        if abs(term) < 1e-17:   # the rest is below round-off (z = 0: after one term)
            break
    return p1, p2


def _integral_scalar(v0: float, accel: float, phase0: float, rate: float,
                     tau: float) -> complex:
    phi1, phi2 = _phi12_scalar(1j * rate * tau)
    return cmath.exp(1j * phase0) * tau * (v0 * phi1 + accel * tau * (phi1 - phi2))


def propagate_one(state, control, tau: float) -> tuple[float, ...]:
    """``propagate`` for one state (6 floats) and one control (3 floats), no numpy."""
    x0, y0, z0, th0, ps0, v0 = state
    dth, dps, acc = control
    plus = _integral_scalar(v0, acc, ps0 + th0, dps + dth, tau)
    minus = _integral_scalar(v0, acc, ps0 - th0, dps - dth, tau)
    climb = _integral_scalar(v0, acc, th0, dth, tau)
    return (x0 + 0.5 * (plus.real + minus.real), y0 + 0.5 * (plus.imag + minus.imag),
            z0 + climb.imag, th0 + dth * tau, ps0 + dps * tau, v0 + acc * tau)


def rates_one(state, control) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """``rates`` for one state and control, no numpy."""
    th, ps, v = state[3], state[4], state[5]
    dth, dps, acc = control
    cth, sth, cps, sps = math.cos(th), math.sin(th), math.cos(ps), math.sin(ps)
    vel = (v * cps * cth, v * sps * cth, v * sth)
    accel = (acc * cps * cth - v * (sps * cth * dps + cps * sth * dth),
             acc * sps * cth + v * (cps * cth * dps - sps * sth * dth),
             acc * sth + v * cth * dth)
    return vel, accel
