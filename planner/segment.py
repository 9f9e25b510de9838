"""One minimum-time segment between two configurations (Eq. 23), solved and checked.

``solve_segment`` builds heading-aware guesses (``planner.initial_guess``), solves the
cached transcription from each, keeps the fastest solution IPOPT accepts, replays it
through the exact dynamics (``planner.verify``) and returns a :class:`SegmentResult`.

Why the guesses matter: fixed end headings with a low minimum speed admit "slow down
and pirouette" local minima that IPOPT reports as converged (Table II's q3 → q4, from
a straight-line guess, is one).

Multi-start policy: the guesses are the Dubins paths between the two poses (radius
V_max / ψ̇_max, shortest first, each flown with the fastest speed law along it), then
Hermite curves as a fallback. The shortest is solved first; a further Dubins start is
tried only while its own flyable time is below ``TRAP_RATIO`` × the best time found
(each start costs a solve, and one that much slower than the best found is unlikely
to lead to a better one), or while nothing has converged. Hermite starts are used only
when no Dubins start converged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from planner.dubins import dubins_candidates
from planner.initial_guess import dubins_guess, hermite_guess
from planner.limits import Limits
from planner.mission_types import Configuration
from planner.model import PointMassModel
from planner.speed_profile import chord_lower_bound_s
from planner.transcription import Guess, RawSolution, transcription
from planner.verify import ReplayCheck, replay_check

TRAP_RATIO = 1.3
MAX_STARTS = 4
HERMITE_SCALES = (1.0, 0.5, 2.0)


@dataclass(frozen=True)
class SegmentResult:
    """A solved, replayed segment. Times in s, distances in m, arrays in the 3D layout.

    Attributes:
        start, end: configuration names. method: "accurate" or "paper".
        time_s: t_f. solve_time_s: IPOPT time over every start tried.
        iterations, status, success: of the chosen start. starts: how many were tried.
        lower_bound_s: chord bound (``planner.speed_profile``); time_s is never below it.
        states: [N, 6] replayed node states; controls: [N-1, 3]; h_s: interval length.
        check: replay errors and bound violation (``planner.verify``).
    """

    start: str
    end: str
    method: str
    time_s: float
    solve_time_s: float
    iterations: int
    status: str
    success: bool
    starts: int
    lower_bound_s: float
    states: np.ndarray = field(repr=False)
    controls: np.ndarray = field(repr=False)
    h_s: float = 0.0
    check: ReplayCheck | None = field(default=None, repr=False)

    @property
    def replay_error_m(self) -> float:
        return self.check.replay_error_m if self.check else math.nan

    @property
    def max_bound_violation(self) -> float:
        return self.check.max_bound_violation if self.check else math.nan

    def summary(self) -> dict:
        """The JSON-able per-segment figures ``mintime plan --json`` prints."""
        c = self.check
        return {
            "start": self.start, "end": self.end, "time_s": self.time_s,
            "solve_time_s": self.solve_time_s, "iterations": self.iterations,
            "status": self.status, "success": self.success, "starts": self.starts,
            "lower_bound_s": self.lower_bound_s, "replay_error_m": c.replay_error_m,
            "max_node_deviation_m": c.max_node_deviation_m,
            "end_heading_error_deg": math.degrees(c.end_heading_error_rad),
            "end_speed_error_m_s": c.end_speed_error_m_s,
            "max_bound_violation": c.max_bound_violation, "worst_bound": c.worst_bound,
        }


def _dubins_guesses(model: PointMassModel, start: Configuration, end: Configuration,
                    limits: Limits, n_nodes: int) -> list[Guess]:
    radius = limits.speed_max_m_s / limits.heading_rate_max_rad_s
    paths = dubins_candidates((start.x_m, start.y_m, start.heading_rad),
                              (end.x_m, end.y_m, end.heading_rad), radius)
    x0, xf = start.state(model), end.state(model)
    return [dubins_guess(model, x0, xf, limits, n_nodes, p) for p in paths]


def _better(sol: RawSolution, best: RawSolution | None) -> bool:
    if best is None:
        return True
    if sol.success != best.success:
        return sol.success
    return sol.tf < best.tf


def solve_segment(model: PointMassModel, start: Configuration, end: Configuration,
                  limits: Limits, n_nodes: int, method: str = "accurate",
                  max_interval_s: float = 5.0, multistart: bool = True) -> SegmentResult:
    """Minimum-time segment ``start`` → ``end`` (Eq. 18-25), best over the starts tried."""
    x0, xf = start.state(model), end.state(model)
    tr = transcription(method, model.dim, n_nodes)
    lower = chord_lower_bound_s(
        start.position_m, end.position_m,
        start.speed_m_s, end.speed_m_s, limits.accel_max_m_s2, limits.speed_max_m_s)

    best: RawSolution | None = None
    solve_time, starts = 0.0, 0
    guesses = _dubins_guesses(model, start, end, limits, n_nodes)
    for guess in guesses[: MAX_STARTS if multistart else 1]:
        if best is not None and best.success and guess.tf >= TRAP_RATIO * best.tf:
            break
        sol = tr.solve(x0, xf, limits, max_interval_s, guess)
        solve_time += sol.solve_time_s
        starts += 1
        if _better(sol, best):
            best = sol
    if best is None or (multistart and not best.success):
        for scale in HERMITE_SCALES if multistart else HERMITE_SCALES[:1]:
            sol = tr.solve(x0, xf, limits, max_interval_s,
                           hermite_guess(model, x0, xf, limits, n_nodes, scale))
            solve_time += sol.solve_time_s
            starts += 1
            if _better(sol, best):
                best = sol
            if best.success:
                break
    assert best is not None

    x0_3d = model.to_3d_states(x0, start.z_m)[0]
    xf_3d = model.to_3d_states(xf, end.z_m)[0]
    controls_3d = model.to_3d_controls(best.controls)
    h = best.tf / (n_nodes - 1)
    nodes_3d = model.to_3d_states(best.states, start.z_m)
    check = replay_check(x0_3d, xf_3d, controls_3d, h, nodes_3d, limits, max_interval_s)
    return SegmentResult(
        start=start.name, end=end.name, method=method, time_s=best.tf,
        solve_time_s=solve_time, iterations=best.iterations, status=best.status,
        success=best.success, starts=starts, lower_bound_s=lower, states=check.states,
        controls=controls_3d, h_s=h, check=check)
