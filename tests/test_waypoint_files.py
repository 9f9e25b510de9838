"""Ground-station missions in the planner: QGroundControl .plan and QGC WPL 110 files,
their items turned into configurations around home, DO_CHANGE_SPEED caps, the fence
check of a whole plan, and every malformed file refused with one line naming the place.

Positions are checked with ``planner.geodetic.Home``, the projection the vehicle maps
with (itself checked against great-circle formulas in ``tests/test_geo.py``).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from planner import MissionError, load_mission, plan_mission
from planner.fence import Fence, FenceCircle, FencePolygon, check_plan
from planner.geodetic import Home
from planner.limits import SMALL_QUADROTOR
from planner.mission_items import MissionItem, waypoint_mission
from planner.missions import MISSIONS_DIR
from planner.qgc_files import parse_qgc_plan, parse_wpl, read_waypoint_file

HOME = Home()
SURVEY = MISSIONS_DIR / "survey_10wp.plan"
TABLE_II = MISSIONS_DIR / "table_ii_waypoints.plan"


def _plan_doc(items, fence=None) -> str:
    return json.dumps({"fileType": "Plan", "version": 1,
                       "mission": {"version": 2, "items": items,
                                   "plannedHomePosition": [HOME.lat_deg, HOME.lon_deg,
                                                           HOME.alt_m]},
                       "geoFence": fence or {"polygons": [], "circles": [], "version": 2},
                       "rallyPoints": {"points": [], "version": 2}})


def _wp(n, e, alt=5.0, command=16, frame=3, p1=0.0, p2=0.0):
    lat, lon, _ = HOME.to_global(n, e, 0.0)
    return {"type": "SimpleItem", "command": command, "frame": frame, "autoContinue": True,
            "params": [p1, p2, 0, None, lat, lon, alt]}


def test_a_qgc_plan_becomes_configurations_at_the_vehicles_positions():
    wf = read_waypoint_file(SURVEY)
    wm = wf.mission()
    assert len(wm.waypoints) == 10 and wm.takeoff_alt_m == pytest.approx(10.0)
    assert wm.end == "rtl" and not wm.skipped
    doc = json.loads(SURVEY.read_text())
    for wp, item in zip(wm.waypoints, doc["mission"]["items"][1:11], strict=True):
        lat, lon, rel = item["params"][4:7]
        n, e, d = HOME.to_local(lat, lon, HOME.alt_m + rel)
        assert (wp.n_m, wp.e_m, wp.d_m) == pytest.approx((n, e, d), abs=1e-6)
    mission = wm.to_mission(SMALL_QUADROTOR)
    assert mission.dim == 2 and mission.altitude_m == pytest.approx(10.0)
    assert mission.free_interior and len(mission.configurations) == 11
    # headings never jump by a turn between consecutive configurations
    h = [c.heading_rad for c in mission.configurations]
    assert max(abs(b - a) for a, b in zip(h[:-1], h[1:], strict=True)) <= math.pi + 1e-9


def test_a_wpl_file_uses_its_first_line_as_home_and_another_home_moves_the_plan():
    lat1, lon1, _ = HOME.to_global(20.0, 10.0, 0.0)
    text = ("QGC WPL 110\n"
            f"0\t1\t0\t16\t0\t0\t0\t0\t{HOME.lat_deg}\t{HOME.lon_deg}\t{HOME.alt_m}\t1\n"
            f"1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t4.0\t1\n"
            f"2\t0\t3\t16\t0\t0\t0\t0\t{lat1:.7f}\t{lon1:.7f}\t4.0\t1\n"
            "3\t0\t2\t21\t0\t0\t0\t0\t0\t0\t0\t1\n")
    wf = parse_wpl(text, "mission.waypoints")
    assert wf.planned_home == (HOME.lat_deg, HOME.lon_deg, HOME.alt_m)
    wm = wf.mission()
    assert wm.end == "land" and wm.takeoff_alt_m == pytest.approx(4.0)
    (wp,) = wm.waypoints
    # the file holds 1e-7 deg (1 cm)
    assert (wp.n_m, wp.e_m, wp.d_m) == pytest.approx((20.0, 10.0, -4.0), abs=0.01)
    # around a vehicle home 10 m north of the file's, the same waypoint is 10 m nearer
    other = HOME.to_global(10.0, 0.0, 0.0)
    wp2 = wf.mission((other[0], other[1], HOME.alt_m)).waypoints[0]
    assert (wp2.n_m, wp2.e_m) == pytest.approx((10.0, 10.0), abs=0.01)


def test_do_change_speed_caps_the_legs_after_it():
    items = [_wp(0, 0, command=22), _wp(30, 0), _wp(30, 30), _wp(0, 30)]
    slow = {"type": "SimpleItem", "command": 178, "frame": 2, "autoContinue": True,
            "params": [1, 1.0, -1, 0, 0, 0, 0]}
    wf = parse_qgc_plan(_plan_doc(items[:2] + [slow] + items[2:]), "speed.plan")
    mission = wf.mission().to_mission(SMALL_QUADROTOR)
    assert mission.segment_speed_max_m_s == (3.0, 1.0, 1.0)
    plan = plan_mission(mission)
    assert plan.joint and all(s.success for s in plan.segments)
    t0 = plan.segments[0].time_s
    t = np.linspace(0.0, plan.total_time_s, 2000)
    speed = np.linalg.norm(plan.trajectory.sample(t).vel_ned_m_s, axis=1)
    assert speed[t < t0].max() > 2.0                     # the first leg is fast
    assert speed[t > t0 + 0.05].max() <= 1.0 + 1e-3       # after the change: capped


def test_the_fence_check_names_the_segment_and_time_of_a_violation():
    plan = plan_mission(load_mission(TABLE_II))
    wf = read_waypoint_file(TABLE_II)
    own = check_plan(plan.trajectory, wf.mission().fence, margin_m=1.0)
    assert own.ok and own.min_margin_m > 1.0
    # an exclusion circle across the third leg
    fence = Fence(wf.mission().fence.polygons, (FenceCircle((5.0, 20.0), 2.0, False),))
    bad = check_plan(plan.trajectory, fence, margin_m=1.0)
    assert not bad.ok and bad.boundary == "exclusion circle 1"
    names = [f"{s.start} -> {s.end}" for s in plan.segments]
    assert names[bad.segment] == "wp2 -> wp3"
    n, e, _ = plan.trajectory.sample(bad.t_s).pos_ned_m
    assert math.hypot(n - 5.0, e - 20.0) - 2.0 == pytest.approx(bad.min_margin_m, abs=1e-6)
    assert "wp2 -> wp3" in bad.message(names) and f"t = {bad.t_s:.2f} s" in bad.message(names)
    # a GF_MAX_HOR_DIST the plan goes beyond
    far = check_plan(plan.trajectory, Fence(max_horizontal_m=20.0))
    assert not far.ok and far.boundary.startswith("GF_MAX_HOR_DIST")


def test_polygon_geometry():
    square = FencePolygon(((0, 0), (10, 0), (10, 10), (0, 10)), True)
    assert square.contains(5, 5) and not square.contains(11, 5)
    assert square.signed_inside_m(5, 2) == pytest.approx(2.0)
    assert square.signed_inside_m(13, 5) == pytest.approx(-3.0)
    with pytest.raises(ValueError, match="at least 3"):
        FencePolygon(((0, 0), (1, 1)), True)


@pytest.mark.parametrize("text, match", [
    ("{not json", "not valid JSON"),
    ('{"fileType": "Plan"}', "mission.items is missing"),
    ('{"fileType": "Mission"}', "not a QGroundControl plan"),
    (_plan_doc([{"type": "SimpleItem", "command": 16, "frame": 3, "params": [0, 0]}]),
     r"mission.items\[0\]: params must be a list of 7"),
    (_plan_doc([_wp(0, 0), _wp(5, 0, frame=10)]), "item 1 .*frame 10 is not supported"),
    (_plan_doc([_wp(0, 0), _wp(5, 5, command=21, frame=3), _wp(9, 9)]),
     "follows the mission's LAND"),
    (_plan_doc([{**_wp(0, 0), "params": [0, 0, 0, 0, 95.0, 8.5, 5]}]),
     "latitude/longitude out of range"),
    (_plan_doc([_wp(0, 0)], {"polygons": [{"inclusion": True, "polygon": [[1, 2]]}]}),
     r"geoFence.polygons\[0\]: needs a polygon"),
])
def test_a_broken_plan_file_is_refused_with_one_line_naming_the_place(text, match):
    with pytest.raises(MissionError, match=match):
        parse_qgc_plan(text, "bad.plan").mission()


def test_items_the_planner_cannot_use_are_named():
    complex_item = {"type": "ComplexItem", "complexItemType": "survey"}
    loiter = _wp(10, 0, command=19, p1=5.0)
    wf = parse_qgc_plan(_plan_doc([_wp(0, 0, command=22), complex_item, _wp(10, 0, p1=3.0),
                                   loiter, _wp(10, 10)]), "odd.plan")
    wm = wf.mission()
    assert [w.seq for w in wm.waypoints] == [1, 3]
    assert any("ComplexItem item (survey) not read" in s for s in wm.skipped)
    assert any("hold time 3 s not flown" in s for s in wm.skipped)
    assert any("NAV_LOITER_TIME" in s for s in wm.skipped)


def test_a_mission_with_no_usable_waypoint_is_refused():
    wm = waypoint_mission([MissionItem(0, 2, 20)], (HOME.lat_deg, HOME.lon_deg, HOME.alt_m),
                          "rtl only", "v")
    with pytest.raises(MissionError, match="no waypoint the planner can fly"):
        wm.to_mission(SMALL_QUADROTOR)


@pytest.mark.slow
def test_mintime_plan_reads_a_plan_file_and_plans_it_jointly(tmp_path):
    out = tmp_path / "survey.json"
    proc = subprocess.run([sys.executable, "-m", "tools.cli", "plan", str(SURVEY), "--json",
                           "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["joint"] and len(summary["segments"]) == 10
    assert summary["total_time_s"] < summary["sequential_time_s"]
    assert out.exists()
