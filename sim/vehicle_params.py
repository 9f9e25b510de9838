"""The vehicle's behaviour parameters, under PX4's names, in SI units, with PX4's defaults.

One mutable :class:`VehicleParams` per vehicle, shared by reference with the parts that
read it (modes, navigator, leg reference, land detector, geofence); they read it at
every use, so a parameter changed in flight (MAVLink PARAM_SET, through the table in
``sim.mavlink.vehicle_params``) takes effect at the next control tick.
"""

from __future__ import annotations

from dataclasses import dataclass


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
    # Mission and RTL (sim.navigator, sim.leg_reference): PX4's multicopter defaults.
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
