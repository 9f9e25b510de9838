"""Thousands of malformed datagrams of every kind: the vehicle drops and counts them,
and still answers and flies. Real UDP on 127.0.0.1, real MAVLink bytes."""

from __future__ import annotations

import math
import random
import struct

import pytest
from pymavlink.dialects.v20 import common as m
from sitl import HOLD, Client, start_vehicle, wait_ready

pytestmark = pytest.mark.realtime  # against the wall clock (tests/conftest.py)


def _frames(n: int) -> list[bytes]:
    """Valid MAVLink 2 frames from a GCS (245/190), of a few kinds."""
    mav = m.MAVLink(None, srcSystem=245, srcComponent=190)
    out = []
    for i in range(n):
        msg = [m.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3),
               m.MAVLink_param_request_read_message(1, 1, b"MIS_TAKEOFF_ALT", -1),
               m.MAVLink_command_long_message(1, 1, 31000, 0, *([math.nan] * 7)),
               m.MAVLink_ping_message(i, i, 0, 0)][i % 4]
        out.append(msg.pack(mav))
        mav.seq = (mav.seq + 1) % 256
    return out


def _with_crc(frame: bytes, msg_id: int, crc_extra: int) -> bytes:
    """Re-stamp a MAVLink 2 frame with another message id and a matching CRC."""
    body = bytearray(frame[:-2])
    body[7:10] = struct.pack("<I", msg_id)[:3]
    crc = m.x25crc(body[1:])
    crc.accumulate(bytes([crc_extra]))
    return bytes(body) + struct.pack("<H", crc.crc)


@pytest.mark.slow
def test_malformed_input_is_dropped_counted_and_survived():
    v = start_vehicle(speedup=5.0, gcs=False)
    client = Client(v.api_client_port)
    try:
        client.heartbeat()
        sock, vehicle = client.conn.port, ("127.0.0.1", v.api_port)
        rng = random.Random(1234)
        good = _frames(400)
        sent = {}

        seq = [0]

        def sync() -> None:
            """PING and wait for the answer: everything sent before it was handled (UDP
            on loopback keeps order; pacing keeps the kernel from dropping any)."""
            seq[0] += 1
            client.conn.mav.ping_send(10_000 + seq[0], seq[0], 0, 0)
            assert client.wait("PING", 10, lambda p: p.seq == seq[0] % 2**32) is not None

        def send(kind: str, datagrams) -> None:
            for i, d in enumerate(datagrams):
                sock.sendto(d, vehicle)
                if i % 100 == 99:
                    sync()
            sync()
            sent[kind] = sent.get(kind, 0) + len(datagrams)

        send("garbage", [bytes(rng.choice([b for b in range(256) if b not in (0xFD, 0xFE)])
                               for _ in range(rng.randint(1, 300))) for _ in range(1500)])
        send("truncated", [f[:rng.randint(1, len(f) - 1)] for f in good * 3])
        send("bad_crc", [f[:-2] + bytes([f[-2] ^ 0xFF, f[-1]]) for f in good * 3])
        send("bad_incompat_flags", [f[:2] + bytes([0x02]) + f[3:] for f in good])
        send("unknown_msgid", [_with_crc(f, 42424, 0) for f in good])
        mav = m.MAVLink(None, srcSystem=245, srcComponent=190)
        bad_setpoints = []
        for i in range(1500):
            vals = [0.0] * 11
            vals[i % 11] = [math.nan, math.inf, -math.inf][i % 3]
            bad_setpoints.append(m.MAVLink_set_position_target_local_ned_message(
                0, 1, 1, 1, 0b010000000000 if i % 2 else 0, *vals).pack(mav))
        send("rejected_setpoint", bad_setpoints)
        # The odd ones ignore yaw (mask 1024): a NaN yaw there is not used, so not refused.
        must_reject = sum(1 for i in range(1500) if not (i % 2 and i % 11 == 9))
        send("junk_commands", [m.MAVLink_command_long_message(
            1, 1, m.MAV_CMD_DO_SET_MODE, 0, 1, 99, 99, 0, 0, 0, 0).pack(mav)
            for _ in range(200)])
        # Several frames in one datagram, garbage between them: the good ones still count.
        send("mixed", [good[0] + b"\x00\x01garbage" + good[2][:5] + good[1] for _ in range(200)])
        send("flood", good * 10)

        # Still alive: it answers, and its counters say what it dropped.
        ack = client.command(31000, timeout_s=10)
        assert ack is not None and ack.result == m.MAV_RESULT_UNSUPPORTED
        st = client.wait("SYS_STATUS", 10, lambda s: s.errors_count4 >= must_reject)
        assert st is not None
        assert st.errors_count1 >= 3900      # bad CRC + garbage + truncated
        assert st.errors_count2 >= 400       # unknown message ids
        assert st.errors_count4 == must_reject  # setpoints with non-finite used fields
        # ... and it still flies: arm, take off, hold at the takeoff altitude.
        wait_ready(client)
        assert client.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == m.MAV_RESULT_ACCEPTED
        assert client.command(m.MAV_CMD_NAV_TAKEOFF).result == m.MAV_RESULT_ACCEPTED
        assert client.mode(30, want=HOLD) is not None
        pos = client.wait("LOCAL_POSITION_NED", 5)
        assert all(math.isfinite(x) for x in (pos.x, pos.y, pos.z)) and abs(pos.z + 2.5) < 0.3
    finally:
        client.close()
        out = v.stop()
    # The summary it prints on the way out names the kinds it dropped.
    for kind in ("garbage", "bad_crc", "truncated", "unknown_msgid", "rejected_setpoint",
                 "bad_incompat_flags"):
        assert kind in out, (kind, out)
