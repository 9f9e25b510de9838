"""Minimum time against Mission mode: one uploaded mission flown twice in lockstep, by
the vehicle's own Mission mode and by ``mintime fly --vehicle-mission``.

Usage (from the repo root; run by hand, outside the test suite)::

    python tools/mission_comparison.py                      # Table II's waypoints
    python tools/mission_comparison.py planner/missions/survey_10wp.plan --out DIR

Both flights start from the same vehicle (profile, seed) with the same mission and
fence uploaded over MAVLink (``bridge.mission_transfer.upload``, as a ground station
does):

- **Mission mode** (PX4's navigator on the simulator): ``MPC_XY_CRUISE`` set to the
  planner's V_max, ``MPC_ACC_HOR`` to its acceleration bound and ``NAV_ACC_RAD`` to the
  0.25 m the plan's arrival is judged by (``--px4-defaults``: PX4's 3 m/s² and 2 m),
  armed, ``MAV_CMD_MISSION_START``; straight legs at cruise speed, slowing at each corner
  to reach it within ``NAV_ACC_RAD``;
- **minimum time**: ``--vehicle-mission``: the bridge downloads the mission, plans
  through its waypoints (headings and speeds free), flies it in OFFBOARD.

The time compared is the same span on both, ``mintime analyze``'s
``last_waypoint_s`` of each log: from leaving the takeoff altitude's hover (Mission
mode: the takeoff item reached; the plan: its t = 0) to the last waypoint (Mission
mode: its MISSION_ITEM_REACHED; the plan: the arrival at the last waypoint, within
0.25 m). It prints both, their ratio, and writes
``DIR/mission_comparison.png`` (both paths) and both logs (``mintime analyze A B``
compares them).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pymavlink.dialects.v20 import common as m  # noqa: E402

from bridge.flight_log import FlightLog  # noqa: E402
from bridge.fly_config import FlyConfig  # noqa: E402
from bridge.mission_transfer import FENCE, MISSION, upload  # noqa: E402
from bridge.vehicle_link import VehicleLink  # noqa: E402
from bridge.vehicle_mission import prepare_vehicle_plan  # noqa: E402
from planner.limits import SMALL_QUADROTOR  # noqa: E402
from planner.missions import MISSIONS_DIR  # noqa: E402
from planner.qgc_files import read_waypoint_file  # noqa: E402
from tools.analysis.summary import analyze  # noqa: E402
from tools.lockstep import LockstepTransport, LockstepVehicle, fly_lockstep  # noqa: E402

GCS_SYSTEM, GCS_COMPONENT = 255, m.MAV_COMP_ID_MISSIONPLANNER


def _ground_station(vehicle: LockstepVehicle, log: FlightLog | None = None) -> VehicleLink:
    """A ground station's link to the lockstep vehicle (system 255, component 190)."""
    return VehicleLink("lockstep-gcs", log=log, system_id=GCS_SYSTEM,
                       component_id=GCS_COMPONENT,
                       transport=LockstepTransport(vehicle, GCS_SYSTEM, GCS_COMPONENT))


def upload_file(link: VehicleLink, wf, fence: bool = True) -> None:
    """The file's mission (a WPL home line first, as MAVProxy sends it) and its fence
    (unless ``fence`` is False)."""
    items = ([wf.home_item] if wf.home_item is not None else []) + list(wf.items)
    items = [type(i)(**{**i.__dict__, "seq": k}) for k, i in enumerate(items)]
    upload(link, items, MISSION)
    if fence and wf.fence_items:
        upload(link, list(wf.fence_items), FENCE)


