"""Replanning in flight: the replanner (``planner.replan``), the spliced
reference (``planner.splice``), the bridge's replan loop (``bridge.replanning``) and a
lockstep flight through gusts with ``--replan 10``, read back from its MCAP log.
"""

from __future__ import annotations

import json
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
    # and its own speed (ẇ Δp) within its share of the speed bound, when that is given:
    # 0.1 x 0.5 m/s for 0.3 m asks 1.875 x 0.3 / 0.05 = 11.25 s, past the accel's 1.86 s
    slow = blend_time_s(0.3, 2.0, floor_s=0.2, cap_s=20.0, speed_max_m_s=0.5)
    assert slow == pytest.approx(11.25)
    ref.add(traj, 100.0, slow, start_s=110.0)   # back, 0.3 m the other way
    extra_v = [np.linalg.norm(ref.sample_at(t).vel_m_s - traj.sample(t - 100.0).vel_m_s)
               for t in np.linspace(110.0, 110.0 + slow, 101)]
    assert 0.1 * 0.5 * 0.95 <= max(extra_v) <= 0.1 * 0.5 * 1.01
    # a speed gap at the splice (2ẇΔv) is held to the same acceleration share: 3 mm/s
    # on Table II's 0.01 m/s² asks 3.75 x 0.003 / 0.0025 = 4.5 s, not the 0.2 s floor
    assert blend_time_s(0.0, 0.01, floor_s=0.2, speed_gap_m_s=0.003) == pytest.approx(4.5)


def test_many_blends_at_once_sample_as_the_full_recursion(fast, monkeypatch):
    """Sixty versions 0.1 s apart, each blending in over 4-5 s (a 10 Hz replan): the
    recursion, cut where older versions weigh under 1e-9, samples fewer plans and as
    the full one does (to nanometres; yaw up to whole turns); the cached instant is the
    same sample and read-only; the positions alone agree with the full samples'."""
    import planner.splice as splice
    from planner.model import wrap_angle

    _, traj = fast
    rng = np.random.default_rng(1)
    ref = SplicedReference(traj, 100.0)
    for i in range(60):
        d = rng.normal(0.0, 0.01, 2)
        moved = Trajectory([type(s)(s.start, s.end, s.t0_s, s.h_s,
                                    s.states + np.array([*d, 0, 0, 0.05 * d[0], 0]),
                                    s.controls) for s in traj.segments], traj.metadata)
        ref.add(moved, 100.0 + rng.normal(0.0, 0.001), float(rng.uniform(4.0, 5.0)),
                start_s=101.0 + 0.1 * i)
    calls = {"n": 0}
    plain = Trajectory.sample_floats

    def counted(self, t):
        calls["n"] += 1
        return plain(self, t)

    monkeypatch.setattr(Trajectory, "sample_floats", counted)
    times = np.linspace(100.5, 112.0, 300)

    def run(negligible):
        monkeypatch.setattr(splice, "NEGLIGIBLE", negligible)
        ref._cache.clear()
        calls["n"] = 0
        samples = [ref.sample_at(t) for t in times]
        n_samples = calls["n"]
        ref._cache.clear()
        calls["n"] = 0
        positions = np.array([ref.position_at(t) for t in times])
        return samples, n_samples, positions, calls["n"]

    full, n_full, pos_full, n_pos_full = run(0.0)
    cut, n_cut, pos_cut, n_pos_cut = run(1e-9)
    assert n_cut < 0.9 * n_full and n_pos_cut < 0.9 * n_pos_full, (n_cut, n_full)
    once = ref.sample_at(times[-1])
    assert ref.sample_at(times[-1]) is once
    with pytest.raises(ValueError):
        once.pos_m[0] = 0.0
    for a, b in zip(cut, full, strict=True):
        assert np.max(np.abs(a.pos_m - b.pos_m)) < 1e-9
        assert np.max(np.abs(a.vel_m_s - b.vel_m_s)) < 1e-9
        assert np.max(np.abs(a.acc_m_s2 - b.acc_m_s2)) < 1e-8
        assert abs(wrap_angle(a.yaw_rad - b.yaw_rad)) < 1e-9
    assert np.max(np.abs(pos_cut - pos_full)) < 1e-9
    assert np.max(np.abs(pos_full - np.array([s.pos_m for s in full]))) < 1e-9


