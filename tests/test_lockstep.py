"""Lockstep flights (tools/lockstep.py): the bridge's flight code and the
vehicle in one process, real MAVLink 2 bytes between them, on the vehicle's clock.

In-process flights need no process and no socket, so they run in the quick loop; the
demo's `--lockstep` is run as a user runs it (a process: marked slow).
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from mcap.reader import make_reader
from record_lockstep_reference import REFERENCE, fly_reference

from bridge.exit_codes import ExitCode
from bridge.fly_config import FlyConfig
from bridge.session import fly_session
from tools.analysis.summary import analyze
from tools.lockstep import EPOCH_US, LockstepTransport, LockstepVehicle, fly_lockstep


@pytest.fixture(scope="module")
def fast_plan():
    from planner import load_mission, plan_mission

    return plan_mission(load_mission("fast_2d")).trajectory


def _fly(traj, log, seed: int = 4, profile: str = "gnss", **vehicle):
    v = LockstepVehicle(profile=profile, seed=seed, **vehicle)
    return fly_lockstep(traj, log, v, mission_name="fast_2d"), v


def _same_figures(got, want, path: str = "") -> None:
    """Nested figures equal: floats to 1e-12 relative (another machine's floating point
    may differ in the last bits), everything else exactly."""
    if isinstance(want, dict):
        assert isinstance(got, dict) and got.keys() == want.keys(), path
        for key in want:
            _same_figures(got[key], want[key], f"{path}/{key}")
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), path
        for k, (g, w) in enumerate(zip(got, want, strict=True)):
            _same_figures(g, w, f"{path}[{k}]")
    elif isinstance(want, float):
        assert got == pytest.approx(want, rel=1e-12, abs=1e-12), path
    else:
        assert got == want, path


def test_a_lockstep_flight_repeats_exactly_and_is_the_reference_flight(tmp_path):
    """Same mission, seed and options: the same messages (every channel, payload and
    time: the sha256) and the same analysis to the last digit. And it is the flight
    ``tests/data/lockstep_fast_2d.json`` recorded, channel by channel, and its analysis
    gives the same figures: what keeps work on the flight's speed honest. (Against the
    recording the figures are compared to 1e-12 and the sha256 is not: another machine's
    floating point may differ in the last bits; ``benchmarks/bench_lockstep.py`` compares
    it on one machine.)"""
    want = json.loads(REFERENCE.read_text())
    first, again = (fly_reference(tmp_path / f"run{k}.mcap") for k in range(2))
    assert first == again
    assert first["exit_code"] == ExitCode.OK and first["flight"] == want["flight"]
    assert first["analysis"]["complete"] and first["analysis"]["tracking_rms_m"] < 0.25
    # log times are the vehicle's clock from the fixed epoch
    assert first["first_log_time_ns"] == want["first_log_time_ns"] == EPOCH_US * 1000
    assert first["vehicle_s"] == want["vehicle_s"]
    assert first["messages"] == want["messages"] > 10_000
    assert first["messages_per_channel"] == want["messages_per_channel"]
    _same_figures(first["analysis"], want["analysis"])


def test_another_seed_is_another_flight():
    """The seed reaches the vehicle's sensors: the bytes two vehicles send in their first
    simulated second (HIGHRES_IMU's noisy samples among them) differ for seeds 4 and 5,
    and are the same for the same seed."""
    sent = []
    for seed in (4, 5, 4):
        vehicle = LockstepVehicle(profile="gnss", seed=seed)
        out = []
        while vehicle.t_s < 1.0:
            vehicle.advance(1.0 - vehicle.t_s)
            out.extend(vehicle.api.outbox)
            vehicle.api.outbox.clear()
        vehicle.close()
        sent.append(b"".join(out))
    assert len(sent[0]) > 1000 and sent[0] != sent[1] and sent[0] == sent[2]


def test_lockstep_carries_the_udp_frames_and_signs_them(fast_plan, tmp_path):
    """The frames are MAVLink 2 (magic 0xFD) both ways, signed (incompat flag 1) when a
    key is set; a companion with the wrong key gets no answer and says so."""
    key = bytes(range(32))
    seen = {"to_vehicle": [], "to_companion": []}
    v = LockstepVehicle(seed=1, signing_key=key)
    deliver = v.api.deliver

    def spy(data: bytes) -> None:
        seen["to_vehicle"].append(bytes(data))
        deliver(data)

    v.api.deliver = spy
    transport = LockstepTransport(v)
    read = transport.read

    def spy_read():
        out = list(v.api.outbox)
        seen["to_companion"].extend(out)
        return read()

    transport.read = spy_read
    result = fly_session(fast_plan, "lockstep", tmp_path / "signed.mcap", FlyConfig(),
                         "fast_2d", signing_key=key, transport=transport)
    assert result.code == ExitCode.OK, result.message
    for way, datagrams in seen.items():
        assert datagrams, way
        assert all(d[0] == 0xFD for d in datagrams), way
        signed = [d for d in datagrams if d[2] & 0x01]
        assert len(signed) > 0.9 * len(datagrams), way
    wrong = LockstepVehicle(seed=1, signing_key=key)
    refused = fly_session(fast_plan, "lockstep", tmp_path / "wrong.mcap",
                          FlyConfig(connect_timeout_wall_s=5.0), "fast_2d",
                          signing_key=bytes(32), transport=LockstepTransport(wrong))
    assert refused.code != ExitCode.OK
    assert "signing-key" in refused.message or "answers no command" in refused.message


@pytest.mark.slow   # a flight to its tracking abort (8 s): out of the quick loop
def test_a_lockstep_flight_that_cannot_be_flown_ends_loudly(fast_plan, tmp_path):
    """A wind the vehicle cannot hold against (25 m/s from the north): the live tracking
    check ends the flight in HOLD with exit code 7, never 'flight complete'."""
    result, _ = _fly(fast_plan, tmp_path / "storm.mcap", profile="mocap",
                     wind_ned_m_s=(-25.0, 0.0, 0.0))
    assert result.code != ExitCode.OK
    assert "flight complete" not in result.message


@pytest.mark.slow
def test_demo_in_lockstep_prints_the_analysis_of_its_log(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "tools.cli", "demo", "--lockstep",
                           "--mission", "fast_2d", "--seed", "3", "--out", str(tmp_path),
                           "--json"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    printed = json.loads(proc.stdout)
    assert printed["lockstep"] is True and printed["message"] == "flight complete"
    r = analyze(tmp_path / "flight.mcap").result
    for key in ("tracking_rms_m", "tracking_max_m", "estimation_rms_m", "setpoint_rate_hz",
                "flown_time_s"):
        assert printed[key] == r[key], key
    assert r["setpoint_rate_hz"] == pytest.approx(50.0, abs=0.05)   # no host to skip one
    with open(tmp_path / "flight.mcap", "rb") as f:
        meta = {md.name: md.metadata for md in make_reader(f).iter_metadata()}["mintime"]
    assert meta["lockstep"] == "True" and meta["seed"] == "3"
