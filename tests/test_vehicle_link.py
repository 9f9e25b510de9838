"""How much the bridge reads per poll (bridge/vehicle_link.py): telemetry waiting on the
socket never holds up the setpoint stream for longer than the caller allows.

Real UDP on 127.0.0.1: a socket plays the vehicle and queues telemetry before each poll.
"""

from __future__ import annotations

import select
import socket

from pymavlink.dialects.v20 import common as m

from bridge.sitl_process import free_udp_port
from bridge.vehicle_link import VehicleLink


def _queue_attitudes(port: int, n: int, link: VehicleLink) -> None:
    """Send ``n`` ATTITUDE datagrams from system 1/1 and wait until they are readable."""
    mav = m.MAVLink(None, srcSystem=1, srcComponent=1)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for k in range(n):
            s.sendto(m.MAVLink_attitude_message(1000 + k, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
                     .pack(mav), ("127.0.0.1", port))
    assert select.select([link.conn.fd], [], [], 5.0)[0], "nothing arrived"


def test_a_poll_with_no_time_left_reads_one_message_and_returns():
    port = free_udp_port()
    link = VehicleLink(f"udpin:127.0.0.1:{port}")
    try:
        _queue_attitudes(port, 10, link)
        assert link.poll(0.0) == 1           # a setpoint is due now: one message, no more
        assert link.poll(5.0, max_messages=4) == 4   # time left: up to max_messages
        assert link.poll(5.0) == 5           # the rest, without waiting for more
        assert link.received == 10
        assert link.clock.last_stamp_s == 1.009
    finally:
        link.conn.close()