def test_a_replan_starts_where_the_vehicle_is_at_the_references_speed(fast):
    """The estimate's position deviation, less a dead band (its noise and the autopilot's
    lag), is carried to when the plan takes effect; its velocity is not (noise and the
    autopilot's corrections, which a plan held to its acceleration bound would keep for
    seconds): the plan starts at the reference's. Each replan's record says both."""
    from types import SimpleNamespace

    _, traj = fast
    records = []
    rp = InFlightReplanner(traj, rate_hz=10.0, synchronous=True, fixed_latency_s=0.02,
                           offset_ne=(3.0, -2.0), record=lambda topic, doc: records.append(doc))
    rp.start(clock_rate=1.0)
    ref = rp.begin(100.0)
    asked = []
    solve = rp.planner.replan
    rp.planner.replan = lambda plan, t, pos, vel, **kw: asked.append((t, pos, vel)) or \
        solve(plan, t, pos, vel, **kw)
    at = ref.sample_at(106.0)   # 1.2 s into the second segment, before its approach
    off = np.array([0.05, -0.03, 0.01])
    state = SimpleNamespace(pos_ned_m=at.pos_ned_m + np.array([3.0, -2.0, 0.0]) + off,
                            vel_ned_m_s=at.vel_ned_m_s * 1.3 + 0.4, pos_stamp_s=106.0,
                            pos_horiz_accuracy_m=0.002)
    t_eff = 106.05 + rp.budget_s(0.02)
    b = ref.sample_at(t_eff)
    rp.tick(106.05, state, 0.02, lambda: 106.05)
    (t_plan, pos, vel), = asked
    assert 100.0 + t_plan == pytest.approx(t_eff)
    # less the dead band: 2 cm, or three of the estimator's sigmas when that is more
    band = 0.02
    np.testing.assert_allclose(pos, b.pos_ned_m + off * (1 - band / np.linalg.norm(off)),
                               atol=1e-12)
    np.testing.assert_allclose(vel, b.vel_ned_m_s, atol=1e-12)
    assert len(ref.versions) == 2 and rp.failures == 0, records
    assert records[-1]["deviation_m"] == pytest.approx(np.linalg.norm(off))
    assert records[-1]["deadband_m"] == band
    # GNSS (0.5 m sigma): a 1.5 m band, and a 0.6 m deviation is not taken up at all
    state.pos_horiz_accuracy_m = 0.5
    assert rp.deadband_m(state) == 1.5
    state.pos_ned_m = ref.sample_at(106.5).pos_ned_m + np.array([3.0, -2.0, 0.0]) + 10 * off
    state.pos_stamp_s = 106.5
    b = ref.sample_at(106.6 + rp.budget_s(0.02))
    rp.tick(106.6, state, 0.02, lambda: 106.6)
    _, pos, _ = asked[-1]
    np.testing.assert_allclose(pos, b.pos_ned_m, atol=1e-12)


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
    for extra, needle in ((["--replan", "0"], "--replan must be in"),
                          (["--replan", "10", "--replan-latency", "0.02"],
                           "goes with --replan in a lockstep flight")):
        proc = subprocess.run([sys.executable, "-m", "tools.cli", "fly", "fast_2d", *extra,
                               "--url", "udpin:127.0.0.1:9", "--connect-timeout", "1"],
                              cwd=ROOT, capture_output=True, text=True, timeout=60)
        assert proc.returncode == 2 and needle in proc.stderr, proc.stderr


