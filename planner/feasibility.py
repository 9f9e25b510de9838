"""Checks made before solving: reject what cannot be flown, naming configuration and bound.

Every configuration must itself satisfy the path bounds (Eq. 25): a speed outside
[V_min, V_max] or a pitch beyond θ_max at a waypoint makes X(t_N) = X_f (Eq. 23d)
unreachable, and IPOPT would only say "infeasible" after a long search. Table III as
printed is the case in point: V = 1 m/s at its waypoints against Table I's 0.2 m/s.
"""

from __future__ import annotations

import math

from planner.errors import InfeasibleMissionError
from planner.mission_types import Mission

_TOL = 1e-12


def check_feasible(mission: Mission) -> None:
    """Raise InfeasibleMissionError listing every configuration that breaks a bound."""
    lim = mission.limits
    problems = []
    for k, c in enumerate(mission.configurations):
        v_max = mission.configuration_speed_max_m_s(k)
        if c.speed_m_s > v_max + _TOL:
            problems.append(f"{c.name}: speed V = {c.speed_m_s:g} m/s is above the limit "
                            f"speed_max_m_s = {v_max:g} m/s")
        if c.speed_m_s < lim.speed_min_m_s - _TOL:
            problems.append(f"{c.name}: speed V = {c.speed_m_s:g} m/s is below the limit "
                            f"speed_min_m_s = {lim.speed_min_m_s:g} m/s")
        if mission.dim == 3 and abs(c.pitch_rad) > lim.pitch_max_rad + _TOL:
            problems.append(f"{c.name}: pitch θ = {math.degrees(c.pitch_rad):g} deg exceeds "
                            f"the limit pitch_max_deg = {math.degrees(lim.pitch_max_rad):g} deg")
    if problems:
        where = mission.source or mission.name
        raise InfeasibleMissionError(
            f"{where}: mission cannot be flown within its limits:\n  "
            + "\n  ".join(problems))
