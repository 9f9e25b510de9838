"""Read a complete MCAP flight log back in tests, through mcap's indexed (summary) reader:
independent of ``tools.analysis``, which reads front to back with a streaming reader."""

from __future__ import annotations

import json
from pathlib import Path

from mcap.reader import make_reader


def log_messages(path: Path, topics: list[str] | None = None) -> dict[str, list]:
    """Topic -> [(log_ns, publish_ns, payload dict)] in file order."""
    out: dict[str, list] = {}
    with open(path, "rb") as f:
        for _, ch, msg in make_reader(f).iter_messages(topics=topics, log_time_order=False):
            out.setdefault(ch.topic, []).append((msg.log_time, msg.publish_time,
                                                 json.loads(msg.data)))
    return out