@pytest.mark.slow
def test_a_gusty_flight_replanned_at_10_hz_and_paused_by_the_pilot(fast, tmp_path):
    """Lockstep, 0.5 m/s gusts, --replan 10; a pilot switches the vehicle to HOLD 9 s
    into the plan and back to OFFBOARD 6 s later (as a ground station does): the flight
    goes on from where the vehicle stopped, replanned, and reaches every configuration
    without landing in between; the setpoint stream is continuous across every splice.

    Each replan is charged 38 ms, so that the flight repeats (a measured charge made it
    depend on this machine's load). With it, the plan replanned after the pause takes over
    between the stamp of an estimate and its sending (stamped up to 6 ms before): that
    estimate must not be checked against the first plan, which ran on through the pause
    13.8 m further (it once ended such a flight "degraded"; the premise is asserted)."""
    from bridge.fly_config import FlyConfig, ReplanConfig
    from sim.modes import FlightMode
    from tools.analysis.log_reader import read_log
    from tools.analysis.summary import analyze
    from tools.lockstep import EPOCH_US, LockstepVehicle, fly_lockstep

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
    vehicle = PilotPauses(seed=3, gust_std_m_s=0.5)
    result = fly_lockstep(traj, log, vehicle,
                          FlyConfig(replan=ReplanConfig(rate_hz=10.0, latency_s=0.038)),
                          mission_name="fast_2d")
    assert vehicle.paused_at is not None and vehicle.resumed_at is not None
    assert result.message.startswith("flight complete"), result.message
    analysis = analyze(log)
    r = analysis.result
    rec = read_log(log)
    resumed = [d for d in rec.decoded("/plan/replans") if d.get("resume")]
    assert len(resumed) == 1 and resumed[0]["accepted"]
    takes_over, = [v["start_vehicle_s"] for v in rec.decoded("/plan/versions")
                   if v["version"] == resumed[0]["version"]]
    lpn = rec.topic("/mavlink/in/LOCAL_POSITION_NED")
    stamped = np.array([d["time_boot_ms"] / 1000 for d in lpn.rows()])
    received = (lpn.log_ns - EPOCH_US * 1000) / 1e9
    assert np.any((stamped < takes_over) & (received >= takes_over)), \
        "the premise: an estimate stamped before the resumed plan, received after it"
    modes = [(m["mode"], m["armed"]) for m in r["flight"]["modes"]]
    assert modes[1:5] == [("OFFBOARD", True), ("HOLD", True), ("OFFBOARD", True),
                          ("HOLD", True)], modes
    assert r["waypoints_reached"] == 5 and all(s["miss_m"] < 0.25 for s in r["segments"])
    texts = [e["text"] for e in r["timeline"]]
    assert any("paused: the vehicle was switched to HOLD" in t for t in texts)
    assert any(t.startswith("bridge: resumed: the rest of the mission replanned") for t in texts)
    # about the pause longer than planned (6 s paused, plus braking and the restart)
    assert traj.duration_s + 4.0 < r["flown_time_s"] < traj.duration_s + 12.0
    assert r["replans"] > 100 and r["replan_failures"] <= 0.25 * r["replans"]
    assert r["tracking_against"] == "setpoints, replanned (truth)"
    assert r["replan_latency_p95_ms"] <= 200.0  # within the deadline (2 periods)
    # The stream stays continuous across every splice: consecutive setpoints (20 ms
    # apart) never step further than the speed bound allows. (Around the pause it moves
    # to where the vehicle holds once the bridge sees the mode, up to a heartbeat late;
    # the vehicle ignores setpoints in HOLD, and that step is not a splice.)
    sp = rec.decoded("/mavlink/out/SET_POSITION_TARGET_LOCAL_NED")
    t0 = rec.decoded("/plan/execution")[0]["t0_vehicle_s"]
    flown = [d for d in sp if d["time_boot_ms"] / 1000 >= t0]
    t = np.array([d["time_boot_ms"] / 1000 for d in flown])[1:]
    p = np.array([[d["x"], d["y"], d["z"]] for d in flown])
    step = np.linalg.norm(np.diff(p, axis=0), axis=1)
    paused = (t >= vehicle.paused_at) & (t <= vehicle.resumed_at + 1.5)
    assert np.max(step[~paused]) < 1.5 * mission.limits.speed_max_m_s * 0.02
    # The heading-rate setpoints stay within the bound the plans keep: a replan starts
    # on the plan's heading, not on the course the gusts swing (which sent 71.6 against
    # 60 deg/s). A little over it is the blends' own yaw rate.
    yaw_rate = np.abs([d["yaw_rate"] for d in flown])[1:][~paused]
    assert np.max(yaw_rate) <= 1.05 * mission.limits.heading_rate_max_rad_s, \
        np.degrees(np.max(yaw_rate))
    versions = rec.decoded("/plan/versions")
    assert len(versions) == r["replans"] - r["replan_failures"]
    # The plots' reference is what was flown, the setpoints: the truth stays within
    # centimetres of it through the flight; the first plan ran on during the pause and
    # is metres away after it.
    from tools.analysis.metrics import in_plan
    from tools.analysis.plots import flown_reference, write_flight_plots
    fd = analysis.data
    truth = in_plan(fd, fd.truth)
    after = truth.t_s > vehicle.resumed_at + 1.5
    ref_pos, ref_yaw = flown_reference(fd, truth.t_s)
    err = np.hypot(*(truth["pos"][:, :2] - ref_pos[:, :2]).T)
    assert np.nanmax(err[~((truth.t_s >= vehicle.paused_at) & ~after)]) < 0.25
    assert np.isfinite(err).mean() > 0.99 and np.all(np.isfinite(ref_yaw[after]))
    _, first_plan = fd.reference(truth.t_s)
    assert np.max(np.hypot(*(truth["pos"][after, :2] - first_plan[after, :2]).T)) > 1.0
    written = write_flight_plots(fd, tmp_path / "plots")
    assert {p.name for p in written} >= {"path.png", "position.png", "heading.png"}


