"""The bridge flying the simulator over real UDP, and the MCAP log read back."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections import Counter

import pytest
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from sitl import HOLD, Client, read_until

from bridge.sitl_process import start_sitl

pytestmark = [pytest.mark.slow, pytest.mark.alone]


def _read_complete(path):
    """Every message of a complete log: (topic, log_time, publish_time, data)."""
    out = []
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None
        for schema, channel, message in reader.iter_messages():
            out.append((channel.topic, message.log_time, message.publish_time, message.data,
                        schema.name))
    return out


def _read_streaming(path):
    """What a streaming reader recovers from a possibly truncated file."""
    from mcap.records import Channel, Message

    channels, out = {}, []
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f, skip_magic=False).records:
                if isinstance(record, Channel):
                    channels[record.id] = record.topic
                elif isinstance(record, Message):
                    out.append((channels.get(record.channel_id), record.log_time))
        except Exception:  # noqa: BLE001 - the truncated tail is expected to fail
            pass
    return out


def test_demo_end_to_end(demo_flight):
    summary, tmp_path = demo_flight.summary, demo_flight.out
    print({k: summary[k] for k in ("flown_time_s", "setpoint_rate_hz", "tracking_rms_m",
                                   "tracking_max_m", "estimation_rms_m")})
    assert abs(summary["flown_time_s"] - summary["planned_time_s"]) < 0.5
    assert summary["tracking_rms_m"] <= 0.05 and summary["tracking_max_m"] <= 0.15
    assert summary["estimation_rms_m"] < 0.05
    for png in ("path_2d.png", "path.png", "position.png", "estimation.png"):  # plan, flight
        assert (tmp_path / "plots" / png).read_bytes()[:4] == b"\x89PNG", png

    with open(tmp_path / "flight.mcap", "rb") as f:
        meta = {md.name: md.metadata for md in make_reader(f).iter_metadata()}["mintime"]
    # the demo's vehicle rides out a 0.5 s wall-clock hiccup at its speed-up
    # (bridge.sitl_process.offboard_loss_timeout_s)
    speedup = float(meta["speedup"])
    assert speedup > 1.0 and summary["exit_code"] == 0
    loss_t = max(1.0, 0.5 * speedup)
    assert float(meta["com_of_loss_t_s"]) == loss_t
    assert f"COM_OF_LOSS_T={loss_t:g}" in meta["vehicle"]

    msgs = _read_complete(tmp_path / "flight.mcap")
    counts = Counter(m[0] for m in msgs)
    for topic in ("/mavlink/in/HEARTBEAT", "/mavlink/in/ATTITUDE", "/mavlink/in/SIM_STATE",
                  "/mavlink/in/LOCAL_POSITION_NED", "/mavlink/in/COMMAND_ACK",
                  "/mavlink/out/SET_POSITION_TARGET_LOCAL_NED", "/mavlink/out/HEARTBEAT",
                  "/mavlink/out/COMMAND_LONG", "/plan/trajectory", "/plan/mission",
                  "/plan/path", "/vehicle/pose", "/vehicle/truth_pose", "/bridge/events"):
        assert counts[topic] > 0, topic
    schemas = {m[0]: m[4] for m in msgs}
    assert schemas["/vehicle/pose"] == "foxglove.PoseInFrame"
    assert schemas["/plan/path"] == "foxglove.PosesInFrame"
    assert schemas["/mavlink/in/ATTITUDE"] == "mavlink.ATTITUDE"
    # Counts consistent with the rates over the vehicle-clock span of the log.
    lpn = [m for m in msgs if m[0] == "/mavlink/in/LOCAL_POSITION_NED"]
    span_s = (lpn[-1][2] - lpn[0][2]) / 1e9
    assert abs(len(lpn) / span_s - 30.0) < 1.5
    att = json.loads(next(m[3] for m in msgs if m[0] == "/mavlink/in/ATTITUDE"))
    assert set(att) >= {"time_boot_ms", "roll", "pitch", "yaw"}
    # The setpoint rate over the flight of the plan, on the vehicle's clock: 50 Hz, less
    # the slots a host stall made the bridge skip (it sends the plan's current sample,
    # never a backlog of stale ones): within 10 % below, 5 % above.
    sps = [m[2] / 1e9 for m in msgs if m[0] == "/mavlink/out/SET_POSITION_TARGET_LOCAL_NED"]
    traj = json.loads(next(m[3] for m in msgs if m[0] == "/plan/trajectory"))
    duration = traj["duration_s"]
    # the plan is flown in the densest stretch of setpoints of that duration
    sps.sort()
    best = max(sum(1 for t in sps if a <= t <= a + duration) for a in sps[::50])
    assert 45.0 <= best / duration <= 52.5, best / duration


def _fly_process(url: str, log, *extra: str) -> subprocess.Popen:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-m", "tools.cli", "fly", "paper_2d", "--url", url,
                             "--log", str(log), *extra], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)


def _wait_output(proc: subprocess.Popen, needle: str, timeout_s: float) -> None:
    if not read_until(proc.stderr, needle, timeout_s):
        raise AssertionError(f"{needle!r} not seen within {timeout_s} s")


def test_sigkill_mid_flight_leaves_a_recoverable_log(tmp_path):
    v = start_sitl(speedup=5.0, gcs=True)
    log = tmp_path / "killed.mcap"
    bridge = _fly_process(v.url, log)
    try:
        _wait_output(bridge, "flying the plan", 120)
        _wait_output(bridge, "segment 1/5", 30)
        for _ in range(4):  # a few more progress lines (0.5 s apart): well into the flight
            _wait_output(bridge, "segment 1/5", 30)
        killed_at_ns = time.time_ns()
        bridge.kill()
        bridge.wait(timeout=10)
    finally:
        if bridge.poll() is None:
            bridge.kill()
        bridge.communicate(timeout=10)
        v.stop()
    recovered = _read_streaming(log)
    assert recovered, "nothing recovered"
    last_ns = max(t for _, t in recovered)
    assert killed_at_ns - last_ns < 1.0e9, (killed_at_ns - last_ns) / 1e9
    topics = Counter(topic for topic, _ in recovered)
    assert topics["/mavlink/out/SET_POSITION_TARGET_LOCAL_NED"] > 100
    assert topics["/plan/trajectory"] == 1


def test_ctrl_c_mid_flight_leaves_hold_and_a_complete_log(tmp_path):
    v = start_sitl(speedup=5.0, gcs=True)
    log = tmp_path / "interrupted.mcap"
    bridge = _fly_process(v.url, log)
    gcs = None
    try:
        _wait_output(bridge, "flying the plan", 120)
        _wait_output(bridge, "segment 1/5", 30)
        bridge.send_signal(signal.SIGINT)
        out, err = bridge.communicate(timeout=30)
        assert bridge.returncode == 130, err[-2000:]
        assert "interrupted" in err
        gcs = Client(v.gcs_client_port)
        hb = gcs.wait("HEARTBEAT", 10, lambda h: h.get_srcComponent() == 1
                      and h.custom_mode == HOLD)
        assert hb is not None and hb.base_mode & 128  # still armed, holding
    finally:
        if bridge.poll() is None:
            bridge.kill()
            bridge.communicate(timeout=10)
        if gcs is not None:
            gcs.close()
        v.stop()
    msgs = _read_complete(log)
    events = [json.loads(m[3])["message"] for m in msgs if m[0] == "/bridge/events"]
    assert any("interrupted" in e and "HOLD" in e for e in events)
    assert any(m[0] == "/mavlink/out/COMMAND_LONG" and json.loads(m[3])["command"] == 176
               and json.loads(m[3])["param3"] == 3 for m in msgs)  # DO_SET_MODE Hold sent
    # mintime analyze on it: a complete file (all recovered) of a plan flown in part.
    from tools.analysis.summary import analyze

    r = analyze(log).result
    assert r["complete"] and r["recovered_fraction"] == 1.0
    assert 0.0 < r["flown_time_s"] < 0.5 * r["planned_time_s"]
    # Stopped in segment 1: no segment was flown to its end (unknown or not reached).
    assert all(s["flown_s"] is None and s["reached"] is not True for s in r["segments"])
