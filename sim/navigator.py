"""The vehicle's navigator: Mission (AUTO.MISSION) and Return (AUTO.RTL), as PX4 flies them.

A multicopter in PX4 flies a mission as straight legs between waypoints: its navigator
(``src/modules/navigator``: ``mission.cpp``, ``mission_block.cpp``, ``rtl*.cpp``) picks
the current item and the next, and the position controller's trajectory generator
(``FlightTaskAuto``) flies the leg between them. This module is the navigator: it
sequences the items and RTL's phases into legs; ``sim.leg_reference`` flies each leg
(the reference, its speed profile and time stretch, the yaw) and gives the speed at a
corner. Per item:

- **Corners.** A waypoint flown through toward another is ended at
  :func:`~sim.leg_reference.corner_speed` (PX4's ``computeMaxSpeedInWaypoint``, from the
  acceptance radius, ``MPC_XY_TRAJ_P``·``MPC_ACC_HOR`` and the cruise speed); 0 at the
  last waypoint and before a hold. The cruise speed is ``MPC_XY_CRUISE`` (or the
  mission's DO_CHANGE_SPEED), never more than ``MPC_XY_VEL_MAX`` (as PX4 caps it); climb
  ≤ ``MPC_Z_VEL_MAX_UP``, descent ≤ ``MPC_Z_VEL_MAX_DN``.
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
  acceptance radius (``do_need_move_to_land``), then descends — min(``MPC_Z_VEL_MAX_DN``,
  ``MPC_XY_CRUISE``) above ``MPC_LAND_ALT1``, ``MPC_LAND_SPEED`` below ``MPC_LAND_ALT2``,
  linear in between — and is reached when the land detector says landed; the vehicle
  disarms after ``COM_DISARM_LAND`` as in AUTO.LAND. RTL is reached at once and switches
  the vehicle to AUTO.RTL (PX4 sends itself a return command). DO_CHANGE_SPEED sets the
  cruise speed for the legs after it (> 0: that speed, m/s; otherwise back to
  ``MPC_XY_CRUISE``).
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

The navigator holds the mission and its progress, as PX4's navigator does (its
``mission_result``): ``mission`` (the items), ``mission_seq`` (the current item's seq),
``mission_state``, ``reached`` (seqs in the order reached: the MAVLink layer sends
MISSION_ITEM_REACHED for each new one); the vehicle shows them under the same names.
It knows its vehicle only through :class:`NavigatorHost`: the parameters, landed or
not, home, the ground's altitude, an event to log ("mission started", "reached
waypoint 3", "mission finished") and a mode to switch to (a mission's RTL item).
"""

from __future__ import annotations

import math
from typing import Protocol

from sim.leg_reference import LegReference, Vec3, corner_speed
from sim.mission_items import MissionState, NavItem, NavKind
from sim.modes import FlightMode
from sim.nav_state import NavState
from sim.setpoint import Setpoint
from sim.vehicle_params import VehicleParams

_MISSION = "mission"
_RTL = "rtl"


class NavigatorHost(Protocol):
    """What the navigator needs of the vehicle that flies it (``sim.vehicle.Vehicle``)."""

    @property
    def params(self) -> VehicleParams:
        """The PX4-named parameters, read at every use."""

    @property
    def landed(self) -> bool:
        """The land detector's verdict."""

    @property
    def home_ned_m(self) -> Vec3 | None:
        """Home (NED, m): where the vehicle armed; None before the first arming."""

    @property
    def ground_d_m(self) -> float:
        """The ground's altitude (NED down, m): where the vehicle armed."""

    def event(self, text: str, severity: str = "info") -> None:
        """Log an event (STATUSTEXT on the MAVLink side)."""

    def request_mode(self, mode: FlightMode, why: str) -> None:
        """Switch the vehicle to ``mode`` now (the navigator's own switch, no command
        checks: a mission's RTL item)."""


