"""Read a flight log (MCAP) front to back with a streaming reader, recovering what a cut
file holds.

A log written by ``mintime fly`` ends with a summary and an index; a killed bridge leaves
a file without them whose complete chunks are still readable in order. This reader never
relies on the summary: it walks the records from the start with
:class:`mcap.stream_reader.StreamReader` (CRCs checked), takes every message of every
complete chunk, and stops at the first record it cannot read, saying why. A chunk is
decompressed and checked as mcap's own reader does, and its records are split here
(``_chunk_records``: the message records without an object each).

Each channel becomes a :class:`~tools.analysis.topic.Topic`: its times as int64
arrays, its payloads compressed (``payload_store``), or not kept at all for a channel
``keep`` leaves out, so a log costs about its file's size and what its analysis reads.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile, McapError, UnsupportedCompressionError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Metadata, Schema
from mcap.stream_reader import CRCValidationError, StreamReader

from tools.analysis.log_format import MCAP_MAGIC as MAGIC
from tools.analysis.log_format import LogFileError
from tools.analysis.payload_store import LEVEL
from tools.analysis.topic import PayloadsNotKept, Topic

__all__ = ["LogFileError", "PayloadsNotKept", "RecoveredLog", "Topic", "read_log"]


@dataclass
class RecoveredLog:
    """What was read from one log file: our MCAP, or a tlog (``tlog_reader``) put in the
    same channels; a ULog (``ulog_reader``) fills only the file's figures here.

    Attributes:
        path: the file.
        topics: topic name -> :class:`Topic`.
        metadata: MCAP metadata records by name (``"mintime"``: versions, command line...).
        complete: the file ended with its footer (a normally closed log).
        stopped_at: why reading stopped early (None for a complete file).
        bytes_total, bytes_read: the file size and how far the readable records reach.
        messages: messages recovered.
        format: ``"mcap"``, ``"tlog"`` or ``"ulog"`` (``log_format.detect``).
        vehicle: the (system, component) whose messages are the vehicle's.
        notes: what the reader noticed and skipped (corrupt bytes, unknown messages).
        native: the reader's own object when it is not MCAP channels (pyulog's ``ULog``),
            for the exports.
    """

    path: Path
    topics: dict[str, Topic]
    metadata: dict[str, dict[str, str]]
    complete: bool
    stopped_at: str | None
    bytes_total: int
    bytes_read: int
    messages: int
    format: str = "mcap"
    vehicle: tuple[int, int] = (1, 1)
    notes: list[str] = field(default_factory=list)
    native: object = None

    def topic(self, name: str) -> Topic | None:
        t = self.topics.get(name)
        return t if t is not None and len(t) else None

    def decoded(self, name: str) -> list[dict]:
        t = self.topics.get(name)
        return t.decoded() if t is not None else []


class _Skipped:
    """What :class:`_Reader` yields for a record it skipped (read, not parsed)."""


class _Reader(StreamReader):
    """mcap's StreamReader, skipping the message indexes: a record of two numbers per
    message that a front-to-back read never uses, read whole (and CRC-summed) instead of
    parsed. A cut one raises as mcap's own read of it would (EndOfFile)."""

    def _read_record(self, opcode: int, length: int):
        if opcode == _OP_MESSAGE_INDEX:
            if len(self._stream.read(length)) != length:
                raise EndOfFile()
            return _SKIPPED
        return super()._read_record(opcode, length)


_SKIPPED = _Skipped()


class _CountingFile:
    """A read-only file wrapper that knows how many bytes were consumed."""

    def __init__(self, f) -> None:
        self._f = f
        self.count = 0

    def read(self, n: int = -1) -> bytes:
        data = self._f.read(n)
        self.count += len(data)
        return data


