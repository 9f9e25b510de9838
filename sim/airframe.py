"""Named airframes: the physical parameters of the rigid body and its motors.

The default, ``iris``, is close to the 3DR Iris that PX4's Gazebo SITL flies (mass,
inertia, arm length); its motor thrust limit, time constant and yaw-moment
coefficient are round figures of the same class. The paper's model (Eq. 2d-2f,
η̈ = τ̃) uses normalised torques τ̃ = I⁻¹τ; the inertia here turns the motors'
physical torques (N·m) into those angular accelerations (rad/s²).

``px4_sih`` is PX4's SIH quadrotor (``simulator_sih``, airframe 10040) at its default
parameters, so that our vehicle answers a setpoint stream as PX4 SITL does; its
autopilot tuning (``sim.autopilot.tuning``) is PX4's, without the drag feed-forward.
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


#: PX4's SIH quadrotor at its default parameters (PX4-Autopilot
#: ``src/modules/simulation/simulator_sih/sih_params.yaml``, as PX4 SITL reports them):
#: SIH_MASS 1 kg; SIH_IXX, SIH_IYY 0.025 and SIH_IZZ 0.03 kg·m²; SIH_T_MAX 5 N per
#: motor; SIH_T_TAU 0.05 s; SIH_Q_MAX 0.1 N·m at full thrust (0.02 N·m per N);
#: SIH_KDV 1 N per m/s of linear drag (F = −KDV·v, in the earth frame as here). SIH
#: flies an X frame whose four motors all roll and pitch it at SIH_L_ROLL = SIH_L_PITCH
#: = 0.2 m (τ = L·Σ±f); in our '+' frame two motors do at ℓ (τ = ℓ·(f_a − f_b)), so
#: ℓ = 2·0.2 m gives the same torque per motor's thrust change, and the same authority.
#: SIH's angular damper (SIH_KDW, 0.025 N·m per rad/s) is not modelled.
PX4_SIH = Airframe(name="px4_sih", mass_kg=1.0, arm_length_m=0.4, ixx_kg_m2=0.025,
                   iyy_kg_m2=0.025, izz_kg_m2=0.03, motor_thrust_max_n=5.0,
                   motor_time_constant_s=0.05, yaw_moment_m=0.02, drag_n_per_m_s=1.0)

AIRFRAMES = {"iris": Airframe(), "px4_sih": PX4_SIH}


def airframe(name: str) -> Airframe:
    """An airframe by name; ValueError listing the known names otherwise."""
    try:
        return AIRFRAMES[name]
    except KeyError:
        raise ValueError(f"unknown airframe {name!r}; known: {', '.join(AIRFRAMES)}") from None
