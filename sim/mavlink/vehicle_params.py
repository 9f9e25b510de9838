"""The vehicle's parameter table: what ``PARAM_REQUEST_LIST`` lists and PARAM_SET sets.

PX4 names where PX4 has the same parameter (``COM_OF_LOSS_T``, ``MIS_TAKEOFF_ALT``,
``MPC_LAND_SPEED``, ...; PX4 units and PX4's types: ``docs/px4-wire.md``), read-only
identity parameters PX4 clients look at (``MAV_SYS_ID`` N+1 on instance N,
``SYS_AUTOSTART`` 10015 = Iris SITL, 10040 = SIH for ``px4_sih``), ``MPC_XY_VEL_D_ACC``
(the autopilot's ``k_d``), the autopilot's Eq. 27-32 gains and saturation
bounds as ``MT_<GAIN>`` (``MT_K_PHI1``, ``MT_M_THETA2``; ranges from
``sim.autopilot.PARAMS``), and the sensor profile's figures as read-only ``SIM_*``
values (``SensorProfile.parameters``; they describe the running simulation: change them
with ``--profile``), and ``SIM_SPEED_FACTOR``, the speed-up it runs at (read-only, our
own: a companion learns it as from PX4 SITL, from ``COM_DL_LOSS_T`` and
``COM_OBC_LOSS_T``, which PX4 SITL's start-up script sets to 10 s and 5 s times its
speed factor; this vehicle reports them so and has no link-loss failsafe of its own).
``MPC_TILTMAX_AIR`` (deg) is the autopilot's tilt limit ``MT_TILT_MAX_RAD`` in PX4's
name and unit: setting either sets both. Mission, RTL and geofence parameters
(``MPC_XY_CRUISE``, ``NAV_ACC_RAD``, ``RTL_*``, ``GF_*``) and ``MPC_XY_VEL_MAX`` are
PX4's, with PX4's multicopter defaults (``sim.vehicle_params.VehicleParams``).
"""

from __future__ import annotations

import math

from sim.autopilot import PARAMS as GAIN_PARAMS
from sim.mavlink.parameters import (
    MAV_PARAM_TYPE_INT32,
    MAV_PARAM_TYPE_REAL32,
    ParamSpec,
    ParamTable,
)

_VEHICLE = {
    "COM_OF_LOSS_T": (0.1, 60.0, "offboard setpoint timeout before failsafe (s)"),
    "MIS_TAKEOFF_ALT": (0.5, 100.0, "takeoff altitude above home (m)"),
    "MPC_TKO_SPEED": (0.1, 5.0, "takeoff climb speed (m/s)"),
    "MPC_LAND_SPEED": (0.1, 3.0, "landing descent speed (m/s)"),
    "COM_DISARM_LAND": (-1.0, 20.0, "auto-disarm delay after landing (s)"),
    "COM_DISARM_PRFLT": (-1.0, 60.0, "auto-disarm if no takeoff after arming (s)"),
    "LNDMC_Z_VEL_MAX": (0.05, 2.0, "land detector: max vertical speed (m/s)"),
    "LNDMC_XY_VEL_MAX": (0.05, 3.0, "land detector: max horizontal speed (m/s)"),
    # Mission and RTL (sim.navigator). MPC_XY_CRUISE goes below PX4's 3 m/s so that a
    # mission can be flown at a planner's V_max; the rest keep PX4's ranges.
    "MPC_XY_CRUISE": (0.1, 20.0, "horizontal speed in Mission and RTL (m/s)"),
    "MPC_XY_VEL_MAX": (0.5, 20.0, "largest horizontal velocity setpoint, every mode (m/s)"),
    "MPC_ACC_HOR": (0.5, 15.0, "acceleration in auto modes (m/s^2)"),
    "MPC_Z_VEL_MAX_UP": (0.5, 8.0, "largest climb rate (m/s)"),
    "MPC_Z_VEL_MAX_DN": (0.5, 4.0, "largest descent rate (m/s)"),
    "MPC_ACC_UP_MAX": (1.0, 15.0, "upward acceleration in auto modes (m/s^2)"),
    "MPC_ACC_DOWN_MAX": (1.0, 15.0, "downward acceleration in auto modes (m/s^2)"),
    "MPC_XY_TRAJ_P": (0.1, 1.0, "share of MPC_ACC_HOR used in turns at waypoints"),
    "MPC_YAWRAUTO_MAX": (5.0, 360.0, "heading rate in auto modes (deg/s)"),
    "MPC_LAND_ALT1": (0.0, 122.0, "landing: slow down below this height (m)"),
    "MPC_LAND_ALT2": (0.0, 122.0, "landing: MPC_LAND_SPEED below this height (m)"),
    "NAV_ACC_RAD": (0.05, 200.0, "waypoint acceptance radius (m)"),
    "NAV_MC_ALT_RAD": (0.05, 200.0, "waypoint altitude acceptance (m)"),
    "RTL_RETURN_ALT": (0.0, 500.0, "RTL: return altitude above home (m)"),
    "RTL_DESCEND_ALT": (0.0, 500.0, "RTL: loiter altitude above home before landing (m)"),
    "RTL_LAND_DELAY": (-1.0, 300.0, "RTL: wait before landing (s), -1 = never land"),
    "GF_MAX_HOR_DIST": (0.0, 10000.0, "geofence: max horizontal distance from home (m), 0 off"),
    "GF_MAX_VER_DIST": (0.0, 10000.0, "geofence: max height above home (m), 0 off"),
}

