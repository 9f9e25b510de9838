"""Telemetry: what each message says about the vehicle, and how often it is sent.

Every builder takes the server and returns one pymavlink message built from the
simulation *now* (or None: nothing to say yet). Stamps mean what PX4 SITL's mean
(measured: ``tests/data/px4_onboard_stream.json``, ``docs/px4-wire.md``): boot time now
(simulation time) for most; SCALED_PRESSURE the barometer sample's time; HOME_POSITION
when home was set; GPS_RAW_INT 0 (no UTC in SITL, as PX4's SIH); SYSTEM_TIME's Unix
time the server's (the wall clock). Rates are per link and in simulation time, PX4's
where cheap (the API link against PX4's onboard link, ``docs/px4-wire.md``), and
settable with SET_MESSAGE_INTERVAL. Position, velocity and attitude come from the EKF's
estimate, as on a real autopilot; SIM_STATE carries the simulator's truth.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as m

from sim.attitude import mat_t_vec, quat_from_rotation, zyx_from_rotation
from sim.mavlink.offboard import FRAME_LOCAL_NED, type_mask_of
from sim.modes import FlightMode
from sim.truth import GRAVITY_M_S2

# MAV_SYS_STATUS_SENSOR bits we report.
SENSORS = (m.MAV_SYS_STATUS_SENSOR_3D_GYRO | m.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | m.MAV_SYS_STATUS_SENSOR_3D_MAG | m.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
           | m.MAV_SYS_STATUS_SENSOR_GPS | m.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
           | m.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | m.MAV_SYS_STATUS_SENSOR_YAW_POSITION
           | m.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
           | m.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
           | m.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | m.MAV_SYS_STATUS_AHRS)
PREARM = m.MAV_SYS_STATUS_PREARM_CHECK

FLIGHT_SW_VERSION = 0x010F00FF  # reported as PX4 v1.15.0 (release), as the contract shows
CAPABILITIES = (m.MAV_PROTOCOL_CAPABILITY_MISSION_INT | m.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | m.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | m.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | m.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | m.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                | m.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                # the fence and rally points over the mission protocol
                # (sim/mavlink/mission_protocol.py), as PX4 sets them
                | m.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                | m.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
                # the float MISSION_ITEM / MISSION_REQUEST are answered too, as by PX4
                | m.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT)


def base_mode(mode: FlightMode, armed: bool) -> int:
    """HEARTBEAT base_mode as PX4 sets it (``docs/mavlink.md``, Telemetry)."""
    flags = m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if mode is FlightMode.POSCTL:
        flags |= m.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | m.MAV_MODE_FLAG_STABILIZE_ENABLED
    elif mode is FlightMode.OFFBOARD:
        flags |= m.MAV_MODE_FLAG_STABILIZE_ENABLED
    else:  # AUTO.*
        flags |= (m.MAV_MODE_FLAG_AUTO_ENABLED | m.MAV_MODE_FLAG_GUIDED_ENABLED
                  | m.MAV_MODE_FLAG_STABILIZE_ENABLED)
    if armed:
        flags |= m.MAV_MODE_FLAG_SAFETY_ARMED
    return flags


def heartbeat(srv):
    st = srv.sim.vehicle.status
    status = m.MAV_STATE_CRITICAL if st.failsafe and st.armed else \
        m.MAV_STATE_ACTIVE if st.armed else m.MAV_STATE_STANDBY
    return m.MAVLink_heartbeat_message(m.MAV_TYPE_QUADROTOR, m.MAV_AUTOPILOT_PX4,
                                       base_mode(st.mode, st.armed), st.mode.custom_mode,
                                       status, 3)


def sys_status(srv):
    healthy = srv.sim.ekf.estimate().healthy
    unhealthy = m.MAV_SYS_STATUS_SENSOR_GPS | m.MAV_SYS_STATUS_AHRS
    health = SENSORS if healthy else SENSORS & ~unhealthy
    if srv.prearm_ok():
        health |= PREARM
    drops = srv.total_drops()
    counts = srv.drop_summary()
    return m.MAVLink_sys_status_message(
        SENSORS | PREARM, SENSORS | PREARM, health, int(1000 * srv.load), 16200, 150,
        srv.battery_remaining_pct(), 0, min(drops, 65535),
        min(counts["bad_crc"] + counts["garbage"] + counts["truncated"], 65535),
        min(counts["unknown_msgid"], 65535), min(counts["bad_signature"], 65535),
        min(counts["rejected_setpoint"], 65535))


def extended_sys_state(srv):
    """The landed state as PX4 reports it, also in Mission and RTL (the navigator's
    takeoff and landing)."""
    vehicle = srv.sim.vehicle
    st, nav = vehicle.status, vehicle.navigator
    auto = st.mode is FlightMode.MISSION or st.mode is FlightMode.RTL
    taking_off = st.armed and (st.mode is FlightMode.TAKEOFF or (auto and nav.taking_off))
    if st.landed and not taking_off:
        landed = m.MAV_LANDED_STATE_ON_GROUND
    elif taking_off:
        landed = m.MAV_LANDED_STATE_TAKEOFF
    elif st.mode is FlightMode.LAND or (auto and nav.landing):
        landed = m.MAV_LANDED_STATE_LANDING
    else:
        landed = m.MAV_LANDED_STATE_IN_AIR
    return m.MAVLink_extended_sys_state_message(m.MAV_VTOL_STATE_UNDEFINED, landed)


def attitude(srv):
    est = srv.sim.ekf.estimate()
    roll, pitch, yaw = zyx_from_rotation(est.rotation)
    p, q, r = est.omega_body_rad_s
    return m.MAVLink_attitude_message(srv.time_boot_ms, roll, pitch, yaw, p, q, r)


def attitude_quaternion(srv):
    est = srv.sim.ekf.estimate()
    w, x, y, z = est.q
    p, q, r = est.omega_body_rad_s
    return m.MAVLink_attitude_quaternion_message(srv.time_boot_ms, w, x, y, z, p, q, r,
                                                 (0.0, 0.0, 0.0, 0.0))


def local_position_ned(srv):
    est = srv.sim.ekf.estimate()
    n, e, d = est.pos_ned_m
    vn, ve, vd = est.vel_ned_m_s
    return m.MAVLink_local_position_ned_message(srv.time_boot_ms, n, e, d, vn, ve, vd)


def global_position_int(srv):
    est = srv.sim.ekf.estimate()
    lat, lon, alt = srv.home.to_global(*est.pos_ned_m)
    vn, ve, vd = est.vel_ned_m_s
    hdg = int(round(math.degrees(est.psi_rad) * 100)) % 36000
    return m.MAVLink_global_position_int_message(
        srv.time_boot_ms, int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
        int(round(-est.pos_ned_m[2] * 1000)), int(round(vn * 100)), int(round(ve * 100)),
        int(round(vd * 100)), hdg)


def gps_raw_int(srv):
    fix = srv.sim.latest_position_fix
    t = 0   # the receiver's UTC: none in SITL (PX4's SIH sends 0 too)
    if fix is None:
        return m.MAVLink_gps_raw_int_message(t, m.GPS_FIX_TYPE_NO_FIX, 0, 0, 0, 65535, 65535,
                                             65535, 65535, 0)
    lat, lon, alt = srv.home.to_global(*fix.pos_ned_m)
    vel = fix.vel_ned_m_s or (0.0, 0.0, 0.0)
    ground = math.hypot(vel[0], vel[1])
    cog = int(round(math.degrees(math.atan2(vel[1], vel[0])) * 100)) % 36000
    std_h, std_v = fix.pos_std_m[0], fix.pos_std_m[2]
    std_vel = fix.vel_std_m_s[0] if fix.vel_std_m_s else 0.0
    fix_type = m.GPS_FIX_TYPE_RTK_FIXED if std_h < 0.05 else m.GPS_FIX_TYPE_3D_FIX
    return m.MAVLink_gps_raw_int_message(
        t, fix_type, int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
        int(min(65534, 100 * std_h)), int(min(65534, 100 * std_v)), int(round(ground * 100)),
        cog, 16, 0, int(1000 * std_h), int(1000 * std_v), int(1000 * std_vel), 0, 0)


def highres_imu(srv):
    imu, mag, baro = srv.sim.latest_imu, srv.sim.latest_mag, srv.sim.latest_baro
    acc = imu.accel_body_m_s2 if imu else (0.0, 0.0, -GRAVITY_M_S2)
    gyr = imu.gyro_body_rad_s if imu else (0.0, 0.0, 0.0)
    field = mag.field_body_gauss if mag else (0.0, 0.0, 0.0)
    alt = baro.altitude_m if baro else 0.0
    amsl = srv.home.alt_m + alt
    return m.MAVLink_highres_imu_message(srv.time_usec, *acc, *gyr, *field,
                                         _pressure_hpa(amsl), 0.0, amsl, 20.0, 0x1FFF, 0)


def _pressure_hpa(amsl_m: float) -> float:
    return 1013.25 * (1.0 - 2.25577e-5 * amsl_m) ** 5.25588  # ISA


def scaled_pressure(srv):
    """The barometer's latest sample, stamped with its sample time (as PX4: the
    sensor_baro sample's boot time, not now)."""
    baro = srv.sim.latest_baro
    if baro is None:
        return None
    return m.MAVLink_scaled_pressure_message(
        int(round(baro.t_s * 1000.0)), _pressure_hpa(srv.home.alt_m + baro.altitude_m), 0.0,
        2000, 0)


