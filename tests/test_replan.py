"""Replanning in flight (issue #14): the replanner (``planner.replan``), the spliced
reference (``planner.splice``), the bridge's replan loop (``bridge.replanning``) and a
lockstep flight through gusts with ``--replan 10``, read back from its MCAP log.
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bridge.replanning import InFlightReplanner
from planner.mission import load_mission
from planner.plan import plan_mission
from planner.replan import ReplanError, Replanner, mission_of
from planner.splice import SplicedReference, blend_time_s
from planner.trajectory import Trajectory

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def fast():
    mission = load_mission("fast_2d")
    return mission, plan_mission(mission).trajectory


def test_the_mission_is_read_back_from_the_plan(fast):
    mission, traj = fast
    back = mission_of(traj)
    assert back.configurations == mission.configurations
    assert back.limits == mission.limits and back.dim == mission.dim
    assert back.nodes_per_segment == mission.nodes_per_segment
    with pytest.raises(ReplanError, match="cannot be replanned"):
        mission_of(Trajectory(traj.segments, {"mission": "x"}))


def test_a_replan_from_the_plans_own_state_keeps_its_time(fast):
    mission, traj = fast
    rp = Replanner(mission)
    t = 0.3 * traj.duration_s
    s = traj.sample(t)
    r = rp.replan(traj, t, s.pos_ned_m, s.vel_ned_m_s)
    assert r.success, r.reason
    # The plan is optimal: replanning its own rest finds the same time, to the solver's
    # tolerance and the coarser nodes of the partial segment.
    assert r.remaining_after_s == pytest.approx(traj.duration_s - t, rel=2e-3)
    assert r.trajectory.segments[0].start == "now"
    assert [s.end for s in r.trajectory.segments] == [s.end for s in traj.segments[
        int(s.segment):]]
    end = r.trajectory.sample(r.trajectory.duration_s)
    assert np.allclose(end.pos_m, traj.sample(traj.duration_s).pos_m, atol=1e-3)


def test_a_gust_past_the_speed_bound_is_a_soft_start(fast):
    mission, traj = fast
    rp = Replanner(mission)
    t = 0.5 * traj.duration_s
    s = traj.sample(t)
    v = s.vel_ned_m_s / np.linalg.norm(s.vel_ned_m_s) * 1.2 * mission.limits.speed_max_m_s
    r = rp.replan(traj, t, s.pos_ned_m + np.array([0.3, -0.2, 0.0]), v)
    assert r.success, r.reason
    assert "clipped" in r.projected
    samples = r.trajectory.sample(np.linspace(0.0, r.trajectory.duration_s, 400))
    assert np.max(samples.speed_m_s) <= mission.limits.speed_max_m_s * (1 + 1e-6)
    assert np.max(np.abs(samples.accel_m_s2)) <= mission.limits.accel_max_m_s2 * (1 + 1e-6)
    start = r.trajectory.sample(0.0).pos_ned_m
    assert np.allclose(start, s.pos_ned_m + np.array([0.3, -0.2, 0.0]), atol=1e-9)


def test_what_cannot_be_replanned_fails_cleanly(fast):
    mission, traj = fast
    rp = Replanner(mission)
    s = traj.sample(3.0)
    nan = rp.replan(traj, 3.0, [math.nan, 0.0, 0.0], s.vel_ned_m_s)
    assert not nan.success and "not finite" in nan.reason
    end = rp.replan(traj, traj.duration_s - 0.1, s.pos_ned_m, s.vel_ned_m_s)
    assert end.status == "skipped" and end.trajectory is None
    # Pushed 4 m past its next configuration: reaching it is a loop, refused or failed.
    far = rp.replan(traj, 3.0, traj.sample(4.7).pos_ned_m + np.array([2.0, 2.0, 0.0]),
                    s.vel_ned_m_s)
    assert not far.success and far.trajectory is None and far.reason


def test_a_waypoint_mission_is_replanned_jointly():
    from planner.limits import SMALL_QUADROTOR
    from planner.qgc_files import read_waypoint_file

    wf = read_waypoint_file(ROOT / "planner" / "missions" / "table_ii_waypoints.plan")
    mission = wf.mission().to_mission(SMALL_QUADROTOR)
    traj = plan_mission(mission).trajectory
    rp = Replanner(mission)
    t = 0.2 * traj.duration_s
    s = traj.sample(t)
    r = rp.replan(traj, t, s.pos_ned_m + np.array([0.0, 0.1, 0.0]), s.vel_ned_m_s)
    assert r.success, r.reason
    assert r.segments == len(traj.segments) - int(s.segment)  # the whole rest, jointly


def test_the_splice_is_continuous_in_position_velocity_acceleration_and_yaw(fast):
    _, traj = fast
    ref = SplicedReference(traj, 100.0)
    # A second version: the plan moved 0.3 m east, spliced in 3 s into the flight.
    moved = Trajectory([type(s)(s.start, s.end, s.t0_s, s.h_s,
                                s.states + np.array([0, 0.3, 0, 0, 0, 0]), s.controls)
                        for s in traj.segments], traj.metadata)
    blend = blend_time_s(0.3, 2.0, floor_s=0.2)
    ref.add(moved, 100.0, blend, start_s=103.0)
    eps = 1e-6
    for t in (103.0, 103.0 + blend):  # the splice and the blend's end
        a, b = ref.sample_at(t - eps), ref.sample_at(t + eps)
        assert np.allclose(a.pos_m, b.pos_m, atol=1e-5)
        assert np.allclose(a.vel_m_s, b.vel_m_s, atol=1e-4)
        assert np.allclose(a.acc_m_s2, b.acc_m_s2, atol=1e-3)
        assert abs(float(a.yaw_rad) - float(b.yaw_rad)) < 1e-5
    mid = ref.sample_at(103.0 + blend / 2)
    old, new = traj.sample(3.0 + blend / 2), moved.sample(3.0 + blend / 2)
    assert np.allclose(mid.pos_m, (old.pos_m + new.pos_m) / 2, atol=1e-9)
    # the blend's own acceleration (the plans are parallel: only ẅ Δp) stays within its
    # share of the bound: 0.25 x 2 m/s²
    extra = [np.linalg.norm(ref.sample_at(t).acc_m_s2 - traj.sample(t - 100.0).acc_m_s2)
             for t in np.linspace(103.0, 103.0 + blend, 101)]
    assert max(extra) <= 0.25 * 2.0 * 1.05


def test_a_rate_the_solver_cannot_sustain_is_said_and_lowered(fast):
    _, traj = fast
    rp = InFlightReplanner(traj, rate_hz=100.0, synchronous=False)
    # at 50x, a 10 ms solve is 0.5 s of vehicle time: far past two 10 ms periods
    text = rp.start(clock_rate=50.0)
    assert "cannot be sustained" in text and rp.rate_hz < 100.0
    assert rp.deadline_s == pytest.approx(2.0 / rp.rate_hz)
    rp.close()
    with pytest.raises(ValueError):
        InFlightReplanner(traj, rate_hz=0.0, synchronous=True)


@pytest.mark.slow
def test_a_bad_replan_rate_is_refused_before_connecting():
    proc = subprocess.run([sys.executable, "-m", "tools.cli", "fly", "fast_2d", "--replan",
                           "0", "--url", "udpin:127.0.0.1:9", "--connect-timeout", "1"],
                          cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "--replan must be in" in proc.stderr, proc.stderr


@pytest.mark.slow
def test_a_gusty_lockstep_flight_replanned_at_10_hz(fast, tmp_path):
    from bridge.flight import FlyConfig
    from tools.analysis.log_reader import read_log
    from tools.analysis.summary import analyze
    from tools.lockstep import LockstepVehicle, fly_lockstep

    mission, traj = fast
    log = tmp_path / "flight.mcap"
    result = fly_lockstep(traj, log, LockstepVehicle(seed=3, gust_std_m_s=0.5),
                          FlyConfig(replan_hz=10.0), mission_name="fast_2d")
    assert result.message.startswith("flight complete"), result.message
    r = analyze(log).result
    assert r["replans"] > 100 and r["replan_failures"] <= 0.1 * r["replans"]
    assert r["tracking_against"] == "setpoints, replanned (truth)"
    assert r["waypoints_reached"] == 5
    assert all(s["miss_m"] < 0.25 for s in r["segments"]), r["segments"]
    assert r["flown_time_s"] < 1.1 * traj.duration_s
    assert r["replan_latency_p95_ms"] <= 200.0  # within the deadline (2 periods)
    # The stream stays continuous across every splice: consecutive setpoints (20 ms
    # apart) never step further than the speed bound allows, with margin.
    rec = read_log(log)
    sp = rec.decoded("/mavlink/out/SET_POSITION_TARGET_LOCAL_NED")
    t0 = rec.decoded("/plan/execution")[0]["t0_vehicle_s"]
    flown = [d for d in sp if d["time_boot_ms"] / 1000 >= t0]
    p = np.array([[d["x"], d["y"], d["z"]] for d in flown])
    step = np.linalg.norm(np.diff(p, axis=0), axis=1)
    assert np.max(step) < 1.5 * mission.limits.speed_max_m_s * 0.02
    v = np.array([[d["vx"], d["vy"], d["vz"]] for d in flown])
    assert np.max(np.linalg.norm(np.diff(v, axis=0), axis=1)) < 0.5
    versions = rec.decoded("/plan/versions")
    assert len(versions) == r["replans"] - r["replan_failures"]


@pytest.mark.slow
def test_a_pause_in_hold_resumes_by_replanning_from_where_the_vehicle_holds(fast, tmp_path):
    """A pilot switches the vehicle to HOLD 8 s into the plan and back to OFFBOARD 6 s
    later (as a ground station does): the flight goes on from where the vehicle stopped,
    replanned, and reaches every configuration, without landing in between."""
    from bridge.flight import FlyConfig
    from sim.modes import FlightMode
    from tools.analysis.summary import analyze
    from tools.lockstep import LockstepVehicle, fly_lockstep

    class PilotPauses(LockstepVehicle):
        def __init__(self, **kw):
            super().__init__(**kw)
            self.offboard_since = self.paused_at = self.resumed_at = None

        def advance(self, timeout_s):
            super().advance(timeout_s)
            v, t = self.sim.vehicle, self.sim.t_s
            mode = v.status.mode
            if mode is FlightMode.OFFBOARD and self.offboard_since is None:
                self.offboard_since = t
            if self.paused_at is None and self.offboard_since is not None and \
                    t > self.offboard_since + 14.0:   # ~5 s of climb and settling, 9 s in
                assert v.set_mode(FlightMode.HOLD).accepted
                self.paused_at = t
            elif self.paused_at is not None and self.resumed_at is None and \
                    t > self.paused_at + 6.0:
                assert v.set_mode(FlightMode.OFFBOARD).accepted
                self.resumed_at = t

    mission, traj = fast
    log = tmp_path / "flight.mcap"
    vehicle = PilotPauses(seed=1)
    result = fly_lockstep(traj, log, vehicle, FlyConfig(replan_hz=5.0),
                          mission_name="fast_2d")
    assert vehicle.paused_at is not None and vehicle.resumed_at is not None
    assert result.message.startswith("flight complete"), result.message
    r = analyze(log).result
    modes = [(m["mode"], m["armed"]) for m in r["flight"]["modes"]]
    assert modes[1:5] == [("OFFBOARD", True), ("HOLD", True), ("OFFBOARD", True),
                          ("HOLD", True)], modes
    assert r["waypoints_reached"] == 5 and all(s["miss_m"] < 0.25 for s in r["segments"])
    texts = [e["text"] for e in r["timeline"]]
    assert any("paused: the vehicle was switched to HOLD" in t for t in texts)
    assert any(t.startswith("bridge: resumed: the rest of the mission replanned") for t in texts)
    # about the pause longer than planned (6 s paused, plus braking and the restart)
    assert traj.duration_s + 4.0 < r["flown_time_s"] < traj.duration_s + 12.0