# INT32 parameters (PX4 enums), sent bytewise.
_VEHICLE_INT = {
    "GF_ACTION": (0, 5, "geofence action: 0 none, 1 warning, 2 hold, 3 RTL, "
                        "4 terminate (lands here), 5 land"),
}


def _attr_spec(name: str, obj, attr: str, lo: float, hi: float, doc: str) -> ParamSpec:
    return ParamSpec(name, MAV_PARAM_TYPE_REAL32, lambda: getattr(obj, attr),
                     lambda v: setattr(obj, attr, float(v)), lo, hi, doc)


def _int_attr_spec(name: str, obj, attr: str, lo: int, hi: int, doc: str) -> ParamSpec:
    # A float sent for an enum (a client that ignores the bytewise encoding) is rounded.
    return ParamSpec(name, MAV_PARAM_TYPE_INT32, lambda: getattr(obj, attr),
                     lambda v: setattr(obj, attr, int(round(v))), lo, hi, doc)


def _const(name: str, value: float, kind: int, doc: str) -> ParamSpec:
    return ParamSpec(name, kind, lambda: value, None, doc=doc)


def _tilt_max_deg_spec(gains) -> ParamSpec:
    """MPC_TILTMAX_AIR: the autopilot's ``tilt_max_rad`` in degrees (one value, two views)."""
    spec = GAIN_PARAMS["tilt_max_rad"]
    return ParamSpec("MPC_TILTMAX_AIR", MAV_PARAM_TYPE_REAL32,
                     lambda: math.degrees(gains.tilt_max_rad),
                     lambda v: gains.set("tilt_max_rad", min(spec.hi, max(spec.lo,
                                                                         math.radians(v)))),
                     round(math.degrees(spec.lo), 6), round(math.degrees(spec.hi), 6),
                     "largest tilt the attitude references may ask for (deg; the same "
                     "limit as MT_TILT_MAX_RAD)")


def _velocity_d_spec(gains) -> ParamSpec:
    """MPC_XY_VEL_D_ACC: the autopilot's ``k_d`` under PX4's name (one value, two views):
    what a companion scales the acceleration feed-forward by (bridge.vehicle_response)."""
    spec = GAIN_PARAMS["k_d"]
    return ParamSpec("MPC_XY_VEL_D_ACC", MAV_PARAM_TYPE_REAL32, lambda: gains.k_d,
                     lambda v: gains.set("k_d", v), spec.lo, spec.hi,
                     "horizontal velocity loop's derivative gain on the measured "
                     "acceleration (the same gain as MT_K_D)")


