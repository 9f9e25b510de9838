"""Test access to a ``mintime sim`` vehicle process on free loopback ports.

The launcher is the product's own (``bridge.sitl_process``, which ``mintime demo`` uses),
so the tests start the vehicle exactly as a user's demo does.
"""

from __future__ import annotations

import select
import time

from bridge.sitl_process import SitlProcess, free_udp_port, start_sitl

Vehicle = SitlProcess


def start_vehicle(*extra: str, speedup: float = 10.0, gcs: bool = True,
                  timeout_s: float = 60.0) -> SitlProcess:
    """Start ``mintime sim`` for a test (GCS link on by default)."""
    return start_sitl(*extra, speedup=speedup, gcs=gcs, timeout_s=timeout_s)


def read_until(stream, needle: str, timeout_s: float, lines: list[str] | None = None) -> bool:
    """Read a child's output line by line until one contains ``needle`` (bounded wait)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        ready, _, _ = select.select([stream], [], [], max(0.0, deadline - time.monotonic()))
        if not ready:
            break
        line = stream.readline()
        if not line:
            break
        if lines is not None:
            lines.append(line)
        if needle in line:
            return True
    return False


__all__ = ["Vehicle", "free_udp_port", "read_until", "start_vehicle"]
