"""Point-mass model of the paper, Eq. 8 and 11, written once, symbolically (CasADi).

3D: state X = [x y z θ ψ V] (Eq. 13), control U = [θ̇ ψ̇ V̇] (Eq. 14)::

    ẋ = V cos ψ cos θ    (8a)      θ̇ = u1   (11a)
    ẏ = V sin ψ cos θ    (8b)      ψ̇ = u2   (11b)
    ż = V sin θ          (8c)      V̇ = u3   (11c)

2D at fixed altitude (Section V-A, θ ≡ 0): state [x y ψ V], control [ψ̇ V̇].

Units: metres, radians, seconds. Frame: x north, y east, z up; ψ from north to east.
Every transcription (``planner.transcription``) discretises the same ``f``. CasADi is
imported when ``f`` is first built, so reading a mission or a stored trajectory (``mintime
sim``, ``mintime analyze``) never loads it.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from planner.limits import Limits

if TYPE_CHECKING:
    import casadi as ca


def wrap_angle(a: float) -> float:
    """An angle (rad) wrapped to [−π, π)."""
    return (a + np.pi) % (2 * np.pi) - np.pi


@dataclass(frozen=True)
class PointMassModel:
    """The point-mass model in 2 or 3 dimensions.

    Attributes:
        dim: 2 (fixed altitude, Section V-A) or 3 (Eq. 8, 11).
    """

    dim: int

    def __post_init__(self) -> None:
        if self.dim not in (2, 3):
            raise ValueError(f"model dimension must be 2 or 3, got {self.dim!r}")

    @property
    def state_names(self) -> tuple[str, ...]:
        return ("x", "y", "psi", "V") if self.dim == 2 else ("x", "y", "z", "theta", "psi", "V")

    @property
    def control_names(self) -> tuple[str, ...]:
        return ("psi_dot", "V_dot") if self.dim == 2 else ("theta_dot", "psi_dot", "V_dot")

    @property
    def nx(self) -> int:
        return len(self.state_names)

    @property
    def nu(self) -> int:
        return len(self.control_names)

    @property
    def i_psi(self) -> int:
        return self.state_names.index("psi")

    @property
    def i_speed(self) -> int:
        return self.state_names.index("V")

    @property
    def i_theta(self) -> int | None:
        return 3 if self.dim == 3 else None

    @cached_property
    def f(self) -> ca.Function:
        """Ẋ = f(X, U) as a CasADi function (SX), Eq. 8 and 11."""
        import casadi as ca

        x = ca.SX.sym("X", self.nx)
        u = ca.SX.sym("U", self.nu)
        if self.dim == 2:
            psi, v = x[2], x[3]
            xdot = ca.vertcat(v * ca.cos(psi), v * ca.sin(psi), u[0], u[1])
        else:
            theta, psi, v = x[3], x[4], x[5]
            xdot = ca.vertcat(
                v * ca.cos(psi) * ca.cos(theta),
                v * ca.sin(psi) * ca.cos(theta),
                v * ca.sin(theta),
                u[0],
                u[1],
                u[2],
            )
        return ca.Function("f", [x, u], [xdot], ["X", "U"], ["Xdot"])

    def state_bounds(self, limits: Limits) -> tuple[np.ndarray, np.ndarray]:
        """Path bounds S_lw ≤ S(X) ≤ S_up (Eq. 23f, 25) on the full state; ±inf elsewhere."""
        lb = np.full(self.nx, -np.inf)
        ub = np.full(self.nx, np.inf)
        lb[self.i_speed], ub[self.i_speed] = limits.speed_min_m_s, limits.speed_max_m_s
        if self.dim == 3:
            lb[3], ub[3] = -limits.pitch_max_rad, limits.pitch_max_rad
        return lb, ub

    def control_bounds(self, limits: Limits) -> tuple[np.ndarray, np.ndarray]:
        """Control bounds C_lw ≤ U ≤ C_up (Eq. 23e, 24)."""
        if self.dim == 2:
            ub = np.array([limits.heading_rate_max_rad_s, limits.accel_max_m_s2])
        else:
            ub = np.array([limits.pitch_rate_max_rad_s, limits.heading_rate_max_rad_s,
                           limits.accel_max_m_s2])
        return -ub, ub

    def to_3d_states(self, states: np.ndarray, altitude_m: float) -> np.ndarray:
        """Rows of model states -> rows of [x y z θ ψ V] (2D gets z = altitude, θ = 0)."""
        states = np.atleast_2d(np.asarray(states, dtype=float))
        if self.dim == 3:
            return states.copy()
        out = np.zeros((states.shape[0], 6))
        out[:, 0:2] = states[:, 0:2]
        out[:, 2] = altitude_m
        out[:, 4:6] = states[:, 2:4]
        return out

    def to_3d_controls(self, controls: np.ndarray) -> np.ndarray:
        """Rows of model controls -> rows of [θ̇ ψ̇ V̇] (2D gets θ̇ = 0)."""
        controls = np.atleast_2d(np.asarray(controls, dtype=float))
        if self.dim == 3:
            return controls.copy()
        out = np.zeros((controls.shape[0], 3))
        out[:, 1:3] = controls
        return out
