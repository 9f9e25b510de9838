"""What keeps ``mintime analyze``'s memory from growing with the log: time series drawn
thinned to the figure's pixels (``plots.thin``), and no channel kept once the figures are
computed unless every channel is exported (``RecoveredLog.release``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tools.analysis import heap
from tools.analysis.plots import MAX_POINTS, thin
from tools.analysis.summary import analyze
from tools.analysis.topic import PayloadsNotKept


def test_a_short_series_is_drawn_as_it_is():
    x = np.arange(100.0)
    y = np.sin(x)
    tx, ty = thin(x, y)
    assert np.array_equal(tx, x) and np.array_equal(ty, y)


def test_a_long_series_keeps_every_run_s_extremes_in_order():
    rng = np.random.default_rng(3)
    n = 100_003
    x = np.linspace(0.0, 1000.0, n)
    y = rng.normal(size=n)
    y[54_321] = 40.0    # a spike
    y[7] = -40.0        # and a dip
    tx, ty = thin(x, y)
    assert len(tx) <= MAX_POINTS and np.all(np.diff(tx) > 0)
    assert 40.0 in ty and -40.0 in ty
    assert ty.max() == y.max() and ty.min() == y.min()
    # every kept sample is one of the series' own
    idx = np.searchsorted(x, tx)
    assert np.array_equal(x[idx], tx) and np.array_equal(y[idx], ty)


def test_a_gap_stays_a_gap():
    n = 50_000
    x = np.arange(float(n))
    y = np.ones(n)
    y[20_000:30_000] = np.nan   # many runs of nothing but NaN
    tx, ty = thin(x, y)
    gap = np.isnan(ty)
    assert gap.any() and tx[gap].min() >= 20_000 and tx[gap].max() < 30_000
    assert not math.isnan(ty[0]) and not math.isnan(ty[-1])


def test_the_channels_are_let_go_once_the_figures_are_computed(lockstep_log):
    """The series stay (what plots and reports draw); a channel read afterwards says it
    was let go. Asked to keep every channel (``--csv``), they are all there."""
    a = analyze(lockstep_log)
    assert a.data.truth is not None and len(a.data.truth) > 100
    topic = a.data.log.topics["/mavlink/in/SIM_STATE"]
    for read in (len, lambda t: next(t.rows())):
        with pytest.raises(PayloadsNotKept, match="SIM_STATE"):
            read(topic)
    kept = analyze(lockstep_log, every_channel=True)
    sim_state = kept.data.log.topic("/mavlink/in/SIM_STATE")
    assert len(sim_state) > 100 and next(sim_state.rows())["_src"] == [1, 1]
    assert kept.result["tracking_rms_m"] == a.result["tracking_rms_m"]


def _rss_kb() -> int:
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmRSS:"))


@pytest.mark.skipif(not heap._malloc_trim(), reason="the C library has no malloc_trim")
def test_what_was_let_go_goes_back_to_the_system():
    """Freed blocks (each too big for Python's own small-object arenas) between blocks
    still alive, as a read log's leave them, stay in the process until ``give_back``
    returns their pages: what the figures after the analysis grow into instead of on
    top of."""
    blocks = [bytes(1024) + bytes([k % 256]) for k in range(60_000)]   # ~60 MB
    alive = blocks[::64] + [blocks[-1]]   # one in 64 KB, and the heap's top: no page trims
    del blocks
    freed = _rss_kb()
    assert heap.give_back()
    assert _rss_kb() < freed - 30_000, (freed, _rss_kb())
    assert len(alive) > 900
