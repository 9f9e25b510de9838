"""Named airframes: the physical parameters of the rigid body and its motors.

The default, ``iris``, is close to the 3DR Iris that PX4's Gazebo SITL flies (mass,
inertia, arm length); its motor thrust limit, time constant and yaw-moment
coefficient are round figures of the same class. The paper's model (Eq. 2d-2f,
η̈ = τ̃) uses normalised torques τ̃ = I⁻¹τ; the inertia here turns the motors'
physical torques (N·m) into those angular accelerations (rad/s²).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from sim.truth import GRAVITY_M_S2


@dataclass(frozen=True)
class Airframe:
    """A '+' quadrotor as in the paper's Figure 1.

    Attributes:
        name: registry name.
        mass_kg: m.
        arm_length_m: ℓ, centre to each motor.
        ixx_kg_m2, iyy_kg_m2, izz_kg_m2: principal inertia (roll, pitch, yaw axes).
        motor_thrust_max_n: per-motor thrust limit (N); the minimum is 0.
        motor_time_constant_s: first-order lag of each motor's thrust.
        yaw_moment_m: τ_Mi = ±yaw_moment_m · f_i (N·m per N of thrust).
        drag_n_per_m_s: linear drag, F = −c (v − v_wind) (N per m/s).
        idle_thrust_fraction: armed-on-ground motor thrust, fraction of hover thrust.
    """

    name: str = "iris"
    mass_kg: float = 1.5
    arm_length_m: float = 0.25
    ixx_kg_m2: float = 0.029125
    iyy_kg_m2: float = 0.029125
    izz_kg_m2: float = 0.055225
    motor_thrust_max_n: float = 8.5
    motor_time_constant_s: float = 0.02
    yaw_moment_m: float = 0.016
    drag_n_per_m_s: float = 0.1
    idle_thrust_fraction: float = 0.1

    def __post_init__(self) -> None:
        for key, value in asdict(self).items():
            if key != "name" and not (isinstance(value, (int, float)) and math.isfinite(value)
                                      and value >= 0):
                raise ValueError(f"airframe {self.name}: {key} must be a finite number >= 0")
        if self.hover_thrust_n * 1.2 > self.thrust_max_n:
            raise ValueError(f"airframe {self.name}: motors cannot lift 1.2x its weight")

    @property
    def weight_n(self) -> float:
        return self.mass_kg * GRAVITY_M_S2

    @property
    def hover_thrust_n(self) -> float:
        return self.weight_n

    @property
    def thrust_max_n(self) -> float:
        return 4.0 * self.motor_thrust_max_n


AIRFRAMES = {"iris": Airframe()}


def airframe(name: str) -> Airframe:
    """An airframe by name; ValueError listing the known names otherwise."""
    try:
        return AIRFRAMES[name]
    except KeyError:
        raise ValueError(f"unknown airframe {name!r}; known: {', '.join(AIRFRAMES)}") from None
