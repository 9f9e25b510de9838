"""The planner against the reference figures of Table II / III.

Reference figures, computed independently of this planner: Table II with Euler single shooting,
N = 84: 68.2500, 76.2496, 76.2496, 62.4814, 68.1178 s (351.348 s); RK4 multiple
shooting, N = 84: 351.324 s. Table III with waypoint speeds 0.2 m/s: Euler N = 70
1042.7 s, RK4 N = 70 1043.9 s.
"""

import numpy as np
import pytest

from planner import load_mission, plan_mission
from planner.speed_profile import chord_lower_bound_s

REL = 5e-4  # 0.05 %

PAPER_2D_SEGMENTS = [68.2500, 76.2496, 76.2496, 62.4814, 68.1178]
# Every segment at its best minimum (accurate scheme); q3 -> q4 has a ~121 s trap.
ACCURATE_2D_SEGMENTS = [68.1807, 76.2431, 76.2431, 62.4767, 68.1807]


def test_paper_method_reproduces_table_ii_figures(plan_2d_paper):
    assert plan_2d_paper.total_time_s == pytest.approx(351.348, rel=REL)
    for seg, ref in zip(plan_2d_paper.segments, PAPER_2D_SEGMENTS, strict=True):
        assert seg.time_s == pytest.approx(ref, rel=REL)
        assert seg.success
    # Euler's states drift from the continuous dynamics: 3-43 mm at the segment ends.
    errors = [s.replay_error_m for s in plan_2d_paper.segments]
    assert 0.002 < min(errors) and max(errors) < 0.05


def test_accurate_method_table_ii(plan_2d_accurate):
    assert plan_2d_accurate.total_time_s == pytest.approx(351.324, rel=REL)
    for seg, ref in zip(plan_2d_accurate.segments, ACCURATE_2D_SEGMENTS, strict=True):
        assert seg.success
        assert seg.time_s == pytest.approx(ref, rel=REL)  # the loop trap is avoided
        assert seg.replay_error_m < 1e-3
        assert seg.max_bound_violation < 1e-6
        assert seg.time_s >= seg.lower_bound_s


def test_the_paper_323_s_is_below_the_chord_lower_bound(mission_2d, plan_2d_accurate):
    lim = mission_2d.limits
    bound = sum(chord_lower_bound_s(a.position_m, b.position_m, a.speed_m_s, b.speed_m_s,
                                    lim.accel_max_m_s2, lim.speed_max_m_s)
                for a, b in mission_2d.segments)
    assert bound == pytest.approx(347.176, abs=1e-3)
    assert 323.2 < bound < plan_2d_accurate.total_time_s


def test_accurate_method_table_iii(plan_3d_accurate):
    assert plan_3d_accurate.total_time_s == pytest.approx(1043.9, rel=REL)
    for seg in plan_3d_accurate.segments:
        assert seg.success, (seg.start, seg.status)
        assert seg.replay_error_m < 1e-3, (seg.start, seg.replay_error_m)
        assert seg.max_bound_violation < 1e-6, (seg.start, seg.check.worst_bound)
    # The hard segment q9 -> q10 has local minima 72.7-99.9 s: we must find the low one.
    q9 = next(s for s in plan_3d_accurate.segments if s.start == "q9")
    assert q9.time_s < 74.0


@pytest.mark.slow
def test_paper_method_table_iii(mission_3d):
    plan = plan_mission(mission_3d, "paper")
    assert plan.total_time_s == pytest.approx(1042.7, rel=REL)


def test_joint_mode_is_strictly_faster(mission_2d, plan_2d_accurate):
    joint = plan_mission(mission_2d, "accurate", joint=True)
    assert joint.sequential_time_s == pytest.approx(plan_2d_accurate.total_time_s)
    assert joint.total_time_s < plan_2d_accurate.total_time_s - 1.0
    traj = joint.trajectory
    # Positions still pass through every waypoint; headings and speeds were free.
    t_join = np.cumsum([0.0] + traj.segment_times_s)
    for t, cfg in zip(t_join, mission_2d.configurations, strict=True):
        pos = traj.sample(t).pos_m
        assert np.linalg.norm(pos[:2] - cfg.position_m[:2]) < 1e-3
    for seg in joint.segments:
        assert seg.max_bound_violation < 1e-6
        assert seg.time_s >= seg.lower_bound_s
    summary = joint.summary()
    assert summary["joint_saving_s"] > 1.0


def test_infeasible_mission_is_rejected_before_solving():
    from planner import InfeasibleMissionError

    with pytest.raises(InfeasibleMissionError, match="q1: speed V = 1 m/s"):
        plan_mission(load_mission("paper_3d"))


def test_unknown_method_is_an_error(mission_2d):
    with pytest.raises(ValueError, match="unknown method"):
        plan_mission(mission_2d, "magic")
