"""How the vehicle packs its frames into datagrams (sim/mavlink/server.py, issue #4).

Frames made close together in wall time share a datagram (``OUTPUT_HOLD_WALL_S``), which
is what lets the vehicle serve its streams at high speed-ups; at real time a tick takes
longer than the hold, so nothing may wait for the next tick: every datagram carries the
frames of one loop pass. Read with a plain socket, as the bytes arrive.
"""

from __future__ import annotations

import socket
import statistics
import time

from pymavlink.dialects.v20 import common as m
from sitl import start_vehicle


def _stamp_ms(msg) -> float | None:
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
