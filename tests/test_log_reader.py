"""The columnar log reader (``tools.analysis.log_reader``, ``topic``, ``payload_store``):
times as arrays, payloads compressed and decoded on each read into columns; a cut file
still recovers its complete chunks; a payload that is not JSON is missing values."""

from __future__ import annotations

import math

import numpy as np
import orjson
import pytest
from log_messages import log_messages
from mcap.writer import CompressionType, Writer

from tools.analysis.log_reader import PayloadsNotKept, read_log
from tools.analysis.payload_store import BLOCK_BYTES


def _write(path, channels: dict[str, list[bytes]], chunk_size: int = 4096) -> None:
    """An MCAP log like the bridge's: JSON channels, zstd chunks, messages interleaved
    and numbered in write order, publish time = log time + 7."""
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        w.start("x-jsonschema", "mintime")
        sid = w.register_schema("any", "jsonschema", b"{}")
        ids = {name: w.register_channel(name, "json", sid) for name in channels}
        seq = 0
        for k in range(max(len(v) for v in channels.values())):
            for name, payloads in channels.items():
                if k < len(payloads):
                    w.add_message(ids[name], log_time=1000 * seq, data=payloads[k],
                                  publish_time=1000 * seq + 7, sequence=seq)
                    seq += 1
        w.finish()


def _telemetry(n: int) -> dict[str, list[bytes]]:
    pos = [orjson.dumps({"time_boot_ms": 20 * k, "x": 0.1 * k, "y": -0.2 * k, "z": -2.5,
                         "_src": [1, 1], "_seq": k % 256}) for k in range(n)]
    odo = [orjson.dumps({"time_usec": 20_000 * k, "pose_covariance": [0.01 * k] * 21,
                         "_src": [1, 1], "_seq": (k + 7) % 256}) for k in range(n)]
    sent = [orjson.dumps({"time_boot_ms": 20 * k, "target_system": 1, "_src": [1, 191],
                          "_seq": k % 256}) for k in range(n)]
    return {"/mavlink/in/LOCAL_POSITION_NED": pos, "/mavlink/in/ODOMETRY": odo,
            "/mavlink/out/SET_POSITION_TARGET_LOCAL_NED": sent}


def test_channels_as_arrays_read_twice_the_same(tmp_path):
    path = tmp_path / "flight.mcap"
    channels = _telemetry(3000)   # several payload blocks per channel
    _write(path, channels)
    log = read_log(path)
    assert log.complete and log.messages == 9000
    expected = log_messages(path)
    for name, payloads in channels.items():
        t = log.topics[name]
        assert t.log_ns.dtype == np.int64 and len(t) == len(payloads)
        assert t.log_ns.tolist() == [m[0] for m in expected[name]]
        assert t.publish_ns.tolist() == [m[1] for m in expected[name]]
        assert list(t.raw()) == payloads
        assert t.decoded() == [orjson.loads(p) for p in payloads]
    assert sum(len(p) for p in channels["/mavlink/in/ODOMETRY"]) > 3 * BLOCK_BYTES
    lp = log.topics["/mavlink/in/LOCAL_POSITION_NED"]
    first = lp.columns("time_boot_ms", "x", "y", "z")
    again = lp.columns("time_boot_ms", "x", "y", "z")
    assert first.shape == (3000, 4) and np.array_equal(first, again)
    assert first[10].tolist() == [200.0, 0.1 * 10, -0.2 * 10, -2.5]
    cov = log.topics["/mavlink/in/ODOMETRY"].columns("time_usec", ("pose_covariance", 21))
    assert cov.shape == (3000, 22) and cov[5, 1:].tolist() == [0.01 * 5] * 21
    # the vehicle's MAVLink channels carry their sources without a payload read
    src = lp.sources
    assert src.source_is((1, 1)).all() and not src.source_is((1, 191)).any()
    assert src.seq[:3].tolist() == [0, 1, 2] and src.named_in((1, 0)).all()


def test_a_channel_not_kept_costs_its_times_only(tmp_path):
    path = tmp_path / "flight.mcap"
    _write(path, _telemetry(200))
    log = read_log(path, keep=lambda name: name.startswith("/mavlink/out/"))
    od = log.topics["/mavlink/in/ODOMETRY"]
    assert od.payloads is None and len(od) == 200 and od.sources.source_is((1, 1)).all()
    with pytest.raises(PayloadsNotKept):
        od.columns("time_usec")
    assert len(log.topics["/mavlink/out/SET_POSITION_TARGET_LOCAL_NED"].decoded()) == 200


