"""Which kind of flight log a file is, from its content (the extension is not trusted).

- ``mcap``: our own log (``mintime fly``), magic ``\\x89MCAP0\\r\\n``;
- ``ulog``: PX4's onboard log, magic ``ULog\\x01\\x12\\x35`` then a version byte;
- ``tlog``: a MAVLink telemetry log (QGroundControl, MAVProxy): records of an 8-byte
  big-endian timestamp (µs) followed by one MAVLink frame (``0xFE`` v1, ``0xFD`` v2);
  confirmed by pymavlink decoding a frame with a valid checksum among the first records.

A file that is none of them (or empty, or missing) raises :class:`LogFileError`, whose
message is the one line ``mintime analyze`` prints before exiting with code 2.
"""

from __future__ import annotations

from pathlib import Path

MCAP_MAGIC = b"\x89MCAP0\r\n"
ULOG_MAGIC = b"ULog\x01\x12\x35"
MAVLINK_MAGICS = (0xFE, 0xFD)
#: how many bytes the tlog check decodes at most
TLOG_PROBE_BYTES = 4096


class LogFileError(Exception):
    """The file is not a flight log that can be read at all (missing, empty, unknown)."""


def detect(path: str | Path) -> str:
    """``"mcap"``, ``"ulog"`` or ``"tlog"``; LogFileError for anything else."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            head = f.read(TLOG_PROBE_BYTES)
    except OSError as exc:
        raise LogFileError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if not head:
        raise LogFileError(f"{path}: the file is empty (0 bytes): no flight log in it")
    if head.startswith(MCAP_MAGIC[:len(head)]):
        return "mcap"
    if head.startswith(ULOG_MAGIC[:len(head)]):
        return "ulog"
    if len(head) > 8 and head[8] in MAVLINK_MAGICS and _decodes_as_tlog(head):
        return "tlog"
    raise LogFileError(f"{path}: not a flight log: neither MCAP, PX4 ULog nor a MAVLink "
                       f"telemetry log (it starts with {head[:12]!r})")


def _decodes_as_tlog(head: bytes) -> bool:
    """pymavlink finds a valid frame (checksum and CRC_EXTRA) right after the first stamp."""
    from pymavlink.dialects.v20 import common

    mav = common.MAVLink(None)
    mav.robust_parsing = True
    try:
        msgs = mav.parse_buffer(head[8:]) or []
    except common.MAVError:
        return False
    return any(msg.get_type() != "BAD_DATA" for msg in msgs)
