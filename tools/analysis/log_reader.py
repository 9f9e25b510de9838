"""Read a flight log (MCAP) front to back with a streaming reader, recovering what a cut
file holds.

A log written by ``mintime fly`` ends with a summary and an index; a killed bridge leaves
a file without them whose complete chunks are still readable in order. This reader never
relies on the summary: it walks the records from the start with
:class:`mcap.stream_reader.StreamReader` (chunk CRCs checked), takes every message of
every complete chunk, and stops at the first record it cannot read, saying why. The
records are mcap's: this module parses none itself.

Each channel becomes a :class:`~tools.analysis.topic.Topic`: its times as int64
arrays, its payloads compressed (``payload_store``), or not kept at all for a channel
``keep`` leaves out, so a log costs about its file's size and what its analysis reads.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import zstandard
from mcap.exceptions import McapError
from mcap.records import Channel, DataEnd, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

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

    def release(self) -> None:
        """Let go of every channel's payloads, times and sources (``Topic.release``): once
        the figures are computed only an export of every channel (``csv_export``) reads
        them, and the plots and the report draw ``FlightData``'s series, into the memory
        the channels held. A channel read afterwards raises PayloadsNotKept. A ULog's
        ``native`` object goes too."""
        for t in self.topics.values():
            t.release()
        self.native = None

    def release_payloads(self, names) -> None:
        """Let go of the payloads of the channels ``names`` (``Topic.release_payloads``):
        once their series are built (``flight_data.FIELDS``) nothing reads them again."""
        for name in names:
            t = self.topics.get(name)
            if t is not None:
                t.release_payloads()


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
        reader = StreamReader(counter, validate_crcs=True)  # type: ignore[arg-type]
        complete, stopped_at, read_to, n = False, None, 0, 0
        try:
            for record in reader.records:
                kind = type(record)
                if kind is Message:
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


def _why(exc: Exception, read_to: int, size: int) -> str:
    name = type(exc).__name__
    if name == "EndOfFile" or isinstance(exc, (struct.error, EOFError)):
        return (f"the file ends inside a record at byte {read_to} of {size} (a log cut "
                f"short, e.g. a killed process): the rest is lost")
    return f"unreadable record after byte {read_to} of {size}: {name}: {exc}"
