"""Shared fixtures: plans are solved once per test session (each takes ~0.1-5 s), the demo
is flown once (its log feeds the bridge tests and the analysis's figure checks), and one
lockstep flight gives the analysis tests a smaller complete log.

Two lanes on three pytest-xdist workers (``-n 3 --dist loadgroup`` in pyproject.toml). The
realtime lane holds every test that runs against the wall clock (marked ``realtime`` or
``alone``, or using the demo's flight): one xdist group, so one worker runs them one at
a time, at normal priority. The cpu lane holds the rest (planner, headless and lockstep
flights, analysis of files, Dask campaigns of lockstep flights), deterministic whatever
CPU they get: each goes to whichever worker is free (those sharing a costly fixture,
``SHARED_FIXTURES``, as one group, built once), which then runs at nice 19
(inherited by the processes it starts). So cpu tests run beside the realtime lane's
light tests (fake vehicles, protocol checks, the analysis of the demo's log), never
beside a vehicle flying at a speed-up against the wall clock (those run ``alone()``,
tests/lanes.py, as in a serial suite), and once the realtime lane is done, on every
worker. Two cpu workers beside the realtime one on a 2-core machine: the realtime lane's
tests mostly wait on the processes they start, and the second cpu worker takes that
share of the cores; at nice 19 the cpu workers take next to nothing from a
normal-priority process that wants the CPU. (Beside a nice-19 cpu lane and no lock, the
demo at 10x fell 0.2 s behind and tracked 25 cm at worst against its 15 cm bound:
priority alone did not protect it.)
``-n 0`` runs everything in one process.
"""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest
from lanes import alone, beside
from px4 import px4_start  # noqa: F401 - the PX4 SITL fixture (tests/px4.py)

from planner import load_mission, plan_mission

#: fixtures whose use puts a test in the realtime lane (they fly over UDP)
REALTIME_FIXTURES = frozenset({"demo_flight"})
#: fixtures of the cpu lane that cost seconds to build (a lockstep flight, a campaign, a
#: Monte-Carlo run) and that a test session or module builds once: the cpu tests using
#: one are one xdist group, so that one worker builds it, not each worker a test lands on
SHARED_FIXTURES = ("lockstep_log", "embedded", "monte_carlo")
#: each test's lane, decided once at collection
LANE = pytest.StashKey[str]()
_niced = False


def _lane(item: pytest.Item) -> str:
    realtime = any(item.get_closest_marker(m) is not None for m in ("realtime", "alone")) \
        or not REALTIME_FIXTURES.isdisjoint(item.fixturenames)
    return "realtime" if realtime else "cpu"


def pytest_collection_modifyitems(config, items) -> None:
    """The realtime lane is one xdist group (one worker, in order); cpu tests go one by
    one to whichever worker is free. The realtime tests are moved to the front: xdist
    hands out groups in collection order, so the group goes first to a worker that has
    not been niced (with a cpu test first, one run of three files sent it to a niced
    worker)."""
    grouped = set()
    for item in items:
        item.stash[LANE] = _lane(item)
        if item.stash[LANE] == "realtime":
            item.add_marker(pytest.mark.xdist_group("realtime"))
            continue
        shared = next((f for f in SHARED_FIXTURES if f in item.fixturenames), None)
        if shared is not None:
            item.add_marker(pytest.mark.xdist_group(shared))
            grouped.add(item.nodeid)
    # stable: in order within each; the cpu groups before the other cpu tests, so that
    # none is left to run last
    items.sort(key=lambda item: (item.stash[LANE] != "realtime", item.nodeid not in grouped))


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    """Setup, call and teardown of each test inside its lane's lock (tests/lanes.py)."""
    if item.stash[LANE] == "cpu":
        lock = beside()
    elif item.get_closest_marker("alone") is not None:
        lock = alone()
    else:
        lock = contextlib.nullcontext()
    with lock:
        yield


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item) -> None:
    """In an xdist worker, the first cpu test lowers the worker's priority, before its
    first fixture; the realtime group, sent first, has then been run whole."""
    global _niced
    if os.environ.get("PYTEST_XDIST_WORKER") is None:
        return
    lane = item.stash[LANE]
    if lane == "cpu" and not _niced:
        os.nice(19)
        _niced = True
    elif lane == "realtime" and _niced:
        pytest.fail("a realtime test was scheduled in the nice-19 lane (pytest-xdist "
                    "must run with --dist loadgroup)", pytrace=False)


@pytest.fixture(scope="session")
def mission_2d():
    return load_mission("paper_2d")


@pytest.fixture(scope="session")
def mission_3d():
    return load_mission("paper_3d_v02")


@pytest.fixture(scope="session")
def plan_2d_accurate(mission_2d):
    return plan_mission(mission_2d, "accurate")


@pytest.fixture(scope="session")
def plan_2d_paper(mission_2d):
    return plan_mission(mission_2d, "paper")


@pytest.fixture(scope="session")
def plan_3d_accurate(mission_3d):
    return plan_mission(mission_3d, "accurate")


@dataclass
class DemoFlight:
    out: Path
    log: Path
    summary: dict     # what `mintime demo --json` printed: the analysis of its log
    stdout: str


@pytest.fixture(scope="session")
def demo_flight(tmp_path_factory) -> DemoFlight:
    """`mintime demo` run once, as a user runs it: the paper's 2D mission at the speed-up
    it picks (10x where the machine holds it)."""
    out = tmp_path_factory.mktemp("demo")
    with alone():
        proc = subprocess.run([sys.executable, "-m", "tools.cli", "demo", "--out", str(out),
                               "--json"], capture_output=True, text=True, timeout=400)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads(proc.stdout[proc.stdout.index("{"):proc.stdout.rindex("}") + 1])
    return DemoFlight(out, out / "flight.mcap", summary, proc.stdout)


@pytest.fixture(scope="session")
def lockstep_log(tmp_path_factory) -> Path:
    """A lockstep flight of fast_2d (mocap, seed 0) in this process: a complete log a
    quarter the size of the demo's (the analysis tests that read a log whole use it)."""
    from tools.lockstep import LockstepVehicle, fly_lockstep

    traj = plan_mission(load_mission("fast_2d")).trajectory
    log = tmp_path_factory.mktemp("lockstep") / "flight.mcap"
    result = fly_lockstep(traj, log, LockstepVehicle(), mission_name="fast_2d")
    assert result.message == "flight complete", result.message
    return log

