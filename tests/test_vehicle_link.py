"""How much the bridge reads per poll (bridge/vehicle_link.py): telemetry waiting on the
socket never holds up the setpoint stream for longer than the caller allows.

Real UDP on 127.0.0.1: a socket plays the vehicle and queues telemetry before each poll.
"""

from __future__ import annotations

import select
import socket
import time
import types

import pytest
from pymavlink.dialects.v20 import common as m

import bridge.transport as transport
from bridge.sitl_process import free_udp_port
from bridge.vehicle_link import VehicleLink

pytestmark = pytest.mark.realtime  # against the wall clock (tests/conftest.py)


def _queue_attitudes(port: int, n: int, link: VehicleLink, per_datagram: int = 1) -> None:
    """Send ``n`` ATTITUDE frames from system 1/1, ``per_datagram`` to a datagram (as the
    vehicle packs them), and wait until they are readable."""
    mav = m.MAVLink(None, srcSystem=1, srcComponent=1)
    frames = [m.MAVLink_attitude_message(1000 + k, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0).pack(mav)
              for k in range(n)]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for i in range(0, n, per_datagram):
            s.sendto(b"".join(frames[i:i + per_datagram]), ("127.0.0.1", port))
    assert select.select([link.transport.conn.fd], [], [], 5.0)[0], "nothing arrived"


def test_a_poll_with_no_time_left_reads_one_message_and_returns():
    port = free_udp_port()
    link = VehicleLink(f"udpin:127.0.0.1:{port}", target_system=1)
    try:
        _queue_attitudes(port, 10, link)
        assert link.poll(0.0) == 1           # a setpoint is due now: one message, no more
        assert link.poll(5.0, max_messages=4) == 4   # time left: up to max_messages
        assert link.poll(5.0) == 5           # the rest, without waiting for more
        assert link.received == 10
        assert link.clock.last_stamp_s == 1.009
    finally:
        link.close()


def test_frames_left_in_a_read_datagram_are_read_without_waiting(monkeypatch):
    port = free_udp_port()
    link = VehicleLink(f"udpin:127.0.0.1:{port}", target_system=1)
    waits = []

    def spy_select(rlist, wlist, xlist, timeout):
        waits.append(timeout)
        return select.select(rlist, wlist, xlist, timeout)

    monkeypatch.setattr(transport, "select", types.SimpleNamespace(select=spy_select))
    try:
        _queue_attitudes(port, 10, link, per_datagram=10)   # one datagram, ten frames
        assert link.poll(0.0) == 1
        # The other nine wait in pymavlink's buffer, where select() cannot see them: the
        # next poll reads them at once instead of waiting for another datagram.
        assert link.poll(5.0) == 9 and waits == []
        assert link.poll(0.01) == 0 and waits == [0.01]   # all read: now it waits
        assert link.clock.last_stamp_s == 1.009
    finally:
        link.close()


def test_telemetry_read_late_is_timed_by_its_arrival_not_its_reading():
    """A bridge short of CPU reads telemetry late. Stamped with the time of reading,
    every stamp would look as late as the backlog, and the vehicle clock estimate (and
    every setpoint indexed by it) would fall behind by the backlog times the speed-up.
    The kernel's arrival stamp keeps the clock right, and the backlog is measured."""
    port = free_udp_port()
    link = VehicleLink(f"udpin:127.0.0.1:{port}", target_system=1)
    mav = m.MAVLink(None, srcSystem=1, srcComponent=1)
    try:
        assert link.transport._timestamps, "no kernel receive stamps on this platform"
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            t0 = time.monotonic()
            for _ in range(20):   # a 1x vehicle whose clock reads 100 s + wall since t0
                stamp_ms = int(1000 * (100.0 + time.monotonic() - t0))
                s.sendto(m.MAVLink_attitude_message(stamp_ms, 0, 0, 0, 0, 0, 0).pack(mav),
                         ("127.0.0.1", port))
        time.sleep(0.3)   # the bridge descheduled: the frames wait in the socket
        while link.poll(0.0, max_messages=100):
            pass
        truth = 100.0 + time.monotonic() - t0
        assert link.received == 20
        assert abs(link.clock.now() - truth) < 0.005, link.clock.now() - truth
        assert link.max_backlog_s >= 0.3
    finally:
        link.close()