class Navigator:
    """Mission and RTL setpoints for its :class:`NavigatorHost` (module docstring).

    The vehicle calls :meth:`mission_setpoint` / :meth:`rtl_setpoint` at every control
    tick in AUTO.MISSION / AUTO.RTL, :meth:`stop` when it leaves either mode or disarms,
    :meth:`load_mission` when a new mission is loaded and :meth:`set_current` when the
    current item is set. ``landing`` is True while it is landing (the vehicle's
    auto-disarm after touchdown applies); ``step`` says what the current activity is
    doing. The mission and its progress (``mission``, ``mission_seq``, ``mission_state``,
    ``reached``) are read-only to others.
    """

    @property
    def taking_off(self) -> bool:
        """Climbing from the ground at the start of a mission (a TAKEOFF item, or the
        vertical takeoff before a waypoint flown from the ground)."""
        return self.activity is not None and self.step in ("takeoff", "takeoff_then")

    def __init__(self, host: NavigatorHost) -> None:
        self._host = host
        self.activity: str | None = None     # _MISSION, _RTL or None
        self.landing = False
        self.cruise_override_m_s: float | None = None   # DO_CHANGE_SPEED
        self.step = ""        # what the current activity is doing (readable state)
        self.ref = LegReference()   # the leg being flown: the setpoint
        # The mission as loaded and its progress (MISSION_CURRENT, MISSION_ITEM_REACHED).
        self.mission: tuple[NavItem, ...] = ()
        self.mission_seq = 0                  # MAVLink seq of the current item
        self.mission_state = MissionState.NO_MISSION
        self.reached: list[int] = []          # seqs reached, in order
        # Index of the current item in ``mission``; hold timer; where a landing descends.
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
        dt = self.ref.tick_dt(nav.t_s)
        if self.landing:
            sp = self._land_tick(nav)
            if sp is None and self.step == "land":
                self._land_reached()
            return sp
        sp = self.ref.advance(nav.pos_ned_m, dt, self._host.params)
        if self.step != "done" and self._arrived(nav):
            self._mission_arrived(nav)
        return sp

    def rtl_setpoint(self, nav: NavState) -> Setpoint | None:
        """The setpoint for this tick in RTL mode (None: idle on the ground)."""
        if self.activity != _RTL:
            self._start(nav, _RTL)
            self._start_rtl(nav)
        dt = self.ref.tick_dt(nav.t_s)
        if self.landing:
            sp = self._land_tick(nav)
            if sp is None and self.step == "land":
                self.step = "landed"
            return sp
        sp = self.ref.advance(nav.pos_ned_m, dt, self._host.params)
        if self.step == "loiter":
            delay = self._host.params.RTL_LAND_DELAY
            if self._loiter_until is None and delay >= 0.0:
                self._loiter_until = nav.t_s + delay
            if self._loiter_until is not None and nav.t_s >= self._loiter_until:
                self._begin_land(self.ref.end_ned_m[:2], "RTL: landing")
        elif self._arrived(nav):
            self._rtl_arrived(nav)
        return sp

    def stop(self) -> None:
        """The vehicle left Mission/RTL (or disarmed): an active mission is paused."""
        if self.activity == _MISSION and self.mission_state is MissionState.ACTIVE:
            self.mission_state = MissionState.PAUSED
        self.activity = None
        self.landing = False
        self.step = ""

    def load_mission(self, items: tuple[NavItem, ...]) -> None:
        """Replace the mission (``()``: none); its first item is current. Forget the old
        one's speed; restart at the new one's current item if flying a mission."""
        self.mission = tuple(items)
        self.mission_seq = items[0].seq if items else 0
        self.mission_state = MissionState.NOT_STARTED if items else MissionState.NO_MISSION
        self.reached.clear()
        self.cruise_override_m_s = None
        self._hold_until = None
        if self.activity == _MISSION:
            self.activity = None   # the next tick starts the new mission at its current item

    def set_current(self, seq: int) -> None:
        """Make item ``seq`` (one of the mission's) current (MISSION_SET_CURRENT): fly to
        it now if flying."""
        self.mission_seq = seq
        if self.activity == _MISSION:
            self.activity = None
            if self.mission_state is MissionState.COMPLETE:
                self.mission_state = MissionState.PAUSED
        elif self.mission_state is MissionState.COMPLETE:
            self.mission_state = MissionState.NOT_STARTED

    def cruise_m_s(self) -> float:
        """The horizontal speed of mission legs now (m/s): DO_CHANGE_SPEED's, else
        ``MPC_XY_CRUISE``, at most ``MPC_XY_VEL_MAX``."""
        c = self.cruise_override_m_s
        p = self._host.params
        return min(c if c is not None else p.MPC_XY_CRUISE, p.MPC_XY_VEL_MAX)


    # -- mission ------------------------------------------------------------------------

    def _start_mission(self, nav: NavState) -> None:
        host = self._host
        items = self.mission
        state = self.mission_state
        if state is MissionState.COMPLETE and host.landed:
            self.mission_seq = items[0].seq   # PX4: a finished mission starts over on the ground
            self.reached.clear()
            self.cruise_override_m_s = None
            state = MissionState.NOT_STARTED
        if state is MissionState.COMPLETE:
            self._hold_here(nav, "done")
            return
        self._index = self._index_of(self.mission_seq)
        self._hold_until = None
        self.mission_state = MissionState.ACTIVE
        if state is MissionState.PAUSED:
            host.event(f"mission resumed at item {self.mission_seq}")
        else:
            host.event("mission started")
        self._begin_item(nav, from_here=True)

    def _index_of(self, seq: int) -> int:
        for i, item in enumerate(self.mission):
            if item.seq == seq:
                return i
        return 0

    def _accept_radius(self, item: NavItem) -> float:
        return item.acceptance_m if item.acceptance_m > 0.0 else self._host.params.NAV_ACC_RAD

    def _begin_item(self, nav: NavState, from_here: bool) -> None:
        """Set up the current item; items done at once (speed, RTL) are passed over."""
        host = self._host
        p, ref = host.params, self.ref
        items = self.mission
        prev_b = ref.end_ned_m
        while True:
            if self._index >= len(items):
                self._finish(nav)
                return
            item = items[self._index]
            self.mission_seq = item.seq
            kind = item.kind
            if kind is NavKind.CHANGE_SPEED:
                speed = item.speed_m_s
                self.cruise_override_m_s = speed if speed is not None and speed > 0.0 \
                    else None
                self._item_reached(item, f"cruise speed {self.cruise_m_s():g} m/s")
                self._index += 1
                continue
            if kind is NavKind.RTL:
                self._item_reached(item, "mission: return to launch")
                self.mission_state = MissionState.COMPLETE
                self.activity = None
                host.request_mode(FlightMode.RTL, "mission item")
                return
            start = ref.pos_ned_m if from_here else prev_b
            rn, re, rd = ref.pos_ned_m
            if kind is NavKind.TAKEOFF:
                alt_d = item.pos_ned_m[2] if item.pos_ned_m is not None \
                    else host.ground_d_m - p.MIS_TAKEOFF_ALT
                if host.landed or rd > alt_d + p.NAV_MC_ALT_RAD:
                    self._leg((rn, re, rd), (rn, re, alt_d), 0.0, p.NAV_ACC_RAD,
                              vz_up=p.MPC_TKO_SPEED, yaw=ref.yaw_rad)
                    self.step = "takeoff"
                    host.event(f"takeoff to {host.ground_d_m - alt_d:.1f} m")
                    return
                self._item_reached(item)   # already above it (PX4 skips the climb)
                self._index += 1
                from_here = True
                continue
            if kind is NavKind.WAYPOINT:
                target = item.pos_ned_m if item.pos_ned_m is not None else ref.pos_ned_m
                if host.landed:
                    alt_d = min(target[2], host.ground_d_m - p.MIS_TAKEOFF_ALT)
                    self._leg((rn, re, rd), (rn, re, alt_d), 0.0, p.NAV_ACC_RAD,
                              vz_up=p.MPC_TKO_SPEED, yaw=ref.yaw_rad)
                    self.step = "takeoff_then"
                    host.event(f"takeoff to {host.ground_d_m - alt_d:.1f} m")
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
        p = self._host.params
        target = item.pos_ned_m if item.pos_ned_m is not None else self.ref.pos_ned_m
        accept = self._accept_radius(item)
        v_end = 0.0
        nxt = self._next_position()
        if nxt is not None and item.hold_s <= 0.0:
            v_end = corner_speed(start[:2], target[:2], nxt[:2], accept, p.MPC_ACC_HOR,
                                 p.MPC_XY_TRAJ_P, self.cruise_m_s())
        self._leg(start, target, v_end, accept, yaw=item.yaw_rad)
        self.step = "goto"

    def _next_position(self) -> Vec3 | None:
        """The next waypoint's position after the current item, if a waypoint is next."""
        for item in self.mission[self._index + 1:]:
            if item.kind is NavKind.CHANGE_SPEED:
                continue
            if item.kind is NavKind.WAYPOINT and item.pos_ned_m is not None:
                return item.pos_ned_m
            return None
        return None

    def _mission_arrived(self, nav: NavState) -> None:
        """The vehicle is within acceptance of the current leg's end."""
        step = self.step
        item = self.mission[self._index]
        if step == "takeoff_then":
            self._goto_waypoint(item, self.ref.end_ned_m)
            return
        if step == "move_to_land":
            self._begin_land(self.ref.end_ned_m[:2], "mission: landing")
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
        self.reached.append(item.seq)
        self._host.event(text or f"reached {item.kind.value} {item.seq}")

    def _land_reached(self) -> None:
        self.step = "landed"
        item = self.mission[self._index]
        self._item_reached(item, f"landed at item {item.seq}")
        self.mission_state = MissionState.COMPLETE
        self._host.event("mission finished")

    def _finish(self, nav: NavState) -> None:
        """Past the last item: complete; hold at the last waypoint (PX4: loiter)."""
        self.mission_state = MissionState.COMPLETE
        self._host.event("mission finished")
        end = self.ref.end_ned_m
        self._leg(end, end, 0.0, self._host.params.NAV_ACC_RAD, yaw=self.ref.yaw_target_rad)
        self.step = "done"

    def _hold_here(self, nav: NavState, step: str) -> None:
        here = self.ref.pos_ned_m
        self._leg(here, here, 0.0, self._host.params.NAV_ACC_RAD, yaw=self.ref.yaw_rad)
        self.step = step

    # -- RTL ------------------------------------------------------------------------------

    def _start_rtl(self, nav: NavState) -> None:
        host = self._host
        p = host.params
        home = host.home_ned_m or nav.pos_ned_m
        self._home = home
        self._loiter_until = None
        if host.landed:
            self._begin_land(home[:2], "")
            return
        ref = self.ref
        rn, re, rd = ref.pos_ned_m
        return_d = home[2] - p.RTL_RETURN_ALT
        self._return_d = min(rd, return_d)        # the higher of the two (NED: smaller)
        host.event(f"RTL: return at {home[2] - self._return_d:.1f} m")
        if rd > return_d + p.NAV_MC_ALT_RAD:
            self._leg(ref.pos_ned_m, (rn, re, return_d), 0.0, p.NAV_ACC_RAD, yaw=ref.yaw_rad)
            self.step = "climb"
        else:
            self._rtl_return()

    def _rtl_return(self) -> None:
        p, home = self._host.params, self._home
        rn, re, _ = self.ref.pos_ned_m
        self._leg((rn, re, self._return_d), (home[0], home[1], self._return_d), 0.0,
                  p.NAV_ACC_RAD, cruise=min(p.MPC_XY_CRUISE, p.MPC_XY_VEL_MAX))
        self.step = "return"

    def _rtl_arrived(self, nav: NavState) -> None:
        p, home = self._host.params, self._home
        if self.step == "climb":
            self._rtl_return()
            return
        if self.step == "return":
            descend_d = home[2] - p.RTL_DESCEND_ALT
            if self._return_d < descend_d - p.NAV_MC_ALT_RAD:
                self._leg((home[0], home[1], self._return_d), (home[0], home[1], descend_d),
                          0.0, p.NAV_ACC_RAD, yaw=self.ref.yaw_rad)
                self.step = "descend"
                return
        # Over home at the descent altitude (or lower): wait RTL_LAND_DELAY, then land.
        end = self.ref.end_ned_m
        self._leg(end, end, 0.0, p.NAV_ACC_RAD, yaw=self.ref.yaw_rad)
        self.step = "loiter"

    # -- landing --------------------------------------------------------------------------

    def _begin_land(self, xy: tuple[float, float], text: str) -> None:
        self._land_xy = (xy[0], xy[1])
        self.landing = True
        self.step = "land"
        if text:
            self._host.event(text)

    def _land_tick(self, nav: NavState) -> Setpoint | None:
        """Descend over the landing point at PX4's landing speed profile."""
        host = self._host
        p = host.params
        if host.landed:
            return None
        height = host.ground_d_m - nav.pos_ned_m[2]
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
                        vel_ned_m_s=(0.0, 0.0, vz), yaw_rad=self.ref.yaw_rad)

    # -- legs -----------------------------------------------------------------------------

    def _start(self, nav: NavState, activity: str) -> None:
        """Begin an activity from the vehicle's state: the reference starts where it is."""
        self.activity = activity
        self.landing = False
        self.ref.reset(nav)

    def _leg(self, a: Vec3, b: Vec3, v_end: float, accept_m: float, *,
             vz_up: float | None = None, yaw: float | None = None,
             cruise: float | None = None) -> None:
        """Fly from ``a`` to ``b`` (NED, m), arriving at ``v_end`` (m/s): at the mission's
        cruise speed unless ``cruise`` (m/s), climbing at ``MPC_Z_VEL_MAX_UP`` unless
        ``vz_up`` (m/s)."""
        p = self._host.params
        self.ref.set_leg(a, b, v_end, accept_m,
                         cruise if cruise is not None else self.cruise_m_s(),
                         vz_up if vz_up is not None else p.MPC_Z_VEL_MAX_UP,
                         p.MPC_Z_VEL_MAX_DN, yaw)

    def _arrived(self, nav: NavState) -> bool:
        """Within the acceptance radius of the leg's end (horizontal) and altitude."""
        return self.ref.arrived(nav.pos_ned_m, self._host.params.NAV_MC_ALT_RAD)
