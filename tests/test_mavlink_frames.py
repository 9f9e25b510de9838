"""The vehicle's own MAVLink 2 framing (``sim.mavlink.link.frame_v2``) is byte for byte
pymavlink's, and pymavlink parses it back (the encoder behind the UDP speed)."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as m

from sim.mavlink import telemetry
from sim.mavlink.link import frame_v2, mcrf4xx
from sim.mavlink.server import ServerConfig, VehicleServer
from sim.simulation import SimConfig, Simulation

pytestmark = pytest.mark.skipif(mcrf4xx is None, reason="no fastcrc: pymavlink packs")


@pytest.fixture(scope="module")
def messages():
    sim = Simulation(SimConfig(seed=1))
    with VehicleServer(sim, ServerConfig(api_port=0, api_remote_port=9, gcs=False)) as srv:
        for _ in range(3000):  # the EKF aligned, every stream has something to say
            sim.step()
        out = [b(srv) for b, _, _ in telemetry.STREAMS.values()]
        out += [b(srv) for b in telemetry.ON_REQUEST.values()]
    out += [m.MAVLink_heartbeat_message(0, 0, 0, 0, 0, 0),          # all-zero payload
            m.MAVLink_statustext_message(6, b""),                    # empty text
            m.MAVLink_statustext_message(4, b"x" * 50),
            m.MAVLink_command_ack_message(400, 0, 0, 0, 255, 190),   # extension fields
            m.MAVLink_param_value_message(b"MPC_XY_VEL_MAX", 1.5, 9, 120, 7)]
    return [msg for msg in out if msg is not None]


def test_frames_are_pymavlinks_byte_for_byte(messages):
    enc = m.MAVLink(None, srcSystem=1, srcComponent=1)
    assert len(messages) >= 20
    for msg in messages:
        for seq in (0, 1, 128, 255):
            enc.seq = seq
            assert frame_v2(msg, seq, 1, 1) == bytes(msg.pack(enc)), msg.get_type()
        assert frame_v2(msg, 3, 42, 191)[5:7] == bytes((42, 191))


def test_pymavlink_parses_the_frames_back(messages):
    parser = m.MAVLink(None)
    frames = [frame_v2(msg, k % 256, 1, 1) for k, msg in enumerate(messages)]
    got = parser.parse_buffer(b"".join(frames))  # CRCs checked
    assert [g.get_type() for g in got] == [msg.get_type() for msg in messages]
    assert [g.get_seq() for g in got] == [k % 256 for k in range(len(messages))]
    # The values survive (as float32 on the wire): re-framed, each is the same bytes.
    for k, (g, frame) in enumerate(zip(got, frames, strict=True)):
        assert frame_v2(g, k % 256, 1, 1) == frame, g.get_type()
