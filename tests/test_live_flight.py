"""``--live``: a flight served to Foxglove while it flies (``mintime demo``, ``mintime fly``,
``mintime sim``), seen by a real WebSocket client (subprotocol ``foxglove.sdk.v1``,
``test_live_view.Viewer``); and the log's ``/vehicle/location`` against Foxglove's
published LocationFix schema.

Each flight is a short mission (one 6 m leg) flown by the CLI in a process of its own,
which prints its live view's URL on stderr; every wait is bounded and every process is
stopped by the test that started it.
"""

from __future__ import annotations

import contextlib
import json
import re
import select
import socket
import subprocess
import sys
import time
from pathlib import Path

import jsonschema
import pytest
from mcap.reader import make_reader
from test_live_view import DATA, WAIT_S, Viewer

from bridge.foxglove_schemas import FIGURES_TOPIC
from bridge.schemas import FOXGLOVE

URL = re.compile(r"live view on (ws://127\.0\.0\.1:(\d+))")
POSE = "foxglove.PoseInFrame"
NS = 1_000_000_000

#: one leg at 3 m/s: a lockstep flight of a few seconds of wall time
SHORT_MISSION = """\
[mission]
name = "live_short"
model = "2d"
altitude_m = 2.0
nodes_per_segment = 30

[limits]
pitch_max_deg = 15.0
speed_min_m_s = 0.001
speed_max_m_s = 3.0
pitch_rate_max_deg_s = 30.0
heading_rate_max_deg_s = 60.0
accel_max_m_s2 = 2.0

[[configurations]]
name = "q0"
x_m = 0.0
y_m = 0.0
heading_deg = 0.0
speed_m_s = 0.01

[[configurations]]
name = "qf"
x_m = 6.0
y_m = 0.0
heading_deg = 0.0
speed_m_s = 0.01
"""


@pytest.fixture
def mission(tmp_path) -> Path:
    path = tmp_path / "live_short.toml"
    path.write_text(SHORT_MISSION)
    return path