def altitude(srv):
    est = srv.sim.ekf.estimate()
    local = -est.pos_ned_m[2]
    amsl = srv.home.alt_m + local
    return m.MAVLink_altitude_message(srv.time_usec, amsl, amsl, local, local, math.nan,
                                      max(0.0, local))


def odometry(srv):
    est = srv.sim.ekf.estimate()
    n, e, d = est.pos_ned_m
    vb = mat_t_vec(est.rotation, *est.vel_ned_m_s)   # velocity in the body frame (FRD)
    p, q, r = est.omega_body_rad_s
    sp, sv, sa = est.pos_std_m, est.vel_std_m_s, est.att_std_rad
    pose_cov = [0.0] * 21
    vel_cov = [0.0] * 21
    for i, k in enumerate((0, 6, 11, 15, 18, 20)):  # diagonal of the upper triangle
        pose_cov[k] = (sp[i] if i < 3 else sa[i - 3]) ** 2
        vel_cov[k] = sv[i] ** 2 if i < 3 else math.nan
    vel_cov[15] = vel_cov[18] = vel_cov[20] = math.nan
    return m.MAVLink_odometry_message(
        srv.time_usec, m.MAV_FRAME_LOCAL_NED, m.MAV_FRAME_BODY_FRD, n, e, d, list(est.q), *vb,
        p, q, r, pose_cov, vel_cov, 0, m.MAV_ESTIMATOR_TYPE_AUTOPILOT, 100 if est.healthy else 0)


