"""The missions at a real vehicle's limits, flown in lockstep (the bridge's flight code
on the vehicle's clock: deterministic, and fast): fast_2d (3 m/s) and survey_3d (5 m/s,
climbs), with both sensor profiles. Bounds are the measured figures with margin (the
numbers measured are in each case's comment).

Table III is flown on the vehicle alone in tests/test_simulation.py (in lockstep it takes
a long share of the suite). What a flight needs to follow it over UDP at a speed-up has
its own tests (tests/test_vehicle_link.py, tests/test_dynamics.py,
tests/test_bridge_overload.py).
"""

from __future__ import annotations

import json

import pytest
from mcap.reader import make_reader

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("mission, profile, rms_bound, max_bound", [
    # in lockstep (RMS / max): fast_2d 5.8 / 14.0 cm on mocap, 12.1 / 23.2 cm on gnss;
    # survey_3d 6.0 / 15.9 cm on mocap, 13.4 / 26.3 cm on gnss (over UDP at 10x within a
    # centimetre of these: 5.8 / 14.2, 14.0 / 27.0, 5.7 / 16.8, 12.1 / 24.3 cm)
    ("fast_2d", "mocap", 0.10, 0.25), ("fast_2d", "gnss", 0.25, 0.50),
    ("survey_3d", "mocap", 0.10, 0.25), ("survey_3d", "gnss", 0.25, 0.50)])
def test_missions_at_real_vehicle_speeds(tmp_path, mission, profile, rms_bound, max_bound):
    """Each mission at a real vehicle's limits and each sensor profile, flown
    by the bridge's flight code in lockstep (the same code as over UDP, on the vehicle's
    clock: deterministic, and a few seconds each)."""
    from planner import load_mission, plan_mission
    from tools.analysis.summary import analyze
    from tools.lockstep import LockstepVehicle, fly_lockstep

    traj = plan_mission(load_mission(mission)).trajectory
    log = tmp_path / "flight.mcap"
    result = fly_lockstep(traj, log, LockstepVehicle(profile=profile), mission_name=mission)
    assert result.message == "flight complete", result.message
    s = analyze(log).result
    print({k: s[k] for k in ("flown_time_s", "tracking_rms_m", "tracking_max_m",
                             "vertical_rms_m", "estimation_rms_m")})
    assert abs(s["flown_time_s"] - s["planned_time_s"]) < 0.1
    assert s["tracking_rms_m"] <= rms_bound and s["tracking_max_m"] <= max_bound
    assert s["vertical_rms_m"] <= 0.05
    truth = s["tracking"]["truth"]
    assert truth["vertical"]["max_m"] <= 0.10
    # the hold hands over at rest: the worst error is not at the start of the plan
    assert truth["horizontal"]["max_at_s"] > 0.5, truth["horizontal"]
    assert all(seg["reached"] for seg in s["segments"])
    # The start pose was held at rest (no velocity, acceleration or yaw-rate
    # feed-forward) until the plan began; the plan's own setpoints then carry them.
    setpoints, t0 = [], None
    with open(log, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(
                topics=["/mavlink/out/SET_POSITION_TARGET_LOCAL_NED", "/plan/execution"]):
            doc = json.loads(message.data)
            if channel.topic == "/plan/execution":
                t0 = doc["t0_vehicle_s"]
            else:
                setpoints.append(doc)
    before = [d for d in setpoints if d["time_boot_ms"] / 1000 < t0 - 0.01]
    during = [d for d in setpoints if d["time_boot_ms"] / 1000 > t0 + 1.0]
    assert len(before) > 50 and during
    rest_fields = ("vx", "vy", "vz", "afx", "afy", "afz", "yaw_rate")
    assert all(d[k] == 0.0 for d in before for k in rest_fields)
    assert max(abs(d["afx"]) + abs(d["afy"]) for d in during) > 1.0   # 2 m/s² plans
