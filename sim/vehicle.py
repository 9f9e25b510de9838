"""The vehicle's mode logic: arming, PX4 modes and transitions, failsafes, commands.

A :class:`Vehicle` decides, at every control tick, which mode it is in and so which
setpoint the autopilot tracks; what each mode flies is another module's:

- disarmed: motors off. Armed on the ground: motors idle until a mode commands a climb.
- HOLD (AUTO.LOITER): hold where HOLD began, braking first if entered at speed
  (``sim.mode_setpoints``).
- TAKEOFF (AUTO.TAKEOFF): climb at ``MPC_TKO_SPEED`` to ``MIS_TAKEOFF_ALT`` above the
  arming point (``sim.mode_setpoints``), then switch to HOLD by itself.
- LAND (AUTO.LAND): descend at ``MPC_LAND_SPEED`` (``sim.mode_setpoints``); the land
  detector (``sim.land_detector``, on the estimate) declares "landed", and
  ``COM_DISARM_LAND`` seconds later the vehicle disarms and switches to HOLD, as PX4
  SITL does (``docs/px4-wire.md``), so it can be armed again without a mode change.
- OFFBOARD: track the last valid external setpoint. Entering needs one received within
  ``COM_OF_LOSS_T``; losing the stream for that long fails over to HOLD. A velocity
  setpoint's horizontal part is capped at ``MPC_XY_VEL_MAX`` (PX4's limit on every
  velocity setpoint); Mission and RTL fly at most at it too.
- POSCTL: accepted as a mode (it is where PX4 boots); without sticks it holds like HOLD.
- MISSION (AUTO.MISSION) and RTL (AUTO.RTL): flown by ``sim.navigator`` (straight legs
  at ``MPC_XY_CRUISE``, slowing at corners; return home, land, disarm), which holds the
  mission and its progress (``mission``, ``mission_seq``, ``mission_state``,
  ``reached``: shown here under the same names). Home is where the vehicle armed.
  ``home_set_s`` is when home was last set, HOME_POSITION's stamp as PX4's: when the
  estimate first became healthy, then at each arming.

The geofence (``sim.geofence``) is checked at ``CHECK_RATE_HZ`` of simulation time on the
estimate whenever the vehicle is armed, in every mode (OFFBOARD included); a breach is
an event and, once per breach, the ``GF_ACTION``: that action is mode logic (which mode,
the failsafe flag, where to hold), so it is taken here.

Commands answer with a :class:`CommandResult` carrying a reason a person can act on.
Arming checks (PX4-like): estimator healthy, landed, not moving, not in LAND; an armed
vehicle that has not taken off within ``COM_DISARM_PRFLT`` disarms itself.
Events (mode changes, failsafes, refusals) are appended to ``events`` for the MAVLink
layer's STATUSTEXT and the logs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import Enum

from sim.geofence import Geofence, GeofenceAction, violation
from sim.land_detector import LandDetector, LandState
from sim.mission_items import FenceAreas, MissionState, NavItem
from sim.mode_setpoints import ModeSetpoints
from sim.modes import FlightMode
from sim.nav_state import NavState
from sim.navigator import Navigator
from sim.setpoint import Setpoint
from sim.vehicle_params import VehicleParams

__all__ = ["ACCEPTED", "CommandResult", "Event", "NavState", "Result", "Vehicle",
           "VehicleParams", "VehicleStatus"]


class Result(Enum):
    ACCEPTED = "accepted"
    DENIED = "denied"
    TEMPORARILY_REJECTED = "temporarily_rejected"
    FAILED = "failed"


@dataclass(frozen=True)
class CommandResult:
    result: Result
    reason: str = ""

    @property
    def accepted(self) -> bool:
        return self.result is Result.ACCEPTED


ACCEPTED = CommandResult(Result.ACCEPTED)

# The modes the control tick tests, as module constants: looking an enum member up on its
# class goes through the enum's metaclass, a module constant is one dictionary lookup, and
# the tick makes five such tests 250 times a second (``benchmarks/bench_sim.py --micro``).
_OFFBOARD, _TAKEOFF, _LAND = FlightMode.OFFBOARD, FlightMode.TAKEOFF, FlightMode.LAND
_MISSION, _RTL, _HOLD = FlightMode.MISSION, FlightMode.RTL, FlightMode.HOLD
_LANDED = LandState.LANDED


@dataclass(frozen=True)
class Event:
    t_s: float
    severity: str   # "info" | "warning" | "critical"
    text: str


@dataclass
class VehicleStatus:
    """Plain inspectable state."""

    armed: bool = False
    mode: FlightMode = FlightMode.HOLD
    landed: bool = True
    in_air_since_s: float | None = None
    landed_since_s: float | None = 0.0
    armed_at_s: float | None = None
    last_setpoint_s: float | None = None
    failsafe: bool = False
    took_off: bool = False   # since arming


class Vehicle:
    """Modes, arming and failsafes; ``update(nav)`` is the setpoint the autopilot flies.

    It is the navigator's :class:`~sim.navigator.NavigatorHost`: ``params``, ``landed``,
    ``home_ned_m``, ``ground_d_m``, ``event`` and ``request_mode``.
    """

    def __init__(self, params: VehicleParams | None = None) -> None:
        self.params = params or VehicleParams()
        self.status = VehicleStatus()
        self.events: list[Event] = []
        self.offboard_setpoint: Setpoint | None = None
        self.rejected_setpoints = 0
        self._land_since_s = 0.0   # when LAND began (vehicle s)
        self._ground_d: float = 0.0
        self._nav: NavState | None = None
        # The ids MISSION_CURRENT reports for the mission and fence as uploaded
        # (``load_mission`` / ``load_fence``): a new id on every completed upload or clear.
        self.mission_id = 0
        self.fence_id = 0
        self.home_ned_m: tuple[float, float, float] | None = None   # set at arming
        #: when home was last set (vehicle s): the estimate first healthy, then each arming
        self.home_set_s: float | None = None
        self.navigator = Navigator(self)
        self.mode_setpoints = ModeSetpoints()
        self.land_detector = LandDetector()
        self.geofence = Geofence()

    # -- the mission, as the navigator holds it -----------------------------------------

    @property
    def mission(self) -> tuple[NavItem, ...]:
        """The mission as uploaded (``load_mission``)."""
        return self.navigator.mission

    @property
    def mission_seq(self) -> int:
        """MAVLink seq of the current item."""
        return self.navigator.mission_seq

    @property
    def mission_state(self) -> MissionState:
        return self.navigator.mission_state

    @property
    def reached(self) -> list[int]:
        """Seqs reached, in order (MISSION_ITEM_REACHED); the navigator appends to it."""
        return self.navigator.reached

    # -- what the navigator reads and asks (NavigatorHost) ------------------------------

    @property
    def landed(self) -> bool:
        """The land detector's verdict (``status.landed``)."""
        return self.status.landed

    @property
    def ground_d_m(self) -> float:
        """The ground's altitude (NED down, m): the estimate's at arming (0 before)."""
        return self._ground_d

    def event(self, text: str, severity: str = "info") -> None:
        """Append an event (``events``): STATUSTEXT on the MAVLink side, and the logs."""
        t = self._nav.t_s if self._nav else 0.0
        self.events.append(Event(t, severity, text))

    def request_mode(self, mode: FlightMode, why: str) -> None:
        """Switch to ``mode`` now, without the command checks (the navigator's switch)."""
        self._set_mode(mode, why)

    def _set_mode(self, mode: FlightMode, why: str = "") -> None:
        if mode is self.status.mode:
            return
        if self.status.mode is _MISSION or self.status.mode is _RTL:
            self.navigator.stop()
        self.status.mode = mode
        self.mode_setpoints.mode_changed()
        if mode is FlightMode.LAND and self._nav:
            self.mode_setpoints.begin_land(self._nav.pos_ned_m[:2])
            self._land_since_s = self._nav.t_s
        self.event(f"mode {mode.px4_name}" + (f" ({why})" if why else ""),
                    "warning" if self.status.failsafe else "info")

    # -- commands -----------------------------------------------------------------------

    def arm(self, force: bool = False) -> CommandResult:
        st, nav = self.status, self._nav
        if st.armed:
            return ACCEPTED  # idempotent
        if not force:
            if st.mode is FlightMode.LAND or st.mode is FlightMode.RTL:
                return self._refuse(Result.TEMPORARILY_REJECTED,
                                    f"arming refused in {st.mode.px4_name}: switch to Hold "
                                    "first")
            if nav is None or not nav.estimator_healthy:
                return self._refuse(Result.TEMPORARILY_REJECTED,
                                    "arming refused: estimator not ready")
            if not st.landed:
                return self._refuse(Result.TEMPORARILY_REJECTED, "arming refused: not landed")
            if math.hypot(*nav.vel_ned_m_s) > 0.3:
                return self._refuse(Result.TEMPORARILY_REJECTED, "arming refused: moving")
            if st.mode is FlightMode.OFFBOARD and not self._setpoint_fresh():
                return self._refuse(Result.TEMPORARILY_REJECTED,
                                    "arming refused: no offboard setpoint")
            # PX4 refuses to arm outside the fence when a breach would act.
            breach = violation(self.fence, nav.pos_ned_m, None, 0.0, 0.0) \
                if self.params.GF_ACTION != GeofenceAction.NONE else None
            if breach:
                return self._refuse(Result.TEMPORARILY_REJECTED,
                                    f"arming refused: geofence: {breach}")
        st.armed = True
        st.armed_at_s = nav.t_s if nav else 0.0
        st.failsafe = False
        st.took_off = False
        self._ground_d = nav.pos_ned_m[2] if nav else 0.0
        self.home_ned_m = nav.pos_ned_m if nav else (0.0, 0.0, 0.0)   # PX4: home at arming
        self.home_set_s = nav.t_s if nav else 0.0
        self.geofence.reset()
        self.mode_setpoints.armed()
        self.event("armed" + (" (forced)" if force else ""))
        return ACCEPTED

    def disarm(self, force: bool = False) -> CommandResult:
        st = self.status
        if not st.armed:
            return ACCEPTED
        if not st.landed and not force:
            return self._refuse(Result.DENIED, "disarm refused: in the air (use force/kill)")
        self._disarm("disarmed" + (" (forced)" if force else ""))
        return ACCEPTED

    def set_mode(self, mode: FlightMode) -> CommandResult:
        st = self.status
        if mode is st.mode:
            return ACCEPTED
        if mode is FlightMode.OFFBOARD and not self._setpoint_fresh():
            return self._refuse(Result.TEMPORARILY_REJECTED,
                                "OFFBOARD refused: no setpoint within COM_OF_LOSS_T")
        if mode is FlightMode.TAKEOFF:
            return self.takeoff()
        if mode is FlightMode.LAND:
            return self.land()
        if mode is FlightMode.MISSION:
            why = self._mission_refusal()
            if why:
                return self._refuse(Result.TEMPORARILY_REJECTED, f"Mission refused: {why}")
        if mode is FlightMode.RTL and (self._nav is None or not self._nav.estimator_healthy):
            return self._refuse(Result.TEMPORARILY_REJECTED,
                                "RTL refused: no position estimate")
        st.failsafe = False
        self._set_mode(mode)
        return ACCEPTED

    def takeoff(self, altitude_m: float | None = None) -> CommandResult:
        st, p = self.status, self.params
        if not st.armed:
            return self._refuse(Result.TEMPORARILY_REJECTED, "takeoff refused: not armed")
        if not st.landed:
            return self._refuse(Result.TEMPORARILY_REJECTED, "takeoff refused: already flying")
        alt = p.MIS_TAKEOFF_ALT if altitude_m is None or not math.isfinite(altitude_m) \
            else altitude_m
        if not 0.5 <= alt <= 100.0:
            return self._refuse(Result.DENIED, f"takeoff refused: altitude {alt} m out of "
                                                "0.5..100 m")
        self.mode_setpoints.takeoff_target_d = self._ground_d - alt
        self._set_mode(FlightMode.TAKEOFF)
        return ACCEPTED

    def land(self) -> CommandResult:
        self._set_mode(FlightMode.LAND)
        return ACCEPTED

    def return_to_launch(self) -> CommandResult:
        """AUTO.RTL (MAV_CMD_NAV_RETURN_TO_LAUNCH): home, land, disarm."""
        return self.set_mode(FlightMode.RTL)

    def start_mission(self, first_seq: float = math.nan) -> CommandResult:
        """MAV_CMD_MISSION_START: Mission mode from item ``first_seq``, and arm.

        As PX4's commander: DENIED without a mission or with a first item that is not
        one; then Mission mode and arming, TEMPORARILY_REJECTED if either is refused.
        ``first_seq`` NaN or -1: from the current item (PX4 refuses NaN; unused
        parameters are NaN on this vehicle's wire, so NaN means "default").
        """
        if not self.mission:
            return self._refuse(Result.DENIED, "mission start denied: no valid mission")
        if math.isfinite(first_seq) and first_seq >= 0:
            res = self.set_mission_current(int(first_seq))
            if not res.accepted:
                return self._refuse(Result.DENIED, f"mission start denied: {res.reason}")
        elif math.isfinite(first_seq) and first_seq != -1:
            return self._refuse(Result.DENIED,
                                f"mission start denied: first item {first_seq:g}")
        res = self.set_mode(FlightMode.MISSION)
        if res.accepted and not self.status.armed:
            res = self.arm()
        if not res.accepted:
            return CommandResult(Result.TEMPORARILY_REJECTED, res.reason)
        return ACCEPTED

    def _mission_refusal(self) -> str:
        """Why Mission mode cannot be entered now ('' if it can)."""
        if not self.mission:
            return "no mission uploaded"
        if self._nav is None or not self._nav.estimator_healthy:
            return "no position estimate"
        return ""

    def load_mission(self, items: tuple[NavItem, ...], mission_id: int) -> None:
        """Replace the mission (a completed upload, or ``()`` for a clear)."""
        self.mission_id = mission_id
        self.navigator.load_mission(items)
        if not items and self.status.mode is FlightMode.MISSION:
            self._set_mode(FlightMode.HOLD, "mission cleared")

    @property
    def fence(self) -> FenceAreas:
        """The geofence areas in force (``load_fence``)."""
        return self.geofence.areas

    def load_fence(self, fence: FenceAreas, fence_id: int) -> None:
        """Replace the geofence areas (a completed FENCE upload, or empty for a clear)."""
        self.fence_id = fence_id
        self.geofence.areas = fence
        self.geofence.reset()

    def set_mission_current(self, seq: int) -> CommandResult:
        """Make item ``seq`` the current one (MISSION_SET_CURRENT, DO_SET_MISSION_CURRENT)."""
        if not any(item.seq == seq for item in self.mission):
            return CommandResult(Result.DENIED, f"no mission item {seq}")
        self.navigator.set_current(seq)
        return ACCEPTED

    def set_offboard_setpoint(self, sp: Setpoint, t_s: float) -> CommandResult:
        reason = sp.validate()
        if reason:
            self.rejected_setpoints += 1
            return CommandResult(Result.DENIED, f"setpoint rejected: {reason}")
        vel = sp.vel_ned_m_s
        if vel is not None:   # PX4 caps every horizontal velocity setpoint
            speed, cap = math.hypot(vel[0], vel[1]), self.params.MPC_XY_VEL_MAX
            if speed > cap:
                k = cap / speed
                sp = replace(sp, vel_ned_m_s=(vel[0] * k, vel[1] * k, vel[2]))
        self.offboard_setpoint = sp
        self.status.last_setpoint_s = t_s
        return ACCEPTED

    def _refuse(self, result: Result, reason: str) -> CommandResult:
        self.event(reason, "warning")
        return CommandResult(result, reason)

    def _setpoint_fresh(self) -> bool:
        st, nav = self.status, self._nav
        if st.last_setpoint_s is None or self.offboard_setpoint is None:
            return False
        now = nav.t_s if nav else st.last_setpoint_s
        return now - st.last_setpoint_s <= self.params.COM_OF_LOSS_T

    def _disarm(self, why: str) -> None:
        st = self.status
        st.armed = False
        st.armed_at_s = None
        self.mode_setpoints.takeoff_target_d = None
        self.navigator.stop()
        self.geofence.reset()
        self.event(why)

    # -- the control tick ---------------------------------------------------------------

    def update(self, nav: NavState) -> Setpoint | None:
        """Run mode logic for this tick; the setpoint to fly, or None (motors off/idle)."""
        self._nav = nav
        st, p = self.status, self.params
        if self.home_set_s is None and nav.estimator_healthy:
            self.home_set_s = nav.t_s   # PX4 sets home once it has a position
        landed = self.land_detector.update(nav, self._ground_d, st.armed, p) is _LANDED
        if landed != st.landed:
            self._land_changed(nav)
        if not st.armed:
            return None
        if st.mode is _OFFBOARD and not self._setpoint_fresh():
            st.failsafe = True
            self._set_mode(FlightMode.HOLD, "offboard setpoint lost: failsafe")
        fence = self.geofence
        if nav.t_s >= fence.due_s:
            why = fence.poll(nav.t_s, nav.pos_ned_m, self.home_ned_m, p.GF_ACTION,
                             p.GF_MAX_HOR_DIST, p.GF_MAX_VER_DIST)
            if why is not None:
                self._geofence_breach(why, int(p.GF_ACTION))
        if st.landed and not st.took_off and st.armed_at_s is not None \
                and nav.t_s - st.armed_at_s > p.COM_DISARM_PRFLT \
                and st.mode not in (_TAKEOFF, _OFFBOARD, _MISSION):
            self._disarm("auto-disarmed: no takeoff within COM_DISARM_PRFLT")
            return None
        # COM_DISARM_LAND after touchdown, or after LAND began on the ground (a LAND on
        # the ground shows in the heartbeat before the disarm, as on PX4).
        if st.landed and (st.mode is _LAND or self.navigator.landing) \
                and st.landed_since_s is not None and st.in_air_since_s is None \
                and nav.t_s - max(st.landed_since_s, self._land_since_s
                                  if st.mode is _LAND else 0.0) > p.COM_DISARM_LAND:
            self._disarm("landed: auto-disarmed")
            if st.mode is _LAND:   # PX4 SITL then shows Hold (docs/px4-wire.md)
                self._set_mode(FlightMode.HOLD, "landed")
            return None
        return self._mode_setpoint(nav)

    def _geofence_breach(self, why: str, action: int) -> None:
        """Report a breach, and act as GF_ACTION says unless a stronger action is on.

        Hold yields to RTL and Land, RTL to Land (PX4's failsafe keeps the more severe
        action). Flight termination (4) is not simulated: the vehicle lands instead.
        """
        st = self.status
        self.event(f"geofence: {why}", "critical")
        mode = st.mode
        if st.landed or action <= GeofenceAction.WARNING:
            return
        if action == GeofenceAction.HOLD:
            if mode is _HOLD or mode is _RTL or mode is _LAND:
                return
            target = FlightMode.HOLD
        elif action == GeofenceAction.RTL:
            if mode is _RTL or mode is _LAND:
                return
            target = FlightMode.RTL
        else:   # LAND, and TERMINATE flown as a landing
            if mode is _LAND:
                return
            target = FlightMode.LAND
        st.failsafe = True
        self._set_mode(target, "geofence breach" + (": terminate not simulated"
                                                    if action == GeofenceAction.TERMINATE
                                                    else ""))
        if target is FlightMode.HOLD and self._nav is not None:
            # Hold at the breach, not past it: braking from here would stop the vehicle
            # up to v²/(2·MPC_ACC_HOR) outside the fence (PX4 predicts the breach and
            # holds before the boundary; this vehicle detects it and comes back to it).
            nav = self._nav
            self.mode_setpoints.hold_at(Setpoint(pos_ned_m=nav.pos_ned_m,
                                                 vel_ned_m_s=(0.0, 0.0, 0.0),
                                                 yaw_rad=nav.yaw_rad))

    def _mode_setpoint(self, nav: NavState) -> Setpoint | None:
        st, p = self.status, self.params
        mode = st.mode
        if mode is _OFFBOARD:
            return self.offboard_setpoint
        if mode is _TAKEOFF:
            sp, done = self.mode_setpoints.takeoff(nav, self._ground_d, p)
            if done:
                self._set_mode(FlightMode.HOLD, "takeoff altitude reached")
                self.mode_setpoints.hold_at(sp)
            return sp
        if mode is _MISSION:
            return self.navigator.mission_setpoint(nav)
        if mode is _RTL:
            return self.navigator.rtl_setpoint(nav)
        if mode is _LAND:
            return self.mode_setpoints.land(nav, st.landed, p)
        # HOLD and POSCTL: hold where we are (in the air), or idle on the ground.
        if st.landed and st.in_air_since_s is None:
            return None
        return self.mode_setpoints.hold(nav, p)

    def _land_changed(self, nav: NavState) -> None:
        """The land detector's verdict changed: touchdown, or takeoff."""
        st = self.status
        if self.land_detector.landed:
            st.landed = True
            st.landed_since_s = nav.t_s
            st.in_air_since_s = None
            self.event("landing detected")
        else:
            st.landed = False
            st.landed_since_s = None
            st.in_air_since_s = nav.t_s
            st.took_off = True
            self.event("takeoff detected")
