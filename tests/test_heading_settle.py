"""The plan starts only on a heading the vehicle is sure of
(``bridge.response_manoeuvres.ResponseManoeuvres.settle_heading``).

Our vehicle's EKF on the ``gnss`` profile reports its heading to about 1.2 degrees
(1 sigma, ODOMETRY's yaw variance) after the climb, and learns it to a few tenths of a
degree from the horizontal accelerations of flight against GNSS, as PX4's estimator
does: asked for 0.5 degrees, the bridge flies out-and-back manoeuvres until it has it;
asked for what it never gets, it ends the flight in HOLD before the plan, saying why.
"""

from __future__ import annotations

import pytest

from bridge.exit_codes import ExitCode
from bridge.fly_config import FlyConfig, ResponseConfig
from planner import load_mission, plan_mission
from tools.analysis.summary import analyze
from tools.lockstep import LockstepVehicle, fly_lockstep

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def fast_2d():
    return plan_mission(load_mission("fast_2d")).trajectory


def _events(log) -> list[str]:
    return [e["text"] for e in analyze(log).result["timeline"] if e.get("kind") != "mode"]


def test_the_plan_waits_for_the_heading_and_manoeuvres_until_it_settles(tmp_path, fast_2d):
    """Asked for 0.5 degrees, the manoeuvres are flown before the plan until the heading
    has it, and the plan is then flown as well as without them; by default (3 degrees)
    our vehicle is not held back at all."""
    flights = {}
    for name, config in (("settle", FlyConfig(response=ResponseConfig(max_heading_std_deg=0.5))),
                         ("default", FlyConfig())):
        log = tmp_path / f"{name}.mcap"
        result = fly_lockstep(fast_2d, log, LockstepVehicle(profile="gnss", seed=3), config,
                              mission_name="fast_2d")
        assert result.message == "flight complete", result.message
        flights[name] = (_events(log), analyze(log).result["tracking_rms_m"])
    events, rms = flights["settle"]
    asked = [e for e in events if "(the plan waits for +-0.5)" in e]
    settled = [e for e in events if "the vehicle's heading settled" in e]
    assert asked and len(settled) == 1, events
    assert events.index(settled[0]) < next(i for i, e in enumerate(events)
                                           if "flying the plan:" in e)
    assert float(settled[0].split("+-")[1].split(" deg")[0]) <= 0.5
    default_events, default_rms = flights["default"]
    assert not any("heading" in e for e in default_events), default_events
    assert rms <= 1.25 * default_rms + 0.02, (rms, default_rms)


def test_a_heading_that_never_settles_ends_in_hold_before_the_plan(tmp_path, fast_2d):
    log = tmp_path / "unsettled.mcap"
    result = fly_lockstep(fast_2d, log, LockstepVehicle(profile="gnss", seed=3),
                          FlyConfig(response=ResponseConfig(max_heading_std_deg=0.001,
                                                            heading_manoeuvres=2)),
                          mission_name="fast_2d")
    assert result.code == ExitCode.DEGRADED, result.message
    assert "heading is still known to only" in result.message
    assert "after 2 manoeuvres" in result.message and "--max-heading-std 0" in result.message
    events = _events(log)
    assert sum("(the plan waits for +-0.001): " in e and "out along" in e
               for e in events) == 2, events
    assert not any("flying the plan:" in e for e in events), events
    assert any("ending the flight in HOLD" in e for e in events), events
