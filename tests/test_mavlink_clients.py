"""Existing MAVLink clients fly `mintime sim` unchanged: MAVSDK-Python 4.x and MAVProxy.

These are the integration tests of the wire seam, run as a user runs the clients, over
real UDP on 127.0.0.1, each against its own vehicle process on free ports.
"""

from __future__ import annotations

import asyncio
import math
import os
import subprocess
import sys
import time

import pytest
from sitl import read_until, start_vehicle, stop_client

pytestmark = pytest.mark.alone  # flies a vehicle against the wall clock (tests/lanes.py)


async def _within(awaitable, timeout_s: float, what: str):
    try:
        return await asyncio.wait_for(awaitable, timeout_s)
    except TimeoutError:
        raise AssertionError(f"timed out after {timeout_s} s waiting for {what}") from None


async def _first(agen, cond, timeout_s: float, what: str):
    async def scan():
        async for value in agen:
            if cond(value):
                return value
        return None
    return await _within(scan(), timeout_s, what)


async def _mavsdk_flight(port: int) -> dict:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import OffboardAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
    from mavsdk.plugins.offboard import PositionNedYaw
    from mavsdk.plugins.telemetry import FlightMode, LandedState

    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    seen = {}
    async with Mavsdk(cfg) as sdk:
        await sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await sdk.first_autopilot(timeout_s=20.0)
        assert system is not None, "MAVSDK found no autopilot"
        tel, act, off = TelemetryAsync(system), ActionAsync(system), OffboardAsync(system)
        health = await _first(tel.subscribe_health(),
                              lambda h: h.is_armable and h.is_local_position_ok
                              and h.is_global_position_ok and h.is_home_position_ok,
                              60, "health ok")
        seen["health"] = health
        home = await _first(tel.subscribe_home(), lambda h: math.isfinite(h.latitude_deg),
                            20, "home")
        seen["home"] = (home.latitude_deg, home.longitude_deg)
        pos = await _first(tel.subscribe_position(), lambda p: math.isfinite(p.latitude_deg),
                           10, "position")
        seen["position"] = pos
        pv = await tel.position_velocity_ned()
        att = await tel.attitude_euler()
        assert math.isfinite(pv.position.north_m) and math.isfinite(att.yaw_deg)
        assert await tel.landed_state() == LandedState.ON_GROUND
        assert await tel.health_all_ok()

        await _within(act.arm(), 10, "arm")
        await _first(tel.subscribe_armed(), bool, 10, "armed")
        await _within(act.takeoff(), 10, "takeoff")
        await _first(tel.subscribe_flight_mode(), lambda m: m == FlightMode.TAKEOFF, 10,
                     "TAKEOFF mode")
        await _first(tel.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD, 60,
                     "HOLD after takeoff")
        assert await tel.in_air()

        await off.set_position_ned(PositionNedYaw(0.0, 0.0, -2.5, 0.0))
        await _within(off.start(), 10, "offboard start")
        await _first(tel.subscribe_flight_mode(), lambda m: m == FlightMode.OFFBOARD, 10,
                     "OFFBOARD mode")
        reached = []
        for target in ((3.0, 2.0, -3.0, 45.0), (-2.0, 4.0, -2.0, -30.0)):
            await off.set_position_ned(PositionNedYaw(*target))
            p = await _first(tel.subscribe_position_velocity_ned(),
                             lambda pv, t=target: math.dist(
                                 (pv.position.north_m, pv.position.east_m, pv.position.down_m),
                                 t[:3]) < 0.2, 60, f"reach {target}")
            a = await tel.attitude_euler()
            reached.append(((p.position.north_m, p.position.east_m, p.position.down_m),
                            a.yaw_deg))
        seen["reached"] = reached
        await _within(off.stop(), 10, "offboard stop")
        await _first(tel.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD, 10,
                     "HOLD after offboard stop")
        await _within(act.land(), 10, "land")
        await _first(tel.subscribe_landed_state(), lambda s: s == LandedState.ON_GROUND, 90,
                     "on ground")
        await _first(tel.subscribe_armed(), lambda a: not a, 30, "auto-disarm")
        await _within(act.disarm(), 10, "disarm when already disarmed")
    return seen


@pytest.mark.slow
def test_mavsdk_flies_the_vehicle():
    v = start_vehicle(speedup=4.0, gcs=False)
    try:
        seen = asyncio.run(asyncio.wait_for(_mavsdk_flight(v.api_client_port), 300))
    finally:
        v.stop()
    assert seen["home"] == pytest.approx((47.397742, 8.545594), abs=1e-6)
    (p1, yaw1), (p2, yaw2) = seen["reached"]
    assert abs(yaw1 - 45.0) < 5.0 and abs(yaw2 + 30.0) < 5.0


