"""Real PX4 SITL for the tests: each test starts its own instance and stops it itself.

``px4_start`` (a fixture) returns a function that starts PX4 SITL (``tools.px4_sitl``,
the SIH quadrotor) on an instance number of this xdist worker's own, with its working
directory (console, parameters, ULogs) under the test's ``tmp_path``; it waits, bounded,
until the autopilot's heartbeat arrives on its companion port, and in teardown stops
every instance it started by its own process (``Px4Sitl.stop``), asserting that PX4
exited cleanly (status 0: SIGTERM closes its ULog) and that its process group is gone.

Instances: 1-8, split between the xdist workers (gw0 1, 3, 5, 7; gw1 2, 4, 6, 8), each
skipped while any of its ports is in use (``tools.px4_sitl.ports_free``: another run,
another engineer's PX4, a bridge listening). Not 0, a person's default (``mintime fly``
listens on 14540). Not 9 nor above: PX4 sends the onboard link of every instance above 9
to 14549 (``px4-rc.mavlink``), where instance 9's companion listens, so there a bridge
would hear every such instance; and ``mintime fly --instance N`` listens on 14540+N.

Without PX4 SITL here (``tools.px4_sitl.find_px4_sitl()`` is None) the tests skip, saying
why, unless ``MINTIME_REQUIRE_PX4=1`` (``.ci/run``), where they fail.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from tools.px4_sitl import (
    DEFAULT_LOCATIONS,
    Px4Sitl,
    Px4SitlError,
    find_px4_sitl,
    ports_free,
    start_px4,
)

#: the instance numbers the tests use (module docstring)
POOL = tuple(range(1, 9))
#: PX4's MAV_AUTOPILOT_PX4, and its quadrotor's MAV_TYPE
AUTOPILOT_PX4, MAV_TYPE_QUADROTOR = 12, 2
#: PX4's custom_mode of OFFBOARD (main mode 6 in bits 16-23)
OFFBOARD_MODE = 6 << 16


def require_px4() -> Path:
    """The PX4 SITL folder; skips the test without it (fails with MINTIME_REQUIRE_PX4=1)."""
    place = find_px4_sitl()
    if place is None:
        reason = ("PX4 SITL not found (set MINTIME_PX4_SITL, or put it at "
                  f"{', '.join(map(str, DEFAULT_LOCATIONS))})")
        if os.environ.get("MINTIME_REQUIRE_PX4") == "1":
            pytest.fail(f"MINTIME_REQUIRE_PX4=1 but {reason}", pytrace=False)
        pytest.skip(reason)
    return place


def worker_instances(pool: tuple[int, ...] = POOL) -> list[int]:
    """This xdist worker's share of ``pool`` (the whole pool outside xdist)."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    count = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1") or 1)
    if not worker.startswith("gw") or count <= 1:
        return list(pool)
    share = list(pool[int(worker[2:]) % count::count])
    return share or list(pool)


def wait_heartbeat(px4: Px4Sitl, timeout_s: float = 20.0, boot_s: float = 0.0):
    """Listen on the instance's companion port (udpin 14540+N) until the heartbeat of its
    autopilot (system N+1, component 1) arrives, then (``boot_s``) until its clock says
    ``boot_s`` seconds since boot; the heartbeat. Fails the test past ``timeout_s`` (wall,
    plus ``boot_s`` at its speed factor)."""
    from pymavlink import mavutil

    assert px4.url.startswith("udpin:"), f"{px4.url}: wait_heartbeat listens, instance <= 9"
    conn = mavutil.mavlink_connection(px4.url, source_system=1, source_component=191,
                                      dialect="common")
    try:
        deadline = time.monotonic() + timeout_s
        heartbeat = None
        while heartbeat is None:
            remaining = deadline - time.monotonic()
            if remaining <= 0 or not px4.running():
                pytest.fail(f"PX4 SITL instance {px4.instance}: no heartbeat from system "
                            f"{px4.system_id} on {px4.url} within {timeout_s:g} s (running: "
                            f"{px4.running()}); console {px4.console}:\n"
                            f"{px4.console_text()[-2000:]}", pytrace=False)
            msg = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=min(remaining, 0.5))
            if msg is not None and msg.get_srcSystem() == px4.system_id \
                    and msg.get_srcComponent() == 1:
                heartbeat = msg
        deadline = time.monotonic() + timeout_s + boot_s / px4.speed_factor
        boot_ms = 0
        while boot_ms < 1000.0 * boot_s:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                pytest.fail(f"PX4 SITL instance {px4.instance}: its clock did not reach "
                            f"{boot_s:g} s since boot (last {boot_ms / 1e3:g} s)", pytrace=False)
            msg = conn.recv_match(type=["SYSTEM_TIME", "ATTITUDE"], blocking=True,
                                  timeout=min(remaining, 0.5))
            if msg is not None and msg.get_srcSystem() == px4.system_id:
                boot_ms = max(boot_ms, msg.time_boot_ms)
        return heartbeat
    finally:
        conn.close()


@pytest.fixture
def px4_start(tmp_path) -> Iterator[Callable[..., Px4Sitl]]:
    """``start(speed_factor=5.0, params=None, boot_s=0.0, pool=POOL, listen=True)``: a
    running PX4 SITL instance of this worker's share of ``pool`` whose heartbeat has
    arrived on its companion port (``listen``; instances up to 9) and whose clock has run
    ``boot_s`` seconds since boot (why: tests/test_px4_flights.py); each one started is
    stopped in teardown."""
    started: list[Px4Sitl] = []

    def start(speed_factor: float = 5.0, params: dict | None = None, boot_s: float = 0.0,
              pool: tuple[int, ...] = POOL, listen: bool = True) -> Px4Sitl:
        source = require_px4()
        tried = []
        for instance in worker_instances(pool):
            if not ports_free(instance):
                tried.append(f"{instance} (ports in use)")
                continue
            workdir = tmp_path / f"px4-{instance}-{len(started)}"
            try:
                px4 = start_px4(instance, speed_factor, params, workdir, source=source,
                                timeout_s=30.0)
            except Px4SitlError as exc:
                if "in use" not in str(exc):   # taken since the check: try the next
                    raise
                tried.append(f"{instance} ({exc})")
                continue
            started.append(px4)
            if listen:
                wait_heartbeat(px4, boot_s=boot_s)
            return px4
        pytest.fail(f"no PX4 SITL instance free for this worker: {'; '.join(tried)}",
                    pytrace=False)

    yield start
    problems = []
    for px4 in started:
        status = px4.stop()
        try:
            os.killpg(px4.proc.pid, 0)
            problems.append(f"instance {px4.instance}: its process group {px4.proc.pid} "
                            "is still there after stop()")
        except ProcessLookupError:
            pass
        if status != 0:
            problems.append(f"instance {px4.instance} exited with status {status} (console "
                            f"{px4.console}):\n{px4.console_text()[-1500:]}")
    assert not problems, "\n".join(problems)
