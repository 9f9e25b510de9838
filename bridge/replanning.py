"""Replanning while the plan is flown (``mintime fly --replan HZ``).

Every 1/HZ seconds of vehicle time the companion plans the rest of the mission from the
vehicle's estimate (``planner.replan``) and splices the new plan into the reference it
streams (``planner.splice``), so the setpoints stay continuous. One replan:

1. at vehicle time t_req, take the latest estimate of the position (at its stamp) and
   carry it to t_eff = t_req + budget along the reference, its deviation dp from the
   reference kept: t_eff is when the new plan takes effect, and it starts there at the
   reference's own speed. Not the estimate's speed: that carries the estimator's noise
   and the autopilot's corrections, and a plan held to the paper's tight acceleration
   bound sheds a speed error only slowly; re-seeded with it at every replan, the
   reference's speed would wander with the noise and its blends stack the differences
   up. What departs from the plan for long, where the vehicle is, is what a replan takes
   up; the autopilot keeps the speed.
   Not all of it: a dead band of radius r = max(``DEADBAND_M``, ``DEADBAND_SIGMAS`` x the
   estimator's own horizontal accuracy, ESTIMATOR_STATUS; the larger of its two on GNSS,
   and the last one received if they stop) is taken off its length (dp (1 − r/|dp|),
   none within r). Within r the deviation is the estimate's noise and the autopilot's
   own lag behind a moving reference, and a plan that takes either up keeps it: each
   replan absorbing the lag would slide the reference back and lengthen the flight. With
   GNSS (a metre of noise) the band is three sigmas wide, so a replan does not steer the
   plan after the noise.
2. solve (IPOPT, warm-started from the current plan shifted in time). Over UDP the solve
   runs in a worker thread (CasADi releases the GIL) while the stream goes on; in
   lockstep it runs in line, and its wall time is charged as vehicle time, as if the
   companion ran at real time beside the vehicle: a lockstep result is what a real
   companion of this speed would see;
3. the latency L (vehicle time from t_req to the solution) decides: L ≤ budget: the plan
   is spliced in at t_eff; budget < L ≤ deadline: at t_req + L (late, still blended in);
   L > deadline (two periods by default), a failure, or an infeasible problem: the plan
   being flown is kept. Every replan is counted and logged with its reason.

The budget is 1.5x the latency measured at start-up (``start``), at least one setpoint
period, at most the deadline. A rate the solver cannot sustain (the start-up latency past
the deadline) is said at start-up and lowered to one it can.

Log: ``/plan/replans`` (one record per replan: vehicle times, latency, iterations,
status, remaining time before and after, what the soft start clipped) and
``/plan/versions`` (each accepted plan: its t = 0 and splice on the vehicle clock, its
blend and the path of what was replanned, vehicle NED).
"""

from __future__ import annotations

import math
import statistics
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from planner.replan import Replanner, ReplanResult, mission_of
from planner.splice import SplicedReference, blend_time_s

REPLAN_SCHEMA = {
    "title": "mintime.replan", "type": "object",
    "properties": {
        "t_request_s": {"type": "number", "description": "vehicle time it was asked"},
        "t_effect_s": {"type": ["number", "null"],
                       "description": "vehicle time the new plan took effect (null: kept)"},
        "latency_s": {"type": "number", "description": "vehicle seconds to the solution"},
        "solve_wall_s": {"type": "number"}, "iterations": {"type": "integer"},
        "status": {"type": "string"}, "accepted": {"type": "boolean"},
        "reason": {"type": ["string", "null"]},
        "remaining_before_s": {"type": "number"},
        "remaining_after_s": {"type": ["number", "null"]},
        "projected": {"type": "string"}, "version": {"type": ["integer", "null"]},
        "blend_s": {"type": ["number", "null"]}, "jump_m": {"type": ["number", "null"]},
        "deviation_m": {"type": ["number", "null"],
                        "description": "the estimate's from the reference (m)"},
        "deadband_m": {"type": ["number", "null"],
                       "description": "the part of it no replan takes up (m)"}}}