#: SYS_AUTOSTART as PX4 SITL reports it for each airframe (sim.airframe)
_AUTOSTART = {"iris": (10015, "PX4 Iris SITL"), "px4_sih": (10040, "PX4 SIH quadrotor X")}


def build_param_table(server) -> ParamTable:
    sim = server.sim
    speedup = float(server.config.speedup)
    autostart, airframe_doc = _AUTOSTART.get(sim.airframe.name, _AUTOSTART["iris"])
    specs = [
        _const("MAV_SYS_ID", server.system_id, MAV_PARAM_TYPE_INT32,
               "MAVLink system id (PX4 SITL: instance + 1)"),
        _const("MAV_TYPE", 2, MAV_PARAM_TYPE_INT32, "MAV_TYPE_QUADROTOR"),
        _const("SYS_AUTOSTART", autostart, MAV_PARAM_TYPE_INT32, f"airframe ({airframe_doc})"),
        # The speed-up the vehicle was started with (PX4 SITL's PX4_SIM_SPEED_FACTOR): a
        # companion compares the clock rate it sees with it (bridge.flight_monitor).
        _const("SIM_SPEED_FACTOR", speedup, MAV_PARAM_TYPE_REAL32,
               "simulated seconds per wall second (--speedup)"),
        # PX4 SITL's start-up script sets these to speed factor × their defaults (10 s, 5 s:
        # etc/init.d-posix/rcS); COM_DL_LOSS_T is INT32 on PX4. Reported, read-only: this
        # vehicle has no GCS- or onboard-computer-link-loss failsafe.
        _const("COM_DL_LOSS_T", round(10.0 * speedup), MAV_PARAM_TYPE_INT32,
               "GCS link loss timeout (s; reported as PX4 SITL sets it: 10 x speed-up)"),
        _const("COM_OBC_LOSS_T", 5.0 * speedup, MAV_PARAM_TYPE_REAL32,
               "onboard computer link loss timeout (s; reported as PX4 SITL sets it: "
               "5 x speed-up)"),
        # PX4's thrust figures (fractions of full thrust): what a companion compares a
        # plan's acceleration with before flying it (bridge.preflight.LimitCheck).
        _const("MPC_THR_HOVER", sim.airframe.hover_thrust_n / sim.airframe.thrust_max_n,
               MAV_PARAM_TYPE_REAL32, "hover thrust (fraction of full thrust, read-only)"),
        _const("MPC_THR_MAX", 1.0, MAV_PARAM_TYPE_REAL32,
               "largest collective thrust (fraction of full thrust, read-only)"),
    ]
    for name, (lo, hi, doc) in _VEHICLE.items():
        specs.append(_attr_spec(name, sim.vehicle.params, name, lo, hi, doc))
    for name, (lo, hi, doc) in _VEHICLE_INT.items():
        specs.append(_int_attr_spec(name, sim.vehicle.params, name, lo, hi, doc))
    gains = sim.autopilot.gains
    specs.append(_tilt_max_deg_spec(gains))
    specs.append(_velocity_d_spec(gains))
    for attr, spec in GAIN_PARAMS.items():
        specs.append(ParamSpec(f"MT_{attr.upper()}", MAV_PARAM_TYPE_REAL32,
                               lambda a=attr: getattr(gains, a),
                               lambda v, a=attr: gains.set(a, v), spec.lo, spec.hi, spec.doc))
    for key, value in sorted(sim.sensors.profile.parameters().items()):
        specs.append(_const(key, float(value), MAV_PARAM_TYPE_REAL32,
                            f"sensor profile {sim.sensors.profile.name}: {key}"))
    return ParamTable(specs)
