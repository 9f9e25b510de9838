"""A bridge starved of CPU must end its flight loudly, never as "flight complete".

The starving is the operating system's: the `mintime fly` process is stopped (SIGSTOP)
for 300 ms of every 400 ms, as a host with too little CPU for the vehicle's speed-up
deschedules it. Real processes, real UDP on 127.0.0.1, the MCAP log read back.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time

import pytest
from mcap.reader import make_reader
from pymavlink import mavutil
from sitl import HOLD, read_until

from bridge.exit_codes import ExitCode
from bridge.sitl_process import start_sitl

pytestmark = [pytest.mark.slow, pytest.mark.alone]


class Starver(threading.Thread):
    """Stop ``pid`` for ``off_s`` of every ``period_s`` until ``stop()``."""

    def __init__(self, pid: int, off_s: float = 0.3, period_s: float = 0.4) -> None:
        super().__init__(daemon=True)
        self.pid, self.off_s, self.on_s = pid, off_s, period_s - off_s
        self.done = threading.Event()

    def run(self) -> None:
        try:
            while not self.done.is_set():
                os.kill(self.pid, signal.SIGSTOP)
                self.done.wait(self.off_s)
                os.kill(self.pid, signal.SIGCONT)
                self.done.wait(self.on_s)
        except ProcessLookupError:
            pass

    def stop(self) -> None:
        self.done.set()
        if self.ident is not None:   # started (a thread never started cannot be joined)
            self.join(timeout=5)
        try:
            os.kill(self.pid, signal.SIGCONT)
        except ProcessLookupError:
            pass


def _fly(url: str, log) -> subprocess.Popen:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-m", "tools.cli", "fly", "paper_2d", "--url", url,
                             "--log", str(log), "--json"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)


def _events_and_modes(log):
    events, modes = [], []
    with open(log, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(
                topics=["/bridge/events", "/mavlink/in/HEARTBEAT"]):
            doc = json.loads(message.data)
            if channel.topic == "/bridge/events":
                events.append(doc["message"])
            elif doc["_src"] == [1, 1]:
                modes.append((doc["custom_mode"], bool(doc["base_mode"] & 128)))
    return events, modes


def _vehicle_mode(port: int, timeout_s: float = 10.0) -> tuple[int, bool] | None:
    """(custom_mode, armed) of the vehicle's next heartbeat on its GCS link."""
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
    try:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            if hb is not None and hb.get_srcComponent() == 1:
                return hb.custom_mode, bool(hb.base_mode & 128)
        return None
    finally:
        conn.close()


def _run_starved(tmp_path, start_after: str | None):
    v = start_sitl("--param", "COM_OF_LOSS_T=20", speedup=10.0, gcs=True)
    log = tmp_path / "starved.mcap"
    try:
        bridge = _fly(v.url, log)
    except BaseException:
        v.stop()
        raise
    starver = Starver(bridge.pid)
    try:
        if start_after is not None:
            assert read_until(bridge.stderr, start_after, 120), f"{start_after!r} not seen"
        starver.start()
        out, err = bridge.communicate(timeout=240)
        starver.stop()
        mode = _vehicle_mode(v.gcs_client_port)
    finally:
        starver.stop()
        if bridge.poll() is None:
            bridge.kill()
            bridge.communicate(timeout=10)
        v.stop()
    summary = json.loads(out[out.index("{"):out.rindex("}") + 1])
    return bridge.returncode, summary, err, log, mode


def test_a_bridge_starved_in_flight_ends_it_in_hold_with_the_degraded_exit_code(tmp_path):
    code, summary, err, log, mode = _run_starved(tmp_path, "flying the plan")
    assert code == ExitCode.DEGRADED, err[-3000:]
    assert "flight complete" not in summary["message"]
    assert "cannot be flown correctly" in summary["message"]
    assert summary["flown_time_s"] == 0.0 or summary["flown_time_s"] < summary["planned_time_s"]
    events, _ = _events_and_modes(log)
    assert any("ending the flight in HOLD" in e for e in events), events
    assert any("HOLD: accepted" in e for e in events), events
    assert mode == (HOLD, True)   # the vehicle is left holding where it was, armed


def test_a_bridge_starved_from_the_start_is_refused_before_arming(tmp_path):
    code, summary, err, log, mode = _run_starved(tmp_path, None)
    assert code == ExitCode.DEGRADED, err[-3000:]
    assert summary["message"].startswith("start-up check: this machine cannot hold"), \
        summary["message"]
    events, modes = _events_and_modes(log)
    assert not any("arm: accepted" in e for e in events), events
    assert not any(armed for _, armed in modes)
    assert mode is not None and not mode[1]   # still disarmed on the ground
