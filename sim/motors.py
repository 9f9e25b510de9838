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
    # base ± a and base ± b span base ± max(|a|, |b|) (exactly: rounding is monotonic).
    # The two-value min/max below are comparisons with the builtins' result (NaN too):
    # a builtin call costs several times as much (``benchmarks/bench_sim.py --micro``), and
    # this runs at every control tick.
    abs_a, abs_b = abs(a), abs(b)
    spread = abs_b if abs_b > abs_a else abs_a
    lo, hi = base - spread, base + spread
    room_yaw = fmax - hi if fmax - hi < lo else lo  # min(lo, fmax - hi) ...
    room_yaw = room_yaw if room_yaw > 0.0 else 0.0  # ... and not below 0
    c = c if c < room_yaw else room_yaw  # c clipped to ±room_yaw
    c = c if c > -room_yaw else -room_yaw
    f1, f3 = base + a + c, base - a + c
    f2, f4 = base - b - c, base + b - c
    # Keep the differential, shift the collective into range, then clip what remains.
    top, bottom = max(f1, f2, f3, f4), min(f1, f2, f3, f4)
    shift = 0.0
    if top > fmax:
        shift = fmax - top
    elif bottom < 0.0:
        shift = -bottom
    f1, f2, f3, f4 = f1 + shift, f2 + shift, f3 + shift, f4 + shift
    if 0.0 < f1 <= fmax and 0.0 < f2 <= fmax and 0.0 < f3 <= fmax and 0.0 < f4 <= fmax:
        return f1, f2, f3, f4  # the usual case: nothing to clip
    return (min(fmax, max(0.0, f1)), min(fmax, max(0.0, f2)), min(fmax, max(0.0, f3)),
            min(fmax, max(0.0, f4)))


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
