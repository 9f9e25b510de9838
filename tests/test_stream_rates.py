"""The telemetry rates the companion asks for (``--stream-rates``, ``bridge.stream_rates``):
the spec, a lockstep flight that asks for them (real MAVLink 2 bytes to the vehicle's
SET_MESSAGE_INTERVAL handler, its ACKs, its streams stopped), the log that says what was
asked, and the analysis that reads it; the command line that refuses a bad spec.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader

from bridge.exit_codes import ExitCode
from bridge.fly_config import FlyConfig
from bridge.stream_rates import LEAN, format_rates, interval_us, parse_stream_rates
from tools.analysis.summary import analyze, text_summary
from tools.lockstep import LockstepVehicle, fly_lockstep

ROOT = Path(__file__).resolve().parents[1]


def test_a_spec_names_messages_and_rates():
    assert parse_stream_rates("HIGHRES_IMU=0, attitude=10") == {"HIGHRES_IMU": 0.0,
                                                                "ATTITUDE": 10.0}
    lean = parse_stream_rates("lean")
    assert lean == LEAN and set(lean.values()) == {0.0}
    later = parse_stream_rates("lean,GPS_RAW_INT=1")   # later items win
    assert later["GPS_RAW_INT"] == 1.0 and later["HIGHRES_IMU"] == 0.0
    assert parse_stream_rates(format_rates(later)) == later
    third = {"ATTITUDE": 100.0 / 3.0}   # every digit, where the short form is not exact
    assert parse_stream_rates(format_rates(third)) == third
    assert interval_us(0.0) == -1.0 and interval_us(50.0) == 20_000.0
    assert parse_stream_rates("HEARTBEAT=0.5") == {"HEARTBEAT": 0.5}   # slowed, not stopped


@pytest.mark.parametrize("spec, says", [
    ("NOT_A_MESSAGE=1", "NOT_A_MESSAGE is not a MAVLink message"),
    ("BAD_DATA=1", "BAD_DATA is not a MAVLink message"),
    ("ATTITUDE=-1", "0 or more"),
    ("ATTITUDE=nan", "finite"),
    ("ATTITUDE=fast", "'fast' is not a rate"),
    ("ATTITUDE", "expected NAME=HZ"),
    ("lean,HEARTBEAT=0", "cannot fly without HEARTBEAT"),
    ("LOCAL_POSITION_NED=0", "cannot fly without LOCAL_POSITION_NED"),
    (" , ", "no stream named"),
])
def test_a_bad_spec_is_refused_with_what_is_wrong(spec, says):
    with pytest.raises(ValueError, match=says):
        parse_stream_rates(spec)


@pytest.fixture(scope="module")
def lean_flight(tmp_path_factory):
    """fast_2d in lockstep asking for ``lean`` and for a stream our vehicle does not send
    (VFR_HUD is in ``lean``: FAILED) and for ATTITUDE at 10 Hz: (result, log)."""
    from planner import load_mission, plan_mission

    traj = plan_mission(load_mission("fast_2d")).trajectory
    log = tmp_path_factory.mktemp("lean") / "flight.mcap"
    config = FlyConfig(stream_rates=parse_stream_rates("lean,ATTITUDE=10"))
    result = fly_lockstep(traj, log, LockstepVehicle(profile="mocap", seed=1), config,
                          mission_name="fast_2d")
    return result, log


def _topics(log: Path) -> dict[str, list]:
    out: dict[str, list] = {}
    with open(log, "rb") as f:
        for _, channel, msg in make_reader(f).iter_messages():
            out.setdefault(channel.topic, []).append(msg)
    return out


def test_a_flight_asks_for_the_rates_and_the_log_says_so(lean_flight):
    result, log = lean_flight
    assert result.code == ExitCode.OK and result.message == "flight complete"
    topics = _topics(log)
    [record] = topics["/bridge/stream_rates"]
    doc = json.loads(record.data)
    assert doc["asked_hz"] == {**LEAN, "ATTITUDE": 10.0}
    results = doc["results"]
    for name in ("HIGHRES_IMU", "ALTITUDE", "GPS_RAW_INT", "SCALED_PRESSURE",
                 "BATTERY_STATUS", "SYSTEM_TIME", "ATTITUDE"):
        assert results[name] == "ACCEPTED", name
    for name in ("VFR_HUD", "VIBRATION", "SERVO_OUTPUT_RAW", "DISTANCE_SENSOR"):
        assert results[name] == "FAILED", name   # our vehicle has no such stream
    # every SET_MESSAGE_INTERVAL went out as a COMMAND_LONG and was answered
    sent = [json.loads(m.data) for m in topics["/mavlink/out/COMMAND_LONG"]]
    asked = [c for c in sent if c["command"] == 511]
    assert len({c["param1"] for c in asked}) == len(LEAN) + 1
    # the stopped streams stop: nothing of them after the record, ATTITUDE at 10 Hz
    after = record.publish_time
    for name in ("HIGHRES_IMU", "ALTITUDE", "GPS_RAW_INT", "SCALED_PRESSURE"):
        late = [m for m in topics.get(f"/mavlink/in/{name}", []) if m.publish_time > after]
        assert not late, name
    att = [m.publish_time for m in topics["/mavlink/in/ATTITUDE"] if m.publish_time > after]
    span_s = (att[-1] - att[0]) * 1e-9
    assert (len(att) - 1) / span_s == pytest.approx(10.0, rel=0.02)
    events = [json.loads(m.data)["message"] for m in topics["/bridge/events"]]
    [said] = [e for e in events if e.startswith("stream rates asked for")]
    assert "HIGHRES_IMU=0" in said and "VFR_HUD (FAILED)" in said


def test_the_analysis_says_what_rates_were_asked_for(lean_flight):
    _, log = lean_flight
    r = analyze(log).result
    asked = r["link"]["stream_rates_asked"]
    assert asked["asked_hz"]["HIGHRES_IMU"] == 0.0 and asked["results"]["ATTITUDE"] == "ACCEPTED"
    assert r["complete"] and r["tracking_rms_m"] < 0.25
    text = text_summary(r)
    assert "stream rates the bridge asked for" in text and "VFR_HUD=0 (FAILED)" in text


def test_a_flight_that_asks_for_nothing_has_no_record(tmp_path):
    """The default: no SET_MESSAGE_INTERVAL, no record, no key in the analysis."""
    from planner import load_mission, plan_mission

    traj = plan_mission(load_mission("fast_2d")).trajectory
    log = tmp_path / "flight.mcap"
    result = fly_lockstep(traj, log, LockstepVehicle(profile="mocap", seed=1),
                          mission_name="fast_2d")
    assert result.code == ExitCode.OK
    topics = _topics(log)
    assert "/bridge/stream_rates" not in topics
    assert all(json.loads(m.data)["command"] != 511
               for m in topics.get("/mavlink/out/COMMAND_LONG", []))
    assert "stream_rates_asked" not in analyze(log).result["link"]


@pytest.mark.parametrize("command", ["fly", "demo"])
def test_the_command_line_refuses_a_bad_spec_before_anything_flies(command, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "tools.cli", command, "fast_2d"
                           if command == "fly" else "--lockstep", "--stream-rates",
                           "HIGHRES_IMU=0,NOPE=3"], cwd=tmp_path, capture_output=True,
                          text=True, timeout=60, env={"PYTHONPATH": str(ROOT),
                                                      "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 2, proc.stderr
    assert "NOPE is not a MAVLink message" in proc.stderr and "Traceback" not in proc.stderr
    assert not list(tmp_path.iterdir())   # no log, no output folder
