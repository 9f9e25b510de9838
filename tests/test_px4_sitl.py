"""The PX4 SITL launcher (``tools.px4_sitl``) against the real firmware: it starts, the
autopilot's heartbeat arrives where PX4 SITL sends it, it stops and nothing of it stays;
a taken port is named; the runnable tree of a flattened copy is made once.
"""

from __future__ import annotations

import os
import socket
import threading
import time
from pathlib import Path

import pytest
from px4 import AUTOPILOT_PX4, MAV_TYPE_QUADROTOR, require_px4, worker_instances
from pymavlink import mavutil

from tools.px4_sitl import (
    Px4SitlError,
    onboard_remote_port,
    ports_free,
    runnable_tree,
    start_px4,
)


def _heartbeat(conn, system_id: int, timeout_s: float, send: bool = False):
    """The first HEARTBEAT of ``system_id`` component 1 on ``conn`` (sending ours once a
    second when ``send``: a udpout peer must speak first), or None."""
    deadline = time.monotonic() + timeout_s
    next_send = 0.0
    while time.monotonic() < deadline:
        if send and time.monotonic() >= next_send:
            conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                                    mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            next_send = time.monotonic() + 1.0
        msg = conn.recv_match(type="HEARTBEAT", blocking=True,
                              timeout=max(0.01, min(0.5, deadline - time.monotonic())))
        if msg is not None and msg.get_srcSystem() == system_id and msg.get_srcComponent() == 1:
            return msg
    return None


def _gone(pid: int) -> bool:
    try:
        os.killpg(pid, 0)
    except ProcessLookupError:
        return True
    return False


@pytest.mark.slow
@pytest.mark.realtime
def test_px4_starts_sends_its_heartbeat_on_14540_plus_n_and_stops(px4_start):
    px4 = px4_start(speed_factor=5.0, listen=False)
    n = px4.instance
    assert px4.system_id == n + 1
    assert onboard_remote_port(n) == 14540 + n
    assert px4.url == f"udpin:127.0.0.1:{14540 + n}"
    assert "Startup script returned successfully" in px4.console_text()
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{14540 + n}", source_system=1,
                                      source_component=191, dialect="common")
    try:
        hb = _heartbeat(conn, n + 1, timeout_s=10.0)
    finally:
        conn.close()
    assert hb is not None, f"no heartbeat from system {n + 1} on 14540+{n} within 10 s:\n" \
        + px4.console_text()[-2000:]
    assert (hb.autopilot, hb.type) == (AUTOPILOT_PX4, MAV_TYPE_QUADROTOR)
    assert not hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED

    pid = px4.proc.pid
    t0 = time.monotonic()
    status = px4.stop()
    stop_s = time.monotonic() - t0
    assert status == 0, px4.console_text()[-2000:]   # SIGTERM, not the SIGKILL after 10 s
    assert stop_s < 5.0, stop_s
    assert not px4.running() and _gone(pid)
    assert not Path(f"/proc/{pid}").exists()
    assert ports_free(n, companion=False)   # its ports are free for the next start
    ulogs = px4.ulogs()
    assert len(ulogs) == 1 and ulogs[0].stat().st_size > 1000, ulogs
    assert ulogs[0].is_relative_to(px4.workdir)


@pytest.mark.slow
@pytest.mark.realtime
def test_an_instance_above_9_answers_at_its_url(px4_start):
    """Every instance above 9 sends its onboard link to 14549 (PX4's px4-rc.mavlink): the
    launcher's URL for it is udpout to its own 14580+N, which PX4 answers."""
    px4 = px4_start(speed_factor=5.0, pool=tuple(range(40, 80)), listen=False)
    n = px4.instance
    assert px4.url == f"udpout:127.0.0.1:{14580 + n}"
    assert f"on udp port {14580 + n} remote port 14549" in px4.console_text()
    conn = mavutil.mavlink_connection(px4.url, source_system=1, source_component=191,
                                      dialect="common")
    try:
        hb = _heartbeat(conn, n + 1, timeout_s=10.0, send=True)
    finally:
        conn.close()
    assert hb is not None and hb.autopilot == AUTOPILOT_PX4, px4.console_text()[-2000:]


