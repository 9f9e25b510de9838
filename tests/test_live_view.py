"""The live view (``bridge.live_view``): a real WebSocket client speaking the Foxglove
protocol (subprotocol ``foxglove.sdk.v1``) against a LiveView on 127.0.0.1:0, and the
foxglove.* messages the project writes checked against Foxglove's published JSON schemas
(``tests/data/foxglove_schemas``).

The protocol (https://github.com/foxglove/ws-protocol/blob/main/docs/spec.md): the server
sends ``serverInfo`` and ``advertise`` (JSON text: channels with id, topic, encoding,
schemaName, schemaEncoding, schema); the client subscribes with
``{"op": "subscribe", "subscriptions": [{"id": S, "channelId": C}]}``; message data is
binary opcode 1 (u32 subscription id, u64 log time ns, payload), the server's time
opcode 2 (u64 ns), all little-endian.
"""

from __future__ import annotations

import contextlib
import json
import math
import socket
import struct
import threading
import time
from pathlib import Path

import jsonschema
import pytest
from mcap.reader import make_reader
from websockets.sync.client import connect

from bridge.flight_log import FlightLog
from bridge.foxglove_schemas import FIGURES, FIGURES_TOPIC, figures, location_fix, world_to_ned
from bridge.live_view import TRACK_TOPIC, LiveView, LiveViewError, latched
from bridge.schemas import FOXGLOVE, foxglove_time, pose

DATA = Path(__file__).parent / "data" / "foxglove_schemas"
LAYOUT = Path(__file__).parents[1] / "tools" / "foxglove" / "mintime-layout.json"
POSE = "foxglove.PoseInFrame"
POSES = "foxglove.PosesInFrame"
FRAME_TRANSFORM = FOXGLOVE["foxglove.FrameTransform"]
NS = 1_000_000_000
#: a guard against a hang, never a timing being measured
WAIT_S = 20.0


