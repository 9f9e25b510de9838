"""One MAVLink link: a MAVLink 2 encoder and a per-datagram parser (``MavlinkLink``),
on a loopback UDP socket (``UdpLink``; in memory for lockstep: ``memory_link``).

PX4 SITL conventions (``docs/mavlink.md``, Ports and ids): the link binds 127.0.0.1:port and
sends to a default remote until a valid frame arrives; from then on it answers the
last sender, from the same socket, so both ``udpin`` and ``udpout`` clients work.

Each datagram is parsed on its own with pymavlink's robust parser: garbage, bad CRCs,
unknown incompat flags, bad signatures and frames cut short are dropped and counted by
kind (``DropCounters``), and parsing resumes at the next frame. Loopback only.
"""

from __future__ import annotations

import errno
import socket
import struct
import time
from collections import Counter

from pymavlink.dialects.v20 import common as mavlink2

from sim.mavlink.signing import UNSIGNED_ALLOWED

#: fastcrc's CRC-16/MCRF4XX, as pymavlink uses it (None without fastcrc: pymavlink packs).
mcrf4xx = getattr(mavlink2, "mcrf4xx", None)

LOOPBACK = "127.0.0.1"
MAX_DATAGRAMS_PER_POLL = 2000
MAX_DATAGRAM = 1400  # bytes: under a 1500-byte MTU, as PX4's UDP links batch

DROP_KINDS = ("garbage", "bad_crc", "bad_incompat_flags", "bad_signature", "malformed",
              "truncated", "unknown_msgid", "wrong_target", "rejected_setpoint",
              "rejected_command", "rejected_param", "send_error")


def classify_bad_data(reason: str) -> str:
    """The drop kind of a pymavlink MAVLink_bad_data reason."""
    if "prefix" in reason:
        return "garbage"
    if "CRC" in reason:
        return "bad_crc"
    if "incompat_flags" in reason:
        return "bad_incompat_flags"
    if "signature" in reason:
        return "bad_signature"
    return "malformed"


class DropCounters(Counter):
    """Counts of dropped input by kind; ``first(kind)`` is true once per kind."""

    def __init__(self) -> None:
        super().__init__()
        self._reported: set[str] = set()

    def add(self, kind: str, n: int = 1) -> bool:
        """Count ``n`` drops of ``kind``; True if this is the first of its kind."""
        self[kind] += n
        if kind in self._reported:
            return False
        self._reported.add(kind)
        return True


_HEADER_V2 = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")


def _capture(_mav, crc_extra: int, payload: bytes, force_mavlink1: bool = False):
    return crc_extra, payload


def frame_v2(msg, seq: int, system_id: int, component_id: int) -> bytes:
    """An unsigned MAVLink 2 frame of ``msg``, byte for byte what ``msg.pack`` makes.

    pymavlink's ``pack`` builds the payload with the message's own ``struct`` (kept here:
    it knows the field order and the arrays), then spends most of its time in ``_pack``
    on header objects and incremental CRC objects. Here the payload is taken from
    ``pack`` itself (its ``_pack`` shadowed on the instance) and framed directly: the
    trailing zeros of the payload dropped (MAVLink 2 truncation, at least one byte
    kept), header, CRC-16/MCRF4XX over header, payload and CRC_EXTRA (fastcrc, as
    pymavlink uses). A fraction of pymavlink's cost per message (``benchmarks/bench_sim.py
    --micro`` prints both).
    """
    msg._pack = _capture
    try:
        crc_extra, payload = msg.pack(None)
    finally:
        del msg._pack
    payload = payload.rstrip(b"\0") or payload[:1]
    msg_id = msg._header.msgId
    head = _HEADER_V2.pack(0xFD, len(payload), 0, 0, seq, system_id, component_id,
                           msg_id & 0xFFFF, msg_id >> 16)
    body = head + payload
    return body + _CRC.pack(mcrf4xx(body[1:] + bytes((crc_extra,)), 0xFFFF))