def test_a_late_replan_keeps_the_plan_being_flown_and_says_why(fast):
    from bridge.replanning import _Request

    _, traj = fast
    records = []
    rp = InFlightReplanner(traj, rate_hz=10.0, synchronous=True,
                           record=lambda topic, doc: records.append((topic, doc)))
    ref = rp.begin(100.0)
    s = traj.sample(5.0)
    result, wall = rp._solve(traj, 5.2, s.pos_ned_m, s.vel_ned_m_s)
    assert result.success
    late = _Request(105.0, 105.2)
    late.result, late.wall_s = result, wall
    rp._finish(late, done_at=105.0 + 0.35)      # past two 0.1 s periods
    assert rp.failures == 1 and len(ref.versions) == 1
    (topic, doc), = records
    assert topic == "/plan/replans" and not doc["accepted"]
    assert doc["reason"].startswith("missed its deadline: 350 ms > 200 ms")
    on_time = _Request(105.0, 105.2)
    on_time.result, on_time.wall_s = result, wall
    rp._finish(on_time, done_at=105.0 + 0.05)
    assert len(ref.versions) == 2 and ref.current.from_s == pytest.approx(105.2)
    assert [t for t, _ in records] == ["/plan/replans", "/plan/versions", "/plan/replans"]


@pytest.mark.slow
@pytest.mark.alone
def test_replanning_over_udp_runs_beside_the_stream(tmp_path):
    """Over UDP the replans run in a worker thread while the setpoints go on: at 8x a
    replan costs eight times its wall time in vehicle time, and the stream goes on."""
    from sitl import start_vehicle

    from tools.analysis.log_reader import read_log
    from tools.analysis.summary import analyze

    vehicle = start_vehicle("--gusts", "0.5", "--seed", "2", speedup=8.0, gcs=False)
    log = tmp_path / "flight.mcap"
    try:
        proc = subprocess.run([sys.executable, "-m", "tools.cli", "fly", "fast_2d",
                               "--replan", "10", "--url", vehicle.url, "--log", str(log),
                               "--quiet"], cwd=ROOT, capture_output=True, text=True,
                              timeout=300)
    finally:
        vehicle.stop()
    assert proc.returncode == 0, proc.stdout + proc.stderr
    r = analyze(log).result
    assert r["replans"] > 30 and r["waypoints_reached"] == 5
    assert r["replan_latency_p50_ms"] > 0 and r["setpoint_rate_hz"] > 40.0
    rec = read_log(log)
    # The solves never held the stream: a solve in line would leave a gap of its whole
    # latency (~100 vehicle ms at 8x) at every replan. In the thread, the Python parts
    # of a solve and the two busy cores delay a setpoint now and then (measured on an
    # idle machine: 21 of 1257 intervals past 30 ms, the worst 86 ms; 1 without
    # replanning), and more on a loaded one, but seldom by a whole solve.
    t0 = rec.decoded("/plan/execution")[0]["t0_vehicle_s"]
    t = np.array([d["time_boot_ms"] / 1000 for d in rec.decoded(
        "/mavlink/out/SET_POSITION_TARGET_LOCAL_NED") if d["time_boot_ms"] / 1000 >= t0])
    gaps = np.diff(t)
    assert np.sum(gaps >= r["replan_latency_p50_ms"] / 1000) < r["replans"] / 10
    assert any("replanning at 10 Hz" in d.get("message", "")
               for d in rec.decoded("/bridge/events"))


