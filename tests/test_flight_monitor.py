"""The bridge's live checks (bridge.flight_monitor), fed explicit vehicle and wall times so
every verdict here is exact and machine-independent."""

from __future__ import annotations

import pytest

from bridge.flight_monitor import TIMING_RANGE_S, FlightMonitor, MonitorLimits


class FakeWall:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


def _monitor(speed_m_s: float = 0.2, **limits) -> tuple[FlightMonitor, FakeWall]:
    wall = FakeWall()
    return FlightMonitor(MonitorLimits(**limits), speed_m_s, wall=wall), wall


def test_timing_thresholds_follow_the_plan_speed():
    # a reference late by dt stands V*dt off: the thresholds are the tracking ones over V
    assert MonitorLimits().timing_limits(0.2) == (2.5, TIMING_RANGE_S[1])   # 0.5/0.2, 2/0.2 capped
    warn, abort = MonitorLimits().timing_limits(3.0)
    assert warn == pytest.approx(0.5 / 3.0) and abort == pytest.approx(2.0 / 3.0)
    assert MonitorLimits().timing_limits(50.0) == (TIMING_RANGE_S[0], TIMING_RANGE_S[0])
    assert MonitorLimits(timing_warn_s=0.2, timing_abort_s=0.3).timing_limits(0.2) == (0.2, 0.3)


def test_bad_limits_are_refused():
    with pytest.raises(ValueError, match="tracking_abort_m"):
        MonitorLimits(tracking_abort_m=float("nan"))
    with pytest.raises(ValueError, match="warn threshold"):
        MonitorLimits(tracking_warn_m=3.0, tracking_abort_m=2.0)


def test_tracking_past_abort_ends_the_flight_only_when_sustained_in_vehicle_and_wall_time():
    mon, wall = _monitor()
    t = 100.0
    # 0.6 s of vehicle time past 2 m: not yet
    for _ in range(7):
        mon.tracking_error(t, 2.5, t - 90.0)
        t += 0.1
        wall.t += 0.1
    assert mon.abort_reason(t) is None
    # one sample back under the threshold resets it
    mon.tracking_error(t, 1.0, t - 90.0)
    for _ in range(12):                  # 1.1 s of vehicle and wall time: it ends
        t += 0.1
        wall.t += 0.1
        mon.tracking_error(t, 2.5, t - 90.0)
    reason = mon.abort_reason(t)
    assert reason is not None and "tracking error past 2 m" in reason
    assert mon.tracking.worst == 2.5


def test_a_host_hiccup_at_a_high_speed_up_is_ridden_out():
    """At 20x a vehicle descheduled for 60 ms of wall time is 1.2 s of vehicle time off
    schedule: that warns, but ends nothing unless it lasts 0.5 s of wall time too."""
    mon, wall = _monitor(speed_m_s=3.0)   # timing abort 0.67 s
    t = 50.0
    for _ in range(3):                     # 3 samples, 20 ms of wall apart: 1.2 s vehicle
        mon.link_timing(t, 0.0, 1.2, 20.0)
        t += 0.4
        wall.t += 0.02
    assert mon.abort_reason(t) is None
    assert any("timing error 1.2 s" in w for w in mon.warnings_due())
    for _ in range(30):                    # the same, for 0.6 s of wall time: it ends
        mon.link_timing(t, 0.0, 1.2, 20.0)
        t += 0.4
        wall.t += 0.02
    assert "timing error past" in (mon.abort_reason(t) or "")


def test_setpoint_gaps_and_backlog_are_measured_in_vehicle_time():
    mon, wall = _monitor()
    period = 0.02
    mon.setpoint_sent(10.00, period)
    mon.setpoint_sent(10.02, period)
    mon.setpoint_sent(10.30, period)      # 0.26 s late
    mon.link_timing(10.3, 0.004, 0.0, 10.0)  # 4 ms of wall backlog at 10x: 0.04 s
    assert mon.timing.worst == pytest.approx(0.26)
    assert mon.backlog.worst == pytest.approx(0.04)
    mon.stream_paused()                   # a command wait: the next gap is not late
    mon.setpoint_sent(20.0, period)
    mon.link_timing(20.0, 0.0, 0.0, 10.0)
    assert mon.timing.worst == pytest.approx(0.26)


def test_warnings_are_rate_limited_and_counted():
    mon, wall = _monitor()
    mon.tracking_error(1.0, 0.8, 1.0)
    first = mon.warnings_due()
    assert len(first) == 1 and "tracking error 0.8 m" in first[0] and "plan time 1.0 s" in first[0]
    mon.tracking_error(1.1, 0.9, 1.1)
    assert mon.warnings_due() == []       # within report_every_s
    wall.t += 5.0
    assert "0.9 m" in mon.warnings_due()[0]
    assert mon.warnings == 2 and mon.summary()["tracking_warnings"] == 2


def test_a_vehicle_slower_than_announced_only_warns():
    mon, wall = _monitor()
    mon.announced_speedup = 20.0
    assert mon.vehicle_pace(19.5, 0.5) is None
    line = mon.vehicle_pace(13.6, 0.97)
    assert "13.6x of the 20x" in line and "97 % busy" in line
    assert mon.abort_reason(100.0) is None


def test_an_overload_in_bouts_ends_the_flight_though_no_bout_lasts():
    """A bridge stopped 300 ms in every 400 ms catches up in each gap, so no figure stays
    past its threshold for a sustained second; past it most of the time, the flight ends."""
    mon, wall = _monitor()
    t = 10.0
    for k in range(150):                   # 3 s of wall time, 20 ms samples
        stopped = (k % 20) < 15            # 300 ms of every 400 ms
        mon.link_timing(t, 0.3 if stopped else 0.0, 0.0, 10.0)   # 3 s backlog at 10x
        t += 0.2
        wall.t += 0.02
        if k < 89:
            assert mon.abort_reason(t) is None, k   # the window is not full yet
    assert "telemetry backlog past 2 s" in (mon.abort_reason(t) or "")
    assert "of the last 2 s of wall time, in bouts" in mon.abort_reason(t)


