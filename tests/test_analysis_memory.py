"""What keeps ``mintime analyze``'s memory from growing with the log: time series drawn
thinned to the figure's pixels (``plots.thin``), and no channel kept once the figures are
computed unless every channel is exported (``RecoveredLog.release``)."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from tools.analysis import heap
from tools.analysis.plots import MAX_POINTS, thin
from tools.analysis.summary import analyze
from tools.analysis.topic import PayloadsNotKept


def test_a_short_series_is_drawn_as_it_is():
    x = np.arange(100.0)
    y = np.sin(x)
    tx, ty = thin(x, y)
    assert np.array_equal(tx, x) and np.array_equal(ty, y)


def test_a_long_series_keeps_every_run_s_extremes_in_order():
    rng = np.random.default_rng(3)
    n = 100_003
    x = np.linspace(0.0, 1000.0, n)
    y = rng.normal(size=n)
    y[54_321] = 40.0    # a spike
    y[7] = -40.0        # and a dip
    tx, ty = thin(x, y)
    assert len(tx) <= MAX_POINTS and np.all(np.diff(tx) > 0)
    assert 40.0 in ty and -40.0 in ty
    assert ty.max() == y.max() and ty.min() == y.min()
    # every kept sample is one of the series' own
    idx = np.searchsorted(x, tx)
    assert np.array_equal(x[idx], tx) and np.array_equal(y[idx], ty)


def test_a_gap_stays_a_gap():
    n = 50_000
    x = np.arange(float(n))
    y = np.ones(n)
    y[20_000:30_000] = np.nan   # many runs of nothing but NaN
    tx, ty = thin(x, y)
    gap = np.isnan(ty)
    assert gap.any() and tx[gap].min() >= 20_000 and tx[gap].max() < 30_000
    assert not math.isnan(ty[0]) and not math.isnan(ty[-1])


def test_the_channels_are_let_go_once_the_figures_are_computed(lockstep_log):
    """The series stay (what plots and reports draw); a channel read afterwards says it
    was let go. Asked to keep every channel (``--csv``), they are all there."""
    a = analyze(lockstep_log)
    assert a.data.truth is not None and len(a.data.truth) > 100
    topic = a.data.log.topics["/mavlink/in/SIM_STATE"]
    for read in (len, lambda t: next(t.rows())):
        with pytest.raises(PayloadsNotKept, match="SIM_STATE"):
            read(topic)
    kept = analyze(lockstep_log, every_channel=True)
    sim_state = kept.data.log.topic("/mavlink/in/SIM_STATE")
    assert len(sim_state) > 100 and next(sim_state.rows())["_src"] == [1, 1]
    assert kept.result["tracking_rms_m"] == a.result["tracking_rms_m"]


def _rss_kb() -> int:
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmRSS:"))


@pytest.mark.skipif(not heap._malloc_trim(), reason="the C library has no malloc_trim")
def test_what_was_let_go_goes_back_to_the_system():
    """Freed blocks (each too big for Python's own small-object arenas) between blocks
    still alive, as a read log's leave them, stay in the process until ``give_back``
    returns their pages: what the figures after the analysis grow into instead of on
    top of."""
    blocks = [bytes(1024) + bytes([k % 256]) for k in range(60_000)]   # ~60 MB
    alive = blocks[::64] + [blocks[-1]]   # one in 64 KB, and the heap's top: no page trims
    del blocks
    freed = _rss_kb()
    assert heap.give_back()
    assert _rss_kb() < freed - 30_000, (freed, _rss_kb())
    assert len(alive) > 900


# --- a tlog's channels as typed columns (field_columns), its stamps packed (delta_column)


def _odometry(**changes):
    """An ODOMETRY as pymavlink decodes it off the wire (its fields' own types)."""
    from pymavlink.dialects.v20 import common as m

    values = dict(time_usec=123_456_789, frame_id=1, child_frame_id=8, x=1.5, y=-2.25,
                  z=0.1, q=[1.0, 0.0, 0.0, 0.0], vx=0.5, vy=0.25, vz=-0.125, rollspeed=0.0,
                  pitchspeed=0.0, yawspeed=0.0, pose_covariance=[0.01 * k for k in range(21)],
                  velocity_covariance=[0.02 * k for k in range(21)])
    values.update(changes)
    mav = m.MAVLink(None, srcSystem=1, srcComponent=1)
    frame = m.MAVLink_odometry_message(**values).pack(mav)
    return m.MAVLink(None).decode(bytearray(frame))


def test_typed_columns_give_what_the_json_gives_to_the_bit():
    """The same messages kept as the bridge's JSON and as typed columns: every column and
    value alike, NaN and ±inf as JSON's null, a field the message has not as missing,
    and a column that was not kept refused by name."""
    from bridge.schemas import mavlink_json
    from tools.analysis.topic import Topic

    msgs = [_odometry(), _odometry(x=math.inf, y=math.nan, time_usec=2**63 + 12345),
            _odometry(pose_covariance=[-math.inf] + [1e-30] * 20, vz=3.4028234663852886e38)]
    spec = ("time_usec", "x", "y", "vz", "frame_id", "no_such_field",
            ("pose_covariance", 21, (0, 6, 20)), ("q", 4), ("q", 3))
    as_json = Topic("/mavlink/in/ODOMETRY", "", "json")
    as_columns = Topic("/mavlink/in/ODOMETRY", "", "json", fields=spec)
    for k, msg in enumerate(msgs):
        for t in (as_json, as_columns):
            t.append(k, k, k, mavlink_json(msg), (1, (1, 1), msg.get_seq()), msg)
    for t in (as_json, as_columns):
        t.finish()
    a, b = as_json.columns(*spec), as_columns.columns(*spec)
    assert a.shape == b.shape == (3, 16)
    assert np.array_equal(a, b, equal_nan=True)
    assert np.isnan(b[1, 1:3]).all() and np.isnan(b[:, 5]).all() and np.isnan(b[:, 13:]).all()
    assert b[1, 0] == float(2**63 + 12345) and np.isnan(b[2, 6])
    for name in ("x", "y", "time_usec", "frame_id", "no_such_field"):
        assert as_columns.values(name) == as_json.values(name), name
    assert as_columns.values("x")[1] is None
    assert as_columns.fields.nbytes < as_json.payloads.nbytes
    with pytest.raises(PayloadsNotKept, match="'z'"):
        as_columns.columns("x", "z")
    with pytest.raises(PayloadsNotKept, match="'vx'"):
        as_columns.values("vx")
    with pytest.raises(PayloadsNotKept, match="ODOMETRY"):
        next(as_columns.rows())


@pytest.mark.parametrize("values", [
    [], [7], [1_700_000_000_000_000_000 + 20_000_000 * k for k in range(1000)],
    [5, 3, 2**31 + 9, -4, 0],                     # steps past int16, back and forth
    [0, 2**62, -(2**62), 2**63 - 1, -(2**63)],    # steps past int32: kept as they are
    [2**63 - 1, -(2**63)]])                       # a step that wraps
def test_a_packed_column_comes_back_exactly(values):
    from tools.analysis.delta_column import DeltaColumn

    a = np.array(values, np.int64)
    packed = DeltaColumn(a)
    assert len(packed) == len(a) and np.array_equal(packed.array(), a)
    assert packed.array().dtype == np.int64
    if len(values) == 1000:   # a 50 Hz channel's stamps: their steps in int32
        assert packed.nbytes == 999 * 4


@pytest.fixture(scope="module")
def lockstep_tlog(tmp_path_factory):
    """fast_2d flown in lockstep, recorded as a ground station's tlog."""
    from tools.lockstep_tlog import record_tlog

    tlog = tmp_path_factory.mktemp("tlog") / "flight.tlog"
    assert record_tlog(tlog, "fast_2d").message == "flight complete"
    return tlog


@pytest.mark.slow
def test_a_tlog_keeps_only_the_fields_its_figures_read_and_gives_the_same_figures(
        lockstep_tlog):
    """A lockstep flight recorded as a ground station's tlog: analysed keeping only the
    fields the figures read, as typed columns, it gives the figures of the analysis that
    keeps every channel's JSON, to the last digit, in a fraction of the memory."""
    from tools.analysis.flight_data import CHANNELS, FIELDS
    from tools.analysis.summary import _json_safe
    from tools.analysis.tlog_reader import read_tlog

    tlog = lockstep_tlog
    lean, full = analyze(tlog), analyze(tlog, every_channel=True)
    assert lean.result["format"] == "tlog"
    assert _json_safe(lean.result) == _json_safe(full.result)
    assert lean.result["estimation_rms_m"] is not None and lean.result["tracking_rms_m"]
    typed = read_tlog(tlog, CHANNELS.__contains__, FIELDS)
    as_json = read_tlog(tlog, CHANNELS.__contains__)
    for name in FIELDS:
        if name in typed.topics:
            t, j = typed.topics[name], as_json.topics[name]
            assert t.payloads is None and len(t) == len(j) > 100, name
            assert t.fields.nbytes < j.payloads.nbytes / 2, name
    assert set(FIELDS) & set(typed.topics) >= {"/mavlink/in/SIM_STATE",
                                               "/mavlink/in/ODOMETRY",
                                               "/mavlink/out/SET_POSITION_TARGET_LOCAL_NED"}


@pytest.mark.slow
def test_a_tlog_s_csv_is_written_as_it_is_read_and_is_the_csv_of_every_channel_kept(
        lockstep_tlog, tmp_path):
    """``mintime analyze --csv`` of a tlog writes each channel's CSV as the file is read,
    keeping none of them: the same files, byte for byte, as ``write_csv`` of the analysis
    that keeps every channel, and the same figures."""
    from tools.analysis.csv_export import write_csv

    kept = analyze(lockstep_tlog, every_channel=True)
    expected = write_csv(kept.data, tmp_path / "kept")
    proc = subprocess.run([sys.executable, "-m", "tools.cli", "analyze", str(lockstep_tlog),
                           "--json", "--csv", str(tmp_path / "streamed")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    streamed = sorted((tmp_path / "streamed").iterdir())
    assert [p.name for p in streamed] == sorted(p.name for p in expected)
    assert len(streamed) > 20 and (tmp_path / "streamed" / "mavlink_in_SIM_STATE.csv").exists()
    for path in streamed:
        assert path.read_bytes() == (tmp_path / "kept" / path.name).read_bytes(), path.name
    assert json.loads(proc.stdout)["tracking_rms_m"] == kept.result["tracking_rms_m"]


def test_a_streamed_channel_whose_rows_change_shape_is_written_again_in_two_passes(
        tmp_path):
    """A row with a column the first had not: the streamed file is dropped and the
    channel written from a read that keeps it, as ``write_csv`` writes such a channel."""
    from tools.analysis.csv_export import StreamedCsv, _channel_csv, write_reshaped
    from tools.analysis.log_reader import RecoveredLog
    from tools.analysis.topic import Topic

    rows = [{"a": 1, "b": [1.5, None]}, {"a": 2}, {"a": 3, "c": "x"}, {"a": 4, "b": [2, 3]}]
    sink = StreamedCsv(tmp_path / "streamed")
    topic = Topic("/bridge/odd", "", "json")
    steady = Topic("/mavlink/in/HEARTBEAT", "", "json")
    for k, row in enumerate(rows):
        sink("/bridge/odd", 10 * k, 5 * k, row)
        sink("/mavlink/in/HEARTBEAT", 10 * k, 5 * k, {"type": k, "_src": [1, 1]})
        topic.append(10 * k, 5 * k, k, json.dumps(row).encode())
        steady.append(10 * k, 5 * k, k, json.dumps({"type": k, "_src": [1, 1]}).encode())
    topic.finish()
    steady.finish()
    assert sink.reshaped == {"/bridge/odd"}
    assert [p.name for p in sink.close()] == ["mavlink_in_HEARTBEAT.csv"]
    log = RecoveredLog(tmp_path, {"/bridge/odd": topic}, {}, True, None, 0, 0, 4)
    assert [p.name for p in write_reshaped(log, sink)] == ["bridge_odd.csv"]
    _channel_csv(topic, tmp_path / "odd.csv", one_pass=False)
    _channel_csv(steady, tmp_path / "hb.csv", one_pass=True)
    assert (tmp_path / "streamed" / "bridge_odd.csv").read_text() == \
        (tmp_path / "odd.csv").read_text()
    assert "c" in (tmp_path / "odd.csv").read_text().splitlines()[0]
    assert (tmp_path / "streamed" / "mavlink_in_HEARTBEAT.csv").read_text() == \
        (tmp_path / "hb.csv").read_text()


def test_mavutil_is_imported_without_the_dialects_nothing_reads():
    """``import_mavutil`` (the bridge's, a tlog's reader's): MAVLink 2, no ``all``
    dialect loaded, the environment as it was; a dialect the environment names is kept."""
    code = ("import os, sys; from planner.mavlink_dialect import import_mavutil; "
            "u = import_mavutil(); "
            "print(u.current_dialect, u.mavlink20(), os.environ.get('MAVLINK_DIALECT'), "
            "sorted(m for m in sys.modules if m.endswith('.all'))); "
            "import pymavlink.dialects.v10.all")
    env = {k: v for k, v in os.environ.items() if k not in ("MAVLINK_DIALECT", "MAVLINK20")}
    plain = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           env=env, timeout=60, check=True)
    assert plain.stdout.split() == ["common", "True", "None", "[]"]
    asked = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           env={**env, "MAVLINK_DIALECT": "minimal"}, timeout=60, check=True)
    assert asked.stdout.split()[:3] == ["minimal", "True", "minimal"]


@pytest.mark.skipif(not heap._malloc_trim(), reason="the C library is not glibc")
def test_large_blocks_freed_leave_no_holes():
    """After a large block is freed, glibc would put the next ones on its heap, where
    freeing them leaves their pages in the process; with ``map_large_blocks`` each is
    mapped on its own and its pages go back when it goes (a child process: the setting
    is the whole process's)."""
    code = ("import sys; from tools.analysis import heap; "
            "heap.map_large_blocks() if sys.argv[1] == 'mapped' else None; "
            "rss = lambda: next(int(l.split()[1]) for l in open('/proc/self/status') "
            "if l.startswith('VmRSS:')); "
            "big = bytearray(8 << 20); del big; "         # raises glibc's threshold to 8 MB
            "blocks = [bytearray(200_000) for _ in range(200)]; "   # 40 MB
            "keep = bytearray(1000); before = rss(); del blocks; "
            "print(before - rss())")
    freed = {how: int(subprocess.run([sys.executable, "-c", code, how], capture_output=True,
                                     text=True, timeout=60, check=True).stdout)
             for how in ("mapped", "heap")}
    assert freed["mapped"] > 35_000, freed      # KB: the 40 MB went back
    assert freed["heap"] < 5_000, freed         # without it they stayed


def test_a_channel_whose_file_cannot_be_opened_while_streaming_is_written_after(
        tmp_path, monkeypatch):
    """Too many files open at once (a tlog of hundreds of message types, a low limit): the
    channel is not lost, it is written from the second read with the reshaped ones."""
    import errno

    from tools.analysis import csv_export
    from tools.analysis.log_reader import RecoveredLog
    from tools.analysis.topic import Topic

    real_open = open
    limited = True

    def one_file_at_a_time(path, *args, **kwargs):
        if limited and "HEARTBEAT" in str(path):
            raise OSError(errno.EMFILE, "Too many open files")
        return real_open(path, *args, **kwargs)

    monkeypatch.setattr(csv_export, "open", one_file_at_a_time, raising=False)
    sink = csv_export.StreamedCsv(tmp_path)
    heartbeat = Topic("/mavlink/in/HEARTBEAT", "", "json")
    for k in range(3):
        sink("/mavlink/in/ATTITUDE", k, k, {"roll": 0.5 * k})
        sink("/mavlink/in/HEARTBEAT", k, k, {"type": k})
        heartbeat.append(k, k, k, json.dumps({"type": k}).encode())
    heartbeat.finish()
    assert [p.name for p in sink.close()] == ["mavlink_in_ATTITUDE.csv"]
    assert sink.reshaped == {"/mavlink/in/HEARTBEAT"}
    limited = False
    log = RecoveredLog(tmp_path, {"/mavlink/in/HEARTBEAT": heartbeat}, {}, True, None, 0, 0, 3)
    assert [p.name for p in csv_export.write_reshaped(log, sink)] == ["mavlink_in_HEARTBEAT.csv"]
    assert (tmp_path / "mavlink_in_HEARTBEAT.csv").read_text().splitlines() == [
        "log_time_ns,publish_time_ns,type", "0,0,0", "1,1,1", "2,2,2"]
