"""Read a PX4 ULog (``.ulg``) with pyulog, PX4's own reader, and say how much of it was
whole.

pyulog reads a cut file as far as its last whole message and stops without a word; to
report it, the file object pyulog reads through notes the reads: a read that returns
some bytes but fewer than asked is the cut, and so is an empty read right after a whole
message header (3 bytes); a clean end is an empty read where a header would start. pyulog's own
corruption flag (bytes skipped to the next sync marker) is reported beside it, and what
it prints about it is captured, not mixed into ``--json`` output.
"""

from __future__ import annotations

import contextlib
import io
import os
from pathlib import Path

from tools.analysis.log_format import LogFileError
from tools.analysis.log_reader import RecoveredLog


class _ReadTracker(io.RawIOBase):
    """A binary file that remembers where a short read (the cut) happened."""

    def __init__(self, f) -> None:
        super().__init__()
        self._f = f
        self.short_read_at: int | None = None   # offset where a partial record starts
        self._last: tuple[int, int, int] | None = None  # (offset, asked, got)

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def read(self, n: int = -1) -> bytes:
        at = self._f.tell()
        data = self._f.read(n)
        if n is not None and n > 0:
            if 0 < len(data) < n:
                self.short_read_at = at
            elif not data and self._last is not None and self._last[1:] == (3, 3):
                self.short_read_at = self._last[0]  # a header with no message after it
            self._last = (at, n, len(data))
        return data

    def seek(self, offset: int, whence: int = 0) -> int:
        return self._f.seek(offset, whence)

    def tell(self) -> int:
        return self._f.tell()

    def close(self) -> None:
        self._f.close()
        super().close()


def read_ulog(path: str | Path):
    """(pyulog ``ULog``, ``RecoveredLog`` with the file's figures); LogFileError when not
    even the header and definitions can be read."""
    from pyulog import ULog

    path = Path(path)
    try:
        size = os.path.getsize(path)
        tracker = _ReadTracker(open(path, "rb"))  # noqa: SIM115 - pyulog closes it
    except OSError as exc:
        raise LogFileError(f"{path}: cannot read: {exc.strerror or exc}") from None
    said = io.StringIO()
    try:
        with contextlib.redirect_stdout(said):
            ulog = ULog(tracker)
    except Exception as exc:  # noqa: BLE001 - any failure in the header is one line
        raise LogFileError(f"{path}: a ULog whose header or definitions cannot be read "
                           f"({type(exc).__name__}: {exc})") from None
    finally:
        if not tracker.closed:
            tracker.close()
    messages = sum(len(d.data["timestamp"]) for d in ulog.data_list)
    cut = tracker.short_read_at
    # A short read in the header stage already failed above; one later is the data's end.
    read_to = cut if cut is not None else size
    notes = [line.strip() for line in said.getvalue().splitlines() if line.strip()]
    if ulog.file_corruption:
        notes.append("pyulog found corrupt data and skipped to the next sync marker")
    if ulog.dropouts:
        notes.append(f"{len(ulog.dropouts)} logging dropouts "
                     f"({sum(d.duration for d in ulog.dropouts) / 1000:.2f} s of data not "
                     "written by the logger)")
    stopped_at = None if cut is None else (
        f"the file ends inside a ULog message at byte {cut} of {size} (a log cut short): "
        "the rest is lost")
    log = RecoveredLog(path, {}, {}, cut is None, stopped_at, size, read_to, messages,
                       format="ulog", vehicle=(0, 0), notes=notes, native=ulog)
    return ulog, log