def _moved(path, dlat_deg: float, name: str):
    """The waypoints of a .plan file moved north by ``dlat_deg``."""
    from planner.qgc_files import parse_waypoint_file

    doc = json.loads(Path(path).read_text())
    for item in doc["mission"]["items"]:
        if item.get("command") == 16:   # MAV_CMD_NAV_WAYPOINT
            item["params"][4] += dlat_deg
    return parse_waypoint_file(json.dumps(doc).encode(), name)


def _mission_changer(new_file, after_offboard_s: float):
    """A lockstep vehicle whose ground station uploads ``new_file``'s mission over
    MAVLink ``after_offboard_s`` into the OFFBOARD flight (as QGroundControl would)."""
    from sim.modes import FlightMode
    from tools.lockstep import LockstepVehicle
    from tools.mission_comparison import _ground_station, upload_file

    class GroundStationChangesTheMission(LockstepVehicle):
        def __init__(self, **kw):
            super().__init__(**kw)
            self.gcs = _ground_station(self)
            self.offboard_since = self.changed_at = None
            self._busy = False

        def advance(self, timeout_s):
            super().advance(timeout_s)
            if self._busy or self.changed_at is not None:
                return
            t, mode = self.sim.t_s, self.sim.vehicle.status.mode
            if mode is FlightMode.OFFBOARD and self.offboard_since is None:
                self.offboard_since = t
            if self.offboard_since is not None and t > self.offboard_since + after_offboard_s:
                self._busy = True    # the upload steps this vehicle too
                try:
                    upload_file(self.gcs, new_file, fence=False)
                finally:
                    self._busy = False
                self.changed_at = t

    return GroundStationChangesTheMission


@pytest.mark.slow
def test_a_mission_changed_in_flight_is_flown_from_where_the_vehicle_is(tmp_path):
    """--vehicle-mission --replan: the ground station uploads another mission 10 s into
    the flight; the bridge holds, downloads and plans the new one from there, and flies
    it to its end without landing in between. Each replan is charged a fixed 30 ms, so
    that the flight repeats whatever this machine's load (the next test charges what
    its solves take)."""
    from bridge.fly_config import FlyConfig, ReplanConfig
    from bridge.vehicle_mission import prepare_vehicle_plan
    from planner.limits import SMALL_QUADROTOR
    from planner.missions import MISSIONS_DIR
    from planner.qgc_files import read_waypoint_file
    from tools.analysis.summary import analyze
    from tools.lockstep import fly_lockstep
    from tools.mission_comparison import upload_file

    first = read_waypoint_file(MISSIONS_DIR / "table_ii_waypoints.plan")
    second = _moved(MISSIONS_DIR / "table_ii_waypoints.plan", 0.00005, "moved.plan")
    vehicle = _mission_changer(second, 12.0)(seed=4)
    vehicle.gcs.wait_heartbeat(10.0)
    upload_file(vehicle.gcs, first, fence=False)
    log = tmp_path / "flight.mcap"
    result = fly_lockstep(None, log, vehicle,
                          FlyConfig(replan=ReplanConfig(rate_hz=5.0, latency_s=0.03)),
                          prepare=lambda link: prepare_vehicle_plan(link, SMALL_QUADROTOR))
    assert vehicle.changed_at is not None
    assert result.message.startswith("flight complete"), result.message
    r = analyze(log).result
    mis = r["vehicle_mission"]       # the analysis reads the last plan: the new mission's
    assert len(mis["waypoints"]) == len(second.mission().waypoints)
    assert r["waypoints_reached"] == len(r["segments"])
    # the bridge's own account: HOLD, the new plan, OFFBOARD again, and only then the end
    texts = [e["text"] for e in r["timeline"] if e["text"].startswith("bridge: ")]
    changed = next(k for k, t in enumerate(texts) if "the mission on the vehicle changed"
                   in t and "holding, and planning" in t)
    after = [t[len("bridge: "):] for t in texts[changed + 1:]]
    assert after[0] == "HOLD: accepted" and after[1].startswith("the new mission (5 segments")
    assert "OFFBOARD: accepted" in after[2:4]
    assert after[-3:] == ["HOLD: accepted", "LAND: accepted", "landed and disarmed"]
    assert not any(t.startswith(("LAND", "RTL")) for t in after[:-3])
    # the new waypoints, 5.6 m north of the old ones, were the ones flown through
    old_n = [w.n_m for w in first.mission().waypoints]
    assert [round(w["pos_ned_m"][0] - n, 1) for w, n in zip(mis["waypoints"], old_n,
                                                           strict=True)] == [5.6] * 5


