"""ULog files for the tests, written by pyulog's own writer (``ULog.write_ulog``).

A topic is given as PX4's logger defines it, its ULog format (``"uint64_t timestamp;float
x;float[4] q;"``: the field types and names of PX4's ``msg/*.msg`` of one release), and
its samples as columns by field name (an array field as an [N, k] array; a field not
given is zeros). pyulog builds the subscription and the record layout from the format as
it does when it reads a log, and writes the definitions, the subscriptions and the data
messages in time order, so the file is what PX4's logger writes, less its padding.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pyulog import ULog


@dataclass
class Topic:
    """One topic instance: its name, ULog format fields and columns (``timestamp`` µs)."""

    name: str
    fields: str
    columns: dict[str, np.ndarray]
    multi_id: int = 0


@dataclass
class Text:
    """A logged text message: syslog level (``ord("4")``: warning), stamp (µs), text."""

    level: int
    t_us: int
    text: str


@dataclass
class LogSpec:
    """What one ULog holds."""

    topics: list[Topic]
    start_us: int = 0
    info: dict[str, str | int] = field(default_factory=dict)
    texts: list[Text] = field(default_factory=list)


def _subscription(topic: Topic, msg_id: int, formats: dict) -> ULog.Data:
    formats[topic.name] = ULog.MessageFormat(f"{topic.name}:{topic.fields}".encode(), None)
    added = ULog._MessageAddLogged(struct.pack("<BH", topic.multi_id, msg_id)
                                   + topic.name.encode(), None, formats)
    n = len(topic.columns["timestamp"])
    records = np.zeros(n, dtype=added.dtype)
    for f in added.field_data:
        name, _, index = f.field_name.partition("[")
        column = topic.columns.get(name)
        if column is not None:
            column = np.asarray(column)
            records[f.field_name] = column[:, int(index[:-1])] if index else column
    added.buffer = bytearray(records.tobytes())
    return ULog.Data(added)


def build_ulog(spec: LogSpec) -> ULog:
    """The spec as pyulog's ``ULog`` (what pyulog would have read from the file)."""
    ulog = ULog(None)
    ulog._file_version = 1
    ulog._start_timestamp = int(spec.start_us)
    formats: dict = {}
    for msg_id, topic in enumerate(spec.topics):
        ulog._data_list.append(_subscription(topic, msg_id, formats))
    ulog._message_formats.update(formats)
    for key, value in spec.info.items():
        ulog._msg_info_dict[key] = value
        ulog._msg_info_dict_types[key] = ("uint32_t" if isinstance(value, int)
                                          else f"char[{len(str(value).encode())}]")
    for t in spec.texts:
        ulog._logged_messages.append(ULog.MessageLogging(
            struct.pack("<BQ", t.level, t.t_us) + t.text.encode(), None))
    stamps = [int(np.max(t.columns["timestamp"])) for t in spec.topics
              if len(t.columns["timestamp"])]
    ulog._last_timestamp = max([spec.start_us, *stamps])
    return ulog


def write_ulog(path: Path, spec: LogSpec) -> Path:
    """Write ``spec`` to ``path`` with pyulog's writer; the path."""
    build_ulog(spec).write_ulog(str(path))
    return path


def records(data: bytes, start: int = 16) -> list[tuple[int, int, int]]:
    """(offset, size with its 3-byte header, type) of each ULog message from ``start``
    (the 16-byte file header's end) to the end of ``data``."""
    out, at = [], start
    while at + 3 <= len(data):
        size, kind = struct.unpack_from("<HB", data, at)
        out.append((at, size + 3, kind))
        at += size + 3
    return out
