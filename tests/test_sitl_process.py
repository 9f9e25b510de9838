"""The simulated vehicle's launcher (bridge/sitl_process.py), as the demo, the tests and
the benchmarks use it."""

from __future__ import annotations

import pytest

from bridge.sitl_process import offboard_loss_timeout_s, start_sitl

pytestmark = pytest.mark.realtime  # against the wall clock (tests/conftest.py)


def test_offboard_loss_headroom_stays_in_px4s_range():
    """0.5 s of wall time at the speed-up, at least PX4's 1 s, at most its 60 s (the
    vehicle refuses more: the demo offers up to 200x)."""
    assert offboard_loss_timeout_s(1.0) == 1.0
    assert offboard_loss_timeout_s(10.0) == 5.0
    assert offboard_loss_timeout_s(200.0) == 60.0


@pytest.mark.slow
def test_a_vehicle_that_cannot_start_says_why():
    with pytest.raises(RuntimeError) as err:
        start_sitl("--param", "COM_OF_LOSS_T=1000", timeout_s=60)
    assert "COM_OF_LOSS_T" in str(err.value) and "outside" in str(err.value)


@pytest.mark.slow
def test_a_vehicle_starts_at_the_highest_speed_up_the_demo_offers():
    vehicle = start_sitl(speedup=200.0)
    try:
        assert "COM_OF_LOSS_T=60" in vehicle.banner
    finally:
        vehicle.stop()