class Process:
    """A ``mintime`` command in its own process, its stderr read line by line."""

    def __init__(self, *args: str) -> None:
        self.proc = subprocess.Popen([sys.executable, "-P", "-m", "tools.cli", *args],
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True)
        self.lines: list[str] = []

    def url(self) -> tuple[str, int]:
        """The live view's URL and port, from the line saying them."""
        deadline = time.monotonic() + WAIT_S
        while time.monotonic() < deadline:
            ready, _, _ = select.select([self.proc.stderr], [], [],
                                        max(0.0, deadline - time.monotonic()))
            if not ready:
                break
            line = self.proc.stderr.readline()
            if not line:
                break
            self.lines.append(line)
            match = URL.search(line)
            if match:
                return match.group(1), int(match.group(2))
        self.stop()
        raise AssertionError(f"no live view URL: {''.join(self.lines)[-2000:]}")

    def wait(self, timeout_s: float) -> tuple[int, str, str]:
        """(exit code, stdout, the rest of stderr); the process is killed past the timeout."""
        try:
            out, err = self.proc.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.stop()
            raise
        return self.proc.returncode, out, err

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.communicate(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.communicate(timeout=10)


def _watch_flight(url: str) -> None:
    """A viewer sees the channels advertised with their schemas and gets the poses in
    advancing vehicle time and the pilot's figures; a second viewer, connecting late, gets
    the plan."""
    with Viewer(url) as viewer:
        viewer.subscribe("/vehicle/pose", FIGURES_TOPIC)
        for topic, schema in (("/vehicle/pose", POSE), ("/vehicle/location",
                                                         "foxglove.LocationFix")):
            viewer.until(lambda t=topic: t in viewer.channels, f"the advertise of {topic}")
            channel = viewer.channels[topic]
            assert channel["schemaName"] == schema and channel["encoding"] == "json"
            assert json.loads(channel["schema"]) == FOXGLOVE[schema]
        viewer.until(lambda: len(viewer.on("/vehicle/pose")) >= 100, "100 poses")
        assert {"/plan/path", "/tf", "/vehicle/track", "/mavlink/in/HEARTBEAT",
                "/mavlink/in/GLOBAL_POSITION_INT"} <= set(viewer.channels)
        times = [t for t, _ in viewer.on("/vehicle/pose")]
        assert times == sorted(times) and times[-1] - times[0] >= NS   # vehicle time
        for t, msg in viewer.on("/vehicle/pose"):
            assert msg["timestamp"] == {"sec": t // NS, "nsec": t % NS}
        with Viewer(url) as late:
            late.subscribe("/plan/path")
            late.until(lambda: late.on("/plan/path"), "the plan, latched")
            (_, path), = late.on("/plan/path")
            assert path["frame_id"] == "ned" and len(path["poses"]) >= 2
        viewer.until(lambda: any(f["tracking_error_m"] is not None and f["speed_m_s"] > 1.0
                                 for _, f in viewer.on(FIGURES_TOPIC)),
                     "the tracking error and speed of the plan being flown")
        figures = viewer.on(FIGURES_TOPIC)
        assert all(f["v_max_m_s"] == 3.0 for _, f in figures)
        assert all(0.0 <= f["link_loss_fraction"] <= 1.0 for _, f in figures)
        stamps = [t for t, _ in figures]   # at most 10 a second of vehicle time
        assert all(b - a >= NS // 10 for a, b in zip(stamps, stamps[1:], strict=False))


def _locations(log: Path) -> list[dict]:
    with open(log, "rb") as f:
        return [json.loads(m.data) for _, _, m in
                make_reader(f).iter_messages(topics=["/vehicle/location"])]


@pytest.mark.slow   # a process of its own
def test_lockstep_demo_served_live(mission, tmp_path):
    """``mintime demo --lockstep --live 0``: watched while it flies; its log's
    ``/vehicle/location`` validates against Foxglove's published LocationFix."""
    demo = Process("demo", "--lockstep", "--mission", str(mission), "--out",
                   str(tmp_path / "out"), "--live", "0", "--json")
    try:
        url, _ = demo.url()
        _watch_flight(url)
        code, out, err = demo.wait(120)
    finally:
        demo.stop()
    assert code == 0, err[-2000:]
    assert json.loads(out[out.index("{"):])["exit_code"] == 0
    fixes = _locations(tmp_path / "out" / "flight.mcap")
    assert len(fixes) > 10
    published = json.loads((DATA / "LocationFix.json").read_text())
    for fix in fixes:
        jsonschema.validate(fix, published)
        jsonschema.validate(fix, FOXGLOVE["foxglove.LocationFix"])
    assert abs(fixes[0]["latitude"] - 47.397742) < 1e-3   # the vehicle's home, PX4 SITL's


@pytest.mark.slow
@pytest.mark.realtime
@pytest.mark.alone   # flies a vehicle against the wall clock (tests/lanes.py)
def test_udp_demo_served_live(mission, tmp_path):
    """The same over UDP: the vehicle in its own process, at a speed-up."""
    demo = Process("demo", "--mission", str(mission), "--speedup", "5", "--out",
                   str(tmp_path / "out"), "--live", "0", "--json")
    try:
        url, _ = demo.url()
        _watch_flight(url)
        code, out, err = demo.wait(300)
    finally:
        demo.stop()
    assert code == 0, err[-2000:]
    assert _locations(tmp_path / "out" / "flight.mcap")


@contextlib.contextmanager
def _port_in_use():
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen()
        yield sock.getsockname()[1]


@pytest.mark.slow   # a process of its own
@pytest.mark.parametrize("command", ["demo", "fly"])
def test_live_port_in_use_refuses_before_arming(command, mission, tmp_path):
    """A port in use: one line naming it, exit 2, and nothing armed: the flight never
    started (no log was opened)."""
    out = tmp_path / "out"
    with _port_in_use() as port:
        args = ["demo", "--lockstep", "--mission", str(mission), "--out", str(out)] \
            if command == "demo" else \
            ["fly", str(mission), "--url", "udpin:127.0.0.1:0", "--log",
             str(out / "flight.mcap"), "--quiet"]
        proc = Process(*args, "--live", str(port))
        try:
            code, _, err = proc.wait(60)
        finally:
            proc.stop()
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and f"127.0.0.1:{port}" in lines[0], err
    assert not (out / "flight.mcap").exists()


def test_live_address_argument():
    import argparse

    from bridge.cli import live_address

    assert live_address("0") == ("127.0.0.1", 0)
    assert live_address("8765") == ("127.0.0.1", 8765)
    assert live_address("0.0.0.0:9000") == ("0.0.0.0", 9000)
    assert live_address("[::1]:9000") == ("::1", 9000)
    for bad in ("", "x", "70000", "host:", ":80", "-1"):
        with pytest.raises(argparse.ArgumentTypeError):
            live_address(bad)


@pytest.mark.slow
@pytest.mark.realtime   # the vehicle runs on the wall clock
def test_sim_served_live(tmp_path):
    """``mintime sim --live 0``: a viewer gets the vehicle's truth pose and estimate."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as client:   # its API peer
        client.bind(("127.0.0.1", 0))
        sim = Process("sim", "--quiet", "--no-gcs", "--api-port", "0", "--api-remote-port",
                      str(client.getsockname()[1]), "--duration", "60", "--live", "0")
        try:
            url, _ = sim.url()
            with Viewer(url) as viewer:
                viewer.subscribe("/vehicle/truth_pose")
                viewer.until(lambda: len(viewer.on("/vehicle/truth_pose")) >= 3,
                             "the truth pose")
                assert viewer.channels["/vehicle/truth_pose"]["schemaName"] == POSE
                assert {"/vehicle/pose", "/vehicle/location"} <= set(viewer.channels)
                (t0, first), *_, (t1, last) = viewer.on("/vehicle/truth_pose")
                assert t1 > t0 and last["frame_id"] == "ned"
                jsonschema.validate(last, json.loads((DATA / "PoseInFrame.json").read_text()))
        finally:
            sim.stop()
