"""A minimum-time plan through the mission stored on the vehicle (``--vehicle-mission``),
or through a ground-station file placed around the vehicle's home.

Once the vehicle is found: its home (HOME_POSITION) and position, its mission and fence
(``bridge.mission_transfer``), its ``GF_MAX_HOR_DIST`` / ``GF_MAX_VER_DIST``; the items
become a waypoint mission around home (``planner.mission_items``, the one conversion),
in the vehicle's local frame (home's own local position added), planned from where
the vehicle is with the waypoints' headings and speeds free (joint mode). The whole
sampled plan is then checked against the fence with ``fence_margin_m`` to spare
(``planner.fence.check_plan``): a plan that leaves it is refused before arming, with
the segment and the time. What the mission ends with (LAND, RTL, or nothing: hold) is
flown by the vehicle after the plan.

The log gets ``/mission/vehicle``: the items as downloaded (or read), the fence, home,
the mission's end, the items the planner left out, the vehicle's mission id, and the
fence check's result.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as m

from bridge.exit_codes import ExitCode
from bridge.link_errors import LinkError
from bridge.mission_transfer import FENCE, MISSION, MissionTransferError, download
from bridge.vehicle_link import VehicleLink
from planner import PlannerError, plan_mission
from planner.fence import Fence, FenceCircle, FencePolygon, check_plan
from planner.limits import Limits
from planner.mission_items import waypoint_mission
from planner.waypoint_mission import WaypointMission

MISSION_DOC_SCHEMA = {
    "title": "mintime.vehicle_mission", "type": "object",
    "description": "the mission the plan was made from: items as downloaded (degrees, "
                   "metres), the fence in local NED, home, the end, what was left out",
    "properties": {"source": {"type": "string"}, "items": {"type": "array"},
                   "fence_items": {"type": "array"}, "fence": {"type": "object"},
                   "home": {"type": "array"}, "end": {"type": "string"},
                   "waypoints": {"type": "array"}, "skipped": {"type": "array"},
                   "mission_id": {"type": ["integer", "null"]},
                   "fence_check": {"type": ["object", "null"]}}}


class MissionRefused(Exception):
    """The mission cannot be planned or flown; ``code`` is the exit status."""

    def __init__(self, message: str, code: ExitCode = ExitCode.REFUSED,
                 document: dict | None = None) -> None:
        super().__init__(message)
        self.code = code
        #: what was downloaded and checked, for the log (None: nothing yet)
        self.document = document


@dataclass
class PreparedPlan:
    """What a session flies once the plan is made on the vehicle's data."""

    trajectory: object
    mission_name: str
    source: str
    end: str                                  # "land" | "rtl" | "hold"
    mission_id: int | None
    document: dict = field(default_factory=dict)
    plan: object = None


def _shifted(wm: WaypointMission, dn: float, de: float, dd: float) -> WaypointMission:
    """The mission in the local frame whose origin is ``(dn, de, dd)`` from home."""
    if dn == de == dd == 0.0:
        return wm
    wps = tuple(dataclasses.replace(w, n_m=w.n_m + dn, e_m=w.e_m + de, d_m=w.d_m + dd)
                for w in wm.waypoints)
    f = wm.fence
    fence = Fence(tuple(FencePolygon(tuple((n + dn, e + de) for n, e in p.vertices_ne_m),
                                     p.inclusion) for p in f.polygons),
                  tuple(FenceCircle((c.center_ne_m[0] + dn, c.center_ne_m[1] + de),
                                    c.radius_m, c.inclusion) for c in f.circles))
    takeoff = None if wm.takeoff_alt_m is None else wm.takeoff_alt_m - dd
    return dataclasses.replace(wm, waypoints=wps, fence=fence, takeoff_alt_m=takeoff)