def test_a_single_hiccup_in_the_window_ends_nothing():
    mon, wall = _monitor()
    t = 10.0
    for k in range(150):
        mon.link_timing(t, 0.3 if 50 <= k < 60 else 0.0, 0.0, 10.0)   # one 200 ms stall
        t += 0.2
        wall.t += 0.02
        assert mon.abort_reason(t) is None


def test_a_sample_after_a_long_gap_counts_no_more_than_the_window():
    """A bridge stopped 6 s: the sample after it, past abort, stands for the whole window
    at most, so once the window is full again the share says 100 %, not 300 %."""
    mon, wall = _monitor()
    t = 10.0
    for _ in range(100):                   # 2 s of good tracking
        mon.tracking_error(t, 0.1, t)
        t += 0.02
        wall.t += 0.02
    t += 6.0
    wall.t += 6.0
    mon.tracking_error(t, 2.5, t)
    for _ in range(95):                    # then 1.9 s within the threshold
        t += 0.02
        wall.t += 0.02
        mon.tracking_error(t, 0.1, t)
    assert mon.tracking.duty() == 1.0
    assert "for 100 % of the last 2 s of wall time" in (mon.abort_reason(t) or "")


def test_after_a_pause_the_first_sample_does_not_stand_for_the_pause():
    """Tracking off on purpose (a pilot's pause) and on again (``tracking_resumed``): the
    gap is no time past abort, and a stretch past it starts again."""
    mon, wall = _monitor()
    t = 10.0
    for _ in range(100):
        mon.tracking_error(t, 0.1, t)
        t += 0.02
        wall.t += 0.02
    t += 6.0
    wall.t += 6.0
    mon.tracking_resumed()
    for _ in range(10):                    # 200 ms past abort, then back within it
        mon.tracking_error(t, 2.5, t)
        t += 0.02
        wall.t += 0.02
    for _ in range(100):
        mon.tracking_error(t, 0.1, t)
        t += 0.02
        wall.t += 0.02
        assert mon.abort_reason(t) is None
    assert mon.tracking.worst == 2.5


class _PacedLink:
    """What ``StartupCheck.judge`` reads of a link over UDP: a PX4 SITL at 5x holding it."""

    class transport:   # noqa: N801 - attribute namespaces
        paced = True

    class clock:   # noqa: N801
        rate, rate_fitted = 5.0, True

    class state:   # noqa: N801
        load = 0.4


def _judge_window(monkeypatch, leads_s: list[float], period_wall_s: float = 0.02):
    """The start-up check over a window of 20 ms samples of the clock lead (vehicle s) at
    a 3 m/s plan (warn 0.167 s, abort 0.667 s) on a 5x SITL: (error or None, figures,
    the lines said)."""
    import bridge.startup_pace as startup_pace
    from bridge.flight_errors import FlightError
    from bridge.startup_pace import StartupCheck

    mon, wall = _monitor(3.0)
    mon.announced_speedup = 5.0
    monkeypatch.setattr(startup_pace.time, "monotonic", wall)
    monkeypatch.setattr(startup_pace.time, "process_time", lambda: 0.0)
    check, said = StartupCheck(load_max=0.75), []
    mon.link_timing(0.0, 0.0, 0.0, 5.0)
    check.begin(mon)
    for i, lead in enumerate(leads_s):
        wall.t += period_wall_s
        mon.link_timing(0.1 * (i + 1), 0.0, lead, 5.0)
    try:
        check.judge(_PacedLink, mon, None, lambda text, level: said.append((level, text)))
    except FlightError as exc:
        return str(exc), check.figures, said
    return None, check.figures, said


def test_the_start_up_check_rides_out_one_hiccup_past_warn_and_says_it(monkeypatch):
    """CI's refusal: one 40 ms pause of PX4 at 5x (0.203 s of its clock) in a 1 s window."""
    leads = [0.01] * 50
    leads[20] = leads[21] = 0.203
    error, figures, said = _judge_window(monkeypatch, leads)
    assert error is None
    assert figures["timing_past_warn_share"] == pytest.approx(0.04)
    assert said == [("warning", "start-up check: bridge 0 % of a core, vehicle 40 % busy, "
                     "vehicle clock 5.0x; timing error past 0.167 s for 4 % of the window, "
                     "worst 0.203 s (vehicle): the clock estimate ran ahead of the vehicle's "
                     "stamps")]


def test_the_start_up_check_refuses_a_lasting_lag_or_one_past_abort(monkeypatch):
    # past warn for 30 % of the window: a pace this machine does not hold
    error, figures, _ = _judge_window(monkeypatch, [0.01] * 35 + [0.25] * 15)
    assert figures["timing_past_warn_share"] == pytest.approx(0.3)
    assert error is not None and error.startswith(
        "start-up check: this machine cannot hold the pace of this flight (timing error "
        "past 0.167 s for 30 % of the window, worst 0.250 s (vehicle)")
    # a single sample past abort (0.667 s): refused however short
    leads = [0.01] * 50
    leads[10] = 0.8
    error, figures, _ = _judge_window(monkeypatch, leads)
    assert figures["timing_past_warn_share"] == pytest.approx(0.02)
    assert error is not None and "timing error past 0.167 s for 2 % of the window, worst " \
        "0.800 s" in error
