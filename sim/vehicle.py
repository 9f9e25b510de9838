"""The vehicle's mode logic: arming, PX4 modes and transitions, failsafe, land detector.

A :class:`Vehicle` decides, at every control tick, which setpoint the autopilot tracks:

- disarmed: motors off. Armed on the ground: motors idle until a mode commands a climb.
- HOLD (AUTO.LOITER): hold the position and heading where HOLD began; entered at speed,
  brake along the path at ``MPC_ACC_HOR`` first and hold where it stops
  (``sim.braking``), as PX4 does.
- TAKEOFF (AUTO.TAKEOFF): climb at ``MPC_TKO_SPEED`` to ``MIS_TAKEOFF_ALT`` above the
  arming point, then switch to HOLD by itself.
- LAND (AUTO.LAND): descend at ``MPC_LAND_SPEED``; the land detector (on the estimate)
  declares "landed", and ``COM_DISARM_LAND`` seconds later the vehicle disarms and
  switches to HOLD, as PX4 SITL does (measured: ``docs/px4-wire.md``), so it can be
  armed again without a mode change.
- OFFBOARD: track the last valid external setpoint. Entering needs one received within
  ``COM_OF_LOSS_T``; losing the stream for that long fails over to HOLD. A velocity
  setpoint's horizontal part is capped at ``MPC_XY_VEL_MAX`` (PX4's limit on every
  velocity setpoint); Mission and RTL fly at most at it too.
- POSCTL: accepted as a mode (it is where PX4 boots); without sticks it holds like HOLD.
- MISSION (AUTO.MISSION) and RTL (AUTO.RTL): flown by ``sim.navigator`` (straight legs
  at ``MPC_XY_CRUISE``, slowing at corners; return home, land, disarm). Home is where
  the vehicle armed. ``home_set_s`` is when home was last set, HOME_POSITION's stamp as
  PX4's: when the estimate first became healthy, then at each arming.

The geofence (``sim.geofence``) is checked at 10 Hz of simulation time on the estimate
whenever the vehicle is armed, in every mode (OFFBOARD included); a breach is an event
and, once per breach, the ``GF_ACTION``.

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

from sim.braking import Brake
from sim.geofence import CHECK_RATE_HZ, Geofence, GeofenceAction, violation
from sim.mission_items import FenceAreas, MissionState, NavItem
from sim.modes import FlightMode
from sim.navigator import Navigator
from sim.records import record
from sim.setpoint import Setpoint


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
_GEOFENCE_PERIOD_S = 1.0 / CHECK_RATE_HZ


@dataclass
class VehicleParams:
    """PX4-named behaviour parameters (SI units; PX4 defaults)."""

    COM_OF_LOSS_T: float = 1.0        # s, offboard setpoint timeout
    MIS_TAKEOFF_ALT: float = 2.5      # m above the arming point
    MPC_TKO_SPEED: float = 1.5        # m/s climb in TAKEOFF
    MPC_LAND_SPEED: float = 0.7       # m/s descent in LAND
    COM_DISARM_LAND: float = 2.0      # s after touchdown
    COM_DISARM_PRFLT: float = 10.0    # s armed on the ground without taking off
    LNDMC_Z_VEL_MAX: float = 0.25     # m/s, land detector vertical speed
    LNDMC_XY_VEL_MAX: float = 0.5     # m/s, land detector horizontal speed
    # Mission and RTL (sim.navigator): PX4's multicopter defaults.
    MPC_XY_CRUISE: float = 5.0        # m/s, horizontal speed on mission legs and RTL
    MPC_XY_VEL_MAX: float = 12.0      # m/s, cap on horizontal velocity setpoints (PX4's)
    MPC_ACC_HOR: float = 3.0          # m/s², acceleration of the auto-mode reference
    MPC_Z_VEL_MAX_UP: float = 3.0     # m/s, climb limit (PX4 auto: MPC_Z_V_AUTO_UP, 3)
    MPC_Z_VEL_MAX_DN: float = 1.5     # m/s, descent limit (PX4 auto: MPC_Z_V_AUTO_DN, 1.5)
    MPC_ACC_UP_MAX: float = 4.0       # m/s², upward acceleration of the reference
    MPC_ACC_DOWN_MAX: float = 3.0     # m/s², downward acceleration of the reference
    MPC_XY_TRAJ_P: float = 0.5        # fraction of MPC_ACC_HOR used in turns (corner speed)
    MPC_YAWRAUTO_MAX: float = 60.0    # deg/s, heading rate in auto modes
    MPC_LAND_ALT1: float = 10.0       # m, below it the landing descent slows down
    MPC_LAND_ALT2: float = 5.0        # m, below it the descent is MPC_LAND_SPEED
    NAV_ACC_RAD: float = 2.0          # m, waypoint acceptance radius (PX4 rc.mc_defaults)
    NAV_MC_ALT_RAD: float = 0.8       # m, waypoint altitude acceptance
    RTL_RETURN_ALT: float = 30.0      # m above home (PX4 rc.mc_defaults; 60 generic)
    RTL_DESCEND_ALT: float = 10.0     # m above home (PX4 rc.mc_defaults; 30 generic)
    RTL_LAND_DELAY: float = 0.0       # s at RTL_DESCEND_ALT before landing (-1: stay)
    # Geofence (sim.geofence).
    GF_ACTION: int = 2                # 0 none, 1 warn, 2 hold, 3 RTL, 4 terminate→land, 5 land
    GF_MAX_HOR_DIST: float = 0.0      # m from home, 0 = off
    GF_MAX_VER_DIST: float = 0.0      # m above home, 0 = off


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


@record
class NavState:
    """What the vehicle knows of itself at a control tick (from the estimate)."""

    t_s: float
    pos_ned_m: tuple[float, float, float]
    vel_ned_m_s: tuple[float, float, float]
    yaw_rad: float
    estimator_healthy: bool
    thrust_fraction: float   # last commanded thrust / hover thrust


class Vehicle:
    """Modes, arming and failsafes; ``setpoint(nav)`` is what the autopilot flies."""

    def __init__(self, params: VehicleParams | None = None) -> None:
        self.params = params or VehicleParams()
        self.status = VehicleStatus()
        self.events: list[Event] = []
        self.offboard_setpoint: Setpoint | None = None
        self.rejected_setpoints = 0
        self._hold_target: Setpoint | None = None
        self._brake: Brake | None = None   # HOLD's braking leg, while it lasts
        self._takeoff_target_d: float | None = None
        self._land_xy: tuple[float, float] | None = None
        self._land_since_s = 0.0   # when LAND began (vehicle s)
        self._ground_d: float = 0.0
        self._nav: NavState | None = None
        self._low_motion_since: float | None = None
        # The mission and fence as uploaded (``load_mission`` / ``load_fence``), with the
        # ids MISSION_CURRENT reports (a new id on every completed upload or clear).
        self.mission: tuple[NavItem, ...] = ()
        self.mission_id = 0
        self.fence_id = 0
        self.mission_seq = 0                  # MAVLink seq of the current item
        self.mission_state = MissionState.NO_MISSION
        self.reached: list[int] = []          # seqs reached, in order (MISSION_ITEM_REACHED)
        self.home_ned_m: tuple[float, float, float] | None = None   # set at arming
        #: when home was last set (vehicle s): the estimate first healthy, then each arming
        self.home_set_s: float | None = None
        self.navigator = Navigator(self)
        self.geofence = Geofence()
        self._fence_due_s = -math.inf   # next geofence check (one lookup in the tick)

    # -- events -------------------------------------------------------------------------

    def _event(self, text: str, severity: str = "info") -> None:
        t = self._nav.t_s if self._nav else 0.0
        self.events.append(Event(t, severity, text))

    def _set_mode(self, mode: FlightMode, why: str = "") -> None:
        if mode is self.status.mode:
            return
        if self.status.mode is _MISSION or self.status.mode is _RTL:
            self.navigator.stop()
        self.status.mode = mode
        self._hold_target = None
        self._brake = None
        if mode is FlightMode.LAND and self._nav:
            self._land_xy = self._nav.pos_ned_m[:2]
            self._land_since_s = self._nav.t_s
        self._event(f"mode {mode.px4_name}" + (f" ({why})" if why else ""),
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
        self._hold_target = None
        self._event("armed" + (" (forced)" if force else ""))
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
        self._takeoff_target_d = self._ground_d - alt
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
        self.mission = tuple(items)
        self.mission_id = mission_id
        self.mission_seq = items[0].seq if items else 0
        self.mission_state = MissionState.NOT_STARTED if items else MissionState.NO_MISSION
        self.reached.clear()
        self.navigator.mission_changed()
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
        self.mission_seq = seq
        self.navigator.current_changed()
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
        self._event(reason, "warning")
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
        self._takeoff_target_d = None
        self.navigator.stop()
        self.geofence.reset()
        self._event(why)

    # -- the control tick ---------------------------------------------------------------

    def update(self, nav: NavState) -> Setpoint | None:
        """Run mode logic for this tick; the setpoint to fly, or None (motors off/idle)."""
        self._nav = nav
        st, p = self.status, self.params
        if self.home_set_s is None and nav.estimator_healthy:
            self.home_set_s = nav.t_s   # PX4 sets home once it has a position
        self._land_detector(nav)
        if not st.armed:
            return None
        if st.mode is _OFFBOARD and not self._setpoint_fresh():
            st.failsafe = True
            self._set_mode(FlightMode.HOLD, "offboard setpoint lost: failsafe")
        if nav.t_s >= self._fence_due_s:
            self._check_geofence(nav)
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

    def _check_geofence(self, nav: NavState) -> None:
        """One geofence check (``CHECK_RATE_HZ``); a breach that begins acts once."""
        p, fence = self.params, self.geofence
        self._fence_due_s = nav.t_s + _GEOFENCE_PERIOD_S
        if p.GF_ACTION == GeofenceAction.NONE \
                or not fence.enabled(p.GF_MAX_HOR_DIST, p.GF_MAX_VER_DIST):
            fence.breached = False
            return
        why = fence.check(nav.pos_ned_m, self.home_ned_m, p.GF_MAX_HOR_DIST,
                          p.GF_MAX_VER_DIST)
        if why is not None:
            self._geofence_breach(why, int(p.GF_ACTION))

    def _geofence_breach(self, why: str, action: int) -> None:
        """Report a breach, and act as GF_ACTION says unless a stronger action is on.

        Hold yields to RTL and Land, RTL to Land (PX4's failsafe keeps the more severe
        action). Flight termination (4) is not simulated: the vehicle lands instead.
        """
        st = self.status
        self._event(f"geofence: {why}", "critical")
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
            self._hold_target = Setpoint(pos_ned_m=nav.pos_ned_m, vel_ned_m_s=(0.0, 0.0, 0.0),
                                         yaw_rad=nav.yaw_rad)

    def _mode_setpoint(self, nav: NavState) -> Setpoint | None:
        st, p = self.status, self.params
        mode = st.mode
        if mode is _OFFBOARD:
            return self.offboard_setpoint
        if mode is _TAKEOFF:
            target = self._takeoff_target_d if self._takeoff_target_d is not None \
                else self._ground_d - p.MIS_TAKEOFF_ALT
            if self._hold_target is None:
                self._hold_target = Setpoint(pos_ned_m=(nav.pos_ned_m[0], nav.pos_ned_m[1],
                                                        target), yaw_rad=nav.yaw_rad)
            h = self._hold_target
            if nav.pos_ned_m[2] - target < 0.1:
                self._set_mode(FlightMode.HOLD, "takeoff altitude reached")
                # Hold at the takeoff point and altitude, not where the switch happened.
                self._hold_target = Setpoint(pos_ned_m=h.pos_ned_m, vel_ned_m_s=(0.0, 0.0, 0.0),
                                             yaw_rad=h.yaw_rad)
                return self._hold_target
            # Climb at MPC_TKO_SPEED: a moving altitude reference ahead of the vehicle.
            d_ref = max(target, nav.pos_ned_m[2] - p.MPC_TKO_SPEED * 0.5)
            return Setpoint(pos_ned_m=(h.pos_ned_m[0], h.pos_ned_m[1], d_ref),
                            vel_ned_m_s=(0.0, 0.0, -p.MPC_TKO_SPEED), yaw_rad=h.yaw_rad)
        if mode is _MISSION:
            return self.navigator.mission_setpoint(nav)
        if mode is _RTL:
            return self.navigator.rtl_setpoint(nav)
        if mode is _LAND:
            if self._land_xy is None:
                self._land_xy = nav.pos_ned_m[:2]
            if st.landed:
                return None  # idle on the ground until disarm
            return Setpoint(pos_ned_m=(self._land_xy[0], self._land_xy[1], nav.pos_ned_m[2]),
                            vel_ned_m_s=(0.0, 0.0, p.MPC_LAND_SPEED), yaw_rad=nav.yaw_rad)
        # HOLD and POSCTL: hold where we are (in the air), or idle on the ground.
        if st.landed and st.in_air_since_s is None:
            return None
        if self._hold_target is None:
            if Brake.needed(nav.vel_ned_m_s):
                self._brake = Brake(nav.t_s, nav.pos_ned_m, nav.vel_ned_m_s, nav.yaw_rad,
                                    p.MPC_ACC_HOR)
                self._hold_target = self._brake.stop
            else:
                self._hold_target = Setpoint(pos_ned_m=nav.pos_ned_m,
                                             vel_ned_m_s=(0.0, 0.0, 0.0), yaw_rad=nav.yaw_rad)
        if self._brake is not None:
            sp = self._brake.setpoint(nav.t_s)
            if sp is not None:
                return sp
            self._brake = None
        return self._hold_target

    def _land_detector(self, nav: NavState) -> None:
        """Landed: near the ground altitude, slow, and little thrust asked, for 0.5 s."""
        st, p = self.status, self.params
        near_ground = nav.pos_ned_m[2] > self._ground_d - 0.15
        slow = abs(nav.vel_ned_m_s[2]) < p.LNDMC_Z_VEL_MAX and \
            math.hypot(nav.vel_ned_m_s[0], nav.vel_ned_m_s[1]) < p.LNDMC_XY_VEL_MAX
        low_thrust = nav.thrust_fraction < 0.9 or not st.armed
        if near_ground and slow and low_thrust:
            if self._low_motion_since is None:
                self._low_motion_since = nav.t_s
            if not st.landed and nav.t_s - self._low_motion_since >= 0.5:
                st.landed = True
                st.landed_since_s = nav.t_s
                st.in_air_since_s = None
                self._event("landing detected")
        else:
            self._low_motion_since = None
            if st.landed and st.armed and not near_ground:
                st.landed = False
                st.landed_since_s = None
                st.in_air_since_s = nav.t_s
                st.took_off = True
                self._event("takeoff detected")