def _free_instance() -> int:
    for n in worker_instances():
        if ports_free(n):
            return n
    pytest.skip("no PX4 SITL instance of this worker has its ports free")


@pytest.mark.parametrize(("base", "link"), [(18570, "GCS link"), (14580, "onboard link")])
def test_a_taken_port_is_named(tmp_path, base, link):
    source = require_px4()
    n = _free_instance()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", base + n))
        assert not ports_free(n)
        with pytest.raises(Px4SitlError) as err:
            start_px4(n, workdir=tmp_path / "px4", source=source)
    text = str(err.value)
    assert f"port {base + n} ({link}, {base}+{n}) in use on 127.0.0.1" in text, text
    assert not (tmp_path / "px4").exists()   # refused before anything was started


def test_a_companion_listening_does_not_stop_a_start_but_counts_as_taken(tmp_path):
    """The fixture's choice (ports_free) counts the companion port; start_px4 does not
    (a bridge may be listening before PX4 starts)."""
    require_px4()
    n = _free_instance()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 14540 + n))
        assert not ports_free(n) and ports_free(n, companion=False)


def test_the_runnable_tree_is_made_once(tmp_path):
    source = require_px4()
    cache = tmp_path / "cache"
    # module links flattened into files holding "px4" (as ../shared/px4-sitl has them)
    flattened = [p for p in (source / "bin").glob("px4-*")
                 if not p.is_symlink() and not os.access(p, os.X_OK)
                 and p.stat().st_size <= 16 and p.read_bytes().strip() == b"px4"]
    if not flattened:   # a tree whose module links work is used as it is
        assert runnable_tree(source, cache) == source and not cache.exists()
        return
    # three at once, as two xdist workers and a person's run can be: one tree, no leftovers
    results: list[Path | BaseException] = []
    barrier = threading.Barrier(3)

    def make() -> None:
        barrier.wait(timeout=10)
        try:
            results.append(runnable_tree(source, cache))
        except BaseException as exc:  # noqa: BLE001 - reported below
            results.append(exc)

    threads = [threading.Thread(target=make) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    assert len(results) == 3 and len(set(results)) == 1, results
    tree = results[0]
    assert isinstance(tree, Path) and tree.parent == cache
    assert sorted(p.name for p in cache.iterdir()) == [tree.name]
    binary = tree / "bin" / "px4"
    assert os.access(binary, os.X_OK)
    assert binary.read_bytes() == (source / "bin" / "px4").read_bytes()
    for path in flattened:
        link = tree / "bin" / path.name
        assert link.is_symlink() and os.readlink(link) == "px4", link
    assert (tree / "etc").resolve() == (source / "etc").resolve()
    before = binary.stat()
    assert runnable_tree(source, cache) == tree   # again: the same tree, not made anew
    after = binary.stat()
    assert (after.st_ino, after.st_mtime_ns) == (before.st_ino, before.st_mtime_ns)
    assert sorted(p.name for p in cache.iterdir()) == [tree.name]


def test_without_px4_the_tests_skip_unless_required(monkeypatch, tmp_path):
    """require_px4: a skip saying where it looked, or (MINTIME_REQUIRE_PX4=1) a failure."""
    import px4 as helper

    monkeypatch.setattr(helper, "find_px4_sitl", lambda: None)
    monkeypatch.delenv("MINTIME_REQUIRE_PX4", raising=False)
    with pytest.raises(pytest.skip.Exception, match="PX4 SITL not found"):
        helper.require_px4()
    monkeypatch.setenv("MINTIME_REQUIRE_PX4", "1")
    with pytest.raises(pytest.fail.Exception, match="MINTIME_REQUIRE_PX4=1 but PX4 SITL"):
        helper.require_px4()
