"""A log that holds another vehicle's telemetry is analysed as the vehicle flown.

PX4 SITL instances above 9 all send their onboard link to UDP 14549, so a bridge flying
instance 9 hears every other instance running on the machine; the bridge logs all of it
(nothing heard is lost), and the analysis must take only the flown vehicle's messages:
the system the bridge addressed its setpoints to.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from tools.analysis.summary import analyze

ROOT = Path(__file__).resolve().parents[1]
MCAP = ROOT / "tests" / "data" / "px4_sitl" / "flight.mcap"
#: the figures that move when another vehicle's estimate and modes are taken for ours
FIGURES = ("tracking_rms_m", "tracking_max_m", "vertical_rms_m", "heading_rms_deg",
           "estimate_tracking_rms_m", "setpoint_tracking_rms_m", "flown_time_s")


def _with_another_vehicle(src: Path, dst: Path, other: int) -> int:
    """Copy ``src`` to ``dst``, and after each of the vehicle's LOCAL_POSITION_NED,
    ATTITUDE and HEARTBEAT messages add one from system ``other`` 40 m away, heading
    the other way, disarmed: what a second PX4 on the same port sends. The count added."""
    added = 0
    with open(src, "rb") as f_in, open(dst, "wb") as f_out:
        reader, writer = make_reader(f_in), Writer(f_out)
        writer.start(profile="", library="test")
        schemas, channels = {}, {}
        for schema, channel, msg in reader.iter_messages(log_time_order=False):
            if schema is not None and schema.id not in schemas:
                schemas[schema.id] = writer.register_schema(schema.name, schema.encoding,
                                                            schema.data)
            if channel.id not in channels:
                channels[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding,
                    schemas.get(channel.schema_id, 0), channel.metadata)
            writer.add_message(channels[channel.id], msg.log_time, msg.data,
                               msg.publish_time, msg.sequence)
            kind = channel.topic.rsplit("/", 1)[-1]
            if not channel.topic.startswith("/mavlink/in/") or \
                    kind not in ("LOCAL_POSITION_NED", "ATTITUDE", "HEARTBEAT"):
                continue
            doc = json.loads(msg.data)
            if doc.get("_src", [0])[0] == other:
                continue
            if kind == "LOCAL_POSITION_NED":
                doc.update(x=doc["x"] + 40.0, y=doc["y"] - 40.0, z=doc["z"] + 5.0)
            elif kind == "ATTITUDE":
                doc.update(yaw=-doc["yaw"], roll=0.3)
            else:
                doc.update(base_mode=doc["base_mode"] & ~128, custom_mode=0)
            doc["_src"] = [other, 1]
            writer.add_message(channels[channel.id], msg.log_time + 1,
                               json.dumps(doc).encode(), msg.publish_time, msg.sequence)
            added += 1
        writer.finish()
    return added


def test_another_vehicles_telemetry_in_the_log_changes_no_figure(tmp_path):
    clean = analyze(MCAP).result
    mixed_path = tmp_path / "two_vehicles.mcap"
    added = _with_another_vehicle(MCAP, mixed_path, other=22)
    assert added > 1000
    mixed = analyze(mixed_path).result
    for key in FIGURES:
        assert mixed[key] == pytest.approx(clean[key], rel=1e-12, abs=1e-12), key
    assert [e["text"] for e in mixed["timeline"]] == [e["text"] for e in clean["timeline"]]
    note = next(n for n in mixed["reader_notes"] if "other systems" in n)
    assert f"system 22: {added} messages" in note
    assert "the flight is system" in note