def test_a_payload_that_is_not_json_is_missing_values(tmp_path):
    path = tmp_path / "flight.mcap"
    payloads = [b'{"x": 1.5, "n": 3, "flag": true, "q": [1, 2, 3, 4]}', b"not json {",
                b"[1, 2]", b'{"x": "1.5", "q": [1, 2]}', b"\xff\xfe"]
    _write(path, {"/mavlink/in/ATTITUDE": payloads})
    t = read_log(path).topics["/mavlink/in/ATTITUDE"]
    assert t.decoded() == [orjson.loads(payloads[0]), {}, {"value": [1, 2]},
                           {"x": "1.5", "q": [1, 2]}, {}]
    cols = t.columns("x", "n", "flag", ("q", 4))
    assert cols[0].tolist()[:2] == [1.5, 3.0] and math.isnan(cols[0, 2])
    assert cols[0, 3:].tolist() == [1.0, 2.0, 3.0, 4.0]
    assert np.isnan(cols[1:]).all()   # not JSON, not an object, a string, a short list
    # a source nobody can tell is (0, 0), and counts as the vehicle's only if it is (0, 0)
    assert t.sources.source_is((0, 0)).all() and (t.sources.seq == -1).all()


def test_a_cut_log_recovers_its_complete_chunks(tmp_path):
    path = tmp_path / "flight.mcap"
    _write(path, _telemetry(1500))
    whole = read_log(path)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    for at in (len(data) // 3, len(data) // 2 + 5, len(data) - 200):   # the last: in
        cut.write_bytes(data[:at])                                       # the summary
        log = read_log(cut)
        assert not log.complete and "ends inside a record" in log.stopped_at
        assert 0 < log.messages <= whole.messages and log.bytes_read <= at
        assert (log.messages < whole.messages) == (at < len(data) - 200)
        for name, t in log.topics.items():
            full = whole.topics[name]
            k = len(t)
            assert t.log_ns.tolist() == full.log_ns[:k].tolist()
            assert t.sequence.tolist() == full.sequence[:k].tolist()
            assert list(t.raw()) == list(full.raw())[:k]
            assert np.array_equal(t.columns("time_boot_ms"), full.columns("time_boot_ms")[:k],
                                  equal_nan=True)


def test_other_systems_are_left_out_by_source(tmp_path):
    """What ``flight_data`` filters by and ``metrics.link`` counts: a source in any form
    JSON allows compares as the decoded pair would."""
    from tools.analysis.topic import Sources

    s = Sources()
    for named, src in ((1, (1, 1)), (2, (2, 1)), (-1, (0, 0)), (1, (1.0, True)),
                       (1, ("1", 1)), (10 ** 30, (10 ** 30, 1))):
        s.append(named, src, 5)
    s.finish()
    assert s.source_is((1, 1)).tolist() == [True, False, False, True, False, False]
    assert s.source_is(("1", 1)).tolist() == [False, False, False, False, True, False]
    assert s.named_in((1, 0)).tolist() == [True, False, True, True, True, False]
    s.select(np.array([False, True, True, True, True, True]))
    assert s.source_is((10 ** 30, 1)).tolist() == [False, False, False, False, True]
    assert s.named_in((10 ** 30,)).tolist() == [False, True, False, False, True]


def test_a_channel_whose_rows_grow_a_field_gets_every_column_in_its_csv(tmp_path):
    """The CSV is written as the rows are decoded; a row with a field the first lacked
    has the channel written again, with the column, empty where a row has none."""
    from tools.analysis.csv_export import write_csv
    from tools.analysis.flight_data import FlightData

    path = tmp_path / "flight.mcap"
    _write(path, {"/bridge/events": [b'{"level": 2}', b'{"level": 3, "text": "a,b"}',
                                     b'{"level": 4}'],
                  "/plan/execution": [b'{"t0_vehicle_s": 1.5, "offset_ne_m": [0, 1]}']})
    write_csv(FlightData(read_log(path)), tmp_path / "csv")
    assert (tmp_path / "csv" / "bridge_events.csv").read_text().splitlines() == [
        "log_time_ns,publish_time_ns,level,text", "0,7,2,", '2000,2007,3,"a,b"', "3000,3007,4,"]
    assert (tmp_path / "csv" / "plan_execution.csv").read_text().splitlines() == [
        "log_time_ns,publish_time_ns,t0_vehicle_s,offset_ne_m[0],offset_ne_m[1]",
        "1000,1007,1.5,0,1"]
