"""The suite's two lanes on two pytest-xdist workers (see tests/conftest.py).

A test that flies a vehicle against the wall clock runs ``alone()``: it waits for the cpu
lane's test in progress to end, and no cpu test starts until it has finished. A cpu-lane
test runs ``beside()`` anything but those. Between processes this is a readers-writer
lock on two files (``fcntl.flock``): the writer takes the gate and then the room, each
reader takes the gate only to enter the room shared, so a waiting writer stops new
readers at the gate (writer priority: the realtime lane never waits behind a stream of
cpu tests). The kernel releases a lock whose holder died. Outside xdist both are no-ops.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

_depth = 0   # alone() nests (a module marked alone whose fixture flies alone too)


def _files() -> tuple[Path, Path] | None:
    run = os.environ.get("PYTEST_XDIST_TESTRUNUID")
    if run is None or os.environ.get("PYTEST_XDIST_WORKER") is None:
        return None
    folder = Path(tempfile.gettempdir()) / f"mintime-test-lanes-{run}"
    folder.mkdir(exist_ok=True)
    return folder / "gate", folder / "room"


@contextlib.contextmanager
def _locked(path: Path, mode: int) -> Iterator[None]:
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o600)
    try:
        fcntl.flock(fd, mode)
        yield
    finally:
        os.close(fd)   # closing the descriptor releases its lock


@contextlib.contextmanager
def alone() -> Iterator[None]:
    """Nothing of the cpu lane runs inside this block."""
    global _depth
    files = _files()
    with contextlib.ExitStack() as held:
        if files is not None and not _depth:
            gate, room = files
            held.enter_context(_locked(gate, fcntl.LOCK_EX))
            held.enter_context(_locked(room, fcntl.LOCK_EX))
        _depth += 1
        try:
            yield
        finally:
            _depth -= 1


@contextlib.contextmanager
def beside() -> Iterator[None]:
    """A cpu-lane test: runs at the same time as anything not ``alone()``."""
    files = _files()
    with contextlib.ExitStack() as held:
        if files is not None:
            gate, room = files
            with _locked(gate, fcntl.LOCK_EX):   # past the gate only while no writer waits
                held.enter_context(_locked(room, fcntl.LOCK_SH))
        yield
