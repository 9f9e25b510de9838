"""Plan a whole mission: segment by segment (the paper), or as one joint problem.

``plan_mission(mission)`` checks the mission against its limits
(``planner.feasibility``), solves each segment (``planner.segment``) and assembles the
:class:`Plan`: per-segment results and the :class:`~planner.trajectory.Trajectory`.

Joint mode (``joint=True``) then solves the whole mission as one multiple-shooting
problem (``planner.transcription.MultipleShooting``) in which the interior
configurations keep their positions but their heading, speed (and pitch, in 3D) are
free within the path bounds. It starts from the segment-by-segment solution, which is
feasible for it, so it can only be faster; ``Plan.sequential_time_s`` keeps that figure.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from planner.feasibility import check_feasible
from planner.mission_types import Mission
from planner.segment import SegmentResult, solve_segment
from planner.speed_profile import chord_lower_bound_s
from planner.trajectory import Trajectory, TrajectorySegment
from planner.transcription import METHODS, joint_transcription
from planner.verify import replay_check

Progress = Callable[[str], None]


@dataclass(frozen=True)
class Plan:
    """A planned mission.

    Attributes:
        mission, method ("accurate" | "paper"), joint.
        segments: one SegmentResult per segment, in flight order.
        trajectory: the reference to fly.
        wall_time_s: planning wall time including building the NLPs.
        sequential_time_s: the segment-by-segment total (equals total_time_s unless joint).
        joint_solve_time_s: IPOPT time of the joint problem (0 unless joint).
    """

    mission: Mission
    method: str
    joint: bool
    segments: tuple[SegmentResult, ...]
    trajectory: Trajectory
    wall_time_s: float
    sequential_time_s: float
    joint_solve_time_s: float = 0.0

    @property
    def total_time_s(self) -> float:
        return float(sum(s.time_s for s in self.segments))

    @property
    def solve_time_s(self) -> float:
        """IPOPT time (s): every segment's starts, plus the joint solve in joint mode."""
        return float(sum(s.solve_time_s for s in self.segments)) + self.joint_solve_time_s

    @property
    def lower_bound_s(self) -> float:
        return float(sum(s.lower_bound_s for s in self.segments))

    def summary(self) -> dict:
        """The JSON object ``mintime plan --json`` prints."""
        out = {
            "mission": self.mission.name,
            "method": self.method,
            "joint": self.joint,
            "nodes_per_segment": self.mission.nodes_per_segment,
            "total_time_s": self.total_time_s,
            "solve_time_s": self.solve_time_s,
            "wall_time_s": self.wall_time_s,
            "lower_bound_s": self.lower_bound_s,
            "max_replay_error_m": max(s.replay_error_m for s in self.segments),
            "max_bound_violation": max(s.max_bound_violation for s in self.segments),
            "segments": [s.summary() for s in self.segments],
        }
        if self.joint:
            out["sequential_time_s"] = self.sequential_time_s
            out["joint_solve_time_s"] = self.joint_solve_time_s
            out["joint_saving_s"] = self.sequential_time_s - self.total_time_s
        return out


def _trajectory(mission: Mission, method: str, joint: bool,
                segments: list[SegmentResult]) -> Trajectory:
    pieces, t0 = [], 0.0
    for s in segments:
        pieces.append(TrajectorySegment(s.start, s.end, t0, s.h_s, s.states, s.controls))
        t0 += s.time_s
    meta = {
        "mission": mission.name,
        "dim": mission.dim,
        "altitude_m": mission.altitude_m if mission.dim == 2 else None,
        "method": method,
        "joint": joint,
        "nodes_per_segment": mission.nodes_per_segment,
        "limits": mission.limits.to_file_units(),
        "configurations": [c.to_file_units(mission.dim) for c in mission.configurations],
        "segment_times_s": [s.time_s for s in segments],
        # what a replan in flight needs to rebuild the problem (planner.replan.mission_of)
        "max_interval_s": mission.max_interval_s,
        "free_interior": mission.free_interior,
        "segment_speed_max_m_s": list(mission.segment_speed_max_m_s),
    }
    return Trajectory(pieces, meta)


