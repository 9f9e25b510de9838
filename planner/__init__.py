"""Minimum-time reference trajectories for a quadrotor (Kahale, Castillo, Bestaoui).

The point-mass model (Eq. 8, 11) with the bounds of Eq. 12 / Table I, transcribed to a
nonlinear program (Eq. 18-25) and solved with CasADi + IPOPT, segment by segment through
a list of configurations (Tables II and III) or as one joint problem.

Public entry points::

    from planner import load_mission, plan_mission, Trajectory
    mission = load_mission("planner/missions/paper_2d.toml")
    plan = plan_mission(mission)              # method="accurate" by default
    sample = plan.trajectory.sample(10.0)     # NED position/velocity/acceleration/yaw

The planner frame is the paper's: x north, y east, z up, heading from north toward
east, angles in radians inside the code and degrees in mission files.
"""

from planner.errors import InfeasibleMissionError, MissionError, PlannerError
from planner.limits import Limits
from planner.mission import load_mission, parse_mission
from planner.mission_types import Configuration, Mission
from planner.trajectory import Trajectory, TrajectorySample

#: what needs CasADi, imported when first used: reading missions and sampling stored
#: trajectories (``mintime sim``, ``mintime analyze``, ``mintime fly traj.json``) never
#: load it
_SOLVER_NAMES = ("Plan", "SegmentResult", "plan_mission")


def __getattr__(name: str):
    if name in _SOLVER_NAMES:
        from planner import plan

        return getattr(plan, name)
    raise AttributeError(f"module 'planner' has no attribute {name!r}")

__all__ = [
    "Configuration",
    "InfeasibleMissionError",
    "Limits",
    "Mission",
    "MissionError",
    "Plan",
    "PlannerError",
    "SegmentResult",
    "Trajectory",
    "TrajectorySample",
    "load_mission",
    "parse_mission",
    "plan_mission",
]