VERSION_SCHEMA = {
    "title": "mintime.plan_version", "type": "object",
    "properties": {
        "version": {"type": "integer"}, "t0_vehicle_s": {"type": "number"},
        "start_vehicle_s": {"type": "number"}, "blend_s": {"type": "number"},
        "duration_s": {"type": "number"},
        "path_ned_m": {"type": "array", "description": "nodes of the replanned part"}}}

#: the budget is this many times the latency measured at start-up
BUDGET_FACTOR = 1.5
#: replans missing their deadline this many times in a row lower the rate in flight to
#: one the latencies seen in flight sustain (a solve in flight shares the machine with
#: the flight, and can take longer than at start-up)
MISSES_TO_SLOW_DOWN = 2
#: the dead band on the deviation a replan takes up (m), at least; and in estimator
#: sigmas (module docstring, 1.)
DEADBAND_M = 0.02
DEADBAND_SIGMAS = 3.0
#: a new plan that parts from the reference during its blend by more than this many
#: times its gap at the splice (plus DIVERGE_M) is refused: blending two plans that go
#: different ways (a turn taken the other side, a different pace) mixes neither
DIVERGE_FACTOR = 2.0
DIVERGE_M = 0.05


@dataclass
class _Request:
    t_request: float
    t_effect: float
    future: Future | None = None
    result: ReplanResult | None = None
    wall_s: float = 0.0
    deviation_m: float | None = None   # the estimate's from the reference
    deadband_m: float | None = None


