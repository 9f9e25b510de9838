"""A lockstep flight (``tools.lockstep``) recorded as a ground station would record it: a
MAVLink telemetry log (``.tlog``) of every frame both ways, beside the flight's MCAP.

Each record is the frame after its 8-byte big-endian stamp in µs (QGroundControl's and
MAVProxy's format), stamped with the vehicle's clock on the lockstep epoch
(``tools.lockstep.EPOCH_US``): the same flight every time, for the analysis of tlogs
(``tools.analysis.tlog_reader``) to be measured and tested on.
"""

from __future__ import annotations

import struct
from pathlib import Path

from planner import load_mission, plan_mission
from planner.mavlink_dialect import plan_ids_dialect
from tools.lockstep import EPOCH_US, LockstepVehicle, fly_lockstep


def record_tlog(path: str | Path, mission: str):
    """Fly ``mission`` in lockstep; write ``path`` (the tlog, renamed into place once
    whole) and ``flight.mcap`` beside it. Returns ``fly_lockstep``'s result."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    vehicle = LockstepVehicle()
    splitter = plan_ids_dialect().MAVLink(None)
    splitter.robust_parsing = True
    tmp = path.with_suffix(".part")
    with open(tmp, "wb") as out:
        def recorder(write):
            def record(data: bytes) -> None:
                stamp = struct.pack(">Q", EPOCH_US + vehicle.sim.time_us)
                for msg in splitter.parse_buffer(data) or ():
                    out.write(stamp + bytes(msg.get_msgbuf()))
                write(data)
            return record

        # both ways: what the vehicle sends, and what is delivered to it
        vehicle.api._write = recorder(vehicle.api._write)
        vehicle.api.deliver = recorder(vehicle.api.deliver)
        traj = plan_mission(load_mission(mission)).trajectory
        result = fly_lockstep(traj, path.parent / "flight.mcap", vehicle, mission_name=mission)
    tmp.rename(path)
    return result