class MavlinkLink:
    """A MAVLink 2 link's framing: the encoder (signing, datagram packing), the
    per-datagram parser and the drop counters. Subclasses move the datagrams:
    ``UdpLink`` on a loopback socket, ``sim.mavlink.memory_link.MemoryLink`` in memory
    (lockstep). ``port`` and ``remote`` name the link's ends for the banner."""

    sock = None          # a UDP link's socket (the server polls it); None in memory
    port = 0
    remote: tuple[str, int] = (LOOPBACK, 0)

    def __init__(self, name: str, system_id: int = 1, component_id: int = 1,
                 signing_key: bytes | None = None) -> None:
        self.name = name
        self.peer_known = False
        self.encoder = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.parser = mavlink2.MAVLink(None)
        self.parser.robust_parsing = True
        self.drops = DropCounters()
        self.sent = 0
        self.received = 0
        self._pending: list[bytes] = []
        self._pending_len = 0
        if signing_key is not None:
            self._setup_signing(signing_key)

    def _setup_signing(self, key: bytes) -> None:
        for mav in (self.encoder, self.parser):
            mav.signing.secret_key = key
            mav.signing.allow_unsigned_callback = lambda _mav, msg_id: msg_id in UNSIGNED_ALLOWED
        self.encoder.signing.sign_outgoing = True
        self.encoder.signing.link_id = 0
        # 10 µs units since 2015-01-01, as the signing specification asks.
        self.encoder.signing.timestamp = int((time.time() - 1420070400) * 100_000)

    def send(self, msg) -> None:
        """Encode one message and queue it; ``flush`` puts the queue on the wire.

        Messages made due by the same loop pass share datagrams of up to
        ``MAX_DATAGRAM`` bytes, as PX4 does: every MAVLink parser (pymavlink, MAVSDK,
        QGroundControl) reads several frames from one datagram, and a sendto costs more
        than the frames in it.
        """
        enc = self.encoder
        buf = msg.pack(enc) if enc.signing.sign_outgoing or mcrf4xx is None else \
            frame_v2(msg, enc.seq, enc.srcSystem, enc.srcComponent)
        enc.seq = (enc.seq + 1) % 256
        if self._pending_len + len(buf) > MAX_DATAGRAM:
            self.flush()
        self._pending.append(buf)
        self._pending_len += len(buf)
        self.sent += 1

    @property
    def pending(self) -> bool:
        """Whether ``send`` queued anything not yet on the wire."""
        return bool(self._pending)

    def _parse_datagram(self, data: bytes) -> list:
        p = self.parser
        p.buf = bytearray()
        p.buf_index = 0
        p.expected_length = mavlink2.HEADER_LEN_V1 + 2
        p.have_prefix_error = False
        good = []
        try:
            msgs = p.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - pymavlink raises bare errors on odd input
            self.drops.add("malformed")
            return good
        for m in msgs:
            if isinstance(m, mavlink2.MAVLink_bad_data):
                self.drops.add(classify_bad_data(str(getattr(m, "reason", ""))))
            elif isinstance(m, mavlink2.MAVLink_unknown):
                self.drops.add("unknown_msgid")
            else:
                good.append(m)
        if p.buf_len() > 0:
            self.drops.add("truncated")
        self.received += len(good)
        return good

    def flush(self) -> None:
        """Send what ``send`` queued, in as few datagrams as fit."""
        if not self._pending:
            return
        data = b"".join(self._pending)
        self._pending.clear()
        self._pending_len = 0
        self._write(data)

    def _write(self, data: bytes) -> None:
        raise NotImplementedError

    def receive(self) -> list[tuple[object, tuple[str, int]]]:
        """Every valid message waiting, with its sender (bounded per call)."""
        raise NotImplementedError

    def close(self) -> None:
        pass


class UdpLink(MavlinkLink):
    """A MAVLink link on a loopback UDP socket."""

    def __init__(self, name: str, bind_port: int, default_remote_port: int,
                 system_id: int = 1, component_id: int = 1,
                 signing_key: bytes | None = None) -> None:
        super().__init__(name, system_id, component_id, signing_key)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((LOOPBACK, bind_port))
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self.remote = (LOOPBACK, default_remote_port)

    def _write(self, data: bytes) -> None:
        try:
            self.sock.sendto(data, self.remote)
        except OSError:
            # Nobody listening (ECONNREFUSED on loopback) or a full buffer: count, go on.
            self.drops.add("send_error")

    def receive(self) -> list[tuple[object, tuple[str, int]]]:
        """Every valid message waiting on the socket, with its sender (bounded per call)."""
        out = []
        for _ in range(MAX_DATAGRAMS_PER_POLL):
            try:
                data, addr = self.sock.recvfrom(65535)
            except BlockingIOError:
                break
            except OSError as exc:
                if exc.errno in (errno.ECONNREFUSED, errno.ECONNRESET):
                    continue  # an ICMP error from an earlier send; not input
                raise
            msgs = self._parse_datagram(data)
            if msgs:
                self.remote = addr
                self.peer_known = True
            out.extend((m, addr) for m in msgs)
        return out

    def close(self) -> None:
        self.sock.close()
