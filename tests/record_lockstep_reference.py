"""Record ``tests/data/lockstep_fast_2d.json``: what the reference lockstep flight (fast_2d,
gnss profile, seed 4) logs, message by message counted per channel, and the analysis of
its log, for ``tests/test_lockstep.py``
(``test_a_lockstep_flight_repeats_exactly_and_is_the_reference_flight``).

Run it (``python tests/record_lockstep_reference.py``) only when a change is meant to
change what a flight does or logs, and say so in the commit: the file is what keeps work
on the flight's speed honest (the same messages, the same figures to the last digit).
"""

from __future__ import annotations

import collections
import hashlib
import json
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT / "tests" / "data" / "lockstep_fast_2d.json"
#: the reference flight
FLIGHT = {"mission": "fast_2d", "profile": "gnss", "seed": 4}
#: analysis keys that describe the file, not the flight (its chunking is wall-timed)
FILE_KEYS = ("log", "bytes_read", "bytes_total")


def fly_reference(log: Path) -> dict:
    """Fly the reference flight to ``log``; what the reference file holds of it."""
    from mcap.reader import make_reader

    from planner import load_mission, plan_mission
    from tools.analysis.summary import analyze
    from tools.lockstep import LockstepVehicle, fly_lockstep

    traj = plan_mission(load_mission(FLIGHT["mission"])).trajectory
    vehicle = LockstepVehicle(profile=FLIGHT["profile"], seed=FLIGHT["seed"])
    result = fly_lockstep(traj, log, vehicle, mission_name=FLIGHT["mission"])
    counts: collections.Counter = collections.Counter()
    digest = hashlib.sha256()
    first_log_ns = None
    with open(log, "rb") as f:
        for _, channel, msg in make_reader(f).iter_messages(log_time_order=False):
            counts[channel.topic] += 1
            first_log_ns = msg.log_time if first_log_ns is None else min(first_log_ns,
                                                                         msg.log_time)
            digest.update(f"{channel.topic}\0{msg.log_time}\0{msg.publish_time}\0".encode())
            digest.update(msg.data)
    analysis = analyze(log).result
    for key in FILE_KEYS:
        analysis.pop(key)
    return {"flight": FLIGHT, "exit_code": int(result.code), "vehicle_s": vehicle.t_s,
            "messages": sum(counts.values()), "messages_per_channel": dict(sorted(counts.items())),
            "first_log_time_ns": first_log_ns,
            # every message's channel, times and bytes: equal on one machine; another
            # machine's floating point may differ in the last bits
            "messages_sha256": digest.hexdigest(), "analysis": analysis}


def main() -> int:
    sys.path.insert(0, str(ROOT))
    with tempfile.TemporaryDirectory() as d:
        ref = fly_reference(Path(d) / "reference.mcap")
    REFERENCE.write_text(json.dumps(ref, indent=1, sort_keys=True) + "\n")
    print(f"wrote {REFERENCE}: {ref['messages']} messages, sha256 {ref['messages_sha256']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