def estimator_status(srv):
    est = srv.sim.ekf.estimate()
    ratios = srv.test_ratios()
    flags = 0
    if est.healthy:
        flags = (m.ESTIMATOR_ATTITUDE | m.ESTIMATOR_VELOCITY_HORIZ | m.ESTIMATOR_VELOCITY_VERT
                 | m.ESTIMATOR_POS_HORIZ_REL | m.ESTIMATOR_POS_HORIZ_ABS
                 | m.ESTIMATOR_POS_VERT_ABS | m.ESTIMATOR_PRED_POS_HORIZ_REL
                 | m.ESTIMATOR_PRED_POS_HORIZ_ABS)
    sp = est.pos_std_m
    return m.MAVLink_estimator_status_message(
        srv.time_usec, flags, ratios.get("vel", 0.0), ratios.get("pos_horiz", 0.0),
        ratios.get("pos_vert", 0.0), ratios.get("mag", 0.0), 0.0, 0.0, math.hypot(sp[0], sp[1]),
        sp[2])


def position_target_local_ned(srv):
    sp = srv.sim.active_setpoint
    if sp is None:
        return None
    pos = sp.pos_ned_m or (math.nan,) * 3
    vel = sp.vel_ned_m_s or (math.nan,) * 3
    acc = sp.acc_ned_m_s2 or (math.nan,) * 3
    return m.MAVLink_position_target_local_ned_message(
        srv.time_boot_ms, FRAME_LOCAL_NED, type_mask_of(sp), *pos, *vel, *acc,
        sp.yaw_rad if sp.yaw_rad is not None else math.nan,
        sp.yaw_rate_rad_s if sp.yaw_rate_rad_s is not None else math.nan)


def battery_status(srv):
    pct = srv.battery_remaining_pct()
    cell_mv = int(3500 + 700 * pct / 100)
    voltages = [cell_mv] * 4 + [65535] * 6
    return m.MAVLink_battery_status_message(0, m.MAV_BATTERY_FUNCTION_ALL,
                                            m.MAV_BATTERY_TYPE_LIPO, 2500, voltages, 1500, -1,
                                            -1, pct)


