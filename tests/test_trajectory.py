"""Trajectory: sampling between nodes is the exact flow; save/load round trip; NED."""

import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from planner import Trajectory
from planner.errors import TrajectoryFileError


def _f(_t, x, u):
    _, _, _, th, ps, v = x
    return [v * np.cos(ps) * np.cos(th), v * np.sin(ps) * np.cos(th), v * np.sin(th),
            u[0], u[1], u[2]]


def test_sample_between_nodes_integrates_the_controls(plan_3d_accurate):
    traj = plan_3d_accurate.trajectory
    seg = traj.segments[9]  # q9 -> q10, the twisting one
    k = 17
    t_node = seg.t0_s + k * seg.h_s
    tau = 0.37 * seg.h_s
    ref = solve_ivp(_f, (0, tau), seg.states[k], args=(seg.controls[k],), rtol=1e-12,
                    atol=1e-13, method="DOP853").y[:, -1]
    s = traj.sample(t_node + tau)
    np.testing.assert_allclose(s.pos_m, ref[:3], atol=1e-9)
    assert s.yaw_rad == pytest.approx(ref[4], abs=1e-12)
    assert s.speed_m_s == pytest.approx(ref[5], abs=1e-12)
    assert s.yaw_rate_rad_s == pytest.approx(seg.controls[k][1])


def test_velocity_and_acceleration_are_consistent(plan_2d_accurate):
    traj = plan_2d_accurate.trajectory
    t = np.linspace(1.0, traj.duration_s - 1.0, 400)
    s = traj.sample(t)
    dt = 1e-4
    vel_fd = (traj.sample(t + dt).pos_m - traj.sample(t - dt).pos_m) / (2 * dt)
    np.testing.assert_allclose(s.vel_m_s, vel_fd, atol=1e-6)
    acc_fd = (traj.sample(t + dt).vel_m_s - traj.sample(t - dt).vel_m_s) / (2 * dt)
    node_times, _ = traj.nodes()
    gap = np.min(np.abs(t[:, None] - node_times[None, :]), axis=1)
    interior = gap > 2 * dt  # the acceleration steps at the nodes (controls change there)
    assert interior.sum() > 300
    np.testing.assert_allclose(s.acc_m_s2[interior], acc_fd[interior], atol=1e-5)
    # 2D: flown at the mission altitude; NED down is -altitude, heading is yaw.
    np.testing.assert_allclose(s.pos_ned_m[:, 2], -2.5)
    np.testing.assert_allclose(s.pos_ned_m[:, :2], s.pos_m[:, :2])
    np.testing.assert_allclose(s.vel_ned_m_s[:, 2], 0.0, atol=1e-12)


def test_passes_through_the_configurations(mission_2d, plan_2d_accurate):
    traj = plan_2d_accurate.trajectory
    t_join = np.cumsum([0.0] + traj.segment_times_s)
    for t, cfg in zip(t_join, mission_2d.configurations, strict=True):
        s = traj.sample(t)
        assert np.linalg.norm(s.pos_m[:2] - cfg.position_m[:2]) < 1e-6
        assert s.yaw_rad == pytest.approx(cfg.heading_rad, abs=1e-6)


def test_outside_the_plan_it_holds(plan_2d_accurate):
    traj = plan_2d_accurate.trajectory
    before, after = traj.sample(-5.0), traj.sample(traj.duration_s + 5.0)
    end = traj.sample(traj.duration_s)
    np.testing.assert_allclose(after.pos_m, end.pos_m, atol=1e-12)
    assert np.all(after.vel_m_s == 0) and np.all(before.vel_m_s == 0)
    assert after.yaw_rate_rad_s == 0
    with pytest.raises(ValueError):
        traj.sample(float("nan"))


def test_save_load_round_trip(tmp_path, plan_3d_accurate):
    traj = plan_3d_accurate.trajectory
    path = tmp_path / "traj.json"
    traj.save(path)
    loaded = Trajectory.load(path)
    t = np.linspace(-1, traj.duration_s + 1, 997)
    a, b = traj.sample(t), loaded.sample(t)
    for field in ("pos_ned_m", "vel_ned_m_s", "acc_ned_m_s2", "yaw_rad", "yaw_rate_rad_s"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    assert loaded.metadata["mission"] == "paper_3d_v02"
    assert loaded.duration_s == traj.duration_s


@pytest.mark.parametrize("mutate, message", [
    (lambda d: d.update(format="other"), "not a mintime trajectory"),
    (lambda d: d.update(version=99), "unsupported version"),
    (lambda d: d["segments"][0].pop("h_s"), "segments[0]: missing or malformed"),
    (lambda d: d["segments"][1].update(t0_s=1.0), "segments[1]: starts at 1.0 s"),
    (lambda d: d["segments"][0]["states"][3].__setitem__(0, None),
     "segments[0]: non-finite values"),
    (lambda d: d["segments"][0]["states"][3].__setitem__(0, "x"),
     "segments[0]: missing or malformed"),
    (lambda d: d["segments"][0].update(controls=[[0, 0, 0]]), "need states [N, 6]"),
])
def test_broken_trajectory_files(tmp_path, plan_2d_accurate, mutate, message):
    doc = plan_2d_accurate.trajectory.to_dict()
    mutate(doc)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(TrajectoryFileError, match=message.replace("[", r"\[")):
        Trajectory.load(path)
    path.write_text('{"format": "mintime.trajectory", "vers')  # truncated
    with pytest.raises(TrajectoryFileError, match="not a JSON trajectory file"):
        Trajectory.load(path)


@pytest.mark.slow
def test_cli_json_and_out(tmp_path):
    out = tmp_path / "plan.json"
    proc = subprocess.run([sys.executable, "-m", "tools.cli", "plan", "paper_2d", "--json",
                           "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    for key in ("total_time_s", "solve_time_s", "method", "segments"):
        assert key in summary
    assert summary["method"] == "accurate"
    assert summary["total_time_s"] == pytest.approx(351.324, rel=5e-4)
    assert len(summary["segments"]) == 5
    for seg in summary["segments"]:
        for key in ("time_s", "solve_time_s", "iterations", "status", "replay_error_m",
                    "max_bound_violation"):
            assert key in seg
    assert "[plan] segment 1/5" in proc.stderr  # progress on stderr
    traj = Trajectory.load(out)
    assert traj.duration_s == pytest.approx(summary["total_time_s"])


@pytest.mark.slow
def test_cli_plots_are_png_images(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "tools.cli", "plan", "paper_3d_v02", "-q",
                           "--plots", str(tmp_path / "plots")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    names = sorted(p.name for p in (tmp_path / "plots").iterdir())
    assert names == ["path_2d.png", "path_3d.png", "profiles.png"]
    for name in names:
        data = (tmp_path / "plots" / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
