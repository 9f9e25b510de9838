"""How the vehicle packs its frames into datagrams, and when its loop sleeps
(sim/mavlink/server.py).

Frames made close together in wall time share a datagram (``OUTPUT_HOLD_WALL_S``), which
is what lets the vehicle serve its streams at high speed-ups; at real time a tick takes
longer than the hold, so nothing may wait for the next tick: every datagram carries the
frames of one loop pass. Read with a plain socket, as the bytes arrive.
"""

from __future__ import annotations

import socket
import statistics
import time

import pytest
from pymavlink.dialects.v20 import common as m
from sitl import start_vehicle

from sim.mavlink.server import (
    MAX_BATCH_S,
    MAX_SLEEP_WALL_S,
    MIN_SLEEP_WALL_S,
    min_sleep_s,
    sleep_plan,
)

pytestmark = pytest.mark.alone  # flies a vehicle against the wall clock (tests/lanes.py)


#: stamps that are not the time a message was built (docs/px4-wire.md, as PX4's): the
#: barometer sample's, when home was set, the GPS receiver's UTC (0)
_NOT_NOW = ("SCALED_PRESSURE", "HOME_POSITION", "GPS_RAW_INT")


def _stamp_ms(msg) -> float | None:
    if msg.get_type() in _NOT_NOW:
        return None
    if hasattr(msg, "time_boot_ms"):
        return float(msg.time_boot_ms)
    if hasattr(msg, "time_usec") and msg.get_type() != "SYSTEM_TIME":
        return msg.time_usec / 1000.0
    return None


def _datagrams(port: int, n: int, timeout_s: float) -> list[list]:
    """Up to ``n`` datagrams sent to ``port``, each parsed into its frames."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", port))
    sock.settimeout(0.5)
    out = []
    deadline = time.monotonic() + timeout_s
    try:
        while len(out) < n and time.monotonic() < deadline:
            try:
                data = sock.recv(65535)
            except TimeoutError:
                continue
            parser = m.MAVLink(None)
            out.append(parser.parse_buffer(data) or [])
    finally:
        sock.close()
    return out


@pytest.mark.slow
def test_at_real_time_each_datagram_is_one_loop_pass():
    v = start_vehicle(speedup=1.0, gcs=False)
    try:
        grams = _datagrams(v.api_client_port, 300, 20.0)
    finally:
        v.stop()
    assert len(grams) >= 100
    assert all(all(f.get_type() != "BAD_DATA" for f in g) for g in grams)  # CRCs good
    spans = []
    for g in grams:
        stamps = [s for s in map(_stamp_ms, g) if s is not None]
        if stamps:
            spans.append(max(stamps) - min(stamps))
    # One tick is 2 ms, one loop pass at most 10 ms (MAX_BATCH_S): a datagram that
    # spans more was held for frames of a later pass. A loaded host may make the loop
    # catch up now and then, so the typical datagram is what is checked.
    assert statistics.median(spans) == 0.0
    assert sum(s <= 10.0 for s in spans) >= 0.9 * len(spans), sorted(spans)[-10:]


@pytest.mark.parametrize("speedup", [0.5, 1.0, 5.0, 50.0, 1000.0])
def test_a_sleep_never_owes_the_simulation_more_than_one_input_batch(speedup):
    sleep = min_sleep_s(speedup)
    assert sleep <= MIN_SLEEP_WALL_S
    assert sleep * speedup <= MAX_BATCH_S + 1e-12   # simulated seconds owed by one sleep
    if speedup <= MAX_BATCH_S / MIN_SLEEP_WALL_S:
        assert sleep == MIN_SLEEP_WALL_S


def _plan(*args) -> tuple[float | None, bool]:
    """sleep_plan, its sleep rounded to the nanosecond (the times below are decimal)."""
    sleep_s, flush = sleep_plan(*args)
    return (None if sleep_s is None else round(sleep_s, 9)), flush


def test_the_loop_sleeps_until_the_next_tick_but_not_less_than_its_minimum():
    # Wall times in seconds; min_sleep 0.2 ms, as at 50x.
    assert _plan(10.0, 10.005, True, None, 2e-4) == (0.005, False)   # a tick 5 ms away
    assert _plan(10.0, 10.00004, True, None, 2e-4) == (2e-4, False)  # 40 µs away
    assert _plan(10.0, 99.0, True, None, 2e-4) == (MAX_SLEEP_WALL_S, False)
    assert _plan(10.0, 9.999, True, None, 2e-4) == (None, False)     # a tick is late
    assert _plan(10.0, 10.005, False, None, 2e-4) == (None, False)   # ticks owed


def test_queued_frames_leave_before_a_sleep_that_would_end_past_their_hold():
    # The next tick is 0.3 ms away and the frames may wait 0.5 ms more, but the sleep
    # is at least 2 ms: they leave first (checking the tick's due time kept them 2 ms).
    assert _plan(10.0, 10.0003, True, 10.0005, 0.002) == (0.002, True)
    # A sleep that ends before the hold: they wait for the frames of the next pass.
    assert _plan(10.0, 10.0003, True, 10.003, 2e-4) == (3e-4, False)
    # The hold is over: they leave, whether or not the loop sleeps.
    assert _plan(10.0, 9.999, True, 9.9995, 2e-4) == (None, True)
    assert _plan(10.0, 10.001, True, 10.0, 2e-4) == (0.001, True)
    # Nothing queued: nothing to flush.
    assert _plan(10.0, 10.001, True, None, 2e-4) == (0.001, False)
