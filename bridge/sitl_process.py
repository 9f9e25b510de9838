"""Start and stop a ``mintime sim`` vehicle in its own process, as a real SITL runs.

The vehicle binds an ephemeral loopback port and first sends to a port the caller
owns, so nothing here ever talks to the PX4 default ports a person's own vehicle or
ground station may be using. Every wait has a timeout; ``stop`` always reaps the child.

A vehicle started here at a speed-up gets offboard-loss headroom (``COM_OF_LOSS_T``,
``offboard_loss_timeout_s``) unless the caller sets that parameter itself: ``mintime
sim`` on its own keeps PX4's default.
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

#: The vehicle's offboard-loss timeout (``COM_OF_LOSS_T``, PX4's default 1 s) counts
#: simulated time, so at a speed-up of X a host that deschedules the companion for 1/X
#: wall seconds fires it: at 10x, 0.1 s, which a loaded host does now and then. A
#: vehicle started here gets max(1 s, X * HICCUP_WALL_S), which rides out a
#: hiccup of that much wall time.
HICCUP_WALL_S = 0.5
#: PX4's largest COM_OF_LOSS_T (s); the vehicle refuses more
COM_OF_LOSS_T_MAX_S = 60.0


def offboard_loss_timeout_s(speedup: float) -> float:
    """``COM_OF_LOSS_T`` (s, simulated) for a vehicle started here at ``speedup``: the
    hiccup headroom, within PX4's range (above 120x the headroom is less than 0.5 s)."""
    return min(COM_OF_LOSS_T_MAX_S, max(1.0, speedup * HICCUP_WALL_S))


BANNER = re.compile(r"API 127\.0\.0\.1:(\d+) -> (\d+)(?:, GCS 127\.0\.0\.1:(\d+) -> (\d+))?")


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class SitlProcess:
    """A running vehicle: its process, its API port, and the port it first sends to."""

    proc: subprocess.Popen
    api_port: int
    api_client_port: int
    gcs_port: int | None
    gcs_client_port: int | None
    banner: str

    @property
    def url(self) -> str:
        """The pymavlink URL a companion uses to reach this vehicle."""
        return f"udpin:127.0.0.1:{self.api_client_port}"

    def stop(self, timeout_s: float = 10.0) -> str:
        """SIGTERM, then SIGKILL after ``timeout_s``; returns what it printed at the end."""
        if self.proc.poll() is None:
            self.proc.terminate()
        try:
            out, _ = self.proc.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, _ = self.proc.communicate(timeout=timeout_s)
        return out or ""


def start_sitl(*extra: str, speedup: float = 1.0, gcs: bool = False,
               timeout_s: float = 60.0, api_client_port: int | None = None,
               python_args: tuple[str, ...] = ()) -> SitlProcess:
    """Start ``mintime sim`` with ``extra`` arguments and wait (bounded) for its banner.

    ``COM_OF_LOSS_T`` is ``offboard_loss_timeout_s(speedup)`` unless ``extra`` sets it
    (``"--param", "COM_OF_LOSS_T=1"`` for PX4's default). ``api_client_port``: the port
    the vehicle first sends to, when the caller has bound it already (default: a free
    one). ``python_args`` go to the vehicle's interpreter before ``-m`` (e.g. ``("-m",
    "cProfile", "-o", "vehicle.prof")``)."""
    api_client = free_udp_port() if api_client_port is None else api_client_port
    # -P: never import from the caller's working directory (a local "sim" folder).
    args = [sys.executable, "-P", *python_args, "-m", "tools.cli", "sim", "--quiet",
            "--speedup", str(speedup), "--api-port", "0", "--api-remote-port", str(api_client)]
    gcs_client = None
    if gcs:
        gcs_client = free_udp_port()
        args += ["--gcs-port", "0", "--gcs-remote-port", str(gcs_client)]
    else:
        args += ["--no-gcs"]
    if not any(a.upper().startswith("COM_OF_LOSS_T=") for a in extra):
        args += ["--param", f"COM_OF_LOSS_T={offboard_loss_timeout_s(speedup):g}"]
    args += list(extra)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=env)
    match, line = wait_for_banner(proc, timeout_s)
    if match:
        return SitlProcess(proc, int(match.group(1)), api_client,
                           int(match.group(3)) if match.group(3) else None, gcs_client,
                           line.strip())
    with contextlib.suppress(Exception):
        proc.kill()
        proc.communicate(timeout=5)
    raise RuntimeError(f"the simulated vehicle did not start: {line.strip()!r}")


def wait_for_banner(proc: subprocess.Popen, timeout_s: float) -> tuple[re.Match | None, str]:
    """Read ``mintime sim``'s stdout (bounded) until its banner: (match, last line read)."""
    deadline = time.monotonic() + timeout_s
    line = ""
    while time.monotonic() < deadline:
        ready, _, _ = select.select([proc.stdout], [], [], max(0.0, deadline - time.monotonic()))
        if not ready:
            break
        read = proc.stdout.readline()
        if not read and proc.poll() is not None:
            break
        line = read if read.strip() else line   # the last thing it said, for the error
        match = BANNER.search(line)
        if match:
            return match, line
    return None, line