def read_log(path: str | Path, keep: Callable[[str], bool] | None = None) -> RecoveredLog:
    """Read ``path``; LogFileError if it is missing, empty or not MCAP at all.

    ``keep(topic)``: whether a channel's payloads are kept (None: every channel's); a
    channel left out keeps its times and, for ``/mavlink/in/*``, its sources."""
    path = Path(path)
    try:
        size = path.stat().st_size
        f = open(path, "rb")  # noqa: SIM115 - closed below
    except OSError as exc:
        raise LogFileError(f"{path}: cannot read: {exc.strerror or exc}") from None
    compressor = zstandard.ZstdCompressor(level=LEVEL)
    schemas: dict[int, Schema] = {}
    channels: dict[int, Topic] = {}
    topics: dict[str, Topic] = {}
    metadata: dict[str, dict[str, str]] = {}

    def channel(record: Channel) -> None:
        sch = schemas.get(record.schema_id)
        t = topics.get(record.topic)
        if t is None:
            t = Topic(record.topic, sch.name if sch else "", record.message_encoding,
                      keep is None or keep(record.topic), compressor)
            topics[record.topic] = t
        channels[record.id] = t

    with f:
        head = f.read(len(MAGIC))
        if not head:
            raise LogFileError(f"{path}: the file is empty (0 bytes): no flight log in it")
        if head != MAGIC[:len(head)]:
            raise LogFileError(f"{path}: not an MCAP file (it starts with {head[:8]!r}, an "
                               f"MCAP log starts with {MAGIC!r})")
        f.seek(0)
        counter = _CountingFile(f)
        reader = _Reader(counter, validate_crcs=True, emit_chunks=True)  # type: ignore[arg-type]
        complete, stopped_at, read_to, n = False, None, 0, 0
        try:
            for record in reader.records:
                kind = type(record)
                if kind is Chunk:
                    inside = _chunk_records(record)
                    for item in inside:
                        if type(item) is tuple:
                            t = channels.get(item[0])
                            if t is not None:
                                t.append(item[2], item[3], item[1], item[4])
                                n += 1
                        elif type(item) is Channel:
                            channel(item)
                        else:
                            schemas[item.id] = item
                    if not inside:
                        continue   # nothing read from it (as mcap's reader yields nothing)
                elif kind is Message:
                    t = channels.get(record.channel_id)
                    if t is not None:
                        t.append(record.log_time, record.publish_time, record.sequence,
                                 record.data)
                        n += 1
                elif kind is Channel:
                    channel(record)
                elif kind is Schema:
                    schemas[record.id] = record
                elif kind is Metadata:
                    metadata[record.name] = dict(record.metadata)
                elif kind is DataEnd:
                    read_to = counter.count
                elif kind is Footer:
                    complete = True
                read_to = max(read_to, counter.count)
        except (McapError, struct.error, EOFError, ValueError) as exc:
            # A cut file ends inside a record; a corrupt one fails a CRC or a decompression.
            stopped_at = _why(exc, read_to, size)
        except Exception as exc:  # zstandard.ZstdError and friends: a damaged chunk
            stopped_at = _why(exc, read_to, size)
    for t in topics.values():
        t.finish()
    if n == 0 and not topics and not complete and read_to <= len(MAGIC):
        raise LogFileError(f"{path}: an MCAP file with no readable records ({stopped_at})")
    return RecoveredLog(path, topics, metadata, complete, stopped_at, size, read_to, n)


_U64 = struct.Struct("<Q")
#: a Message record's fixed part: channel id, sequence, log time, publish time
_MESSAGE = struct.Struct("<HIQQ")
_OP_MESSAGE, _OP_CHANNEL, _OP_SCHEMA = int(Opcode.MESSAGE), int(Opcode.CHANNEL), int(Opcode.SCHEMA)
_OP_MESSAGE_INDEX = int(Opcode.MESSAGE_INDEX)


def _chunk_data(chunk: Chunk) -> bytes:
    """A chunk's records, decompressed and CRC-checked as mcap's reader does."""
    if chunk.compression == "zstd":
        data = zstandard.decompress(chunk.data, chunk.uncompressed_size)
    elif chunk.compression == "lz4":
        try:
            import lz4.frame
        except ImportError:
            raise UnsupportedCompressionError("lz4") from None
        data = lz4.frame.decompress(chunk.data)
    else:
        data = chunk.data
    if chunk.uncompressed_crc != 0:
        crc = zlib.crc32(data)
        if crc != chunk.uncompressed_crc:
            raise CRCValidationError(expected=chunk.uncompressed_crc, actual=crc,
                                     record=chunk)
    return data


def _chunk_records(chunk: Chunk) -> list:
    """The records of one chunk, all or none (an exception): a message as the tuple
    (channel id, sequence, log time, publish time, payload), a Channel or Schema as
    mcap's record; others skipped. Read as mcap's ``breakup_chunk`` reads them (a short
    field raises, a short payload is what is there)."""
    data = _chunk_data(chunk)
    out: list = []
    pos, end = 0, len(data)
    head = _MESSAGE.unpack_from
    while pos < end:
        op = data[pos]
        (length,) = _U64.unpack_from(data, pos + 1)
        pos += 9
        if op == _OP_MESSAGE:
            cid, seq, log_ns, pub_ns = head(data, pos)
            # mcap reads length - 22 payload bytes: none asked (22), or nothing left
            stop, wanted = (pos + length, length > 22) if length >= 22 else (end, True)
            if wanted and pos + 22 >= end:
                raise EndOfFile()
            out.append((cid, seq, log_ns, pub_ns, data[pos + 22:stop]))
            pos = min(stop, end)
        elif op in (_OP_CHANNEL, _OP_SCHEMA):
            stream = ReadDataStream(BytesIO(data[pos:]))
            out.append(Channel.read(stream) if op == _OP_CHANNEL else Schema.read(stream))
            pos += stream.count
        else:
            if length and pos >= end:
                raise EndOfFile()
            pos += length
    return out


def _why(exc: Exception, read_to: int, size: int) -> str:
    name = type(exc).__name__
    if name == "EndOfFile" or isinstance(exc, (struct.error, EOFError)):
        return (f"the file ends inside a record at byte {read_to} of {size} (a log cut "
                f"short, e.g. a killed process): the rest is lost")
    return f"unreadable record after byte {read_to} of {size}: {name}: {exc}"