def free_interior_indices(dim: int) -> tuple[int, ...]:
    """State indices left free at interior configurations (joint mode): heading and
    speed, and θ in 3D."""
    return (2, 3) if dim == 2 else (3, 4, 5)


def _solve_joint(mission: Mission, method: str, seq: list[SegmentResult],
                 progress: Progress) -> tuple[list[SegmentResult], float]:
    model, n = mission.model, mission.nodes_per_segment
    progress(f"joint: building the {len(seq)}-segment problem")
    tr = joint_transcription(method, mission.dim, n, len(seq))
    keep = [0, 1, 4, 5] if mission.dim == 2 else list(range(6))
    keep_u = [1, 2] if mission.dim == 2 else [0, 1, 2]
    states = np.vstack([s.states[:-1] for s in seq] + [seq[-1].states[-1:]])[:, keep]
    controls = np.vstack([s.controls for s in seq])[:, keep_u]
    configs = [c.state(model) for c in mission.configurations]
    progress("joint: solving")
    seg_limits = [mission.segment_limits(i) for i in range(len(seq))]
    xs, us, tfs, status, ok, iters, elapsed = tr.solve_joint(
        configs, seg_limits, mission.max_interval_s, states, controls,
        [s.time_s for s in seq], free_interior_indices(mission.dim))
    out = []
    for i, s in enumerate(seq):
        a, b = i * (n - 1), (i + 1) * (n - 1)
        seg_states = model.to_3d_states(xs[a:b + 1], mission.altitude_m)
        seg_controls = model.to_3d_controls(us[a:b])
        h = float(tfs[i]) / (n - 1)
        target = seg_states[-1].copy()
        target[:3] = model.to_3d_states(configs[i + 1], mission.altitude_m)[0][:3]
        check = replay_check(seg_states[0], target, seg_controls, h, seg_states,
                             seg_limits[i], mission.max_interval_s)
        a_cfg, b_cfg = mission.configurations[i], mission.configurations[i + 1]
        free_v = seg_limits[i].speed_max_m_s  # the bound is lowest at the fastest free speed
        lower = chord_lower_bound_s(
            a_cfg.position_m, b_cfg.position_m,
            a_cfg.speed_m_s if i == 0 else free_v,
            b_cfg.speed_m_s if i == len(seq) - 1 else free_v,
            mission.limits.accel_max_m_s2, seg_limits[i].speed_max_m_s)
        out.append(replace(s, time_s=float(tfs[i]), iterations=iters, status=status,
                           success=ok, lower_bound_s=lower, states=check.states,
                           controls=seg_controls, h_s=h, check=check))
    return out, elapsed


def plan_mission(mission: Mission, method: str = "accurate", joint: bool | None = None,
                 multistart: bool = True, progress: Progress | None = None) -> Plan:
    """Plan ``mission``; raises InfeasibleMissionError before solving what cannot be flown.

    Args:
        method: "accurate" (RK4 multiple shooting, the default) or "paper" (Eq. 22).
        joint: also solve the whole mission jointly, interior headings/speeds free;
            None: the mission's own ``free_interior`` (a waypoint mission plans jointly).
        multistart: allow extra starts on segments that look trapped.
        progress: called with one line of text per step (the CLI prints it to stderr).
    """
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    progress = progress or (lambda _msg: None)
    if joint is None:
        joint = mission.free_interior
    check_feasible(mission)
    wall0 = time.perf_counter()
    model = mission.model
    segments = []
    for i, (a, b) in enumerate(mission.segments):
        progress(f"segment {i + 1}/{len(mission.segments)} {a.name} -> {b.name} ({method})")
        segments.append(solve_segment(model, a, b, mission.segment_limits(i),
                                      mission.nodes_per_segment, method,
                                      mission.max_interval_s, multistart))
    sequential = float(sum(s.time_s for s in segments))
    joint_elapsed = 0.0
    if joint and len(segments) > 1:
        segments, joint_elapsed = _solve_joint(mission, method, segments, progress)
    return Plan(mission, method, joint, tuple(segments),
                _trajectory(mission, method, joint, segments),
                time.perf_counter() - wall0, sequential, joint_elapsed)