def fly_mission_mode(wf, log_path: Path, profile: str, seed: int,
                     params: list[tuple[str, float]], timeout_s: float = 900.0) -> None:
    """Upload, arm, start the mission, log it until the vehicle reports it complete."""
    vehicle = LockstepVehicle(profile=profile, seed=seed, params=params)
    log = FlightLog(log_path, {"mission": wf.name, "flown_by": "vehicle Mission mode",
                               **vehicle.describe()})
    link = _ground_station(vehicle, log)
    try:
        link.wait_heartbeat(10.0)
        link.wait_for(lambda: link.state.prearm_ok, 60.0, "pre-arm checks")
        upload_file(link, wf)
        for cmd, params in ((m.MAV_CMD_COMPONENT_ARM_DISARM, (1,)),
                            (m.MAV_CMD_MISSION_START, (0, 0))):
            result, reason = link.command(cmd, *params)
            if result != m.MAV_RESULT_ACCEPTED:
                raise RuntimeError(f"command {cmd} refused: {result} {reason}")
        # MISSION_STATE_COMPLETE: past the last waypoint (landed, or on to RTL)
        link.wait_for(lambda: link.state.mission_state == 5, timeout_s, "the mission's end")
    finally:
        log.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("plan", nargs="?", default=str(MISSIONS_DIR / "table_ii_waypoints.plan"))
    ap.add_argument("--out", type=Path, default=Path("mission_comparison"))
    ap.add_argument("--profile", default="mocap")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--px4-defaults", action="store_true",
                    help="fly Mission mode with PX4's MPC_ACC_HOR (3 m/s2) and NAV_ACC_RAD "
                         "(2 m) instead of the plan's 2 m/s2 and 0.25 m arrival")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    wf = read_waypoint_file(args.plan)
    vmax = SMALL_QUADROTOR.speed_max_m_s
    # 1. the vehicle's own Mission mode
    params = [("MPC_XY_CRUISE", vmax)]
    if not args.px4_defaults:   # the same terms as the plan: its acceleration and arrival
        params += [("MPC_ACC_HOR", SMALL_QUADROTOR.accel_max_m_s2), ("NAV_ACC_RAD", 0.25)]
    a_log = args.out / "mission_mode.mcap"
    fly_mission_mode(wf, a_log, args.profile, args.seed, params)
    # both times are mintime analyze's ``last_waypoint_s`` of the two logs
    mission_mode_s = analyze(a_log).result["last_waypoint_s"]
    # 2. the minimum-time plan through the same uploaded mission
    vehicle = LockstepVehicle(profile=args.profile, seed=args.seed)
    gcs = _ground_station(vehicle)
    gcs.wait_heartbeat(10.0)
    upload_file(gcs, wf)
    b_log = args.out / "minimum_time.mcap"
    result = fly_lockstep(None, b_log, vehicle, FlyConfig(),
                          prepare=lambda link: prepare_vehicle_plan(link, SMALL_QUADROTOR))
    rb = analyze(b_log).result
    plan_s = rb["last_waypoint_s"]
    out = {"mission": wf.name, "cruise_m_s": vmax, "mission_mode_params": dict(params),
           "mission_mode_s": mission_mode_s,
           "minimum_time_s": plan_s, "minimum_time_exit": int(result.code),
           "planned_s": rb["planned_time_s"],
           "ratio": (plan_s / mission_mode_s) if plan_s and mission_mode_s else None,
           "logs": [str(a_log), str(b_log)]}
    _figure(args.out / "mission_comparison.png", str(a_log), str(b_log), out)
    print(json.dumps(out, indent=2))
    return 0


def _figure(path: Path, log_a: str, log_b: str, out: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tools.analysis.flight_data import load_flight
    from tools.analysis.log_reader import read_log

    fig, ax = plt.subplots(figsize=(7, 6))
    for log, label in ((log_a, f"Mission mode ({out['mission_mode_s']:.1f} s)"
                        if out["mission_mode_s"] else "Mission mode"),
                       (log_b, f"minimum time ({out['minimum_time_s']:.1f} s)"
                        if out["minimum_time_s"] else "minimum time")):
        fd = load_flight(read_log(log))
        track = fd.truth if fd.truth is not None else fd.estimate
        if track is not None and len(track):
            p = track["pos"]
            ax.plot(p[:, 1], p[:, 0], label=label)
    fd = load_flight(read_log(log_b))
    if fd.vehicle_mission:
        w = fd.vehicle_mission.get("waypoints", [])
        ax.plot([x["e_m"] for x in w], [x["n_m"] for x in w], "k+", ms=12, label="waypoints")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_aspect("equal")
    ax.legend()
    ax.set_title(f"{out['mission']}: the vehicle's Mission mode\n(cruise "
                 f"{out['cruise_m_s']:g} m/s) against the minimum-time plan", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
