"""The companion flies a minimum-time plan through a ground-station mission:
a QGroundControl .plan placed around the vehicle's home and flown in lockstep, the
mission and fence in the log, the analysis of waypoints and fence margins; a plan that
leaves the fence is refused before arming, naming the segment and the time.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from bridge.exit_codes import ExitCode
from bridge.fly_config import FlyConfig
from bridge.vehicle_mission import prepare_vehicle_plan
from planner.fence import Fence, FenceCircle
from planner.limits import SMALL_QUADROTOR
from planner.missions import MISSIONS_DIR
from planner.qgc_files import read_waypoint_file
from tools.analysis.log_reader import read_log
from tools.analysis.summary import analyze
from tools.lockstep import LockstepVehicle, fly_lockstep

TABLE_II = MISSIONS_DIR / "table_ii_waypoints.plan"


def _fly_file(wf, log, margin=1.0, seed=3):
    vehicle = LockstepVehicle(profile="mocap", seed=seed)
    result = fly_lockstep(None, log, vehicle, FlyConfig(),
                          prepare=lambda link: prepare_vehicle_plan(
                              link, SMALL_QUADROTOR, "accurate", wf, margin))
    return result, vehicle


@pytest.fixture(scope="module")
def table_ii_flight(tmp_path_factory):
    log = tmp_path_factory.mktemp("wp") / "table_ii.mcap"
    result, vehicle = _fly_file(read_waypoint_file(TABLE_II), log)
    return result, vehicle, log


def test_a_plan_file_is_flown_through_every_waypoint_and_landed(table_ii_flight):
    result, vehicle, log = table_ii_flight
    assert result.code == ExitCode.OK, result.message
    assert not vehicle.sim.vehicle.status.armed          # the mission's LAND, disarmed
    r = analyze(log).result
    mis = r["vehicle_mission"]
    assert mis["end"] == "land" and mis["items"] == 7
    assert [w["name"] for w in mis["waypoints"]] == [f"wp{i}" for i in range(1, 6)]
    assert r["waypoints_reached"] == 5
    assert all(w["miss_m"] < 0.25 for w in mis["waypoints"])
    # arrivals in order, the last at the end of the plan
    arrivals = [w["arrival_s"] for w in mis["waypoints"]]
    assert arrivals == sorted(arrivals)
    assert arrivals[-1] == pytest.approx(r["planned_time_s"], abs=0.5)
    # the flown path stays inside the file's inclusion polygon, as the plan did
    assert mis["fence"]["boundary"] == "inclusion polygon 1" and not mis["fence"]["breached"]
    assert mis["fence"]["min_margin_m"] > 5.0
    assert mis["plan_fence_check"]["ok"]


def test_the_log_records_the_mission_as_read(table_ii_flight):
    _, _, log = table_ii_flight
    (doc,) = read_log(log).decoded("/mission/vehicle")
    plan = json.loads(TABLE_II.read_text())
    items = plan["mission"]["items"]
    assert [i["command"] for i in doc["items"]] == [i["command"] for i in items]
    assert [i["lat_deg"] for i in doc["items"]] == [i["params"][4] for i in items]
    assert len(doc["fence"]["polygons"]) == 1 and doc["fence_items"][0]["command"] == 5001


def test_a_plan_leaving_the_fence_is_refused_before_arming(tmp_path):
    wf = read_waypoint_file(TABLE_II)
    # an exclusion zone over the third leg
    from planner.geodetic import Home
    from planner.mission_items import MissionItem

    lat, lon, _ = Home().to_global(5.0, 20.0, 0.0)
    bad = type(wf)(**{**wf.__dict__, "fence_items": wf.fence_items + (
        MissionItem(4, 0, 5004, 2.0, lat_deg=lat, lon_deg=lon, mission_type=1),)})
    result, vehicle = _fly_file(bad, tmp_path / "refused.mcap")
    assert result.code == ExitCode.REFUSED
    assert "exclusion circle 1" in result.message and "wp2 -> wp3" in result.message
    assert "t = " in result.message
    assert not vehicle.sim.vehicle.status.took_off and not vehicle.sim.vehicle.status.armed
    (doc,) = read_log(tmp_path / "refused.mcap").decoded("/mission/vehicle")
    assert doc["fence_check"]["ok"] is False
    assert Fence.from_dict(doc["fence"]).circles == (
        FenceCircle(tuple(doc["fence"]["circles"][0]["center_ne_m"]), 2.0, False),)


@pytest.mark.slow
def test_mintime_fly_refuses_vehicle_mission_with_a_file_and_names_bad_files(tmp_path):
    bad = tmp_path / "broken.plan"
    bad.write_text('{"fileType": "Plan", "mission": {"items": [{"type": "SimpleItem"}]}}')
    for args, needle in ([["--vehicle-mission", str(TABLE_II)], "give no mission file"],
                         [[str(bad)], "params must be a list of 7"]):
        proc = subprocess.run([sys.executable, "-m", "tools.cli", "fly", *args,
                               "--connect-timeout", "1"], capture_output=True, text=True,
                              timeout=60)
        assert proc.returncode == 2 and needle in proc.stderr, proc.stderr
        assert "Traceback" not in proc.stderr


def test_vehicle_mission_downloads_what_a_ground_station_uploaded_and_flies_it(tmp_path):
    """--vehicle-mission in lockstep: a ground station uploads the file's mission and
    fence over MAVLink; the bridge downloads both, plans, flies, and lands."""
    from tools.mission_comparison import _ground_station, upload_file

    wf = read_waypoint_file(TABLE_II)
    vehicle = LockstepVehicle(profile="mocap", seed=5)
    gcs = _ground_station(vehicle)
    gcs.wait_heartbeat(10.0)
    upload_file(gcs, wf)
    log = tmp_path / "vehicle_mission.mcap"
    result = fly_lockstep(None, log, vehicle, FlyConfig(),
                          prepare=lambda link: prepare_vehicle_plan(link, SMALL_QUADROTOR))
    assert result.code == ExitCode.OK, result.message
    r = analyze(log).result
    mis = r["vehicle_mission"]
    assert mis["source"].startswith("the vehicle's mission")
    assert mis["mission_id"] is not None
    assert r["waypoints_reached"] == 5 and mis["end"] == "land"
    assert len(mis["waypoints"]) == 5 and mis["fence"]["min_margin_m"] > 5.0
    assert r["last_waypoint_s"] == mis["waypoints"][-1]["arrival_s"]
    # the same waypoints as read from the file itself, to the centimetre of 1e-7 deg
    own = [(w.n_m, w.e_m) for w in wf.mission().waypoints]
    got = [tuple(w["pos_ned_m"][:2]) for w in mis["waypoints"]]
    assert np.asarray(got) == pytest.approx(np.asarray(own), abs=0.02)


def test_the_patched_messages_keep_the_wire_of_pymavlinks_common():
    """The vehicle builds, and the companion parses, the three messages with the plan ids
    from the one dialect: each keeps its base message's id, CRC_EXTRA and fields in
    order, the ids after them, so a frame of either is read by a plain ``common`` parser
    and a plain frame by the dialect."""
    from pymavlink.dialects.v20 import common

    from planner.mavlink_dialect import plan_ids_dialect

    d = plan_ids_dialect()
    for name, ids in [("mission_current", ["mission_id", "fence_id", "rally_points_id"]),
                      ("mission_count", ["opaque_id"]), ("mission_ack", ["opaque_id"])]:
        new, base = (getattr(mod, f"MAVLink_{name}_message") for mod in (d, common))
        assert (new.id, new.crc_extra) == (base.id, base.crc_extra), name
        assert new.fieldnames[:len(base.fieldnames)] == base.fieldnames, name
        assert new.fieldnames[len(base.fieldnames):][-len(ids):] == ids, name
    # a frame of the vehicle's, read by a plain parser; a plain one, by the dialect
    frame = d.MAVLink_mission_current_message(3, 5, 2, 1, 7, 8, 9).pack(
        d.MAVLink(None, srcSystem=1, srcComponent=1))
    (plain,) = common.MAVLink(None).parse_buffer(frame)
    assert (plain.get_type(), plain.seq, plain.total) == ("MISSION_CURRENT", 3, 5)
    old = common.MAVLink_mission_current_message(4, 6, 2, 1).pack(
        common.MAVLink(None, srcSystem=1, srcComponent=1))
    (ours,) = d.MAVLink(None).parse_buffer(old)
    assert (ours.seq, ours.mission_id, ours.fence_id, ours.rally_points_id) == (4, 0, 0, 0)


def test_mission_mode_is_timed_from_the_vehicles_own_reports(tmp_path):
    """The vehicle's Mission mode flown from a ground station's upload (lockstep): the
    analysis times it from the first MISSION_ITEM_REACHED (the takeoff) to that of the
    last waypoint, as read from the log's messages directly here."""
    from tools.mission_comparison import fly_mission_mode

    log = tmp_path / "mission_mode.mcap"
    fly_mission_mode(read_waypoint_file(TABLE_II), log, "mocap", 1, [("MPC_XY_CRUISE", 3.0)])
    topic = read_log(log).topic("/mavlink/in/MISSION_ITEM_REACHED")
    reached = [(pub / 1e9, d["seq"]) for pub, d in zip(topic.publish_ns, topic.decoded(),
                                                        strict=True)]
    assert [q for _, q in reached] == list(range(7))    # takeoff, 5 waypoints, land
    r = analyze(log).result
    assert r["last_waypoint_s"] == pytest.approx(reached[5][0] - reached[0][0], abs=1e-9)
    assert r["vehicle_mission"]["last_waypoint_from"].startswith("MISSION_ITEM_REACHED")
    assert 15.0 < r["last_waypoint_s"] < 60.0    # 5 legs of 10-11 m at up to 3 m/s
