"""PX4's events as text: why it refuses to arm, fails over, or warns.

PX4 (v1.13 on) reports most of what it has to say in MAVLink EVENT messages, not
STATUSTEXT: an event id and argument bytes, whose text is in the vehicle's own event
definitions (https://mavlink.io/en/services/events.html). A ground station reads where
those are from the autopilot's COMPONENT_METADATA (the general metadata file, a MAVLink
FTP URI) and downloads them over MAVLink FTP; so does the companion, once, before
arming (``fetch_definitions``). The FTP client is pymavlink's own (``pymavlink.mavftp``),
driven through the companion's link so that every other message is still read, handled
and logged meanwhile (``_LinkMaster``); the decoder is PX4's libevents parser as pyulog
ships it (``pyulog.libevents_parse``).

A vehicle that has none of this (our simulator, an older PX4, a link without FTP) says
so in a line, and its events, if any, are named by their id.
"""

from __future__ import annotations

import json
import lzma
import struct
import time
from collections import deque

from bridge.link_errors import LinkError

#: COMP_METADATA_TYPE_EVENTS in the general metadata file's ``metadataTypes``
_EVENTS_TYPE = 4
_MSG_ID_COMPONENT_METADATA = 397
_FTP_TIMEOUT_S = 10.0


class EventDecoder:
    """EVENT messages to (severity, text) with the vehicle's event definitions."""

    def __init__(self, definitions: dict | None = None) -> None:
        self._parser = None
        if definitions is not None:
            from pyulog.libevents_parse.parser import Parser

            parser = Parser()
            parser.load_definitions(definitions)
            parser.set_profile("normal")
            self._parser = parser

    @property
    def has_definitions(self) -> bool:
        return self._parser is not None

    def decode(self, msg) -> tuple[int, str]:
        """(MAV_SEVERITY-like external log level, text) of an EVENT message."""
        level = msg.log_levels & 0x0F
        event = None
        if self._parser is not None:
            try:
                event = self._parser.parse(msg.id, bytes(msg.arguments))
            except Exception:  # noqa: BLE001 - a definition that does not fit its bytes
                event = None
        if event is None:
            return level, f"[event {msg.id:#x}, not in the vehicle's event definitions]"
        return level, event.message()


class _LinkMaster:
    """What ``pymavlink.mavftp.MAVFTP`` needs of a connection (``mav`` to send with,
    ``recv_match`` for its replies, our ids), over a ``VehicleLink``: a wait for a reply
    polls the link, which reads, handles and logs everything else as always."""

    def __init__(self, link) -> None:
        self.link = link
        self.mav = link.transport.mav
        self.source_system = self.mav.srcSystem
        self.source_component = self.mav.srcComponent
        self.replies: deque = deque()

    def recv_match(self, type=None, blocking=False, timeout=None):  # noqa: A002 - pymavlink's
        deadline = time.monotonic() + (timeout or 0.0)
        while not self.replies:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            self.link.poll(min(left, 0.05))
        return self.replies.popleft()


def _ftp_path(uri: str) -> str | None:
    """The MAVLink FTP path of an ``mftp://[[;comp=N]]path`` URI; None for another scheme."""
    if not uri.startswith("mftp://"):
        return None
    path = uri[len("mftp://"):]
    if path.startswith("[;comp="):
        path = path[path.index("]") + 1:]
    return path


def _download(link, path: str) -> bytes:
    """A file of the vehicle's over MAVLink FTP (xz-decompressed if it is xz); OSError."""
    import logging

    from pymavlink import mavftp

    master = _LinkMaster(link)
    link.ftp_inbox = master.replies
    got: list[bytes] = []
    quiet = logging.getLogger().level
    logging.getLogger().setLevel(logging.CRITICAL)   # mavftp logs each step at INFO/ERROR
    try:
        ftp = mavftp.MAVFTP(master, link.target, 1)
        # mavftp calls back with None when it gives a transfer up (a session it ends
        # on a timeout): a file not read, not a file object
        ftp.cmd_get([path], callback=lambda fh: got.append(None if fh is None else fh.read()))
        ret = ftp.process_ftp_reply("OpenFileRO", timeout=_FTP_TIMEOUT_S)
    except (AttributeError, KeyError, TypeError, ValueError, struct.error) as exc:
        raise OSError(f"MAVLink FTP failed reading {path} ({type(exc).__name__}: {exc})") \
            from None
    finally:
        link.ftp_inbox = None
        logging.getLogger().setLevel(quiet)
    if not got or got[0] is None:
        raise OSError(f"MAVLink FTP could not read {path} ({ret.error_code.name})")
    data = got[0]
    return lzma.decompress(data) if path.endswith(".xz") else data


def fetch_definitions(link, timeout_s: float = 3.0) -> tuple[dict | None, str]:
    """The vehicle's event definitions (a libevents JSON document), and a line saying
    where they came from or why there are none."""
    from pymavlink.dialects.v20 import common as m

    link.state.component_metadata = None
    try:
        result, _ = link.command(m.MAV_CMD_REQUEST_MESSAGE, _MSG_ID_COMPONENT_METADATA,
                                 timeout_s=0.5, attempts=3)
    except LinkError:
        return None, "the vehicle does not answer a request for its COMPONENT_METADATA"
    if result != m.MAV_RESULT_ACCEPTED:
        return None, "the vehicle has no COMPONENT_METADATA (no event definitions)"
    try:
        link.wait_for(lambda: link.state.component_metadata is not None, timeout_s,
                      "COMPONENT_METADATA")
    except LinkError:
        return None, "the vehicle accepted but sent no COMPONENT_METADATA"
    general_uri = link.state.component_metadata
    path = _ftp_path(general_uri)
    if path is None:
        return None, f"its general metadata is not on the vehicle ({general_uri})"
    try:
        general = json.loads(_download(link, path))
        uri = next((t.get("uri", "") for t in general.get("metadataTypes", [])
                    if t.get("type") == _EVENTS_TYPE), None)
        if uri is None:
            return None, f"its general metadata ({general_uri}) lists no event definitions"
        events_path = _ftp_path(uri)
        if events_path is None:
            return None, f"its event definitions are not on the vehicle ({uri})"
        definitions = json.loads(_download(link, events_path))
    except (OSError, ValueError, lzma.LZMAError) as exc:
        return None, f"its event definitions could not be read: {exc}"
    return definitions, f"event definitions read from the vehicle ({uri})"
