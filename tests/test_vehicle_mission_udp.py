"""``mintime fly --vehicle-mission`` as a user runs it, against a ``mintime sim``
process over UDP: a ground station (pymavlink, on the vehicle's GCS link) uploads a
mission; while the bridge flies its plan, the ground station uploads another one; the
bridge sees MISSION_CURRENT's mission_id change, says so, and ends in HOLD (exit 8).
"""

from __future__ import annotations

import subprocess
import sys
import time

import pytest
from sitl import read_until, start_vehicle

from bridge.exit_codes import ExitCode
from bridge.px4_modes import HOLD
from bridge.vehicle_link import VehicleLink
from planner.missions import MISSIONS_DIR
from planner.qgc_files import read_waypoint_file
from tools.mission_comparison import upload_file

pytestmark = pytest.mark.alone  # flies a vehicle against the wall clock (tests/lanes.py)


@pytest.mark.slow
def test_a_mission_changed_in_flight_ends_the_flight_in_hold(tmp_path):
    v = start_vehicle(speedup=5.0, gcs=True)
    gcs = None
    fly = None
    try:
        gcs = VehicleLink(f"udpin:127.0.0.1:{v.gcs_client_port}", system_id=255,
                          component_id=190)
        gcs.wait_heartbeat(20.0)
        upload_file(gcs, read_waypoint_file(MISSIONS_DIR / "survey_10wp.plan"))   # 82 s
        first_id = gcs.state.mission_id
        log = tmp_path / "changed.mcap"
        fly = subprocess.Popen([sys.executable, "-m", "tools.cli", "fly", "--vehicle-mission",
                                "--url", v.url, "--log", str(log)], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
        lines: list[str] = []
        assert read_until(fly.stderr, "flying the plan", 120.0, lines), "".join(lines)
        gcs.catch_up()   # what queued on the ground station's link while it waited
        # another mission, its fence left as it is (the new one would put the vehicle
        # outside it, and the vehicle's geofence would take over first)
        upload_file(gcs, read_waypoint_file(MISSIONS_DIR / "table_ii_waypoints.plan"),
                    fence=False)
        out, err = fly.communicate(timeout=60)
        err = "".join(lines) + err
        assert fly.returncode == ExitCode.MISSION_CHANGED, err
        assert "the mission on the vehicle changed" in err
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and gcs.state.mission_id == first_id:
            gcs.poll(0.1)
        assert gcs.state.mission_id != first_id
        gcs.wait_for(lambda: gcs.state.custom_mode == HOLD and gcs.state.armed, 10.0,
                     "the vehicle holding in the air")
    finally:
        if fly is not None and fly.poll() is None:
            fly.kill()
            fly.communicate(timeout=10)
        if gcs is not None:
            gcs.close()
        v.stop()
