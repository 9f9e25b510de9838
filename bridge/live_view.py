"""The live view (``--live``): the flight log's channels served to Foxglove as they are
written, over the Foxglove WebSocket protocol (subprotocol ``foxglove.sdk.v1``).

The server is Foxglove's own (``foxglove-sdk``, a Rust core) on a ``foxglove.Context`` of
the live view's own, so nothing else in the process logs to it and it logs nowhere else.
The flight log calls ``publish`` for each record it writes; a viewer subscribes to the
topics its panels show, and the SDK sends only those.

Contract for the flight:

- ``publish`` never blocks and never raises: the SDK queues each message per viewer and,
  when a viewer reads too slowly, drops that viewer's oldest queued messages (its control
  queue full, it disconnects that viewer); an error of ours or of the SDK is counted
  (``errors``, the first in ``error``) and stops the live view, never the flight.
- It costs the flight little: a message on a channel nobody subscribes to goes no further
  than a check; the others wait in a queue that a thread of the live view hands to the
  SDK every ``flush_wall_s`` of wall time, in one burst, so that the server's threads wake
  up once a batch, not once a message (a wake-up costs far more than a message).
- Times are the vehicle's clock (ns since its boot; the log's ``publish_time``): each
  message's log time, and the server's time (the ``time`` capability), broadcast as the
  newest message's time after each batch (at most once per ``time_step_s`` of it), so a
  viewer of a flight at a speed-up plays at that speed-up.
- A viewer that connects late still gets the documents (the plan ``/plan/path``, the
  mission, ...): the latest message of every latched channel (``latched``) is logged
  again when a viewer subscribes to it. The SDK logs to every subscriber of a channel
  (its Python API cannot address one viewer), so the viewers already there get that
  message again; for a document or a path that is harmless.
- ``/vehicle/track``: the estimate's track so far (``foxglove.PosesInFrame``), one pose
  per ``track_step_s`` of vehicle time from ``/vehicle/pose``, at most ``max_track_poses``
  (past that every other pose goes and the step doubles), sent every
  ``track_publish_s`` of vehicle time while someone watches it, and on subscribing.
- ``/tf``: ``ned`` placed in an upright ``world`` (``bridge.foxglove_schemas.world_to_ned``),
  latched, so a 3D panel shows the flight with the sky up.
- ``/live/figures`` (``LiveFigures``): the pilot's figures, the live view's only.
"""

from __future__ import annotations

import json
import math
import threading
from collections import deque

import foxglove
import orjson
from foxglove.websocket import Capability, ChannelView, Client, ServerListener

from bridge.foxglove_schemas import FIGURES, FIGURES_TOPIC, figures, world_to_ned
from bridge.schemas import FOXGLOVE, foxglove_time

#: the estimate's pose, the source of the track
POSE_TOPIC = "/vehicle/pose"
TRACK_TOPIC = "/vehicle/track"
TF_TOPIC = "/tf"
#: schemas of channels that stream (each message replaces nothing): never latched
_STREAM_SCHEMAS = frozenset({"foxglove.PoseInFrame", "foxglove.Log", "foxglove.LocationFix"})
_TRACK_SCHEMA = FOXGLOVE["foxglove.PosesInFrame"]
_TF_SCHEMA = FOXGLOVE["foxglove.FrameTransform"]
_NS = 1_000_000_000
#: the channels a layout shows, made when the view starts: advertised to a viewer as it
#: connects, not while it may be subscribing to the channels it has just been told of
#: (the SDK can advertise a channel new to a viewer before it takes subscriptions to it)
KNOWN_CHANNELS = {
    POSE_TOPIC: FOXGLOVE["foxglove.PoseInFrame"],
    "/vehicle/truth_pose": FOXGLOVE["foxglove.PoseInFrame"],
    "/vehicle/location": FOXGLOVE["foxglove.LocationFix"],
    "/plan/path": FOXGLOVE["foxglove.PosesInFrame"],
    "/bridge/events": FOXGLOVE["foxglove.Log"],
    "/vehicle/events": FOXGLOVE["foxglove.Log"],
    FIGURES_TOPIC: FIGURES,
}


class LiveViewError(OSError):
    """The live view cannot start (the port is taken, the host is not this machine's): an
    OSError, so a caller catches it without loading this module."""


