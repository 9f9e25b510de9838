"""Every channel of a log as a CSV file, for pandas or a spreadsheet.

One file per topic, named after it (``/mavlink/in/SIM_STATE`` → ``mavlink_in_SIM_STATE.csv``),
columns ``log_time_ns``, ``publish_time_ns`` (the vehicle's clock), then the payload's
fields: nested objects flattened with dots (``pose.position.x``), short arrays spread
over ``name[0]``, ``name[1]``..., anything bigger (the stored plan) as one JSON cell.
``tracking.csv`` adds the derived series: plan time, reference, truth and estimate in
local NED (m), truth at the estimate's stamps.

A PX4 ULog: one file per topic instance as pyulog's ``ulog2csv`` names them
(``vehicle_local_position_0.csv``), its own columns (``timestamp`` in µs first).
"""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import numpy as np

from tools.analysis.flight_data import FlightData
from tools.analysis.metrics import in_plan

MAX_SPREAD = 64  # arrays up to this length get one column per element
#: rows of a ULog topic turned into Python values at a time (bounds what is alive)
ROWS_AT_ONCE = 4096


def _flatten(value, prefix: str, out: dict) -> None:
    if isinstance(value, dict):
        for k, v in value.items():
            _flatten(v, f"{prefix}.{k}" if prefix else k, out)
    elif isinstance(value, list) and len(value) <= MAX_SPREAD and \
            all(not isinstance(v, (list, dict)) for v in value):
        for i, v in enumerate(value):
            out[f"{prefix}[{i}]"] = v
    elif isinstance(value, list):
        out[prefix] = json.dumps(value, separators=(",", ":"))
    else:
        out[prefix] = value