def prepare_vehicle_plan(link: VehicleLink, limits: Limits, method: str = "accurate",
                         waypoint_file=None, fence_margin_m: float = 1.0, progress=None,
                         timeout_s: float = 20.0) -> PreparedPlan:
    """Download (or place ``waypoint_file``), plan, check against the fence.

    Raises MissionRefused (exit 2) for a mission that cannot be planned or leaves the
    fence, and LinkError when the vehicle does not answer.
    """
    progress = progress or (lambda _m: None)
    st = link.state
    link.command(m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_HOME_POSITION)
    link.wait_for(lambda: st.home is not None and st.pos_ned_m is not None, timeout_s,
                  "the vehicle's home position and local position")
    if waypoint_file is not None:
        source = waypoint_file.source
        try:
            wm = waypoint_file.mission(st.home)
        except PlannerError as exc:
            raise MissionRefused(str(exc)) from None
        fence_items = list(waypoint_file.fence_items)
    else:
        source = f"the vehicle's mission ({link.url})"
        try:
            items = download(link, MISSION)
            fence_items = download(link, FENCE)
        except MissionTransferError as exc:
            raise MissionRefused(str(exc), ExitCode.COMMAND_TIMEOUT) from None
        progress(f"downloaded {len(items)} mission items and {len(fence_items)} fence items")
        try:  # the id a change in flight is told by (MISSION_CURRENT, ~1 Hz)
            link.wait_for(lambda: st.mission_id is not None, 3.0, "MISSION_CURRENT.mission_id")
        except LinkError:
            progress("warning: the vehicle reports no mission_id (MISSION_CURRENT): a "
                     "mission changed in flight will not be noticed")
        try:
            wm = waypoint_mission(items, st.home, "vehicle_mission", source, fence_items)
        except PlannerError as exc:
            raise MissionRefused(str(exc)) from None
    if wm.skipped:
        progress("items not used: " + "; ".join(wm.skipped))
    gf = link.read_params(["GF_MAX_HOR_DIST", "GF_MAX_VER_DIST"], 1.0)
    wm = dataclasses.replace(wm, fence=dataclasses.replace(
        wm.fence, max_horizontal_m=gf["GF_MAX_HOR_DIST"] or None,
        max_vertical_m=gf["GF_MAX_VER_DIST"] or None))
    wm = _shifted(wm, *st.home_local_ned_m)
    document = {"source": source, "items": list(wm.items),
                "fence_items": [i.to_dict() for i in fence_items],
                "fence": wm.fence.to_dict(), "home": list(st.home), "end": wm.end,
                "waypoints": [dataclasses.asdict(w) for w in wm.waypoints],
                "skipped": list(wm.skipped), "mission_id": st.mission_id,
                "fence_check": None}
    try:
        mission = wm.to_mission(limits, start_ned_m=st.pos_ned_m[:2])
        progress(f"planning {len(mission.segments)} segments through {len(wm.waypoints)} "
                 f"waypoints ({mission.dim}d, joint)")
        plan = plan_mission(mission, method, progress=progress)
    except PlannerError as exc:
        raise MissionRefused(f"the mission cannot be planned: {exc}", ExitCode.REFUSED,
                             document) from None
    failed = [f"{s.start}->{s.end}" for s in plan.segments if not s.success]
    if failed:
        raise MissionRefused(f"the planner did not converge on {', '.join(failed)}",
                             ExitCode.REFUSED, document)
    check = check_plan(plan.trajectory, wm.fence, fence_margin_m)
    if check is not None:
        document["fence_check"] = {"min_margin_m": check.min_margin_m, "t_s": check.t_s,
                                   "segment": check.segment, "boundary": check.boundary,
                                   "required_m": check.required_m, "ok": check.ok}
        names = [f"{s.start} -> {s.end}" for s in plan.segments]
        if not check.ok:
            raise MissionRefused(f"refusing to fly: {check.message(names)}",
                                 ExitCode.REFUSED, document)
        progress(f"the plan keeps {check.min_margin_m:.1f} m from the fence "
                 f"({check.boundary})")
    return PreparedPlan(plan.trajectory, wm.name, source, wm.end, st.mission_id, document,
                        plan)