def latched(topic: str, schema_name: str) -> bool:
    """Whether a channel's latest message is sent again to a viewer that subscribes late:
    the documents and paths (the plan, the mission, the vehicle's response, ``/tf``), not
    the streams (MAVLink, poses, events, fixes, the figures)."""
    return not (topic.startswith("/mavlink/") or topic == FIGURES_TOPIC
                or schema_name in _STREAM_SCHEMAS)


def _schema_bytes(schema: bytes | str | dict) -> bytes:
    if isinstance(schema, bytes):
        return schema
    if isinstance(schema, str):
        return schema.encode()
    return json.dumps(schema).encode()


class _Listener(ServerListener):
    """The server's callbacks, passed on to the live view once there is one (the server
    starts first: its port is the view's). A callback only notes what happened: the SDK
    calls it on its own thread, where calling the server again is not safe."""

    def __init__(self) -> None:
        self.view: LiveView | None = None

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        if self.view is not None:
            self.view._subscribed.append(channel.topic)   # answered on the view's thread


class LiveView:
    """A Foxglove WebSocket server mirroring the flight log; ``LiveView.start`` makes one."""

    def __init__(self, server, context: foxglove.Context, host: str, *, track_step_s: float,
                 track_publish_s: float, time_step_s: float, max_track_poses: int,
                 flush_wall_s: float) -> None:
        self._server = server
        self._context = context
        self.host = host
        #: the port the server listens on (the one bound, when started with port 0)
        self.port: int = server.port
        #: publishes and callbacks that failed; the first stops the live view
        self.errors = 0
        #: the first failure, as text; None while there is none
        self.error: str | None = None
        #: messages logged to the server (viewers subscribed or not)
        self.messages = 0
        self._lock = threading.Lock()
        self._stopped = False
        self._stop_lock = threading.Lock()   # one stop at a time: close waits for _fail's
        self._channels: dict[str, foxglove.Channel] = {}
        #: topic -> (its channel, latched, the pose the track is made of)
        self._topics: dict[str, tuple[foxglove.Channel, bool, bool]] = {}
        #: (channel, payload, ns) to log, for channels someone subscribes to
        self._queue: deque = deque()
        #: topics a viewer subscribed to since the last batch
        self._subscribed: deque = deque()
        self._flush_wall_s = flush_wall_s
        self._wake = threading.Event()
        self._latest: dict[str, tuple[bytes, int]] = {}   # latched topic -> (payload, ns)
        self._newest_ns = 0
        self._broadcast_ns: int | None = None
        self._time_step_ns = int(time_step_s * _NS)
        self._track: list[dict] = []
        self._track_ns: int | None = None                 # the newest track pose's time
        self._track_step_ns = int(track_step_s * _NS)
        self._track_publish_ns = int(track_publish_s * _NS)
        self._track_sent_ns: int | None = None
        self._max_track = max(2, max_track_poses)
        self._track_channel = self._channel(TRACK_TOPIC, _TRACK_SCHEMA["title"],
                                            _schema_bytes(_TRACK_SCHEMA))
        self._channel(TF_TOPIC, _TF_SCHEMA["title"], _schema_bytes(_TF_SCHEMA))
        for topic, schema in KNOWN_CHANNELS.items():
            self._channel(topic, schema["title"], _schema_bytes(schema))
        self._latest[TF_TOPIC] = (orjson.dumps(world_to_ned(0)), 0)
        self._flusher = threading.Thread(target=self._flush_loop, name="live-view-flush",
                                         daemon=True)
        self._flusher.start()

    @classmethod
    def start(cls, host: str = "127.0.0.1", port: int = 8765, *, track_step_s: float = 0.2,
              track_publish_s: float = 1.0, time_step_s: float = 0.02,
              max_track_poses: int = 2000, flush_wall_s: float = 0.04) -> LiveView:
        """Listen on ``host``:``port`` (port 0: a free one, then in ``.port``).
        ``time_step_s``: the vehicle time between two broadcasts of the server's time;
        ``flush_wall_s``: the wall time between two batches handed to the server.
        Raises ``LiveViewError`` naming host:port if the server cannot listen there."""
        if not 0 <= port <= 65535:
            raise LiveViewError(f"live view: cannot listen on {host}:{port}: "
                                f"a port is 0..65535")
        context = foxglove.Context()
        listener = _Listener()
        try:
            server = foxglove.start_server(name="mintime", host=host, port=port,
                                           capabilities=[Capability.Time],
                                           server_listener=listener, context=context)
        except Exception as exc:   # the SDK's bind and address errors are RuntimeErrors
            detail = str(exc).removeprefix("FoxgloveError: ")
            raise LiveViewError(f"live view: cannot listen on {host}:{port}: {detail}") \
                from exc
        try:
            view = cls(server, context, host, track_step_s=track_step_s,
                       track_publish_s=track_publish_s, time_step_s=time_step_s,
                       max_track_poses=max_track_poses, flush_wall_s=flush_wall_s)
        except BaseException:
            server.stop()
            raise
        listener.view = view
        return view

    @property
    def url(self) -> str:
        """The address a viewer opens (Foxglove: Open connection, Foxglove WebSocket)."""
        return f"ws://{self.host}:{self.port}"

    @property
    def running(self) -> bool:
        """False once closed or stopped by an error."""
        return not self._stopped

    # -- what the flight log calls ------------------------------------------------------

    def publish(self, topic: str, schema_name: str, schema: bytes | str | dict,
                payload: bytes | dict, vehicle_ns: int) -> None:
        """Mirror one record: ``payload`` (JSON bytes, or a dict to encode) on ``topic``,
        whose JSON schema is ``schema`` (named ``schema_name``), at ``vehicle_ns`` (the
        vehicle's clock, ns). Never blocks, never raises (``errors``)."""
        if self._stopped:
            return
        try:
            self._publish(topic, schema_name, schema, payload, max(0, int(vehicle_ns)))
        except Exception as exc:   # the flight goes on without the live view
            self._fail(exc)

    def _publish(self, topic: str, schema_name: str, schema, payload, t_ns: int) -> None:
        known = self._topics.get(topic)
        if known is None:
            channel = self._channels.get(topic) or \
                self._channel(topic, schema_name, _schema_bytes(schema))
            known = self._topics[topic] = (channel, latched(topic, schema_name),
                                           topic == POSE_TOPIC)
        channel, is_latched, is_pose = known
        data = payload if isinstance(payload, bytes) else \
            orjson.dumps(payload, option=orjson.OPT_SERIALIZE_NUMPY)
        if is_latched:
            with self._lock:
                self._latest[topic] = (data, t_ns)
        if t_ns > self._newest_ns:
            self._newest_ns = t_ns
        if channel.has_sinks():
            self._queue.append((channel, data, t_ns))
        self.messages += 1
        if is_pose:
            self._track_pose(data, t_ns)

    # -- the batches --------------------------------------------------------------------

    def _flush_loop(self) -> None:
        """Every ``flush_wall_s``: the queued messages to the server, then its time."""
        while not self._stopped:
            self._wake.wait(self._flush_wall_s)
            try:
                self._flush()
            except Exception as exc:   # on our thread: nothing may escape
                self._fail(exc)
                return

    def _flush(self) -> None:
        subscribed = self._subscribed
        while subscribed:
            self._on_subscribe(subscribed.popleft())
        queue = self._queue
        while queue:
            channel, data, t_ns = queue.popleft()
            channel.log(data, log_time=t_ns)
        with self._lock:
            newest, last = self._newest_ns, self._broadcast_ns
            due = newest > 0 and (last is None or newest - last >= self._time_step_ns)
            if due:
                self._broadcast_ns = newest
        if due:
            self._server.broadcast_time(newest)

    def _channel(self, topic: str, schema_name: str, schema: bytes) -> foxglove.Channel:
        channel = foxglove.Channel(
            topic, message_encoding="json", context=self._context,
            schema=foxglove.Schema(name=schema_name, encoding="jsonschema", data=schema))
        self._channels[topic] = channel
        return channel

    # -- the track ----------------------------------------------------------------------

    def _track_pose(self, data: bytes, t_ns: int) -> None:
        """Add the pose to the track if ``track_step_s`` has passed since the last one (or
        the clock went back: a new clock), and send the track when due and watched."""
        with self._lock:
            if self._track_ns is not None and 0 <= t_ns - self._track_ns < self._track_step_ns:
                return
        pose = orjson.loads(data)["pose"]
        with self._lock:
            self._track.append(pose)
            self._track_ns = t_ns
            if len(self._track) > self._max_track:
                self._track = self._track[::2]
                self._track_step_ns *= 2
            due = self._track_sent_ns is None or \
                not 0 <= t_ns - self._track_sent_ns < self._track_publish_ns
        if due and self._track_channel.has_sinks():
            self._log_track()

    def _log_track(self) -> None:
        with self._lock:
            if self._track_ns is None:
                return
            t_ns, poses = self._track_ns, list(self._track)
            self._track_sent_ns = t_ns
        msg = {"timestamp": foxglove_time(t_ns), "frame_id": "ned", "poses": poses}
        self._track_channel.log(orjson.dumps(msg), log_time=t_ns)

    # -- viewers ------------------------------------------------------------------------

    def _on_subscribe(self, topic: str) -> None:
        """A viewer subscribed (on the view's thread, not in the SDK's callback, which
        must not call back into the server): the vehicle's time now, then a latched
        channel's latest message, or the track, again."""
        if self._stopped:
            return
        try:
            with self._lock:
                now = self._newest_ns or None
                if now is not None:
                    self._broadcast_ns = now
            if now is not None:
                self._server.broadcast_time(now)
            if topic == TRACK_TOPIC:
                self._log_track()
                return
            with self._lock:
                latest = self._latest.get(topic)
            channel = self._channels.get(topic)
            if latest is not None and channel is not None:
                channel.log(latest[0], log_time=latest[1])
        except Exception as exc:   # the flight goes on without the live view
            self._fail(exc)

    # -- stopping -----------------------------------------------------------------------

    def _fail(self, exc: BaseException) -> None:
        """Count the failure; the first stops the server, on a thread of its own (this may
        be the flight's thread, or the SDK's, which stopping waits for)."""
        with self._lock:
            self.errors += 1
            first = self.error is None
            if first:
                self.error = f"{type(exc).__name__}: {exc}"
            self._stopped = True
        self._wake.set()
        if first:
            threading.Thread(target=self._stop_server, name="live-view-stop",
                             daemon=True).start()

    def _stop_server(self) -> None:
        with self._stop_lock:
            try:
                self._server.stop()   # a second stop does nothing
            except Exception:   # stopping a server that failed: nothing more to do
                pass

    def close(self) -> None:
        """Hand the server what is queued, stop it (its viewers are disconnected) and
        close the channels."""
        if not self._stopped:
            try:
                self._flush()
            except Exception as exc:   # closing: the flight is over, nothing to stop
                self._fail(exc)
        with self._lock:
            self._stopped = True
        self._wake.set()
        if self._flusher is not threading.current_thread():
            self._flusher.join(timeout=5.0)
        self._stop_server()
        for channel in list(self._channels.values()):
            channel.close()

    def __enter__(self) -> LiveView:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class LiveFigures:
    """The pilot's figures on ``FIGURES_TOPIC`` (``bridge.foxglove_schemas.figures``), at
    most one per ``period_s`` of vehicle time: the live view's only, never logged.

    Called with each estimate the vehicle sends (LOCAL_POSITION_NED, once the link has
    handled it: ``VehicleLink.on_estimate``), it reads what the flight computes already:
    the live tracking check's error for that very estimate (``FlightMonitor.last_tracking``;
    null when the plan is not being measured), the estimate's horizontal speed against
    ``v_max_m_s`` (the plan's speed limit), and the link's loss (MAVLink sequence gaps
    over all frames expected, ``VehicleLink.lost_frames`` and ``received``). Built only
    with ``--live``: a flight without it pays nothing.
    """

    def __init__(self, view: LiveView, link, monitor, v_max_m_s: float | None,
                 period_s: float = 0.1) -> None:
        self._view = view
        self._link = link
        self._monitor = monitor
        self._v_max = v_max_m_s
        self._period_ms = max(1, round(period_s * 1000))
        self._next_ms: int | None = None
        self._schema = _schema_bytes(FIGURES)
        #: figures published
        self.published = 0

    def __call__(self, msg) -> None:
        t_ms = msg.time_boot_ms
        nxt = self._next_ms
        if nxt is not None and 0 < nxt - t_ms <= self._period_ms:
            return   # not due (a stamp far back is a new clock: due)
        self._next_ms = t_ms + self._period_ms
        t_s = t_ms / 1000.0
        last = self._monitor.last_tracking if self._monitor is not None else None
        tracking = last[1] if last is not None and last[0] == t_s else None
        link = self._link
        expected = link.lost_frames + link.received
        loss = link.lost_frames / expected if expected else None
        t_ns = t_ms * 1_000_000
        self._view.publish(FIGURES_TOPIC, FIGURES["title"], self._schema,
                           figures(tracking, math.hypot(msg.vx, msg.vy), self._v_max, loss,
                                   t_ns), t_ns)
        self.published += 1
