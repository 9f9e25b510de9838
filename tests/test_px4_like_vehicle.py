"""Our vehicle as PX4 SITL's SIH quadrotor (``sim/airframe.py`` px4_sih, its tuning in
``sim/autopilot.py``): the airframe's drag (SIH_KDV, 1 N per m/s on 1 kg) is left to
PX4's loops, which do not feed it forward, so the bridge's drag compensation
(``--drag-ff``, ``bridge/vehicle_response.py``) can be flown in lockstep, over seeds and
wind, and not only against a wall-clock PX4."""

from __future__ import annotations

from pathlib import Path

import pytest

from bridge.fly_config import FlyConfig, ResponseConfig
from planner import load_mission, plan_mission
from sim.airframe import airframe
from tools.analysis.summary import analyze
from tools.lockstep import LockstepVehicle, fly_lockstep

#: fast_2d's first segment (10 m N, 5 m E, turning 90 deg, 5.3 s), the recorded PX4 flight's
MISSION = Path(__file__).parent / "data" / "px4_sitl" / "mission.toml"


def test_the_drag_feed_forward_on_the_px4_like_vehicle(tmp_path):
    """``--drag-ff off`` and ``auto`` on px4_sih: both find its drag, c/m = 1 /s (the
    identification measures the airframe, whatever its autopilot feeds forward); with the
    feed-forward the vehicle flies well over twice as close to the plan."""
    traj = plan_mission(load_mission(str(MISSION))).trajectory
    af = airframe("px4_sih")
    drag = af.drag_n_per_m_s / af.mass_kg
    result = {}
    for mode in ("off", "auto"):
        log = tmp_path / f"{mode}.mcap"
        flown = fly_lockstep(traj, log, LockstepVehicle(airframe="px4_sih", seed=3),
                             FlyConfig(response=ResponseConfig(drag_ff=mode)),
                             mission_name="px4_short_2d")
        assert flown.code == 0, flown.message
        result[mode] = analyze(log).result
    off, auto = result["off"], result["auto"]
    assert off["drag_identified_per_s"] == pytest.approx(drag, rel=0.05)
    assert off["drag_feed_forward_per_s"] == 0.0
    assert auto["drag_identified_per_s"] == pytest.approx(drag, rel=0.05)
    assert auto["drag_feed_forward_per_s"] == pytest.approx(drag, rel=0.05)
    assert auto["vehicle_response"]["identified_plan_s"] < 0.0   # known before the plan
    # 84 and 27 cm with the bridge streaming the plan as it is (PX4 SITL flew this plan
    # 91 cm off, replanned, without a feed-forward: tests/data/px4_sitl); a correction of
    # the bridge's own on top of the plan shrinks both, hence a ratio and no floor
    assert auto["estimate_tracking_rms_m"] < off["estimate_tracking_rms_m"] / 2


@pytest.mark.slow
def test_the_demo_flies_the_px4_like_vehicle_as_a_user_asks_for_it(tmp_path):
    """``mintime demo --lockstep --airframe px4_sih --drag-ff auto``: the vehicle reports
    PX4's velocity-loop damping (MPC_XY_VEL_D_ACC 0.2), the bridge scales its
    acceleration feed-forward by it, identifies the drag, closes its tracking loop, and
    fast_2d is flown within 20 cm RMS, every waypoint within 0.5 m."""
    import subprocess
    import sys

    run = subprocess.run([sys.executable, "-m", "tools.cli", "demo", "--lockstep",
                          "--mission", "fast_2d", "--airframe", "px4_sih", "--drag-ff",
                          "auto", "--out", str(tmp_path), "--json"],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    assert "streamed 1.20x" in run.stderr and "MPC_XY_VEL_D_ACC 0.2" in run.stderr
    result = analyze(tmp_path / "flight.mcap").result
    assert result["acceleration_feed_forward_gain"] == pytest.approx(1.2)
    assert result["drag_identified_per_s"] == pytest.approx(1.0, rel=0.05)
    assert result["vehicle_response"]["track_kp_per_s2"] > 0.0
    assert result["estimate_tracking_rms_m"] <= 0.20
    assert all(s["reached"] and s["miss_m"] <= 0.5 for s in result["segments"])
    params = {d["param_id"]: d["param_value"] for d in _params(tmp_path / "flight.mcap")}
    assert params["MPC_XY_VEL_D_ACC"] == pytest.approx(0.2)


def _params(log):
    from tests.log_messages import log_messages

    return [d for _, _, d in log_messages(log, ["/mavlink/in/PARAM_VALUE"]).get(
        "/mavlink/in/PARAM_VALUE", [])]
