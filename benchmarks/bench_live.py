"""Benchmark the live view's cost to the bridge; run by hand, outside the test suite.

Usage (from the repo root)::

    python benchmarks/bench_live.py                       # fast_2d, 3 alternated pairs
    python benchmarks/bench_live.py --runs 5 --subscribe all --mission paper_2d

Each run flies the same lockstep flight (``tools.lockstep``, the demo's flight without
its planning and analysis) twice, back to back: without a live view, and with one
(``bridge.live_view.LiveView``, what ``--live`` opens) watched by a Foxglove client in a
process of its own (the ``websockets`` client, subprotocol ``foxglove.sdk.v1``)
subscribed to the layout's topics (``--subscribe layout``: the panels of
``tools/foxglove/mintime-layout.json``) or to every channel (``all``: the MAVLink
channels too, as a Raw Messages panel on each would).

The figure is the bridge's CPU per simulated second: this process's CPU (every thread,
``getrusage``: the flight's and the live server's own) less the vehicle's (the thread
time spent stepping it, ``LockstepVehicle.advance``), over the vehicle seconds flown. It
prints one JSON line per flight and the medians with their ratio (live / without).
The runs alternate so that drift in the machine's speed falls on both cases alike.
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bridge.fly_config import FlyConfig  # noqa: E402
from bridge.live_view import LiveView  # noqa: E402
from planner import load_mission, plan_mission  # noqa: E402
from tools.lockstep import LockstepVehicle, fly_lockstep  # noqa: E402

LAYOUT = Path(__file__).resolve().parents[1] / "tools" / "foxglove" / "mintime-layout.json"

#: the viewer: subscribes to each channel as it is advertised (those in argv[2], or all
#: with "*"), prints "ready" once connected, and at the end the messages it received
VIEWER = r"""
import json, sys
from websockets.sync.client import connect
url, wanted = sys.argv[1], set(json.loads(sys.argv[2]))
got = 0
with connect(url, subprotocols=["foxglove.sdk.v1"], max_size=None, proxy=None) as ws:
    print("ready", flush=True)
    subs = 0
    try:
        for frame in ws:
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg.get("op") == "advertise":
                    new = [{"id": (subs := subs + 1), "channelId": c["id"]}
                           for c in msg["channels"] if "*" in wanted or c["topic"] in wanted]
                    if new:
                        ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
            elif frame[0] == 1:
                got += 1
    except Exception:
        pass
print(got, flush=True)
"""


def layout_topics() -> list[str]:
    """The topics the layout's panels show."""
    config = json.loads(LAYOUT.read_text())["configById"]
    topics = {"/tf", "/vehicle/track", "/live/figures"}
    for key, panel in config.items():
        if key.startswith("3D!"):
            topics |= set(panel.get("topics", {}))
        elif key.startswith("map!"):
            topics |= set(panel.get("layers", {})) | {panel.get("followTopic", "")}
        elif key.startswith("RosOut!"):
            topics.add(panel["topicToRender"])
        elif key.startswith("Plot!"):
            topics |= {p["value"].split(".")[0] for p in panel["paths"]}
    return sorted(t for t in topics if t.startswith("/"))


class TimedVehicle(LockstepVehicle):
    """The lockstep vehicle, the thread time it spends stepping counted (``vehicle_s``)."""

    vehicle_s = 0.0

    def advance(self, timeout_s: float) -> None:
        t0 = time.thread_time()
        try:
            super().advance(timeout_s)
        finally:
            self.vehicle_s += time.thread_time() - t0


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def flight(traj, tmp: Path, live: bool, topics: list[str]) -> dict:
    """One lockstep flight: the bridge's CPU ms per simulated second, and what the viewer
    received."""
    vehicle = TimedVehicle()
    view = viewer = None
    if live:
        view = LiveView.start(port=0)
        viewer = subprocess.Popen([sys.executable, "-c", VIEWER, view.url, json.dumps(topics)],
                                  stdout=subprocess.PIPE, text=True)
        assert viewer.stdout.readline().strip() == "ready", "the viewer did not connect"
    try:
        cpu0 = _cpu()
        result = fly_lockstep(traj, tmp / f"live_{live}.mcap", vehicle, FlyConfig(),
                              mission_name="bench", live=view)
        cpu = _cpu() - cpu0
    finally:
        if view is not None:
            view.close()
    received = None
    if viewer is not None:
        try:
            out, _ = viewer.communicate(timeout=30)
            received = int(out.split()[-1])
        except (subprocess.TimeoutExpired, ValueError, IndexError):
            viewer.kill()
            viewer.communicate()
    assert result.code == 0, result.message
    sim_s = vehicle.t_s
    return {"live": live, "sim_s": round(sim_s, 2),
            "bridge_cpu_ms_per_sim_s": round(1000 * (cpu - vehicle.vehicle_s) / sim_s, 2),
            "vehicle_cpu_ms_per_sim_s": round(1000 * vehicle.vehicle_s / sim_s, 2),
            "published": view.messages if view is not None else None,
            "received": received}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mission", default="fast_2d")
    parser.add_argument("--runs", type=int, default=3, help="pairs of flights (default 3)")
    parser.add_argument("--subscribe", choices=("layout", "all"), default="layout")
    args = parser.parse_args()
    traj = plan_mission(load_mission(args.mission)).trajectory
    topics = layout_topics() if args.subscribe == "layout" else ["*"]
    off, on = [], []
    with tempfile.TemporaryDirectory() as folder:
        tmp = Path(folder)
        flight(traj, tmp, False, topics)   # warm-up: imports, caches
        for _ in range(args.runs):
            for live, runs in ((False, off), (True, on)):
                row = flight(traj, tmp, live, topics)
                print(json.dumps(row), flush=True)
                runs.append(row["bridge_cpu_ms_per_sim_s"])
    without, with_live = statistics.median(off), statistics.median(on)
    print(json.dumps({"mission": args.mission, "subscribe": args.subscribe,
                      "topics": topics, "runs": args.runs,
                      "bridge_cpu_ms_per_sim_s_without": without,
                      "bridge_cpu_ms_per_sim_s_live": with_live,
                      "ratio": round(with_live / without, 3)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
