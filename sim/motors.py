"""The motor layer of Figure 1: mixing, per-motor limits, first-order lag.

'+' frame: motor 1 front, 2 right, 3 rear, 4 left; 1 and 3 turn counter-clockwise
(seen from above), so their reaction torque yaws the body clockwise, i.e. +ψ in NED::

    u   = f1 + f2 + f3 + f4
    τ_θ = (f1 − f3)·ℓ            front motor up: nose up, +θ
    τ_φ = (f4 − f2)·ℓ            left motor up: right wing down, +φ
    τ_ψ = k·(f1 + f3 − f2 − f4)

The paper writes τ_φ = (f2 − f4)ℓ; with our body axes (x forward, y right, z down) the
torque r × F of the right motor's thrust is −ℓ·f2 about x, so the sign is flipped here
to keep φ > 0 ⇒ ÿ > 0 as Eq. 2b requires. ``mix`` and ``forces`` agree on it.

``mix`` inverts the map for commanded (u, τ_ψ, τ_θ, τ_φ) and saturates each motor to
[0, f_max], giving up yaw torque first and then collective thrust, as multicopter
mixers do. The lag itself is integrated exactly in ``sim.dynamics``.
"""

from __future__ import annotations

from dataclasses import dataclass

from sim.airframe import Airframe


def mix(af: Airframe, u: float, tau_psi: float, tau_theta: float,
        tau_phi: float) -> tuple[float, float, float, float]:
    """Per-motor thrust commands (N) for thrust u (N) and body torques (N·m)."""
    fmax = af.motor_thrust_max_n
    a = tau_theta / (2.0 * af.arm_length_m)
    b = tau_phi / (2.0 * af.arm_length_m)
    c = tau_psi / (4.0 * af.yaw_moment_m)
    base = u / 4.0
    # Roll/pitch differential first; the yaw term may only use the remaining headroom.
    lo = min(base + a, base - a, base - b, base + b)
    hi = max(base + a, base - a, base - b, base + b)
    room_yaw = max(0.0, min(lo, fmax - hi))
    c = max(-room_yaw, min(room_yaw, c))
    f1, f3 = base + a + c, base - a + c
    f2, f4 = base - b - c, base + b - c
    # Keep the differential, shift the collective into range, then clip what remains.
    top, bottom = max(f1, f2, f3, f4), min(f1, f2, f3, f4)
    shift = 0.0
    if top > fmax:
        shift = fmax - top
    elif bottom < 0.0:
        shift = -bottom
    return (min(fmax, max(0.0, f1 + shift)), min(fmax, max(0.0, f2 + shift)),
            min(fmax, max(0.0, f3 + shift)), min(fmax, max(0.0, f4 + shift)))


def forces(af: Airframe, f1: float, f2: float, f3: float,
           f4: float) -> tuple[float, float, float, float]:
    """(u, τ_ψ, τ_θ, τ_φ) in N and N·m of the motor thrusts (Figure 1)."""
    ell = af.arm_length_m
    return (f1 + f2 + f3 + f4, af.yaw_moment_m * (f1 + f3 - f2 - f4), (f1 - f3) * ell,
            (f4 - f2) * ell)


@dataclass
class MotorState:
    """Actual thrusts (N) of the four motors; ``sim.dynamics`` advances their lag."""

    f1: float = 0.0
    f2: float = 0.0
    f3: float = 0.0
    f4: float = 0.0
