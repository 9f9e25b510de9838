"""Read a PX4 ULog (``.ulg``) with pyulog, PX4's own reader (``ulog_parser``: reading on
past a message it cannot parse), and say how much of it was whole.

A ULog is a 16-byte header, then messages: a 3-byte header (size, type), then that many
bytes. pyulog reads a cut file as far as its last whole message and stops without a word;
to report it, the file object pyulog reads through follows its framing: a header read
that returns 1 or 2 bytes, or the read of a message's body that returns fewer bytes than
its header gave, is the cut (at that message's header); an empty read where a header
would start is the clean end. pyulog's other reads (its search for a sync marker) do not
count. pyulog's own corruption flag (a message it could not parse, bytes skipped) is
reported beside it, and what it prints about it is captured, not mixed into ``--json``
output.

A file that is not a ULog, whose header or definitions cannot be read, or that holds no
data message (a header only, definitions only: nothing logged) raises LogFileError.
"""

from __future__ import annotations

import contextlib
import io
import os
import struct
from collections.abc import Collection
from pathlib import Path

from tools.analysis.log_format import LogFileError
from tools.analysis.log_reader import RecoveredLog
from tools.analysis.ulog_parser import KeepReadingULog

#: the size of a ULog message header (uint16 size, uint8 type)
HEADER_BYTES = 3


class _ReadTracker(io.RawIOBase):
    """A binary file that notes where pyulog's framing found the file cut."""

    def __init__(self, f) -> None:
        super().__init__()
        self._f = f
        self.cut_at: int | None = None   # offset of the message the file ends inside
        self._header: tuple[int, int] | None = None   # (offset, body size) just read

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def read(self, n: int = -1) -> bytes:
        at = self._f.tell()
        data = self._f.read(n)
        if n is None or n <= 0:
            return data
        header, self._header = self._header, None
        if header is not None and at == header[0] + HEADER_BYTES and n == header[1]:
            if len(data) < n:
                self.cut_at = header[0]          # the body of that header, short
        elif n == HEADER_BYTES:
            if len(data) == HEADER_BYTES:
                self._header = (at, struct.unpack_from("<H", data)[0])
            elif data:
                self.cut_at = at                 # a header, short
        return data

    def seek(self, offset: int, whence: int = 0) -> int:
        return self._f.seek(offset, whence)

    def tell(self) -> int:
        return self._f.tell()

    def close(self) -> None:
        self._f.close()
        super().close()


def read_ulog(path: str | Path, topics: Collection[str] | None = None):
    """(pyulog ``ULog``, ``RecoveredLog`` with the file's figures); LogFileError when not
    even the header and definitions can be read, or no data message was. ``topics``:
    the only topics whose data is loaded (None: all); the figures (messages, duration,
    corruption) are the whole file's all the same (``ulog_parser``)."""
    path = Path(path)
    try:
        size = os.path.getsize(path)
        tracker = _ReadTracker(open(path, "rb"))  # noqa: SIM115 - pyulog closes it
    except OSError as exc:
        raise LogFileError(f"{path}: cannot read: {exc.strerror or exc}") from None
    said = io.StringIO()
    try:
        with contextlib.redirect_stdout(said):
            ulog = KeepReadingULog(tracker, message_name_filter_list=None if topics is None
                                   else list(topics))
    except Exception as exc:  # noqa: BLE001 - any failure in the header is one line
        raise LogFileError(f"{path}: a ULog whose header or definitions cannot be read "
                           f"({type(exc).__name__}: {exc})") from None
    finally:
        if not tracker.closed:
            tracker.close()
    cut = tracker.cut_at
    stopped_at = None if cut is None else (
        f"the file ends inside a ULog message at byte {cut} of {size} "
        + ("(a log cut short, or a damaged message's size read past it: pyulog found "
           "corrupt data before it)" if ulog.file_corruption else "(a log cut short)")
        + ": the rest is lost")
    messages = sum(len(d.data["timestamp"]) for d in ulog.data_list) + ulog.skipped_messages
    if not messages:
        raise LogFileError(f"{path}: a ULog with no data messages (its header, "
                           f"{len(ulog.message_formats)} message formats, "
                           f"{len(ulog.initial_parameters)} parameters"
                           + (f"; {stopped_at}" if stopped_at else "")
                           + "): nothing was logged")
    # A short read in the header stage already failed above; one later is the data's end.
    read_to = cut if cut is not None else size
    notes = [line.strip() for line in said.getvalue().splitlines() if line.strip()]
    if ulog.file_corruption:
        notes.append("pyulog found corrupt data: messages it could not parse were skipped")
    if ulog.dropouts:
        notes.append(f"{len(ulog.dropouts)} logging dropouts "
                     f"({sum(d.duration for d in ulog.dropouts) / 1000:.2f} s of data not "
                     "written by the logger)")
    log = RecoveredLog(path, {}, {}, cut is None, stopped_at, size, read_to, messages,
                       format="ulog", vehicle=(0, 0), notes=notes, native=ulog)
    return ulog, log
