"""The vehicle's navigator: Mission (AUTO.MISSION) and Return (AUTO.RTL), as PX4 flies them.

A multicopter in PX4 flies a mission as straight legs between waypoints: its navigator
(``src/modules/navigator``: ``mission.cpp``, ``mission_block.cpp``, ``rtl*.cpp``) picks
the current item and the next, and the position controller's trajectory generator
(``FlightTaskAuto``) moves a reference along the leg at ``MPC_XY_CRUISE``, accelerating
and braking with ``MPC_ACC_HOR``, so that it arrives at each corner at the speed the
turn allows. This module does the same with a simpler, cheaper reference:

- **Reference.** A point (position, velocity) integrated at every control tick: its
  velocity is steered toward a *desired* velocity — along the leg at the speed profile
  below, plus a pull back onto the leg's line (``_CROSS_TRACK_GAIN``) — with the change
  limited to ``MPC_ACC_HOR`` (m/s², in norm). Horizontal speed ≤ the cruise speed
  (itself ≤ ``MPC_XY_VEL_MAX``, as PX4 caps it), climb ≤ ``MPC_Z_VEL_MAX_UP``,
  descent ≤ ``MPC_Z_VEL_MAX_DN``. The setpoint the
  autopilot tracks is that point: position + velocity and acceleration feed-forward +
  yaw. PX4's generator is jerk-limited (``MPC_JERK_AUTO``); this one is not.
- **Speed profile.** v = min(cruise, √(v_end² + 2·a·d)) with d the distance left to
  where the leg must be flown at v_end: the waypoint itself when v_end = 0, the
  acceptance circle when the vehicle turns there. If the vehicle falls behind the
  reference by more than ``_ERR_MAX_M`` / 2, the reference slows down, and stops at
  ``_ERR_MAX_M`` (PX4's time stretch, ``MPC_XY_ERR_MAX`` = 2 m).
- **Corners.** The speed at a waypoint is PX4's ``computeMaxSpeedInWaypoint``: the speed
  on a circle tangent to both legs at the acceptance radius R with the lateral
  acceleration ``MPC_XY_TRAJ_P``·``MPC_ACC_HOR``, v = √(k·a·R·tan(α/2)) (α the angle
  between the legs at the waypoint, π when straight on), no more than the speed from
  which it can still stop at the next waypoint. 0 at the last waypoint and before a hold.
- **Acceptance.** A waypoint is reached when the estimate is within its acceptance
  radius horizontally (the item's param2 if > 0, else ``NAV_ACC_RAD``; PX4's multicopter
  default is 2 m) and ``NAV_MC_ALT_RAD`` vertically, then held ``hold_s`` (param1): only
  then is it reported reached (PX4 reports after the hold) and the next leg begins,
  from that waypoint.
- **Yaw.** Toward the waypoint (``MPC_YAW_MODE`` 0: the leg's bearing), or the item's
  yaw if it has one; turned at ``MPC_YAWRAUTO_MAX``.
- **Items.** TAKEOFF climbs vertically at ``MPC_TKO_SPEED`` to its altitude (at least
  ``MIS_TAKEOFF_ALT`` above the ground when the item has none); a WAYPOINT while landed
  first takes off vertically to its altitude, but at least ``MIS_TAKEOFF_ALT`` (PX4's
  ``do_need_vertical_takeoff``), so that a mission starts from the ground.
  LAND flies to its position at the current altitude if it is farther than the
  acceptance radius (``do_need_move_to_land``), then descends — ``MPC_Z_VEL_MAX_DN`` above
  ``MPC_LAND_ALT1``, ``MPC_LAND_SPEED`` below ``MPC_LAND_ALT2``, linear in between — and
  is reached when the land detector says landed; the vehicle disarms after
  ``COM_DISARM_LAND`` as in AUTO.LAND. RTL is reached at once and switches the vehicle to
  AUTO.RTL (PX4 sends itself a return command). DO_CHANGE_SPEED sets the cruise speed
  for the legs after it (> 0: that speed, m/s; otherwise back to ``MPC_XY_CRUISE``).
- **States** (MAVLink ``MISSION_STATE``): NOT_STARTED → ACTIVE when Mission mode is
  flown; PAUSED when the mode is left mid-mission, resumed at the current item (flown
  to from where the vehicle is) when Mission mode is entered again; COMPLETE after the
  last item: without LAND or RTL the vehicle then holds at the last waypoint, still in
  Mission mode, as PX4 does. A complete mission entered again on the ground starts over.

Return (AUTO.RTL), PX4's ``RTL_TYPE`` 0 (straight home) without the altitude cone
(``RTL_CONE_ANG`` 0): climb vertically to ``RTL_RETURN_ALT`` above home if lower, fly
home at the cruise speed at that altitude (or the current one, if higher), descend to
``RTL_DESCEND_ALT`` above home, wait ``RTL_LAND_DELAY`` s (-1: hold there), land as
above and disarm. Home is where the vehicle armed.

The navigator writes the mission's progress to its vehicle: ``mission_seq`` (the
current item's seq), ``mission_state``, ``reached`` (seqs in the order reached: the
MAVLink layer sends MISSION_ITEM_REACHED for each new one), and events ("mission
started", "reached waypoint 3", "mission finished") through the vehicle's event list.
Everything per tick is plain float arithmetic (it runs at the control rate).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from sim.autopilot import wrap_pi
from sim.mission_items import MissionState, NavItem, NavKind
from sim.modes import FlightMode
from sim.setpoint import Setpoint

if TYPE_CHECKING:
    from sim.vehicle import NavState, Vehicle

Vec3 = tuple[float, float, float]

_CROSS_TRACK_GAIN = 1.0    # 1/s: desired velocity back onto the leg per metre off it
_STOP_GAIN = 2.0           # 1/s: along-track speed per metre in the last metres to a stop
_ERR_MAX_M = 2.0           # PX4 MPC_XY_ERR_MAX: reference waits for the vehicle beyond this
_MAX_DT_S = 0.1            # a longer gap between ticks is integrated as this much

_MISSION = "mission"
_RTL = "rtl"


def corner_speed(prev_ne: tuple[float, float], wp_ne: tuple[float, float],
                 next_ne: tuple[float, float], accept_radius_m: float, acc_m_s2: float,
                 traj_p: float, cruise_m_s: float) -> float:
    """The horizontal speed (m/s) at waypoint ``wp`` between the legs prev→wp→next.

    PX4's ``computeMaxSpeedInWaypoint``: a circle tangent to both legs at the acceptance
    radius R, flown with the lateral acceleration ``traj_p · acc_m_s2``, gives
    v = √(traj_p · a · R · tan(α/2)), α the angle at ``wp`` between the two legs (π when
    straight on, 0 when turning back). Capped at the cruise speed and at the speed from
    which the vehicle can still stop at ``next`` (√(2 a |wp→next|)).
    """
    n1, e1 = prev_ne[0] - wp_ne[0], prev_ne[1] - wp_ne[1]
    n2, e2 = next_ne[0] - wp_ne[0], next_ne[1] - wp_ne[1]
    l1, l2 = math.hypot(n1, e1), math.hypot(n2, e2)
    if l1 < 1e-3 or l2 < 1e-3:
        return 0.0
    cos_alpha = (n1 * n2 + e1 * e2) / (l1 * l2)
    alpha = math.acos(max(-1.0, min(1.0, cos_alpha)))
    speed = cruise_m_s if alpha > math.pi - 1e-3 else \
        math.sqrt(traj_p * acc_m_s2 * accept_radius_m * math.tan(alpha / 2.0))
    return min(speed, cruise_m_s, math.sqrt(2.0 * acc_m_s2 * l2))


class Navigator:
    """Mission and RTL setpoints for a :class:`~sim.vehicle.Vehicle` (module docstring).

    The vehicle calls :meth:`mission_setpoint` / :meth:`rtl_setpoint` at every control
    tick in AUTO.MISSION / AUTO.RTL, :meth:`stop` when it leaves either mode or disarms,
    :meth:`mission_changed` when a new mission is loaded and :meth:`current_changed`
    when the current item is set. ``landing`` is True while it is landing (the vehicle's
    auto-disarm after touchdown applies).
    """

    @property
    def taking_off(self) -> bool:
        """Climbing from the ground at the start of a mission (a TAKEOFF item, or the
        vertical takeoff before a waypoint flown from the ground)."""
        return self.activity is not None and self.step in ("takeoff", "takeoff_then")

    def __init__(self, vehicle: Vehicle) -> None:
        self.vehicle = vehicle
        self.activity: str | None = None     # _MISSION, _RTL or None
        self.landing = False
        self.cruise_override_m_s: float | None = None   # DO_CHANGE_SPEED
        self.step = ""        # what the current activity is doing (readable state)
        # The reference (the setpoint): position, velocity, yaw; the last tick's time.
        self._r: Vec3 = (0.0, 0.0, 0.0)
        self._rv: Vec3 = (0.0, 0.0, 0.0)
        self._yaw = 0.0
        self._t: float | None = None
        # The leg: from _a to _b, unit vector _u, length _len, speed limits.
        self._a: Vec3 = (0.0, 0.0, 0.0)
        self._b: Vec3 = (0.0, 0.0, 0.0)
        self._u: Vec3 = (0.0, 0.0, 0.0)
        self._len = 0.0
        self._v_end = 0.0
        self._brake_offset = 0.0
        self._v_path = 0.0
        self._v_h = 0.0
        self._vz_up = 0.0
        self._vz_dn = 0.0
        self._yaw_target = 0.0
        self._accept_m = 0.0
        # The mission: index of the current item in vehicle.mission; hold timer.
        self._index = 0
        self._hold_until: float | None = None
        self._land_xy: tuple[float, float] = (0.0, 0.0)
        # RTL: home (NED, m), the altitude it returns at (down, m), the loiter timer.
        self._home: Vec3 = (0.0, 0.0, 0.0)
        self._return_d = 0.0
        self._loiter_until: float | None = None

    # -- the vehicle's calls ------------------------------------------------------------

    def mission_setpoint(self, nav: NavState) -> Setpoint | None:
        """The setpoint for this tick in Mission mode (None: idle on the ground)."""
        if self.activity != _MISSION:
            self._start(nav, _MISSION)
            self._start_mission(nav)
            if self.activity != _MISSION:   # the first item was RTL
                return None
        dt = self._dt(nav)
        if self.landing:
            sp = self._land_tick(nav)
            if sp is None and self.step == "land":
                self._land_reached()
            return sp
        sp = self._track(nav, dt)
        if self.step != "done" and self._arrived(nav):
            self._mission_arrived(nav)
        return sp

    def rtl_setpoint(self, nav: NavState) -> Setpoint | None:
        """The setpoint for this tick in RTL mode (None: idle on the ground)."""
        if self.activity != _RTL:
            self._start(nav, _RTL)
            self._start_rtl(nav)
        dt = self._dt(nav)
        if self.landing:
            sp = self._land_tick(nav)
            if sp is None and self.step == "land":
                self.step = "landed"
            return sp
        sp = self._track(nav, dt)
        if self.step == "loiter":
            delay = self.vehicle.params.RTL_LAND_DELAY
            if self._loiter_until is None and delay >= 0.0:
                self._loiter_until = nav.t_s + delay
            if self._loiter_until is not None and nav.t_s >= self._loiter_until:
                self._begin_land(self._b[:2], "RTL: landing")
        elif self._arrived(nav):
            self._rtl_arrived(nav)
        return sp

    def stop(self) -> None:
        """The vehicle left Mission/RTL (or disarmed): an active mission is paused."""
        v = self.vehicle
        if self.activity == _MISSION and v.mission_state is MissionState.ACTIVE:
            v.mission_state = MissionState.PAUSED
        self.activity = None
        self.landing = False
        self.step = ""

    def mission_changed(self) -> None:
        """A new mission was loaded: forget the old one's speed; restart if flying it."""
        self.cruise_override_m_s = None
        self._hold_until = None
        if self.activity == _MISSION:
            self.activity = None   # the next tick starts the new mission at its current item

    def current_changed(self) -> None:
        """The current item was set (MISSION_SET_CURRENT): fly to it now if flying."""
        v = self.vehicle
        if self.activity == _MISSION:
            self.activity = None
            if v.mission_state is MissionState.COMPLETE:
                v.mission_state = MissionState.PAUSED
        elif v.mission_state is MissionState.COMPLETE:
            v.mission_state = MissionState.NOT_STARTED

    # -- mission ------------------------------------------------------------------------

    def _start_mission(self, nav: NavState) -> None:
        v = self.vehicle
        items = v.mission
        state = v.mission_state
        if state is MissionState.COMPLETE and v.status.landed:
            v.mission_seq = items[0].seq   # PX4: a finished mission starts over on the ground
            v.reached.clear()
            self.cruise_override_m_s = None
            state = MissionState.NOT_STARTED
        if state is MissionState.COMPLETE:
            self._hold_here(nav, "done")
            return
        self._index = self._index_of(v.mission_seq)
        self._hold_until = None
        v.mission_state = MissionState.ACTIVE
        if state is MissionState.PAUSED:
            v._event(f"mission resumed at item {v.mission_seq}")
        else:
            v._event("mission started")
        self._begin_item(nav, from_here=True)

    def _index_of(self, seq: int) -> int:
        for i, item in enumerate(self.vehicle.mission):
            if item.seq == seq:
                return i
        return 0

    def _cruise(self) -> float:
        c = self.cruise_override_m_s
        p = self.vehicle.params
        return min(c if c is not None else p.MPC_XY_CRUISE, p.MPC_XY_VEL_MAX)

    def _accept_radius(self, item: NavItem) -> float:
        return item.acceptance_m if item.acceptance_m > 0.0 else self.vehicle.params.NAV_ACC_RAD

    def _begin_item(self, nav: NavState, from_here: bool) -> None:
        """Set up the current item; items done at once (speed, RTL) are passed over."""
        v, p = self.vehicle, self.vehicle.params
        items = v.mission
        prev_b = self._b
        while True:
            if self._index >= len(items):
                self._finish(nav)
                return
            item = items[self._index]
            v.mission_seq = item.seq
            kind = item.kind
            if kind is NavKind.CHANGE_SPEED:
                speed = item.speed_m_s
                self.cruise_override_m_s = speed if speed is not None and speed > 0.0 \
                    else None
                self._item_reached(item, f"cruise speed {self._cruise():g} m/s")
                self._index += 1
                continue
            if kind is NavKind.RTL:
                self._item_reached(item, "mission: return to launch")
                v.mission_state = MissionState.COMPLETE
                self.activity = None
                v._set_mode(FlightMode.RTL, "mission item")
                return
            start = self._r if from_here else prev_b
            rn, re, rd = self._r
            if kind is NavKind.TAKEOFF:
                alt_d = item.pos_ned_m[2] if item.pos_ned_m is not None \
                    else v._ground_d - p.MIS_TAKEOFF_ALT
                if v.status.landed or rd > alt_d + p.NAV_MC_ALT_RAD:
                    self._leg((rn, re, rd), (rn, re, alt_d), 0.0, p.NAV_ACC_RAD,
                              vz_up=p.MPC_TKO_SPEED, yaw=self._yaw)
                    self.step = "takeoff"
                    v._event(f"takeoff to {v._ground_d - alt_d:.1f} m")
                    return
                self._item_reached(item)   # already above it (PX4 skips the climb)
                self._index += 1
                from_here = True
                continue
            if kind is NavKind.WAYPOINT:
                target = item.pos_ned_m if item.pos_ned_m is not None else self._r
                if v.status.landed:
                    alt_d = min(target[2], v._ground_d - p.MIS_TAKEOFF_ALT)
                    self._leg((rn, re, rd), (rn, re, alt_d), 0.0, p.NAV_ACC_RAD,
                              vz_up=p.MPC_TKO_SPEED, yaw=self._yaw)
                    self.step = "takeoff_then"
                    v._event(f"takeoff to {v._ground_d - alt_d:.1f} m")
                    return
                self._goto_waypoint(item, start)
                return
            # LAND: move over the landing point first if it is not below us.
            # No position: land where the previous leg ended (PX4 copies the previous
            # position setpoint), or here when the mission starts with it.
            xy = (item.pos_ned_m[0], item.pos_ned_m[1]) if item.pos_ned_m is not None \
                else (start[0], start[1])
            if math.hypot(xy[0] - rn, xy[1] - re) > p.NAV_ACC_RAD:
                self._leg(start, (xy[0], xy[1], rd), 0.0, p.NAV_ACC_RAD)
                self.step = "move_to_land"
                return
            self._begin_land(xy, "mission: landing")
            return

    def _goto_waypoint(self, item: NavItem, start: Vec3) -> None:
        p = self.vehicle.params
        target = item.pos_ned_m if item.pos_ned_m is not None else self._r
        accept = self._accept_radius(item)
        v_end = 0.0
        nxt = self._next_position()
        if nxt is not None and item.hold_s <= 0.0:
            v_end = corner_speed(start[:2], target[:2], nxt[:2], accept, p.MPC_ACC_HOR,
                                 p.MPC_XY_TRAJ_P, self._cruise())
        self._leg(start, target, v_end, accept, yaw=item.yaw_rad)
        self.step = "goto"

    def _next_position(self) -> Vec3 | None:
        """The next waypoint's position after the current item, if a waypoint is next."""
        for item in self.vehicle.mission[self._index + 1:]:
            if item.kind is NavKind.CHANGE_SPEED:
                continue
            if item.kind is NavKind.WAYPOINT and item.pos_ned_m is not None:
                return item.pos_ned_m
            return None
        return None

    def _mission_arrived(self, nav: NavState) -> None:
        """The vehicle is within acceptance of the current leg's end."""
        v, step = self.vehicle, self.step
        item = v.mission[self._index]
        if step == "takeoff_then":
            self._goto_waypoint(item, self._b)
            return
        if step == "move_to_land":
            self._begin_land(self._b[:2], "mission: landing")
            return
        if step == "goto" and item.hold_s > 0.0:
            if self._hold_until is None:
                self._hold_until = nav.t_s + item.hold_s
            if nav.t_s < self._hold_until:
                return
        self._hold_until = None
        self._item_reached(item)
        self._index += 1
        self._begin_item(nav, from_here=False)

    def _item_reached(self, item: NavItem, text: str | None = None) -> None:
        v = self.vehicle
        v.reached.append(item.seq)
        v._event(text or f"reached {item.kind.value} {item.seq}")

    def _land_reached(self) -> None:
        v = self.vehicle
        self.step = "landed"
        item = v.mission[self._index]
        self._item_reached(item, f"landed at item {item.seq}")
        v.mission_state = MissionState.COMPLETE
        v._event("mission finished")

    def _finish(self, nav: NavState) -> None:
        """Past the last item: complete; hold at the last waypoint (PX4: loiter)."""
        v = self.vehicle
        v.mission_state = MissionState.COMPLETE
        v._event("mission finished")
        self._leg(self._b, self._b, 0.0, v.params.NAV_ACC_RAD, yaw=self._yaw_target)
        self.step = "done"

    def _hold_here(self, nav: NavState, step: str) -> None:
        here = self._r
        self._leg(here, here, 0.0, self.vehicle.params.NAV_ACC_RAD, yaw=self._yaw)
        self.step = step

    # -- RTL ------------------------------------------------------------------------------

    def _start_rtl(self, nav: NavState) -> None:
        v, p = self.vehicle, self.vehicle.params
        home = v.home_ned_m or nav.pos_ned_m
        self._home = home
        self._loiter_until = None
        if v.status.landed:
            self._begin_land(home[:2], "")
            return
        rn, re, rd = self._r
        return_d = home[2] - p.RTL_RETURN_ALT
        self._return_d = min(rd, return_d)        # the higher of the two (NED: smaller)
        v._event(f"RTL: return at {home[2] - self._return_d:.1f} m")
        if rd > return_d + p.NAV_MC_ALT_RAD:
            self._leg(self._r, (rn, re, return_d), 0.0, p.NAV_ACC_RAD, yaw=self._yaw)
            self.step = "climb"
        else:
            self._rtl_return()

    def _rtl_return(self) -> None:
        p, home = self.vehicle.params, self._home
        rn, re, _ = self._r
        self._leg((rn, re, self._return_d), (home[0], home[1], self._return_d), 0.0,
                  p.NAV_ACC_RAD, cruise=min(p.MPC_XY_CRUISE, p.MPC_XY_VEL_MAX))
        self.step = "return"

    def _rtl_arrived(self, nav: NavState) -> None:
        p, home = self.vehicle.params, self._home
        if self.step == "climb":
            self._rtl_return()
            return
        if self.step == "return":
            descend_d = home[2] - p.RTL_DESCEND_ALT
            if self._return_d < descend_d - p.NAV_MC_ALT_RAD:
                self._leg((home[0], home[1], self._return_d), (home[0], home[1], descend_d),
                          0.0, p.NAV_ACC_RAD, yaw=self._yaw)
                self.step = "descend"
                return
        # Over home at the descent altitude (or lower): wait RTL_LAND_DELAY, then land.
        self._leg(self._b, self._b, 0.0, p.NAV_ACC_RAD, yaw=self._yaw)
        self.step = "loiter"

    # -- landing --------------------------------------------------------------------------

    def _begin_land(self, xy: tuple[float, float], text: str) -> None:
        self._land_xy = (xy[0], xy[1])
        self.landing = True
        self.step = "land"
        if text:
            self.vehicle._event(text)

    def _land_tick(self, nav: NavState) -> Setpoint | None:
        """Descend over the landing point at PX4's landing speed profile."""
        v, p = self.vehicle, self.vehicle.params
        if v.status.landed:
            return None
        height = v._ground_d - nav.pos_ned_m[2]
        fast = min(p.MPC_Z_VEL_MAX_DN, p.MPC_XY_CRUISE)
        slow = p.MPC_LAND_SPEED
        alt1, alt2 = p.MPC_LAND_ALT1, p.MPC_LAND_ALT2
        if height >= alt1:
            vz = fast
        elif height <= alt2 or alt1 <= alt2:
            vz = slow
        else:
            vz = slow + (fast - slow) * (height - alt2) / (alt1 - alt2)
        vz = vz if vz > slow else slow
        return Setpoint(pos_ned_m=(self._land_xy[0], self._land_xy[1], nav.pos_ned_m[2]),
                        vel_ned_m_s=(0.0, 0.0, vz), yaw_rad=self._yaw)

    # -- the reference ------------------------------------------------------------------

    def _start(self, nav: NavState, activity: str) -> None:
        """Begin an activity from the vehicle's state: the reference starts where it is."""
        self.activity = activity
        self.landing = False
        self._r = nav.pos_ned_m
        self._rv = nav.vel_ned_m_s
        self._yaw = nav.yaw_rad
        self._yaw_target = nav.yaw_rad
        self._b = nav.pos_ned_m
        self._t = nav.t_s

    def _dt(self, nav: NavState) -> float:
        t0, self._t = self._t, nav.t_s
        dt = nav.t_s - t0 if t0 is not None else 0.0
        return dt if dt < _MAX_DT_S else _MAX_DT_S

    def _leg(self, a: Vec3, b: Vec3, v_end: float, accept_m: float, *,
             vz_up: float | None = None, yaw: float | None = None,
             cruise: float | None = None) -> None:
        """Fly from ``a`` to ``b`` (NED, m), arriving at ``v_end`` (m/s)."""
        p = self.vehicle.params
        self._a, self._b = a, b
        dn, de, dd = b[0] - a[0], b[1] - a[1], b[2] - a[2]
        length = math.sqrt(dn * dn + de * de + dd * dd)
        self._len = length
        self._v_h = cruise if cruise is not None else self._cruise()
        self._vz_up = vz_up if vz_up is not None else p.MPC_Z_VEL_MAX_UP
        self._vz_dn = p.MPC_Z_VEL_MAX_DN
        if length < 1e-6:
            self._u = (0.0, 0.0, 0.0)
            self._v_path = 0.0
        else:
            un, ue, ud = dn / length, de / length, dd / length
            self._u = (un, ue, ud)
            uh = math.hypot(un, ue)
            v_path = self._v_h / uh if uh > 1e-6 else math.inf
            if ud < -1e-6:
                v_path = min(v_path, self._vz_up / -ud)
            elif ud > 1e-6:
                v_path = min(v_path, self._vz_dn / ud)
            self._v_path = v_path
        self._v_end = min(v_end, self._v_path)
        # Turning: be at the corner speed when the acceptance circle is reached.
        self._brake_offset = min(accept_m, length) if v_end > 0.0 else 0.0
        self._accept_m = accept_m
        if yaw is not None:
            self._yaw_target = yaw
        elif math.hypot(dn, de) > 0.5:
            self._yaw_target = math.atan2(de, dn)

    def _arrived(self, nav: NavState) -> bool:
        """Within the acceptance radius of the leg's end (horizontal) and altitude."""
        b, pos = self._b, nav.pos_ned_m
        return (math.hypot(pos[0] - b[0], pos[1] - b[1]) < self._accept_m
                and abs(pos[2] - b[2]) < self.vehicle.params.NAV_MC_ALT_RAD)

    def _track(self, nav: NavState, dt: float) -> Setpoint:
        """Advance the reference by ``dt`` along the leg; the setpoint it makes."""
        p = self.vehicle.params
        rn, re, rd = self._r
        vn, ve, vd = self._rv
        an, ae, ad = self._a
        un, ue, ud = self._u
        # Along-track distance left and the offset from the leg's line.
        s = (rn - an) * un + (re - ae) * ue + (rd - ad) * ud
        left = self._len - s
        xn, xe, xd = rn - an - s * un, re - ae - s * ue, rd - ad - s * ud
        v_end = self._v_end
        if left > 0.0:
            brake = left - self._brake_offset
            v_al = math.sqrt(v_end * v_end + 2.0 * p.MPC_ACC_HOR * (brake if brake > 0.0
                                                                     else 0.0))
            v_al = min(v_al, self._v_path, v_end + _STOP_GAIN * left)
        else:   # past the end (the vehicle lagging at a corner): come back to it
            v_al = _STOP_GAIN * left
        # Time stretch: wait for a vehicle that has fallen behind the reference.
        pos = nav.pos_ned_m
        err = math.sqrt((pos[0] - rn) ** 2 + (pos[1] - re) ** 2 + (pos[2] - rd) ** 2)
        if err > 0.5 * _ERR_MAX_M and v_al > 0.0:
            stretch = 2.0 - 2.0 * err / _ERR_MAX_M
            v_al *= stretch if stretch > 0.0 else 0.0
        k = _CROSS_TRACK_GAIN
        wn, we, wd = v_al * un - k * xn, v_al * ue - k * xe, v_al * ud - k * xd
        wh = math.hypot(wn, we)
        if wh > self._v_h:
            wn, we = wn * self._v_h / wh, we * self._v_h / wh
        wd = -self._vz_up if wd < -self._vz_up else self._vz_dn if wd > self._vz_dn else wd
        # Acceleration toward the desired velocity: horizontal limited in norm to
        # MPC_ACC_HOR, vertical to MPC_ACC_UP_MAX / MPC_ACC_DOWN_MAX.
        if dt > 0.0:
            acc_n, acc_e, acc_d = (wn - vn) / dt, (we - ve) / dt, (wd - vd) / dt
            acc = math.hypot(acc_n, acc_e)
            a_max = p.MPC_ACC_HOR
            if acc > a_max:
                scale = a_max / acc
                acc_n, acc_e = acc_n * scale, acc_e * scale
            if acc_d < -p.MPC_ACC_UP_MAX:
                acc_d = -p.MPC_ACC_UP_MAX
            elif acc_d > p.MPC_ACC_DOWN_MAX:
                acc_d = p.MPC_ACC_DOWN_MAX
            vn, ve, vd = vn + acc_n * dt, ve + acc_e * dt, vd + acc_d * dt
            self._rv = (vn, ve, vd)
            self._r = (rn + vn * dt, re + ve * dt, rd + vd * dt)
            # Yaw toward the target at MPC_YAWRAUTO_MAX.
            step_max = math.radians(p.MPC_YAWRAUTO_MAX) * dt
            dy = wrap_pi(self._yaw_target - self._yaw)
            dy = step_max if dy > step_max else -step_max if dy < -step_max else dy
            self._yaw += dy
            yaw_rate = dy / dt
        else:
            acc_n = acc_e = acc_d = 0.0
            yaw_rate = 0.0
        return Setpoint(pos_ned_m=self._r, vel_ned_m_s=self._rv,
                        acc_ned_m_s2=(acc_n, acc_e, acc_d), yaw_rad=self._yaw,
                        yaw_rate_rad_s=yaw_rate)
