"""Errors the planner raises: each carries a message a person can act on."""


class PlannerError(Exception):
    """Base class of every error the planner raises on purpose."""


class MissionError(PlannerError):
    """A mission file is unreadable or malformed (the message names the place)."""


class InfeasibleMissionError(PlannerError):
    """A mission asks for something the limits forbid (names configuration and bound)."""


class TrajectoryFileError(PlannerError):
    """A stored trajectory file is unreadable or malformed."""