class InFlightReplanner:
    """Replans a flight at ``rate_hz`` (vehicle time); see the module docstring.

    Args:
        trajectory: the plan being flown (its metadata names the mission).
        rate_hz: replans per vehicle second. deadline_periods: a replan later than this
            many periods is dropped. synchronous: solve in line (lockstep).
        offset_ne: plan position + offset = vehicle local NED.
        record: called with each record (the flight logs it).
        say: called with a line and its level ("info", "warning") for the flight's
            events (a rate lowered in flight).
        fixed_latency_s: in lockstep, charge this vehicle time per replan instead of the
            measured wall time: a replanned lockstep flight then repeats exactly (a
            campaign's flights can be flown again to the bit), at the price of the
            latency no longer being this machine's.
        deadband_m: the dead band's radius at least (m; module docstring, 1.).
    """

    def __init__(self, trajectory, rate_hz: float, synchronous: bool,
                 deadline_periods: float = 2.0, offset_ne=(0.0, 0.0), record=None,
                 fixed_latency_s: float | None = None, deadband_m: float = DEADBAND_M,
                 say=None) -> None:
        if not (rate_hz > 0 and math.isfinite(rate_hz)):
            raise ValueError(f"--replan needs a rate > 0 Hz, got {rate_hz!r}")
        self.mission = mission_of(trajectory)
        self.planner = Replanner(self.mission)
        self.first = trajectory
        self.rate_hz = float(rate_hz)
        self.deadline_periods = deadline_periods
        self.synchronous = synchronous
        if fixed_latency_s is not None and not (synchronous and fixed_latency_s >= 0.0):
            raise ValueError("a fixed replan latency is for lockstep flights (over UDP the "
                             "latency is the solve's own), and >= 0")
        self.fixed_latency_s = fixed_latency_s
        self.deadband_floor_m = deadband_m
        self.offset = np.array([offset_ne[0], offset_ne[1], 0.0])
        self.record = record or (lambda kind, doc: None)
        self.say = say or (lambda text, level: None)
        self._misses = 0   # replans in a row that missed their deadline
        self.reference: SplicedReference | None = None
        self.latency_s = 0.0          # vehicle seconds, measured at start-up
        self.replans = 0
        self.failures = 0
        self.latencies: list[float] = []
        self._next = math.inf
        self._pending: _Request | None = None
        self._pool = None if synchronous else ThreadPoolExecutor(1, "mintime-replan")

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def deadline_s(self) -> float:
        return self.deadline_periods * self.period_s

    def budget_s(self, setpoint_period_s: float) -> float:
        return min(self.deadline_s, max(setpoint_period_s, BUDGET_FACTOR * self.latency_s))

    # -- start-up -------------------------------------------------------------------------

    def start(self, clock_rate: float) -> str:
        """Build the transcriptions, measure a replan (three, from the plan's own states
        at a quarter, half and three quarters) and set the rate the solver sustains.
        ``clock_rate``: vehicle seconds per wall second (1 in lockstep: the latency is
        charged as if at real time). Returns what it found, for the log."""
        build = self.planner.prepare()
        if self.fixed_latency_s is not None:   # nothing measured: the flight repeats
            self.latency_s = self.fixed_latency_s
            return (f"replanning at {self.rate_hz:g} Hz, each replan charged a fixed "
                    f"{1e3 * self.latency_s:g} ms of vehicle time (lockstep, repeatable)")
        walls = []
        for share in (0.25, 0.5, 0.75):
            t = share * self.first.duration_s
            s = self.first.sample(t)
            t0 = time.perf_counter()
            self.planner.replan(self.first, t, s.pos_ned_m, s.vel_ned_m_s)
            walls.append(time.perf_counter() - t0)
        rate = clock_rate if not self.synchronous else 1.0
        self.latency_s = statistics.median(walls) * rate
        worst = max(walls) * rate
        text = (f"replanning at {self.rate_hz:g} Hz: a replan takes {1e3 * self.latency_s:.0f}"
                f" ms of vehicle time (worst of 3: {1e3 * worst:.0f} ms; transcriptions "
                f"built in {build:.2f} s)")
        if worst > self.deadline_s:
            sustainable = self.deadline_periods / (BUDGET_FACTOR * worst)
            text += (f"; {self.rate_hz:g} Hz cannot be sustained (deadline "
                     f"{1e3 * self.deadline_s:.0f} ms): replanning at {sustainable:.2g} Hz")
            self.rate_hz = sustainable
        return text

    def begin(self, t0_vehicle: float) -> SplicedReference:
        """The reference the flight streams, from the plan's start on the vehicle clock."""
        self.reference = SplicedReference(self.first, t0_vehicle)
        self._next = t0_vehicle + self.period_s
        return self.reference

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)

    # -- in flight ------------------------------------------------------------------------

    def tick(self, now: float, state, setpoint_period_s: float, clock_now) -> None:
        """Called by the flight loop every turn: collect a finished replan, start one when
        due. ``state``: the link's VehicleState; ``clock_now``: the vehicle clock."""
        req = self._pending
        if req is not None and req.future is not None and req.future.done():
            req.result, req.wall_s = self._outcome(req.future)
            self._finish(req, clock_now())
        if now < self._next or self._pending is not None:
            return
        self._next = now + self.period_s
        if state.pos_ned_m is None or state.pos_stamp_s is None:
            return
        ref = self.reference
        version = ref.current
        t_eff = now + self.budget_s(setpoint_period_s)
        if t_eff >= version.end_s:
            return
        # The estimate's deviation from the reference at its stamp, carried to t_eff,
        # at the reference's velocity there (module docstring, 1.).
        a = ref.sample_at(state.pos_stamp_s)
        dp = np.asarray(state.pos_ned_m) - self.offset - a.pos_ned_m
        deviation = float(np.linalg.norm(dp))
        band = self.deadband_m(state)
        dp = dp * (max(0.0, deviation - band) / deviation if deviation > 0.0 else 0.0)
        b = ref.sample_at(t_eff)
        pos = b.pos_ned_m + dp
        vel = b.vel_ned_m_s
        req = _Request(now, t_eff, deviation_m=deviation, deadband_m=band)
        args = (version.trajectory, t_eff - version.t0_s, pos, vel)
        if self._pool is None:
            req.result, req.wall_s = self._outcome(None, args)
            # In lockstep no vehicle time passed: charge the wall time as vehicle time.
            self._finish(req, now + self._charged(req.wall_s))
        else:
            req.future = self._pool.submit(self._solve, *args)
            self._pending = req

    def deadband_m(self, state) -> float:
        """The dead band's radius (m) for the estimator's latest accuracy."""
        acc = getattr(state, "pos_horiz_accuracy_m", None)
        return max(self.deadband_floor_m, DEADBAND_SIGMAS * acc) if acc else \
            self.deadband_floor_m

    def _charged(self, wall_s: float) -> float:
        """The vehicle time a solve in line costs: its wall time, or the fixed latency."""
        return wall_s if self.fixed_latency_s is None else self.fixed_latency_s

    def _outcome(self, future: Future | None, args=()) -> tuple[ReplanResult, float]:
        """A solve's (result, wall s), in line or from its future; our own bug inside
        becomes a failed replan that keeps the plan being flown, never a crash."""
        t0 = time.perf_counter()
        try:
            return future.result() if future is not None else self._solve(*args)
        except Exception as exc:  # noqa: BLE001 - reported as the replan's reason
            return ReplanResult(None, False, "error", 0, 0.0, 0.0, None, 0, 0,
                                reason=f"the replan raised {type(exc).__name__}: {exc}"), \
                time.perf_counter() - t0

    def _solve(self, plan, t_plan, pos, vel, resume=False) -> tuple[ReplanResult, float]:
        t0 = time.perf_counter()
        result = self.planner.replan(plan, t_plan, pos, vel, resume=resume)
        return result, time.perf_counter() - t0

    # -- a pause ----------------------------------------------------------------------------

    def resume(self, t_plan: float, state, clock_now, wait) -> ReplanResult:
        """After a pause (HOLD, then OFFBOARD again): the rest of the plan from plan time
        ``t_plan`` of the current version (where the pause began), from the vehicle's
        state now. ``wait(done)`` streams the hold pose until ``done()``. The new plan is
        spliced in (no blend: the vehicle is at rest where it starts) when the solution
        arrives; a failure is returned for the flight to end in HOLD."""
        if self._pending is not None:   # a replan from before the pause: stale
            self._pending.future.cancel()
            self._pending = None
        version = self.reference.current
        pos = np.asarray(state.pos_ned_m) - self.offset
        vel = np.asarray(state.vel_ned_m_s)
        now = clock_now()
        req = _Request(now, now)
        args = (version.trajectory, t_plan, pos, vel, True)
        if self._pool is None:
            req.result, req.wall_s = self._outcome(None, args)
            done_at = now + self._charged(req.wall_s)   # as in flight
            wait(lambda: clock_now() >= done_at)
        else:
            future = self._pool.submit(self._solve, *args)
            wait(future.done)
            req.result, req.wall_s = self._outcome(future)
            done_at = clock_now()
        r = req.result
        doc = self._counted(req, done_at - now, resume=True)
        if r.success:
            self._accept(r, done_at, 0.0, done_at, 0.0, doc)
            self._next = done_at + self.period_s
        else:
            self.failures += 1
        self.record("/plan/replans", doc)
        return r

    def _counted(self, req: _Request, latency: float, **extra) -> dict:
        """Count a replan and its latency; its ``/plan/replans`` record, not yet accepted."""
        r = req.result
        self.replans += 1
        self.latencies.append(latency)
        return {"t_request_s": req.t_request, "t_effect_s": None, "latency_s": latency,
                "solve_wall_s": req.wall_s, "iterations": r.iterations, "status": r.status,
                "accepted": False, "reason": r.reason,
                "remaining_before_s": r.remaining_before_s,
                "remaining_after_s": r.remaining_after_s, "projected": r.projected,
                "version": None, "blend_s": None, "jump_m": None,
                "deviation_m": req.deviation_m, "deadband_m": req.deadband_m, **extra}

    def _accept(self, r: ReplanResult, t0: float, blend: float, start: float, jump: float,
                doc: dict) -> None:
        """Splice ``r``'s plan (its t = 0 at vehicle time ``t0``) in from ``start``."""
        ref = self.reference
        ref.add(r.trajectory, t0, blend, start)
        doc.update(accepted=True, t_effect_s=start, version=len(ref.versions) - 1,
                   blend_s=blend, jump_m=jump)
        self.record("/plan/versions", self._version_doc(len(ref.versions) - 1, r))

    def _finish(self, req: _Request, done_at: float) -> None:
        self._pending = None
        r = req.result
        if r.status == "skipped":   # nothing to replan (the approach to a configuration)
            return
        latency = max(0.0, done_at - req.t_request)
        doc = self._counted(req, latency)
        if r.success and latency > self.deadline_s:
            doc["reason"] = (f"missed its deadline: {1e3 * latency:.0f} ms > "
                             f"{1e3 * self.deadline_s:.0f} ms")
            self._missed(latency)
        elif r.success:
            self._misses = 0
        if r.success and doc["reason"] is None:
            ref = self.reference
            start = max(req.t_effect, done_at)
            new = r.trajectory
            at_new, at_ref = new.sample(start - req.t_effect), ref.sample_at(start)
            jump = float(np.linalg.norm(at_new.pos_m - at_ref.pos_m))
            # the speed gap too: a plan whose soft start clipped the reference's speed
            # (where earlier blends lifted it past V_max) differs from it by a little
            # speed, which a blend at its floor would close with far more acceleration
            # than the plan's bound
            gap = float(np.linalg.norm(at_new.vel_m_s - at_ref.vel_m_s))
            # within the new plan: a blend past its end would mix in its held end pose
            left = new.duration_s - (start - req.t_effect)
            limits = self.mission.limits
            blend = min(blend_time_s(jump, limits.accel_max_m_s2, floor_s=2.0 * self.period_s,
                                     speed_max_m_s=limits.speed_max_m_s, speed_gap_m_s=gap),
                        max(2.0 * self.period_s, 0.8 * left))
            apart = max(float(np.linalg.norm(new.sample(t - req.t_effect).pos_m
                                             - ref.position_at(t)))
                        for t in np.linspace(start, start + blend, 9))
            if apart > DIVERGE_FACTOR * jump + DIVERGE_M:
                doc["reason"] = (f"the new plan parts from the one being flown by "
                                 f"{apart:.2f} m within its {blend:.2f} s blend (gap "
                                 f"{jump:.2f} m at the splice): refused")
            else:
                self._accept(r, req.t_effect, blend, start, jump, doc)
        if not doc["accepted"]:
            self.failures += 1
        self.record("/plan/replans", doc)

    def _missed(self, latency: float) -> None:
        """A replan later than its deadline: after ``MISSES_TO_SLOW_DOWN`` in a row, the
        rate and the budget follow what replans take in flight (the slowest of the last
        ones), and the flight says so. Over a paced link only: a lockstep flight keeps its
        rate whatever its solves were charged, so that it repeats."""
        self._misses += 1
        if self._misses < MISSES_TO_SLOW_DOWN or self.synchronous:
            return   # in lockstep a solve costs no vehicle time but what it is charged
        self._misses = 0
        recent = self.latencies[-2 * MISSES_TO_SLOW_DOWN:]
        worst, before, expected = max(recent), self.rate_hz, self.latency_s
        self.latency_s = max(expected, statistics.median(recent))
        self.rate_hz = min(before, self.deadline_periods / (BUDGET_FACTOR * worst))
        self.say(f"replans take up to {1e3 * worst:.0f} ms of vehicle time in flight "
                 f"(expected {1e3 * expected:.0f} ms): replanning at {self.rate_hz:.2g} Hz "
                 f"instead of {before:.2g} Hz", "warning")

    def _version_doc(self, k: int, r: ReplanResult) -> dict:
        v = self.reference.versions[k]
        nodes = [s.states[:, :3] for s in v.trajectory.segments[:r.segments]]
        path = np.vstack(nodes) * np.array([1.0, 1.0, -1.0]) + self.offset
        return {"version": k, "t0_vehicle_s": v.t0_s, "start_vehicle_s": v.from_s,
                "blend_s": v.blend_s, "duration_s": v.trajectory.duration_s,
                "path_ned_m": np.round(path, 4).tolist()}

    def summary(self) -> dict:
        lat = sorted(self.latencies)
        return {"replans": self.replans, "replan_failures": self.failures,
                "replan_latency_p50_ms": 1e3 * float(np.percentile(lat, 50)) if lat else None,
                "replan_latency_p95_ms": 1e3 * float(np.percentile(lat, 95)) if lat else None,
                "replan_hz": self.rate_hz}