def _read_until(proc, needle: str, timeout_s: float, buf: list[str]) -> bool:
    return read_until(proc.stdout, needle, timeout_s, buf)


@pytest.mark.slow
def test_mavproxy_lists_parameters_and_arms():
    import MAVProxy  # noqa: F401 - a test dependency: missing, the test fails, not skips
    v = start_vehicle(speedup=2.0)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "MAVProxy.mavproxy", f"--master=udpin:127.0.0.1:{v.gcs_client_port}",
         "--no-state", "--nowait"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        env=env)
    out: list[str] = []
    try:
        assert _read_until(proc, "Received", 60, out), "".join(out[-20:])  # parameters
        proc.stdin.write("param show MIS_TAKEOFF_ALT\n")
        proc.stdin.flush()
        assert _read_until(proc, "MIS_TAKEOFF_ALT", 20, out), "".join(out[-20:])
        proc.stdin.write("param show SYS_AUTOSTART\n")
        proc.stdin.flush()
        assert _read_until(proc, "10015", 20, out), "".join(out[-20:])
        # Wait until the EKF is ready, then arm.
        deadline = time.monotonic() + 60
        armed = False
        while time.monotonic() < deadline and not armed:
            proc.stdin.write("arm throttle\n")
            proc.stdin.flush()
            armed = _read_until(proc, "ARMED", 5, out)
        assert armed, "".join(out[-30:])
    finally:
        stop_client(proc)
        v.stop()


async def _mavsdk_mission(port: int, waypoints) -> dict:
    """MAVSDK's mission plugin, as a ground-station script uses it: upload, download,
    arm, start, follow the progress to the end (a landing), disarmed."""
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.mission import MissionAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
    from mavsdk.plugins.mission import MissionItem, MissionPlan

    def item(lat, lon, action):
        return MissionItem(lat, lon, 5.0, 3.0, True, math.nan, math.nan,
                           MissionItem.CameraAction.NONE, math.nan, math.nan, math.nan,
                           math.nan, math.nan, action)

    none, land = MissionItem.VehicleAction.NONE, MissionItem.VehicleAction.LAND
    plan = MissionPlan([item(lat, lon, land if k == len(waypoints) - 1 else none)
                        for k, (lat, lon) in enumerate(waypoints)])
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    out: dict = {"progress": []}
    async with Mavsdk(cfg) as sdk:
        await sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await sdk.first_autopilot(timeout_s=20.0)
        assert system is not None, "MAVSDK found no autopilot"
        tel, act, mis = TelemetryAsync(system), ActionAsync(system), MissionAsync(system)
        await _first(tel.subscribe_health(), lambda h: h.is_armable, 60, "armable")
        await _within(mis.set_return_to_launch_after_mission(False), 10, "no RTL after")
        await _within(mis.upload_mission(plan), 20, "mission upload")
        out["down"] = await _within(mis.download_mission(), 20, "mission download")
        await _within(act.arm(), 10, "arm")
        await _within(mis.start_mission(), 10, "mission start")

        async def follow():
            async for p in mis.subscribe_mission_progress():
                out["progress"].append((p.current, p.total))
                if p.total and p.current == p.total:
                    return
        await _within(follow(), 240, "the mission's progress to its end")
        out["finished"] = await _within(mis.is_mission_finished(), 10, "is_mission_finished")
        await _first(tel.subscribe_armed(), lambda a: not a, 120, "landed and disarmed")
        pos = await tel.position_velocity_ned()
        out["end_ned"] = (pos.position.north_m, pos.position.east_m)
    return out


@pytest.mark.slow
def test_mavsdk_mission_plugin_flies_a_mission_to_the_end():
    """Issue #12: MAVSDK's mission plugin uploads, downloads, starts a mission on the
    ground and follows its progress until the vehicle has landed at its last waypoint."""
    from planner.geodetic import Home

    home = Home()
    ne = [(15.0, 0.0), (15.0, 15.0), (0.0, 15.0)]
    waypoints = [home.to_global(n, e, 0.0)[:2] for n, e in ne]
    v = start_vehicle(speedup=5.0, gcs=False)
    try:
        out = asyncio.run(asyncio.wait_for(_mavsdk_mission(v.api_client_port, waypoints),
                                           400))
    finally:
        v.stop()
    down = out["down"].mission_items
    got = [x for i in down for x in (i.latitude_deg, i.longitude_deg)]
    assert got == pytest.approx([x for wp in waypoints for x in wp], abs=1e-7)
    currents = [c for c, _ in out["progress"]]
    assert currents == sorted(currents) and currents[-1] == out["progress"][-1][1]
    assert out["finished"] is True
    assert out["end_ned"] == pytest.approx(ne[-1], abs=1.0)   # landed at the last waypoint
