"""The bridge's estimate of the vehicle clock (bridge.vehicle_clock), fed stamps the way a
link delivers them: at a telemetry rate, with delays, after a stall, across a reboot.

Wall times are given explicitly, so these runs are exact and machine-independent.
"""

from __future__ import annotations

import numpy as np
import pytest

from bridge.vehicle_clock import VehicleClock

SPEEDUP = 5.0
MSG_RATE = 1300.0  # telemetry messages per wall second, as the demo at 5x delivers


def _feed(clock: VehicleClock, w0: float, w1: float, rng, offset: float = 100.0,
          speedup: float = SPEEDUP) -> float:
    """Stamps sent every 1/MSG_RATE wall s over [w0, w1), read after a random delay
    (mostly under 1 ms, sometimes 10 ms) and in order, as one socket delivers them;
    returns the wall time of the next send."""
    w, read = w0, -np.inf
    while w < w1:
        delay = rng.exponential(0.0003) + (0.01 if rng.random() < 0.05 else 0.0)
        read = max(read, w + delay)
        clock.observe(offset + speedup * w, read)
        w += 1.0 / MSG_RATE
    return w


def test_follows_a_sped_up_vehicle_through_jittered_delays():
    rng = np.random.default_rng(1)
    clock = VehicleClock()
    w = _feed(clock, 1000.0, 1003.0, rng)
    assert clock.rate == pytest.approx(SPEEDUP, rel=2e-3)
    truth = 100.0 + SPEEDUP * w
    # the least-delayed stamps set it: within a few vehicle milliseconds of the truth
    assert clock.now(w) == pytest.approx(truth, abs=0.005)
    assert clock.wall_delay(1.0) == pytest.approx(1.0 / SPEEDUP, rel=2e-3)


def test_a_backlog_after_a_stall_does_not_pull_the_estimate_back():
    """The bridge descheduled 0.2 s, then reading what queued up, 10 messages per loop
    turn: the estimate must stay at the vehicle's time (the stamps are old, the vehicle
    is not). With a "latest few stamps" estimate it fell ~1 s behind, and the setpoint
    stream, indexed by it, went silent until the backlog was read."""
    rng = np.random.default_rng(2)
    clock = VehicleClock()
    w_stall = _feed(clock, 1000.0, 1003.0, rng)
    stall_s = 0.2
    queued = [100.0 + SPEEDUP * (w_stall + k / MSG_RATE)
              for k in range(int(stall_s * MSG_RATE))]
    w = w_stall + stall_s
    worst = 0.0
    k_next = len(queued)
    while queued:
        for _ in range(10):
            if queued:
                clock.observe(queued.pop(0), w)
        # new stamps keep arriving while the backlog is read
        while w_stall + k_next / MSG_RATE <= w:
            queued.append(100.0 + SPEEDUP * (w_stall + k_next / MSG_RATE))
            k_next += 1
        worst = min(worst, clock.now(w) - (100.0 + SPEEDUP * w))
        w += 0.0005
    assert worst > -0.01, f"the estimate fell {-worst:.3f} s behind the vehicle"
    assert clock.rate == pytest.approx(SPEEDUP, rel=0.02)


def test_a_vehicle_reboot_restarts_the_estimate():
    rng = np.random.default_rng(3)
    clock = VehicleClock()
    w0 = _feed(clock, 1000.0, 1003.0, rng, offset=500.0)
    w = _feed(clock, w0, w0 + 3.0, rng, offset=-SPEEDUP * w0)  # the clock restarts at 0
    assert clock.now(w) == pytest.approx(SPEEDUP * (w - w0), abs=0.005)


def test_a_vehicle_that_slows_down_is_followed_within_a_window():
    """A simulator that cannot keep its speed-up: from 5x to 3x."""
    rng = np.random.default_rng(4)
    clock = VehicleClock()
    w = _feed(clock, 1000.0, 1003.0, rng)
    v_at = 100.0 + SPEEDUP * w
    w = _feed(clock, w, w + 4.0, rng, offset=v_at - 3.0 * w, speedup=3.0)
    assert clock.rate == pytest.approx(3.0, rel=0.01)
    assert clock.now(w) == pytest.approx(v_at + 3.0 * 4.0, abs=0.02)


def test_no_stamp_yet_is_an_error_not_a_guess():
    clock = VehicleClock()
    assert not clock.valid
    with pytest.raises(RuntimeError, match="no time stamp"):
        clock.now(0.0)
    clock.observe(12.0, 50.0)
    assert clock.valid and clock.now(50.0) == pytest.approx(12.0)