@pytest.mark.slow
def test_a_new_mission_that_cannot_be_flown_leaves_the_vehicle_holding(tmp_path):
    from bridge.exit_codes import ExitCode
    from bridge.fly_config import FlyConfig, ReplanConfig
    from bridge.vehicle_mission import prepare_vehicle_plan
    from planner.limits import SMALL_QUADROTOR
    from planner.missions import MISSIONS_DIR
    from planner.qgc_files import read_waypoint_file
    from sim.modes import FlightMode
    from tools.lockstep import fly_lockstep
    from tools.mission_comparison import upload_file

    first = read_waypoint_file(MISSIONS_DIR / "table_ii_waypoints.plan")
    broken = _moved(MISSIONS_DIR / "table_ii_waypoints.plan", 0.002, "far.plan")  # 220 m
    vehicle = _mission_changer(broken, 8.0)(seed=4, params=[("GF_MAX_HOR_DIST", 80.0)])
    vehicle.gcs.wait_heartbeat(10.0)
    upload_file(vehicle.gcs, first, fence=False)
    log = tmp_path / "flight.mcap"
    result = fly_lockstep(None, log, vehicle, FlyConfig(replan=ReplanConfig(rate_hz=5.0)),
                          prepare=lambda link: prepare_vehicle_plan(link, SMALL_QUADROTOR))
    assert result.code == ExitCode.MISSION_CHANGED, result.message
    assert "cannot be flown from here" in result.message and "holds" in result.message
    st = vehicle.sim.vehicle.status
    assert st.mode is FlightMode.HOLD and st.armed and not st.landed


def test_a_replan_that_raises_keeps_the_plan_and_the_flight(fast):
    """Our own bug inside a solve is a failed replan with its reason, never a crash."""
    from types import SimpleNamespace

    _, traj = fast
    records = []
    rp = InFlightReplanner(traj, rate_hz=10.0, synchronous=True,
                           record=lambda topic, doc: records.append(doc))
    ref = rp.begin(100.0)

    def broken(*_args, **_kw):
        raise KeyError("no such segment")

    rp.planner.replan = broken
    s = traj.sample(5.0)
    state = SimpleNamespace(pos_ned_m=tuple(s.pos_ned_m), vel_ned_m_s=tuple(s.vel_ned_m_s),
                            pos_stamp_s=105.0)
    rp.tick(105.0, state, 0.02, lambda: 105.0)
    assert rp.failures == 1 and len(ref.versions) == 1
    assert records[-1]["reason"] == "the replan raised KeyError: 'no such segment'"
    json.dumps(records[-1], allow_nan=False)   # what the log writes