def file_name(topic: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", topic.strip("/")) + ".csv"


def write_csv(fd: FlightData, out_dir, channels: bool = True) -> list[Path]:
    """Every channel's CSV (``channels``: False where they were streamed as the log was
    read, ``StreamedCsv``) and ``tracking.csv``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    if fd.log.format == "ulog" and fd.log.native is not None:
        return _ulog_csv(fd.log.native, out)
    for name, topic in sorted(fd.log.topics.items()) if channels else ():
        path = out / file_name(name)
        if not _channel_csv(topic, path, one_pass=True):
            _channel_csv(topic, path, one_pass=False)
        written.append(path)
    tracking = _tracking_csv(fd, out / "tracking.csv")
    if tracking is not None:
        written.append(tracking)
    return written


class StreamedCsv:
    """Each channel's CSV written as a reader reads its messages (``tlog_reader``'s
    ``sink``), nothing of it kept: the files ``write_csv`` writes from kept channels, row
    for row. A channel's columns are its first row's (a MAVLink message type's fields);
    a channel with a row of another shape stops there and is named in ``reshaped``, to be
    written again from a read that keeps it (``_channel_csv``'s two passes), as is one
    whose file could not be opened (too many open at once: then its error, if any, comes
    from that second write)."""

    def __init__(self, out_dir) -> None:
        self.out = Path(out_dir)
        self.out.mkdir(parents=True, exist_ok=True)
        self._open: dict[str, tuple] = {}   # topic -> (file, writer, columns)
        self.reshaped: set[str] = set()

    def __call__(self, topic: str, log_ns: int, publish_ns: int, row: dict) -> None:
        if topic in self.reshaped:
            return
        flat: dict = {}
        _flatten(row, "", flat)
        entry = self._open.get(topic)
        if entry is None:
            try:
                f = open(self.out / file_name(topic), "w", newline="", encoding="utf-8")  # noqa: SIM115
            except OSError:   # e.g. no more files open at once: written after, as reshaped
                self.reshaped.add(topic)
                return
            w = csv.writer(f)
            columns = dict.fromkeys(flat)
            w.writerow(["log_time_ns", "publish_time_ns", *columns])
            entry = self._open[topic] = (f, w, columns)
        f, w, columns = entry
        if not flat.keys() <= columns.keys():   # a column the first row had not
            self.reshaped.add(topic)
            f.close()
            del self._open[topic]
            return
        w.writerow([log_ns, publish_ns, *("" if flat.get(c) is None else flat[c]
                                          for c in columns)])

    def close(self) -> list[Path]:
        """Close every file; the channels written whole, in topic order."""
        for f, _, _ in self._open.values():
            f.close()
        return [self.out / file_name(t) for t in sorted(self._open)]


def write_reshaped(log, sink: StreamedCsv) -> list[Path]:
    """The channels ``sink`` could not write in one pass, from ``log`` (a read that kept
    their payloads), in two."""
    written = []
    for name in sorted(sink.reshaped):
        topic = log.topics.get(name)
        if topic is not None:
            path = sink.out / file_name(name)
            _channel_csv(topic, path, one_pass=False)
            written.append(path)
    return written


def _channel_csv(topic, path: Path, one_pass: bool) -> bool:
    """Write one channel's CSV, none of it held. ``one_pass``: the columns are the first
    row's (a channel's rows have one shape), rows written as they are decoded; False
    (nothing written that counts) when a later row has a field the first had not.
    Else two passes over the channel: its columns, then its rows."""
    columns: dict[str, None] = {}
    if not one_pass:
        for row in topic.rows():
            flat: dict = {}
            _flatten(row, "", flat)
            for k in flat:
                columns.setdefault(k, None)
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        if not one_pass:
            w.writerow(["log_time_ns", "publish_time_ns", *columns])
        for k, (log_ns, pub_ns, row) in enumerate(zip(topic.log_ns.tolist(),
                                                      topic.publish_ns.tolist(),
                                                      topic.rows(), strict=True)):
            flat = {}
            _flatten(row, "", flat)
            if one_pass:
                known = len(columns)
                for c in flat:
                    columns.setdefault(c, None)
                if k == 0:
                    w.writerow(["log_time_ns", "publish_time_ns", *columns])
                elif len(columns) != known:
                    return False   # the rows above lack a column: written again
            w.writerow([log_ns, pub_ns, *("" if flat.get(c) is None else flat[c]
                                          for c in columns)])
        if one_pass and not len(topic):
            w.writerow(["log_time_ns", "publish_time_ns"])
    return True


def _ulog_csv(ulog, out: Path) -> list[Path]:
    written = []
    for d in sorted(ulog.data_list, key=lambda d: (d.name, d.multi_id)):
        names = ["timestamp"] + [k for k in d.data if k != "timestamp"]
        path = out / file_name(f"{d.name}_{d.multi_id}")
        with open(path, "w", newline="", encoding="utf-8") as f:
            w = csv.writer(f)
            w.writerow(names)
            n = len(d.data["timestamp"])
            for at in range(0, n, ROWS_AT_ONCE):   # a topic's columns as Python values
                w.writerows(zip(*(d.data[k][at:at + ROWS_AT_ONCE].tolist() for k in names),
                                strict=True))
        written.append(path)
    return written


def _tracking_csv(fd: FlightData, path: Path) -> Path | None:
    est = in_plan(fd, fd.estimate)
    if est is None:
        return None
    _, ref = fd.reference(est.t_s)
    cols = {"vehicle_time_s": est.t_s, "plan_time_s": fd.plan_t(est.t_s)}
    for i, a in enumerate("ned"):
        cols[f"ref_{a}_m"] = ref[:, i]
    if fd.truth is not None and len(fd.truth) > 1:
        for i, a in enumerate("ned"):
            cols[f"truth_{a}_m"] = np.interp(est.t_s, fd.truth.t_s, fd.truth["pos"][:, i],
                                             left=np.nan, right=np.nan)
    for i, a in enumerate("ned"):
        cols[f"est_{a}_m"] = est["pos"][:, i]
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(list(cols))
        for row in zip(*cols.values(), strict=True):
            w.writerow(["" if not np.isfinite(v) else f"{v:.6f}" for v in row])
    return path
