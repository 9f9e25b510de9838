"""PX4 following its own setpoints: a mission's waypoints flown as a PX4 mission.

``python -m tools.px4_own_mission [-i N] [--mission fast_2d] [--speed 3] [--speed-factor F]``
starts PX4 SITL (``tools.px4_sitl``), uploads the mission's configurations as PX4
mission items around PX4's home (takeoff to the mission's altitude, DO_CHANGE_SPEED,
the waypoints, land at the last one), arms, starts it (AUTO.MISSION), waits for the
landing, stops PX4, and prints from PX4's own ULog: the estimate's RMS and largest
horizontal distance from PX4's own ``trajectory_setpoint`` while PX4 flies the mission
and moves, and the estimate's RMS distance from SIH's ground truth. It is the baseline
the bridge's tracking on PX4 is judged against (``docs/px4.md``).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

#: PX4's vehicle_status.nav_state of AUTO.MISSION
NAV_STATE_AUTO_MISSION = 3
#: setpoint speed (m/s) above which a sample counts as flying a leg
MOVING_M_S = 0.3


def mission_items(mission_name: str, home: tuple[float, float, float], speed_m_s: float):
    """The mission's configurations as PX4 mission items around ``home`` (lat, lon, alt)."""
    from pymavlink.dialects.v20 import common as m

    from planner import load_mission
    from planner.geodetic import ned_to_global
    from planner.mission_items import MissionItem

    mission = load_mission(mission_name)
    alt = mission.altitude_m if mission.dim == 2 else None
    rel = m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    lat0, lon0, alt0 = home
    first_alt = alt if alt is not None else float(mission.configurations[0].z_m)
    items = [MissionItem(0, rel, m.MAV_CMD_NAV_TAKEOFF, lat_deg=lat0, lon_deg=lon0,
                         alt_m=first_alt),
             MissionItem(1, m.MAV_FRAME_MISSION, m.MAV_CMD_DO_CHANGE_SPEED, param1=1,
                         param2=speed_m_s, param3=-1)]
    for c in mission.configurations:
        lat, lon, _ = ned_to_global(c.x_m, c.y_m, 0.0, lat0, lon0, alt0)
        items.append(MissionItem(len(items), rel, m.MAV_CMD_NAV_WAYPOINT, lat_deg=lat,
                                 lon_deg=lon, alt_m=alt if alt is not None else c.z_m))
    items.append(MissionItem(len(items), rel, m.MAV_CMD_NAV_LAND, lat_deg=lat, lon_deg=lon))
    return items


def fly(instance: int, mission: str, speed_m_s: float, speed_factor: float | None,
        workdir: str) -> str:
    """Fly ``mission`` as PX4's own mission on a fresh PX4 SITL; the ULog's path."""
    from pymavlink.dialects.v20 import common as m

    from bridge.mission_transfer import MISSION, upload
    from bridge.vehicle_link import VehicleLink
    from tools.px4_sitl import start_px4

    px4 = start_px4(instance, speed_factor, workdir=workdir)
    rate = speed_factor or 1.0
    try:
        link = VehicleLink(px4.url, target_system=px4.system_id)
        try:
            link.wait_heartbeat(30.0)
            link.command(m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_HOME_POSITION)
            link.wait_for(lambda: link.state.home is not None and link.state.prearm_ok,
                          60.0, "PX4's home and its pre-arm checks")
            upload(link, mission_items(mission, link.state.home, speed_m_s), MISSION)
            link.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            link.command(m.MAV_CMD_MISSION_START, 0, 0)
            link.wait_for(lambda: link.state.armed, 10.0, "armed")
            link.wait_for(lambda: not link.state.armed, 600.0 / rate + 30.0,
                          "the mission flown and landed")
        finally:
            link.close()
    finally:
        px4.stop()
    return str(sorted(px4.ulogs())[-1])


def figures(ulog_path: str) -> dict:
    """The estimate against PX4's own setpoints and against SIH's truth (m)."""
    from pyulog import ULog

    data = {d.name: d.data for d in ULog(ulog_path).data_list}
    ts, lp = data["trajectory_setpoint"], data["vehicle_local_position"]
    gt, vs = data["vehicle_local_position_groundtruth"], data["vehicle_status"]
    t = ts["timestamp"]
    mode = np.interp(t, vs["timestamp"], (vs["nav_state"] == NAV_STATE_AUTO_MISSION) * 1.0)
    use = (mode > 0.99) & np.isfinite(ts["position[0]"]) & \
        (np.hypot(ts["velocity[0]"], ts["velocity[1]"]) > MOVING_M_S)
    est = [np.interp(t, lp["timestamp"], lp[k]) for k in ("x", "y")]
    truth = [np.interp(t, gt["timestamp"], gt[k]) for k in ("x", "y")]
    off = np.hypot(est[0] - ts["position[0]"], est[1] - ts["position[1]"])[use]
    est_err = np.hypot(est[0] - truth[0], est[1] - truth[1])[use]
    return {"samples": int(use.sum()), "estimate_vs_setpoint_rms_m": float(np.sqrt(np.mean(
        off ** 2))), "estimate_vs_setpoint_max_m": float(off.max()),
        "estimate_vs_truth_rms_m": float(np.sqrt(np.mean(est_err ** 2)))}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("-i", "--instance", type=int, default=14)
    p.add_argument("--mission", default="fast_2d")
    p.add_argument("--speed", type=float, default=3.0, help="mission speed (m/s)")
    p.add_argument("--speed-factor", type=float, default=None)
    p.add_argument("--workdir", default=None)
    args = p.parse_args(argv)
    workdir = args.workdir or f"px4-own-mission-{args.instance}"
    ulog = fly(args.instance, args.mission, args.speed, args.speed_factor, workdir)
    f = figures(ulog)
    print(f"{args.mission} as PX4's own mission at {args.speed:g} m/s ({ulog}): estimate vs "
          f"PX4's own setpoint RMS {100 * f['estimate_vs_setpoint_rms_m']:.1f} cm, max "
          f"{100 * f['estimate_vs_setpoint_max_m']:.1f} cm; estimate vs SIH's truth RMS "
          f"{100 * f['estimate_vs_truth_rms_m']:.1f} cm ({f['samples']} samples)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
