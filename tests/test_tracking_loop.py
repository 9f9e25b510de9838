"""The companion's outer tracking loop (``bridge.tracking_loop``)."""

from __future__ import annotations

import math

import pytest

from bridge.tracking_loop import MAX_AGE_S, MAX_CORRECTION_M_S2, TrackingLoop, tracking_loop


def test_the_correction_is_kp_times_the_position_error_plus_kv_times_the_velocity_error():
    loop = TrackingLoop(3.0, 1.5)
    dn, de = loop.correction((10.0, 5.0), (2.0, 0.0), (9.9, 5.2), (1.8, 0.1), 0.02)
    assert (dn, de) == pytest.approx((3.0 * 0.1 + 1.5 * 0.2, 3.0 * -0.2 + 1.5 * -0.1))


def test_a_stale_or_broken_estimate_adds_nothing_and_a_jump_is_limited():
    loop = TrackingLoop()
    assert loop.correction((1.0, 0.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0),
                           MAX_AGE_S + 0.01) == (0.0, 0.0)
    assert loop.correction((1.0, 0.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), -0.1) == (0.0, 0.0)
    assert loop.correction((1.0, 0.0), (0.0, 0.0), (math.nan, 0.0), (0.0, 0.0),
                           0.0) == (0.0, 0.0)
    dn, de = loop.correction((30.0, 40.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), 0.0)
    assert math.hypot(dn, de) == pytest.approx(MAX_CORRECTION_M_S2)
    assert dn / de == pytest.approx(30.0 / 40.0)
    assert TrackingLoop(0.0, 0.0).correction((5.0, 0.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0),
                                             0.0) == (0.0, 0.0)


@pytest.mark.parametrize("spec, gains", [(None, (5.0, 2.5)), ("off", (0.0, 0.0)),
                                         ("0,0", (0.0, 0.0)), (" 2, 1 ", (2.0, 1.0))])
def test_track_gains_are_read(spec, gains):
    loop = tracking_loop(spec)
    assert (loop.kp_per_s2, loop.kv_per_s) == gains


@pytest.mark.parametrize("bad", ["3", "a,b", "1,2,3", "-1,1", "nan,1", "50,1"])
def test_bad_track_gains_are_refused(bad):
    with pytest.raises(ValueError, match="--track-gains"):
        tracking_loop(bad)


@pytest.mark.slow
def test_the_loop_tightens_a_lockstep_flight_and_is_logged(tmp_path):
    """fast_2d in lockstep on our vehicle, with the loop (the default) and without it:
    the truth closer to the plan with it, and the gains flown in /vehicle/response."""
    from bridge.fly_config import FlyConfig, ResponseConfig
    from planner import load_mission, plan_mission
    from tools.analysis.summary import analyze
    from tools.lockstep import LockstepVehicle, fly_lockstep

    traj = plan_mission(load_mission("fast_2d")).trajectory
    out = {}
    for name, gains in (("on", None), ("off", "off")):
        log = tmp_path / f"{name}.mcap"
        result = fly_lockstep(traj, log, LockstepVehicle(seed=2),
                              FlyConfig(response=ResponseConfig(track_gains=gains)),
                              mission_name="fast_2d")
        assert result.message == "flight complete", result.message
        out[name] = analyze(log).result
    on, off = out["on"], out["off"]
    assert on["vehicle_response"]["track_kp_per_s2"] == 5.0
    assert on["vehicle_response"]["track_kv_per_s"] == 2.5
    assert off["vehicle_response"]["track_kp_per_s2"] == 0.0
    assert on["tracking_rms_m"] < 0.85 * off["tracking_rms_m"], (on["tracking_rms_m"],
                                                                 off["tracking_rms_m"])
    assert on["tracking_max_m"] < off["tracking_max_m"]