@pytest.mark.slow
def test_a_replanned_lockstep_flight_repeats_exactly_with_a_fixed_latency(fast, tmp_path):
    """With each replan charged a fixed latency (--replan-latency), nothing in the flight
    depends on this machine's speed: two runs give the same analysis to the last digit
    (a campaign's replanned flights can then be flown again exactly)."""
    from bridge.fly_config import FlyConfig, ReplanConfig
    from tools.analysis.summary import analyze
    from tools.lockstep import LockstepVehicle, fly_lockstep

    _, traj = fast
    runs = []
    for k in range(2):
        log = tmp_path / f"run{k}.mcap"
        result = fly_lockstep(traj, log, LockstepVehicle(seed=5, gust_std_m_s=0.5),
                              FlyConfig(replan=ReplanConfig(rate_hz=2.0, latency_s=0.02)),
                              mission_name="fast_2d")
        assert result.message.startswith("flight complete"), result.message
        r = analyze(log).result
        for key in ("log", "bytes_read", "bytes_total"):   # the file's chunking is wall-timed
            r.pop(key)
        runs.append(r)
    assert runs[0]["replans"] > 20 and runs[0]["replan_latency_p50_ms"] == pytest.approx(20.0)
    assert runs[0] == runs[1]
    with pytest.raises(ValueError, match="for lockstep flights"):
        InFlightReplanner(traj, 10.0, synchronous=False, fixed_latency_s=0.02)


@pytest.mark.slow   # a replanned gnss flight in lockstep (11 s): out of the quick loop
def test_a_replanned_flight_on_gnss_takes_its_dead_band_from_the_vehicle(fast, tmp_path):
    """``--profile gnss --replan 10`` as a user flies it (lockstep, 0.5 m/s gusts): the
    dead band is three of the sigmas the vehicle's ESTIMATOR_STATUS reports (a GNSS
    position is good to decimetres, and a plan that took that noise up would chase it),
    and the flight still reaches every configuration, replanned."""
    from bridge.fly_config import FlyConfig, ReplanConfig
    from tools.analysis.log_reader import read_log
    from tools.analysis.summary import analyze
    from tools.lockstep import LockstepVehicle, fly_lockstep

    _, traj = fast
    log = tmp_path / "gnss.mcap"
    result = fly_lockstep(traj, log, LockstepVehicle(profile="gnss", seed=2, gust_std_m_s=0.5),
                          FlyConfig(replan=ReplanConfig(rate_hz=10.0, latency_s=0.02)),
                          mission_name="fast_2d")
    assert result.message.startswith("flight complete"), result.message
    r = analyze(log).result
    assert r["replans"] > 100 and r["replan_failures"] == 0
    assert r["tracking_against"] == "setpoints, replanned (truth)"
    assert r["waypoints_reached"] == 5 and all(s["miss_m"] < 0.5 for s in r["segments"])
    rec = read_log(log)
    replans = rec.decoded("/plan/replans")
    t0, t1 = replans[0]["t_request_s"], replans[-1]["t_request_s"]
    sigma = np.median([d["pos_horiz_accuracy"] for d in rec.decoded("/mavlink/in/ESTIMATOR_STATUS")
                       if d["pos_horiz_accuracy"] is not None       # NaN before the first fix
                       and t0 <= d["time_usec"] / 1e6 <= t1])
    bands = np.array([d["deadband_m"] for d in replans])
    assert sigma > 0.05 and np.all(bands > 0.02)
    assert np.median(bands) == pytest.approx(3.0 * sigma, rel=0.2)


def test_a_replanned_flights_plan_window_ends_with_its_newest_version(fast):
    """The analysis checks limits and tracking up to where the reference ends: the newest
    version's end, sooner than the first plan's (a flight that arrived early: after it
    comes the hold and the landing, whose descent was once read as 246 % over V_max) or
    later; an older version that ended later does not count."""
    from tools.analysis.flight_data import Execution, FlightData

    _, traj = fast
    fd = FlightData(log=None, trajectory=traj,
                    execution=Execution(100.0, (0.0, 0.0), 50.0, "/plan/execution"))
    assert fd.plan_window == (100.0, 100.0 + traj.duration_s)
    end = 100.0 + traj.duration_s
    fd.versions = [{"version": 1, "t0_vehicle_s": 105.0, "duration_s": end - 105.0 + 3.0},
                   {"version": 2, "t0_vehicle_s": 106.0, "duration_s": end - 106.0 - 2.0}]
    assert fd.plan_window == (100.0, pytest.approx(end - 2.0))
    fd.versions.append({"version": 3, "t0_vehicle_s": 107.0, "duration_s": end - 107.0 + 1.0})
    assert fd.plan_window == (100.0, pytest.approx(end + 1.0))
