"""The mission completes over a lossy link (20 % loss, up to 50 ms delay) and tracks
within twice the clean figure.

The mission is Table II's first turn, shortened to 4 m x 2 m (34.7 s): the loss and
the delay act on every setpoint and every command alike. The delay is the link's in the
vehicle's time, 0 to 50 ms: the vehicle runs at 4x, so the relay holds a datagram up to
12.5 ms of wall time (measured: 1.62 cm RMS lossy against 1.13 clean, 1.4x). A relay
that held 50 ms of wall time gave the vehicle twice (at 2x) to four times (at 4x) the
link the issue describes, and the lossy flight tracked 2.0x to 2.4x the clean figure
from that delay alone (once over the line in CI: 2.39 against 1.18 cm)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from log_messages import log_messages
from lossy_relay import LossyRelay
from pymavlink.dialects.v20 import common as mavlink2

from bridge.sitl_process import free_udp_port, start_sitl

pytestmark = [pytest.mark.slow, pytest.mark.alone]

#: the link's delay, at most, in the vehicle's time (s)
LINK_DELAY_MAX_S = 0.05

SHORT_MISSION = """
[mission]
name = "table_ii_first_turn"
model = "2d"
altitude_m = 2.5
nodes_per_segment = 84
[[configurations]]
name = "q0"
x_m = 0.0
y_m = 0.0
heading_deg = 0.0
speed_m_s = 0.01
[[configurations]]
name = "q1"
x_m = 4.0
y_m = 2.0
heading_deg = 90.0
speed_m_s = 0.1
"""


def _start(mission, log, lossy: bool, speedup: float = 4.0):
    """A vehicle (behind the lossy relay if ``lossy``) and `mintime fly` on it, started."""
    companion = free_udp_port()
    relay = None
    if lossy:
        relay = LossyRelay(companion, max_delay_s=LINK_DELAY_MAX_S / speedup)
        relay.start()
        vehicle = start_sitl("--api-remote-port", str(relay.vehicle_side_port),
                             speedup=speedup)
    else:
        vehicle = start_sitl(speedup=speedup)
        companion = vehicle.api_client_port
    proc = subprocess.Popen([sys.executable, "-m", "tools.cli", "fly", str(mission), "--url",
                             f"udpin:127.0.0.1:{companion}", "--log", str(log), "--json",
                             "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    return vehicle, relay, proc


def _finish(vehicle, relay, proc) -> dict:
    try:
        out, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=10)
        vehicle.stop()
        if relay is not None:
            relay.stop()
    assert proc.returncode == 0, err[-3000:]
    return json.loads(out)


def test_lossy_link(tmp_path):
    mission = tmp_path / "short.toml"
    mission.write_text(SHORT_MISSION)
    # Both flights at once, on their own vehicles (each with its bridge takes about a
    # third of a core at 4x).
    flights = [_start(mission, tmp_path / "clean.mcap", lossy=False)]
    try:
        flights.append(_start(mission, tmp_path / "lossy.mcap", lossy=True))
    finally:
        results, errors = [], []
        for flight in flights:   # every vehicle and process is stopped, whatever failed
            try:
                results.append(_finish(*flight))
            except (AssertionError, subprocess.TimeoutExpired) as exc:
                errors.append(exc)
        if errors:
            raise errors[0]
    from tools.analysis.summary import analyze

    clean, lossy = (analyze(tmp_path / f"{name}.mcap").result for name in ("clean", "lossy"))
    assert all(r["exit_code"] == 0 for r in results)
    relay = flights[1][1]
    share = relay.dropped / max(1, relay.dropped + relay.forwarded)
    print(f"clean: RMS {100 * clean['tracking_rms_m']:.2f} cm, max "
          f"{100 * clean['tracking_max_m']:.2f} cm; lossy ({100 * share:.1f} % dropped): RMS "
          f"{100 * lossy['tracking_rms_m']:.2f} cm, max {100 * lossy['tracking_max_m']:.2f} cm")
    assert 0.17 < share < 0.23
    # The stream outlived any lost HOLD command: no offboard-loss failsafe on the way out
    # (the vehicle's heartbeats say MAV_STATE_CRITICAL while one is active; STATUSTEXTs
    # may be lost, heartbeats come every second). The landing took its 2.5 m / 0.7 m/s
    # plus detection and COM_DISARM_LAND (it disarms 6.5-6.6 s after LAND is accepted):
    # no heartbeat says armed later than 7.5 s after LAND, dated in the vehicle's own time
    # by the newest LOCAL_POSITION_NED stamp received before it. Not the first disarmed
    # heartbeat: each heartbeat lost (1 Hz, 20 %) delays that by a second (CI once saw
    # 10.3 s); losses only make the last armed one earlier. Nor the bridge's own stamp for
    # an event: that is its estimate of the vehicle clock, which runs ahead while a loaded
    # host stalls the vehicle.
    log = log_messages(tmp_path / "lossy.mcap", ["/mavlink/in/HEARTBEAT", "/bridge/events",
                                                 "/mavlink/in/LOCAL_POSITION_NED"])
    heartbeats = [(rx, d) for rx, _, d in log["/mavlink/in/HEARTBEAT"] if d["_src"] == [1, 1]]
    states = [d["system_status"] for _, d in heartbeats]
    assert len(states) > 30 and mavlink2.MAV_STATE_CRITICAL not in states  # ~50 s, 20 % lost
    stamps = sorted((rx, pub) for rx, pub, _ in log["/mavlink/in/LOCAL_POSITION_NED"])

    def vehicle_time(rx_ns: int) -> float:
        return max(pub for r, pub in stamps if r <= rx_ns) / 1e9

    land_rx = next(rx for rx, _, d in log["/bridge/events"] if d["message"] == "LAND: accepted")
    armed = [rx for rx, d in heartbeats
             if rx > land_rx and d["base_mode"] & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED]
    disarmed = [rx for rx, d in heartbeats
                if rx > land_rx and not d["base_mode"] & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED]
    assert disarmed, "no heartbeat after LAND says disarmed"
    # (every armed one after LAND lost, 0.2^5, leaves nothing later than LAND itself)
    armed_for_s = max((vehicle_time(rx) - vehicle_time(land_rx) for rx in armed), default=0.0)
    print(f"landing: still armed {armed_for_s:.2f} s after LAND (last armed heartbeat)")
    assert armed_for_s < 7.5
    # mintime analyze sees the relay's loss in the vehicle's sequence numbers.
    assert lossy["link_loss_fraction"] == pytest.approx(share, abs=0.03)
    assert clean["link_loss_fraction"] < 0.01
    assert abs(lossy["flown_time_s"] - lossy["planned_time_s"]) < 0.5
    assert lossy["tracking_rms_m"] <= 2.0 * clean["tracking_rms_m"]


def test_signed_link_flies_and_keeps_the_key_out_of_the_log(tmp_path):
    key = "correct horse battery staple"
    mission = tmp_path / "short.toml"
    mission.write_text(SHORT_MISSION)
    vehicle = start_sitl("--signing-key", key, speedup=10.0)
    try:
        wrong = subprocess.run([sys.executable, "-m", "tools.cli", "fly", str(mission), "--url",
                                vehicle.url, "--log", str(tmp_path / "wrong.mcap"),
                                "--signing-key", "not the key", "--quiet"],
                               capture_output=True, text=True, timeout=120)
        right = subprocess.run([sys.executable, "-m", "tools.cli", "fly", str(mission), "--url",
                                vehicle.url, "--log", str(tmp_path / "right.mcap"),
                                "--signing-key", key, "--quiet", "--json"],
                               capture_output=True, text=True, timeout=300)
    finally:
        vehicle.stop()
    assert wrong.returncode == 4 and "check --signing-key" in wrong.stderr, wrong.stderr[-2000:]
    assert right.returncode == 0, right.stderr[-2000:]
    import hashlib

    secret = hashlib.sha256(key.encode()).digest()
    for log in ("wrong.mcap", "right.mcap"):
        data = (tmp_path / log).read_bytes()
        assert key.encode() not in data and secret not in data and secret.hex().encode() \
            not in data
        assert b"<redacted>" in data