def home_position(srv):
    """Home as PX4 stamps it: sent once set (the estimate healthy), stamped with the boot
    time it was last set (``Vehicle.home_set_s``: then, and at each arming, as PX4 sets it
    again). Its position stays the local frame's origin, where the vehicle starts (PX4
    reports where it armed: a difference, ``docs/px4-wire.md``: the analysis puts
    SIM_STATE's truth in local NED around HOME_POSITION's latitude and longitude)."""
    t = srv.sim.vehicle.home_set_s
    if t is None:
        return None
    h = srv.home
    return m.MAVLink_home_position_message(int(round(h.lat_deg * 1e7)), int(round(h.lon_deg * 1e7)),
                                           int(round(h.alt_m * 1000)), 0.0, 0.0, 0.0,
                                           (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0,
                                           int(round(t * 1e6)))


def system_time(srv):
    return m.MAVLink_system_time_message(srv.unix_time_usec, srv.time_boot_ms)


def sim_state(srv):
    """The simulator's truth (attitude, body accelerations and rates, position, velocity)."""
    tr = srv.sim.truth()
    w, x, y, z = quat_from_rotation(tr.rotation)
    roll, pitch, yaw = zyx_from_rotation(tr.rotation)
    an, ae, ad = tr.acc_ned_m_s2
    fx, fy, fz = mat_t_vec(tr.rotation, an, ae, ad - GRAVITY_M_S2)  # specific force, body
    p, q, r = tr.omega_body_rad_s
    lat, lon, alt = srv.home.to_global(*tr.pos_ned_m)
    vn, ve, vd = tr.vel_ned_m_s
    return m.MAVLink_sim_state_message(w, x, y, z, roll, pitch, yaw, fx, fy, fz, p, q, r,
                                       lat, lon, alt, 0.0, 0.0, vn, ve, vd,
                                       int(round(lat * 1e7)), int(round(lon * 1e7)))


def mission_current(srv):
    """MISSION_CURRENT with the plan ids (``sim/mavlink/mission_protocol.py``)."""
    return srv.missions.mission_current()


def autopilot_version(srv):
    return m.MAVLink_autopilot_version_message(
        CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
        0x4D494E54494D4501, [0] * 18)


#: message id -> (builder, default Hz on the API link, default Hz on the GCS link). The API
#: link's rates are PX4 SITL's onboard link's where cheap; ATTITUDE (PX4: 100 Hz),
#: ATTITUDE_QUATERNION and GLOBAL_POSITION_INT (50) are slower, deliberately
#: (``docs/px4-wire.md``: what each message costs a lockstep flight).
STREAMS = {
    m.MAVLINK_MSG_ID_HEARTBEAT: (heartbeat, 1.0, 1.0),
    m.MAVLINK_MSG_ID_SYS_STATUS: (sys_status, 5.0, 1.0),
    m.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: (extended_sys_state, 5.0, 1.0),
    m.MAVLINK_MSG_ID_ATTITUDE: (attitude, 30.0, 10.0),
    m.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: (attitude_quaternion, 30.0, 0.0),
    m.MAVLINK_MSG_ID_LOCAL_POSITION_NED: (local_position_ned, 30.0, 10.0),
    m.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: (global_position_int, 30.0, 5.0),
    m.MAVLINK_MSG_ID_GPS_RAW_INT: (gps_raw_int, 8.0, 1.0),
    m.MAVLINK_MSG_ID_HIGHRES_IMU: (highres_imu, 50.0, 0.0),
    m.MAVLINK_MSG_ID_ALTITUDE: (altitude, 10.0, 1.0),
    m.MAVLINK_MSG_ID_ODOMETRY: (odometry, 30.0, 0.0),
    m.MAVLINK_MSG_ID_ESTIMATOR_STATUS: (estimator_status, 1.0, 1.0),
    m.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: (position_target_local_ned, 10.0, 1.0),
    m.MAVLINK_MSG_ID_BATTERY_STATUS: (battery_status, 0.5, 0.5),
    m.MAVLINK_MSG_ID_SCALED_PRESSURE: (scaled_pressure, 1.0, 1.0),
    m.MAVLINK_MSG_ID_HOME_POSITION: (home_position, 0.5, 0.5),
    m.MAVLINK_MSG_ID_SYSTEM_TIME: (system_time, 1.0, 1.0),
    m.MAVLINK_MSG_ID_SIM_STATE: (sim_state, 30.0, 0.0),
    m.MAVLINK_MSG_ID_MISSION_CURRENT: (mission_current, 1.0, 1.0),
}

#: messages REQUEST_MESSAGE can ask for beyond the streams.
ON_REQUEST = {m.MAVLINK_MSG_ID_AUTOPILOT_VERSION: autopilot_version}
