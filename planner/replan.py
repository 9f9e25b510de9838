"""Replanning the rest of a mission in flight, from the vehicle's state.

``Replanner.replan(plan, t_eff, pos_ned, vel_ned)`` plans the rest of ``plan`` as if it
started at plan time ``t_eff`` from the given state (the caller's estimate, extrapolated
to when the new plan takes effect) and returns a new :class:`~planner.trajectory.
Trajectory` whose t = 0 is ``t_eff``. The problem is the plan's own (Eq. 18-25, the
accurate transcription, ``planner.transcription.MultipleShooting``) with the first node
fixed to that state:

- a mission whose configurations are fixed in full (the paper's): only the segment being
  flown is replanned, to its end configuration; every later segment starts from a fixed
  configuration, so the rest of the plan is already optimal and is kept as it is;
- a waypoint mission (``Mission.free_interior``: headings and speeds at the waypoints
  free): the whole rest of the mission, jointly.

The approach to a configuration is not replanned in its last ``freeze_s`` = V_max /
a_max (the time to change speed fully, within 0.5 .. 30 s): close to a configuration
with a fixed heading and speed (every one of the paper's missions, the last of a
waypoint mission), a vehicle pushed aside can only reach it exactly by a loop, and the
plan being flown arrives close to it without one; at a waypoint whose heading is free,
consecutive replans choose the turn afresh each time, and splicing turn after turn in
makes the acceleration setpoint jitter. A replan that would lengthen the rest of the
mission by more than ``DETOUR_SHARE`` is refused for the first reason.

The partial segment gets nodes in proportion to the time it has left (a multiple of
``NODE_STEP``, at least ``MIN_NODES``, at most ``MAX_NODES`` or the mission's N): a
transcription per size, built once (``prepare`` builds them all before the flight).
IPOPT starts from the current plan shifted in time (its states and controls sampled at
the new nodes), with a looser tolerance than offline planning (``REPLAN_OPTIONS``).

The start state is the vehicle's position and speed with the plan's heading and
flight-path angle at that instant (``_start_state`` says why not the course). Soft
start: a speed outside the bounds (a gust pushed V past V_max) is projected onto them (V
clipped) before solving, and the clipping is reported: the plan then respects every
bound from its first instant, and the problem is always feasible from where the vehicle
is. (Fixing the raw state and bounding from the first interval on would be feasible too,
but with the paper's 0.01 m/s² it forces an interval of seconds to shed a few cm/s, and
every interval of the segment with it.)
Units: m, m/s, rad, s; NED in, the planner frame (x north, y east, z up) inside.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np

from planner.limits import Limits
from planner.mission_types import DEFAULT_MAX_INTERVAL_S, Configuration, Mission
from planner.model import PointMassModel
from planner.plan import free_interior_indices
from planner.trajectory import Trajectory, TrajectorySegment
from planner.transcription import MultipleShooting

#: IPOPT for a warm-started replan: a looser tolerance than offline planning (1e-8),
#: no more iterations than a replan can afford
REPLAN_OPTIONS = {"ipopt.tol": 1e-6, "ipopt.acceptable_tol": 1e-5,
                  "ipopt.acceptable_iter": 3, "ipopt.max_iter": 200,
                  "ipopt.mu_init": 1e-3, "ipopt.warm_start_init_point": "yes"}
#: node counts of a partial segment: multiples of this, at least MIN_NODES, at most
#: MAX_NODES (or the mission's N if fewer): fewer nodes than a full segment's keep a
#: replan's solve short of its period (``benchmarks/bench_replan.py`` prints the times)
NODE_STEP = 8
MIN_NODES = 8
MAX_NODES = 64
#: a segment with less than this left (s) is not replanned: it is all but flown
MIN_REMAINING_S = 0.2
#: a replan whose rest of the mission is longer than the current plan's by more than
#: this share (plus DETOUR_S) is a detour (a loop back to a configuration the vehicle was
#: pushed past): it is refused and the current plan kept
DETOUR_SHARE = 0.1
DETOUR_S = 0.3


@lru_cache(maxsize=64)
def _transcription(dim: int, n_nodes: int, n_segments: int) -> MultipleShooting:
    return MultipleShooting(PointMassModel(dim), n_nodes, n_segments, "rk4",
                            options=REPLAN_OPTIONS)


class ReplanError(ValueError):
    """A trajectory that cannot be replanned (it does not say what mission it flies)."""


def mission_of(trajectory: Trajectory) -> Mission:
    """The mission a stored plan was made for, from its metadata (``planner.plan``):
    configurations, limits, nodes, speed caps. ReplanError if it lacks them."""
    meta = trajectory.metadata
    try:
        dim = int(meta["dim"])
        alt = float(meta.get("altitude_m") or 0.0)
        limits = Limits(**{Limits.FILE_KEYS[k][0]: Limits.FILE_KEYS[k][1](float(v))
                           for k, v in meta["limits"].items() if k in Limits.FILE_KEYS})
        configs = tuple(
            Configuration(str(c["name"]), float(c["x_m"]), float(c["y_m"]),
                          float(c.get("z_m", alt)) if dim == 3 else alt,
                          math.radians(float(c.get("pitch_deg", 0.0))),
                          math.radians(float(c["heading_deg"])), float(c["speed_m_s"]))
            for c in meta["configurations"])
        return Mission(str(meta.get("mission") or "plan"), dim, configs, limits,
                       int(meta["nodes_per_segment"]), alt,
                       float(meta.get("max_interval_s", DEFAULT_MAX_INTERVAL_S)),
                       free_interior=bool(meta.get("free_interior", meta.get("joint"))),
                       segment_speed_max_m_s=tuple(float(v) for v in
                                                   meta.get("segment_speed_max_m_s", ())))
    except (KeyError, TypeError, ValueError) as exc:
        raise ReplanError(f"the plan does not say what mission it flies, so it cannot be "
                          f"replanned: its metadata lacks or garbles {exc}") from None


@dataclass(frozen=True)
class ReplanResult:
    """One replan. ``trajectory`` (t = 0 at the plan time asked for) is None when it
    failed; ``reason`` then says why. Times in s."""

    trajectory: Trajectory | None
    success: bool
    status: str
    iterations: int
    solve_s: float
    remaining_before_s: float
    remaining_after_s: float | None
    segments: int
    nodes: int
    projected: str = ""
    reason: str | None = None


class Replanner:
    """Replans the rest of ``mission`` (see the module docstring)."""

    def __init__(self, mission: Mission) -> None:
        self.mission = mission
        self.model = mission.model
        self._index = {c.name: k for k, c in enumerate(mission.configurations)}
        lim = mission.limits
        #: the last seconds of an approach to a fixed configuration are not replanned
        self.freeze_s = float(min(30.0, max(0.5, lim.speed_max_m_s / lim.accel_max_m_s2)))

    def node_count(self, remaining_s: float, segment_s: float) -> int:
        """Nodes for a partial segment with ``remaining_s`` of its ``segment_s`` left."""
        n = min(self.mission.nodes_per_segment, MAX_NODES)
        share = min(1.0, max(0.0, remaining_s / max(segment_s, 1e-9)))
        k = NODE_STEP * math.ceil(max(MIN_NODES, share * n) / NODE_STEP)
        return int(min(n, k))

    def prepare(self) -> float:
        """Build every transcription a replan can need; returns the wall time (s)."""
        t = time.perf_counter()
        n, dim = self.mission.nodes_per_segment, self.mission.dim
        sizes = sorted({self.node_count(k * NODE_STEP, n) for k in range(n // NODE_STEP + 2)})
        if self.mission.free_interior:
            for s in range(1, len(self.mission.configurations)):
                _transcription(dim, n, s)
        else:
            for size in sizes:
                _transcription(dim, size, 1)
        return time.perf_counter() - t

    # -- the state --------------------------------------------------------------------

    def _start_state(self, pos_ned, vel_ned, plan_sample, limits) -> tuple[np.ndarray, str]:
        """The model state a replan starts from: position and speed from the vehicle's
        state, heading ψ and flight-path angle θ the plan's at that instant.

        The direction is the reference's, not the vehicle's course: ψ is the yaw the
        vehicle is commanded to (the autopilot turns the body with it), and its rate
        bound is a bound on what is commanded. Under gusts the course swings by
        degrees about the heading; restarting ψ on it would turn the heading setpoint
        back at every replan and push the heading-rate setpoints past ψ̇_max. Where the
        vehicle is and how fast it goes are what replanning takes up; the direction it
        is pushed is left to the autopilot's feedback."""
        n, e, d = (float(v) for v in pos_ned)
        vn, ve, vd = (float(v) for v in vel_ned)
        speed = math.sqrt(vn * vn + ve * ve + vd * vd)
        psi, theta = float(plan_sample.yaw_rad), float(plan_sample.pitch_rad)
        notes = []
        lo, hi = limits.speed_min_m_s, limits.speed_max_m_s
        if not lo <= speed <= hi:
            notes.append(f"V {speed:.3f} m/s clipped to [{lo:g}, {hi:g}]")
            speed = min(max(speed, lo), hi)
        if self.model.dim == 2:
            return np.array([n, e, psi, speed]), "; ".join(notes)
        return np.array([n, e, -d, theta, psi, speed]), "; ".join(notes)

    def _model_states(self, s) -> np.ndarray:
        """Trajectory samples (arrays) as model states [K, nx]."""
        x, y, z = s.pos_m[:, 0], s.pos_m[:, 1], s.pos_m[:, 2]
        if self.model.dim == 2:
            return np.column_stack([x, y, s.yaw_rad, s.speed_m_s])
        return np.column_stack([x, y, z, s.pitch_rad, s.yaw_rad, s.speed_m_s])

    def _model_controls(self, s) -> np.ndarray:
        if self.model.dim == 2:
            return np.column_stack([s.yaw_rate_rad_s, s.accel_m_s2])
        return np.column_stack([s.pitch_rate_rad_s, s.yaw_rate_rad_s, s.accel_m_s2])

    # -- replanning -------------------------------------------------------------------

    def replan(self, plan: Trajectory, t_eff: float, pos_ned, vel_ned,
               resume: bool = False) -> ReplanResult:
        """The rest of ``plan`` from plan time ``t_eff``, starting at this state.

        ``resume``: the flight was paused and the plan is no longer flyable as it is (a
        resume after HOLD): the freeze and the detour rule do not apply, and a segment
        all but flown hands over to the next one."""
        seg_k = int(plan.sample(min(max(t_eff, 0.0), plan.duration_s)).segment)
        seg = plan.segments[seg_k]
        if resume and seg.t0_s + seg.duration_s - t_eff <= MIN_REMAINING_S \
                and seg_k + 1 < len(plan.segments):
            seg_k += 1
            seg = plan.segments[seg_k]
            t_eff = seg.t0_s + 1e-9
        remaining = plan.duration_s - t_eff
        seg_left = seg.t0_s + seg.duration_s - t_eff

        def failed(reason: str, status: str = "not solved") -> ReplanResult:
            return ReplanResult(None, False, status, 0, 0.0, remaining, None, 0, 0,
                                reason=reason)

        if not all(math.isfinite(float(v)) for v in (*pos_ned, *vel_ned)):
            return failed("the state is not finite (NaN in the estimate)")
        end_index = self._index.get(seg.end)
        if end_index is None:
            return failed(f"the plan's segment end {seg.end!r} is not a configuration "
                          f"of mission {self.mission.name!r}")
        if remaining <= MIN_REMAINING_S or seg_left <= MIN_REMAINING_S:
            return failed(f"{min(remaining, seg_left):.2f} s left of the segment: nothing "
                          "to replan", "skipped")
        mission = self.mission
        joint = mission.free_interior and seg_k + 1 < len(plan.segments)
        if seg_left < self.freeze_s and not resume:
            return failed(f"the approach to {seg.end} ({seg_left:.2f} s left, under "
                          f"{self.freeze_s:.2f} s) is flown as planned", "skipped")
        limits = mission.segment_limits(end_index - 1)
        x0, projected = self._start_state(pos_ned, vel_ned, plan.sample(t_eff), limits)
        if joint:
            ends = list(range(end_index, len(mission.configurations)))
            n = mission.nodes_per_segment
            tr = _transcription(mission.dim, n, len(ends))
            times = [np.linspace(t_eff, seg.t0_s + seg.duration_s, n)]
            times += [s.t0_s + s.h_s * np.arange(n) for s in plan.segments[seg_k + 1:]]
            seg_limits = [mission.segment_limits(k - 1) for k in ends]
        else:
            ends = [end_index]
            n = self.node_count(seg_left, seg.duration_s)
            tr = _transcription(mission.dim, n, 1)
            times = [np.linspace(t_eff, seg.t0_s + seg.duration_s, n)]
            seg_limits = [limits]
        if len(times) != len(ends):
            return failed("the plan's segments do not follow the mission's configurations")
        # The current plan, shifted: its states at the new nodes, its controls on the
        # intervals; node 0 is replaced by the vehicle's state (fixed by the bounds).
        states = [self._model_states(plan.sample(tt))[:-1] for tt in times]
        last = self._model_states(plan.sample(np.array([times[-1][-1]])))
        controls = [self._model_controls(plan.sample(tt[:-1])) for tt in times]
        states = np.vstack(states + [last])
        states[0] = x0
        controls = np.vstack(controls)
        tfs = [float(tt[-1] - tt[0]) for tt in times]
        configs = [x0] + [mission.configurations[k].state(self.model) for k in ends]
        free = free_interior_indices(mission.dim) if joint else ()
        t_start = time.perf_counter()
        try:
            xs, us, tf, status, ok, iters, _ = tr.solve_joint(
                configs, seg_limits, mission.max_interval_s, states, controls, tfs, free)
        except Exception as exc:  # noqa: BLE001 - a solver failure is a failed replan
            return failed(f"the solver failed: {type(exc).__name__}: {exc}", "error")
        solve_s = time.perf_counter() - t_start
        if not ok or not np.all(np.isfinite(xs)) or not np.all(np.isfinite(tf)):
            return ReplanResult(None, False, status, iters, solve_s, remaining, None,
                                len(ends), n, projected, f"IPOPT: {status}")
        pieces, t0 = [], 0.0
        alt = mission.altitude_m
        for i, k in enumerate(ends):
            a, b = i * (n - 1), (i + 1) * (n - 1)
            h = float(tf[i]) / (n - 1)
            start = "now" if i == 0 else mission.configurations[k - 1].name
            pieces.append(TrajectorySegment(start, mission.configurations[k].name, t0, h,
                                            self.model.to_3d_states(xs[a:b + 1], alt),
                                            self.model.to_3d_controls(us[a:b])))
            t0 += float(tf[i])
        for s in plan.segments[seg_k + len(ends):]:  # kept as they are
            pieces.append(replace(s, t0_s=t0))
            t0 += s.duration_s
        meta = dict(plan.metadata)
        meta["replanned_at_plan_s"] = t_eff
        new = Trajectory(pieces, meta)
        if new.duration_s > remaining * (1.0 + DETOUR_SHARE) + DETOUR_S and not resume:
            return ReplanResult(None, False, "detour", iters, solve_s, remaining,
                                new.duration_s, len(ends), n, projected,
                                f"the new plan takes {new.duration_s:.2f} s where the current "
                                f"one has {remaining:.2f} s left: a detour, refused")
        return ReplanResult(new, True, status, iters, solve_s, remaining, new.duration_s,
                            len(ends), n, projected)