class Viewer:
    """A Foxglove client: the advertised channels, subscriptions, messages received."""

    def __init__(self, url: str, max_queue: int | None = 1024) -> None:
        self._closing = contextlib.ExitStack()
        self.ws = self._closing.enter_context(
            connect(url, subprotocols=["foxglove.sdk.v1"], proxy=None, max_size=None,
                    max_queue=max_queue, open_timeout=WAIT_S))
        assert self.ws.subprotocol == "foxglove.sdk.v1"
        self.channels: dict[str, dict] = {}   # topic -> advertised channel
        self.sub_topic: dict[int, str] = {}   # subscription id -> topic
        self.messages: list[tuple[str, int, bytes]] = []   # (topic, log ns, payload)
        self.times: list[int] = []
        info = json.loads(self.ws.recv(timeout=WAIT_S))
        assert info["op"] == "serverInfo" and "time" in info["capabilities"]

    def _take(self, frame) -> None:
        if isinstance(frame, str):
            msg = json.loads(frame)
            if msg["op"] == "advertise":
                self.channels.update({c["topic"]: c for c in msg["channels"]})
            return
        if frame[0] == 1:
            sub, log_ns = struct.unpack_from("<IQ", frame, 1)
            self.messages.append((self.sub_topic[sub], log_ns, bytes(frame[13:])))
        elif frame[0] == 2:
            self.times.append(struct.unpack_from("<Q", frame, 1)[0])

    def until(self, done, what: str) -> None:
        """Receive until ``done()``; fail after WAIT_S."""
        deadline = time.monotonic() + WAIT_S
        while not done():
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f"no {what} within {WAIT_S} s")
            try:
                self._take(self.ws.recv(timeout=left))
            except TimeoutError:
                pass

    def pump(self) -> None:
        """Take what has arrived, waiting at most a moment."""
        try:
            self._take(self.ws.recv(timeout=0.05))
        except TimeoutError:
            pass

    def subscribe(self, *topics: str) -> None:
        self.until(lambda: all(t in self.channels for t in topics), f"advertise of {topics}")
        subs = []
        for topic in topics:
            sid = len(self.sub_topic) + 1
            self.sub_topic[sid] = topic
            subs.append({"id": sid, "channelId": self.channels[topic]["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def on(self, topic: str) -> list[tuple[int, dict]]:
        return [(t, json.loads(p)) for top, t, p in self.messages if top == topic]

    def close(self) -> None:
        self._closing.close()

    def __enter__(self) -> Viewer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@pytest.fixture
def view():
    v = LiveView.start(port=0)
    yield v
    v.close()


def _pose(view: LiveView, k: int, dt_s: float = 0.02, t0_ns: int = 5 * NS) -> int:
    t = t0_ns + int(k * dt_s * NS)
    view.publish("/vehicle/pose", POSE, FOXGLOVE[POSE],
                 {"timestamp": foxglove_time(t), "frame_id": "ned",
                  "pose": pose(0.1 * k, 0.0, -2.0)}, t)
    return t


def _plan(n: int = 5) -> dict:
    return {"timestamp": foxglove_time(0), "frame_id": "ned",
            "poses": [pose(float(i), 2.0 * i, -2.0) for i in range(n)]}


def test_channels_advertised_subscribed_and_played_in_vehicle_time(view):
    """The log's channels are advertised with their JSON schemas; a subscriber gets the
    messages with their vehicle-clock times, and the server's time follows them."""
    assert view.port > 0 and view.url == f"ws://127.0.0.1:{view.port}"
    _pose(view, 0)
    view.publish("/mavlink/in/HEARTBEAT", "mavlink.HEARTBEAT", b'{"type":"object"}',
                 b'{"type":2}', 5 * NS)
    viewer = Viewer(view.url)
    try:
        viewer.subscribe("/vehicle/pose")
        advertised = viewer.channels["/vehicle/pose"]
        assert advertised["encoding"] == "json"
        assert advertised["schemaName"] == POSE
        assert advertised["schemaEncoding"] == "jsonschema"
        assert json.loads(advertised["schema"]) == FOXGLOVE[POSE]
        assert json.loads(viewer.channels["/mavlink/in/HEARTBEAT"]["schema"]) == \
            {"type": "object"}
        assert {"/vehicle/track", "/tf"} <= set(viewer.channels)
        # published until the subscription has taken effect, then 50 more
        k, got = 1, lambda: viewer.on("/vehicle/pose")
        deadline = time.monotonic() + WAIT_S
        while not got() and time.monotonic() < deadline:
            _pose(view, k)
            k += 1
            viewer.pump()
        first = k
        for j in range(first, first + 50):
            last_ns = _pose(view, j)
        viewer.until(lambda: viewer.on("/vehicle/pose")[-1:] and
                     viewer.on("/vehicle/pose")[-1][0] == last_ns, "the last pose")
        times = [t for t, _ in viewer.on("/vehicle/pose")]
        assert times == sorted(times) and len(set(times)) == len(times)
        for t, msg in viewer.on("/vehicle/pose"):   # the log time is the message's stamp
            assert msg["timestamp"] == foxglove_time(t)
        viewer.until(lambda: viewer.times and viewer.times[-1] >= last_ns - 0.02 * NS,
                     "the server's time near the last pose")
        assert viewer.times == sorted(viewer.times)
        assert max(viewer.times) <= last_ns
        assert view.errors == 0 and view.running
    finally:
        viewer.close()


def test_late_viewer_gets_the_plan_and_the_track_so_far(view):
    """A viewer connecting after the plan and 3 s of flight gets the plan (latched) and the
    track so far, decimated to one pose per 0.2 s of vehicle time."""
    early = Viewer(view.url)
    try:
        plan = _plan()
        view.publish("/plan/path", POSES, FOXGLOVE[POSES], plan, 4 * NS)
        for k in range(151):   # 3 s at 50 Hz
            last_ns = _pose(view, k)
        late = Viewer(view.url)
        try:
            late.subscribe("/plan/path", TRACK_TOPIC, "/tf")
            late.until(lambda: late.on("/plan/path") and late.on(TRACK_TOPIC)
                       and late.on("/tf") and late.times, "the plan, the track, /tf, the time")
            (t_plan, got_plan), = late.on("/plan/path")
            assert got_plan == plan and t_plan == 4 * NS
            (t_track, track), = late.on(TRACK_TOPIC)
            assert t_track == last_ns and track["frame_id"] == "ned"
            assert track["timestamp"] == foxglove_time(last_ns)
            north = [p["position"]["x"] for p in track["poses"]]
            assert len(north) == 16   # t = 0, 0.2, ..., 3.0 s
            assert north == pytest.approx([0.1 * 10 * i for i in range(16)])
            assert late.on("/tf")[0][1] == world_to_ned(0)
            assert late.times and late.times[-1] == last_ns   # told the time on subscribing
        finally:
            late.close()
        # the early viewer, connected all along but subscribed to nothing, got nothing
        early.until(lambda: TRACK_TOPIC in early.channels, "advertise")
        assert early.messages == []
    finally:
        early.close()


def test_track_sent_while_watched_and_bounded(view):
    """A viewer of the track gets it again every second of vehicle time as it grows; a
    long flight's track stays within max_track_poses."""
    small = LiveView.start(port=0, max_track_poses=20)
    viewer = Viewer(small.url)
    try:
        _pose(small, 0)
        viewer.subscribe(TRACK_TOPIC)
        viewer.until(lambda: viewer.on(TRACK_TOPIC), "the track on subscribing")
        for k in range(1, 501):   # 10 s at 50 Hz
            last_ns = _pose(small, k)
        # the newest track pose is at most a (doubled) step and a second behind
        viewer.until(lambda: viewer.on(TRACK_TOPIC)[-1][0] >= last_ns - 2 * NS, "the track")
        tracks = viewer.on(TRACK_TOPIC)
        assert len(tracks) >= 9
        assert all(len(msg["poses"]) <= 20 for _, msg in tracks)
        assert len(tracks[-1][1]["poses"]) >= 10   # thinned, still covering the flight
        assert tracks[-1][1]["poses"][0]["position"]["x"] == 0.0
    finally:
        viewer.close()
        small.close()


def test_port_in_use_is_a_live_view_error(view):
    with pytest.raises(LiveViewError, match=f"127.0.0.1:{view.port}"):
        LiveView.start(port=view.port)
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen()
        port = sock.getsockname()[1]
        with pytest.raises(LiveViewError, match=f"cannot listen on 127.0.0.1:{port}"):
            LiveView.start(port=port)
    with pytest.raises(LiveViewError, match="127.0.0.1:70000"):
        LiveView.start(port=70000)


def test_a_stuck_viewer_does_not_block_publish(view):
    """A viewer that subscribes and then does not read: publish goes on, the SDK drops that
    viewer's oldest queued messages, and the viewer, reading again, is still served."""
    n, payload = 20_000, {"blob": "x" * 2000}   # ~40 MB: past the socket's and SDK's buffers
    with Viewer(view.url, max_queue=1) as stuck:   # its client stops reading off the socket
        view.publish("/mavlink/in/BULK", "mavlink.BULK", {"type": "object"}, payload, 6 * NS)
        stuck.subscribe("/mavlink/in/BULK")
        deadline = time.monotonic() + WAIT_S
        while not stuck.messages:   # until the subscription has taken effect
            assert time.monotonic() < deadline, "the subscription took no effect"
            view.publish("/mavlink/in/BULK", "mavlink.BULK", {"type": "object"}, payload,
                         6 * NS)
            stuck.pump()
        done = threading.Event()

        def flood() -> None:   # 1 us apart: one broadcast of the time, no control backlog
            for k in range(1, n + 1):
                view.publish("/mavlink/in/BULK", "mavlink.BULK", {"type": "object"},
                             payload, 6 * NS + 1000 * k)
            done.set()

        threading.Thread(target=flood, daemon=True).start()
        assert done.wait(120), "publish blocked behind a viewer that does not read"
        assert view.errors == 0 and view.running
        got = len(stuck.messages)
        while True:   # what reached it: less than was published
            stuck.pump()
            if len(stuck.messages) == got:
                stuck.pump()
                if len(stuck.messages) == got:
                    break
            got = len(stuck.messages)
        assert 0 < got < n, got
        last = 6 * NS + 1000 * (n + 1)
        view.publish("/mavlink/in/BULK", "mavlink.BULK", {"type": "object"}, payload, last)
        stuck.until(lambda: stuck.messages[-1][1] == last, "the message after the flood")


def test_an_error_stops_the_live_view_not_the_caller(view):
    """A publish that fails (here: a payload JSON cannot carry) is counted and stops the
    live view; it raises nothing, and later publishes do nothing."""
    view.publish("/bad", "x.Bad", {"type": "object"}, {"x": object()}, NS)
    assert view.errors == 1 and "TypeError" in view.error and not view.running
    _pose(view, 0)
    assert view.errors == 1 and view.messages == 0
    deadline = time.monotonic() + WAIT_S
    while True:   # the server stops on a thread of its own
        try:
            with socket.create_connection(("127.0.0.1", view.port), timeout=1):
                pass
        except OSError:
            break
        assert time.monotonic() < deadline, "the server still listens"
        time.sleep(0.05)
    view.close()   # closing a stopped view is fine


def test_latched_channels():
    assert latched("/plan/path", POSES) and latched("/plan/mission", "mintime.mission")
    assert latched("/mission/vehicle", "mintime.vehicle_mission")
    assert latched("/tf", "foxglove.FrameTransform")
    assert not latched("/mavlink/in/HEARTBEAT", "mavlink.HEARTBEAT")
    assert not latched("/vehicle/pose", POSE) and not latched("/bridge/events", "foxglove.Log")
    assert not latched("/vehicle/location", "foxglove.LocationFix")
    assert not latched(FIGURES_TOPIC, FIGURES["title"])


# -- the messages against Foxglove's published schemas ------------------------------------

def _published(name: str) -> dict:
    """A published schema (``foxglove.X`` -> ``tests/data/foxglove_schemas/X.json``)."""
    return json.loads((DATA / f"{name.removeprefix('foxglove.')}.json").read_text())


def test_our_schemas_are_json_schemas():
    for schema in [*FOXGLOVE.values(), FIGURES]:
        jsonschema.Draft202012Validator.check_schema(schema)
    for name in ("PoseInFrame", "PosesInFrame", "Log", "LocationFix", "FrameTransform"):
        assert _published(f"foxglove.{name}")["title"] == f"foxglove.{name}"


def test_every_foxglove_message_we_write_validates_against_the_published_schema(tmp_path):
    """Written through FlightLog and read back with mcap: each foxglove.* message validates
    against Foxglove's published schema, and every message against its channel's own."""
    path = tmp_path / "flight.mcap"
    q = (math.cos(0.3), 0.0, 0.0, math.sin(0.3))
    with FlightLog(path) as log:
        log.pose("/vehicle/pose", 1.0, 2.0, -3.0, q, 10, 1_500_000_000)
        log.pose("/vehicle/truth_pose", 1.1, 2.1, -3.1, q, 11, 1_500_000_001)
        log.foxglove("/plan/path", POSES, _plan(), 12, 0)
        for level in ("debug", "info", "warning", "error"):
            log.event(level, f"an event at {level}", 13, 2 * NS)
        for level in range(8):
            log.vehicle_event(level, "the vehicle says", 14, 2 * NS + level)
        log.location("/vehicle/location", 47.397742, 8.545594, 488.1, 15, 3 * NS)
        log.pose("/vehicle/pose", math.nan, 2.0, -3.0, q, 15, 3 * NS)   # skipped
        log.location("/vehicle/location", math.inf, 8.5, 488.0, 15, 3 * NS)   # skipped
        log.document("/tf", FRAME_TRANSFORM["title"], FRAME_TRANSFORM, world_to_ned(0), 16, 0)
        log.document(FIGURES_TOPIC, FIGURES["title"], FIGURES,
                     figures(0.12, 7.5, 10.0, 0.01, 4 * NS), 17, 4 * NS)
        log.document(FIGURES_TOPIC, FIGURES["title"], FIGURES,
                     figures(float("nan"), None, 10.0, float("inf"), 5 * NS), 18, 5 * NS)
        assert log.skipped == 2
    seen: dict[str, int] = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            doc = json.loads(message.data)
            jsonschema.validate(doc, json.loads(schema.data))
            if schema.name.startswith("foxglove."):
                jsonschema.validate(doc, _published(schema.name))
            seen[schema.name] = seen.get(schema.name, 0) + 1
            if channel.topic == FIGURES_TOPIC and doc["timestamp"] == foxglove_time(5 * NS):
                assert doc["tracking_error_m"] is None and doc["speed_m_s"] is None
                assert doc["link_loss_fraction"] is None and doc["v_max_m_s"] == 10.0
    assert seen == {POSE: 2, POSES: 1, "foxglove.Log": 12, "foxglove.LocationFix": 1,
                    "foxglove.FrameTransform": 1, FIGURES["title"]: 2}


def test_location_fix_and_figures():
    fix = location_fix(47.5, 8.5, 500.0, 3 * NS + 5)
    assert fix["timestamp"] == {"sec": 3, "nsec": 5}
    assert (fix["latitude"], fix["longitude"], fix["altitude"]) == (47.5, 8.5, 500.0)
    jsonschema.validate(fix, _published("foxglove.LocationFix"))
    fig = figures(0.1, 2.0, 3.0, 0.5, NS)
    assert fig == {"timestamp": {"sec": 1, "nsec": 0}, "tracking_error_m": 0.1,
                   "speed_m_s": 2.0, "v_max_m_s": 3.0, "link_loss_fraction": 0.5}
    jsonschema.validate(fig, FIGURES)


def test_world_to_ned_stands_ned_upright():
    """The transform's rotation takes NED's axes to ENU's north, east and down."""
    r = world_to_ned()["rotation"]
    w, x, y, z = r["w"], r["x"], r["y"], r["z"]

    def rotate(v):   # q v q*, for a unit quaternion
        vx, vy, vz = v
        tx, ty, tz = 2 * (y * vz - z * vy), 2 * (z * vx - x * vz), 2 * (x * vy - y * vx)
        return (vx + w * tx + y * tz - z * ty, vy + w * ty + z * tx - x * tz,
                vz + w * tz + x * ty - y * tx)

    assert rotate((1, 0, 0)) == pytest.approx((0, 1, 0), abs=1e-12)   # north: ENU's y
    assert rotate((0, 1, 0)) == pytest.approx((1, 0, 0), abs=1e-12)   # east: ENU's x
    assert rotate((0, 0, 1)) == pytest.approx((0, 0, -1), abs=1e-12)  # down: -z


# -- the layout ----------------------------------------------------------------------------

def _panel_ids(node) -> list[str]:
    if isinstance(node, str):
        return [node]
    return _panel_ids(node["first"]) + _panel_ids(node["second"])


def test_layout_names_the_channels_we_serve():
    """tools/foxglove/mintime-layout.json: Foxglove's layout file (configById and the
    mosaic of panel ids), its panels on topics the log and the live view write."""
    layout = json.loads(LAYOUT.read_text())
    panels = _panel_ids(layout["layout"])
    assert sorted(panels) == sorted(layout["configById"])
    kinds = {p.split("!")[0] for p in panels}
    assert kinds == {"3D", "map", "Plot", "RosOut"}
    config = layout["configById"]
    three_d = next(v for k, v in config.items() if k.startswith("3D!"))
    assert {"/vehicle/pose", "/vehicle/truth_pose", "/plan/path", TRACK_TOPIC} <= \
        set(three_d["topics"])
    plot = next(v for k, v in config.items() if k.startswith("Plot!"))
    fields = {p["value"].removeprefix(FIGURES_TOPIC + ".") for p in plot["paths"]}
    assert fields == set(FIGURES["properties"]) - {"timestamp"}
    logs = {v["topicToRender"] for k, v in config.items() if k.startswith("RosOut!")}
    assert logs == {"/bridge/events", "/vehicle/events"}
    maps = [v for k, v in config.items() if k.startswith("map!")]
    assert maps[0]["followTopic"] == "/vehicle/location"
