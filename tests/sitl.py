"""Start and stop a ``mintime sim`` vehicle process for a test, on free loopback ports.

The vehicle binds ephemeral ports (``--api-port 0``) and its first destination is a
port the test owns, so a test never sends to the PX4 default ports a person's vehicle
or ground station may be using.
"""

from __future__ import annotations

import contextlib
import os
import re
import select
import socket
import subprocess
import sys
import time
from dataclasses import dataclass

BANNER = re.compile(r"API 127\.0\.0\.1:(\d+) -> (\d+)(?:, GCS 127\.0\.0\.1:(\d+) -> (\d+))?")


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Vehicle:
    proc: subprocess.Popen
    api_port: int
    api_client_port: int
    gcs_port: int | None
    gcs_client_port: int | None
    banner: str

    def stop(self, timeout_s: float = 10.0) -> str:
        """Stop the process (SIGTERM, then SIGKILL) and return what it printed after."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                out, _ = self.proc.communicate(timeout=timeout_s)
                return out or ""
            except subprocess.TimeoutExpired:
                self.proc.kill()
                out, _ = self.proc.communicate(timeout=timeout_s)
                return out or ""
        return ""


def start_vehicle(*extra: str, speedup: float = 10.0, gcs: bool = True,
                  timeout_s: float = 60.0) -> Vehicle:
    """Start ``mintime sim`` and wait (bounded) for its banner."""
    api_client = free_udp_port()
    args = [sys.executable, "-m", "tools.cli", "sim", "--quiet", "--speedup", str(speedup),
            "--api-port", "0", "--api-remote-port", str(api_client)]
    gcs_client = None
    if gcs:
        gcs_client = free_udp_port()
        args += ["--gcs-port", "0", "--gcs-remote-port", str(gcs_client)]
    else:
        args += ["--no-gcs"]
    args += list(extra)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, env=env)
    deadline = time.monotonic() + timeout_s
    line = ""
    while time.monotonic() < deadline:
        ready, _, _ = select.select([proc.stdout], [], [], max(0.0, deadline - time.monotonic()))
        if not ready:
            break
        line = proc.stdout.readline()
        if not line and proc.poll() is not None:
            break
        match = BANNER.search(line)
        if match:
            return Vehicle(proc, int(match.group(1)), api_client,
                           int(match.group(3)) if match.group(3) else None, gcs_client,
                           line.strip())
    with contextlib.suppress(Exception):
        proc.kill()
        proc.communicate(timeout=5)
    raise RuntimeError(f"vehicle did not start: {line!r}")
