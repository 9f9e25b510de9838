"""One short PX4 flight as ULogs of several PX4 releases: the topics `mintime analyze`
reads, in the shape each release's logger wrote them (``ulog_writer``).

The formats are PX4's ``msg/*.msg`` of each release as the logger writes them (float32 as
``float``, float64 as ``double``, uint8 as ``uint8_t``), cut to the fields the analysis
reads and a few beside them; what changed between releases, from the history of PX4's
message definitions:

========  =====================================================================
release   what the analysis sees change
========  =====================================================================
v1.5      ``vehicle_local_position`` without ``evh`` / ``evv`` (added 2017-03);
          ``vehicle_attitude_setpoint`` with ``q_d_valid`` and Euler angles; no
          ``trajectory_setpoint``: the position setpoint is
          ``vehicle_local_position_setpoint``
v1.8      ``evh`` / ``evv``; SITL ground truth (``*_groundtruth``, 2016-11)
v1.10     ``trajectory_setpoint`` (2018-10), a ``vehicle_local_position_setpoint``
          message: ``x``, ``y``, ``z``, ``yaw``
v1.12     ``timestamp_sample`` on the estimates (2020-09); no ``q_d_valid``
          (2020-02)
v1.14     ``trajectory_setpoint`` its own message: ``position[3]`` (2022-05);
          ``failsafe_flags`` with the modes' requirements (2022-10)
v1.16     ``vehicle_attitude_setpoint`` without ``roll_body`` / ``pitch_body`` /
          ``yaw_body`` (2024-08); SIH's ground truth
========  =====================================================================

The flight (PX4's clock, s since boot): disarmed in AUTO_LOITER from 2 s, armed in
AUTO_TAKEOFF at 10 s (off the ground at 11 s, 5 m up by 14 s), OFFBOARD from 15 s (an
arc north and east), AUTO_LAND at 30 s (down at 37.5 s), disarmed in AUTO_LOITER at
38.5 s; the log ends at 42 s. The estimate lags the setpoints 0.3 s; the truth is the
estimate plus a few centimetres.
"""

from __future__ import annotations

import numpy as np
from ulog_writer import LogSpec, Text, Topic

_LP_V15 = ("uint64_t timestamp;uint8_t estimator_type;bool xy_valid;bool z_valid;"
           "bool v_xy_valid;bool v_z_valid;float x;float y;float z;float vx;float vy;float vz;"
           "float yaw;uint64_t ref_timestamp;double ref_lat;double ref_lon;float ref_alt;"
           "float eph;float epv;")
_LP_V18 = ("uint64_t timestamp;bool xy_valid;bool z_valid;bool v_xy_valid;bool v_z_valid;"
           "float x;float y;float z;float vx;float vy;float vz;float z_deriv;float ax;"
           "float ay;float az;float yaw;uint64_t ref_timestamp;double ref_lat;"
           "double ref_lon;float ref_alt;float eph;float epv;float evh;float evv;")
_LP_V112 = ("uint64_t timestamp;uint64_t timestamp_sample;bool xy_valid;bool z_valid;"
            "bool v_xy_valid;bool v_z_valid;float x;float y;float z;float vx;float vy;"
            "float vz;float heading;uint64_t ref_timestamp;double ref_lat;double ref_lon;"
            "float ref_alt;float eph;float epv;float evh;float evv;bool dead_reckoning;")
_ATT_V15 = "uint64_t timestamp;float rollspeed;float pitchspeed;float yawspeed;float[4] q;"
_ATT_V112 = ("uint64_t timestamp;uint64_t timestamp_sample;float[4] q;float[4] delta_q_reset;"
             "uint8_t quat_reset_counter;")
_ATT_SP_V15 = ("uint64_t timestamp;float roll_body;float pitch_body;float yaw_body;"
               "float yaw_sp_move_rate;float[4] q_d;bool q_d_valid;float thrust;")
_ATT_SP_V112 = ("uint64_t timestamp;float roll_body;float pitch_body;float yaw_body;"
                "float yaw_sp_move_rate;float[4] q_d;float[3] thrust_body;")
_ATT_SP_V116 = "uint64_t timestamp;float yaw_sp_move_rate;float[4] q_d;float[3] thrust_body;"
_LPS_V15 = ("uint64_t timestamp;float x;float y;float z;float yaw;float vx;float vy;float vz;"
            "float acc_x;float acc_y;float acc_z;")
_LPS_V110 = ("uint64_t timestamp;float x;float y;float z;float yaw;float yawspeed;float vx;"
             "float vy;float vz;float[3] acceleration;float[3] jerk;float[3] thrust;")
_TS_V114 = ("uint64_t timestamp;float[3] position;float[3] velocity;float[3] acceleration;"
            "float[3] jerk;float yaw;float yawspeed;")
_STATUS_V15 = ("uint64_t timestamp;uint8_t nav_state;uint8_t arming_state;uint8_t hil_state;"
               "bool failsafe;uint8_t system_type;uint8_t system_id;")
_STATUS_V114 = ("uint64_t timestamp;uint64_t armed_time;uint64_t takeoff_time;"
                "uint8_t arming_state;uint8_t latest_arming_reason;"
                "uint8_t latest_disarming_reason;uint64_t nav_state_timestamp;"
                "uint8_t nav_state_user_intention;uint8_t nav_state;bool failsafe;"
                "bool failsafe_and_user_took_over;")
_LAND_V15 = "uint64_t timestamp;bool landed;bool freefall;"
_LAND_V112 = ("uint64_t timestamp;float alt_max;bool freefall;bool ground_contact;"
              "bool maybe_landed;bool landed;bool in_ground_effect;")
_FAILSAFE_V114 = ("uint64_t timestamp;uint32_t mode_req_local_position;"
                  "uint32_t mode_req_offboard_signal;bool local_position_invalid;"
                  "bool offboard_control_signal_lost;")

#: release -> topic -> ULog format fields: each release, the one before it changed
_V15 = {"vehicle_local_position": _LP_V15, "vehicle_attitude": _ATT_V15,
        "vehicle_attitude_setpoint": _ATT_SP_V15, "vehicle_local_position_setpoint": _LPS_V15,
        "vehicle_status": _STATUS_V15, "vehicle_land_detected": _LAND_V15}
_V18 = {**_V15, "vehicle_local_position": _LP_V18,
        "vehicle_local_position_groundtruth": _LP_V18, "vehicle_attitude_groundtruth": _ATT_V15}
_V110 = {**_V15, "vehicle_local_position": _LP_V18, "trajectory_setpoint": _LPS_V110,
         "vehicle_local_position_setpoint": _LPS_V110, "vehicle_land_detected": _LAND_V112}
_V112 = {**_V110, "vehicle_local_position": _LP_V112, "vehicle_attitude": _ATT_V112,
         "vehicle_attitude_setpoint": _ATT_SP_V112}
_V114 = {**_V112, "trajectory_setpoint": _TS_V114, "vehicle_status": _STATUS_V114,
         "failsafe_flags": _FAILSAFE_V114}
_V116 = {**_V114, "vehicle_attitude_setpoint": _ATT_SP_V116,
         "vehicle_local_position_groundtruth": _LP_V112, "vehicle_attitude_groundtruth": _ATT_V112}
FORMATS: dict[str, dict[str, str]] = {"v1.5": _V15, "v1.8": _V18, "v1.10": _V110,
                                      "v1.12": _V112, "v1.14": _V114, "v1.16": _V116}
#: ver_sw_release of each (0xAABBCCTT: major, minor, patch, 255 = a release)
RELEASE_NUMBERS = {"v1.5": 0x010500FF, "v1.8": 0x010800FF, "v1.10": 0x010A00FF,
                   "v1.12": 0x010C00FF, "v1.14": 0x010E00FF, "v1.16": 0x011000FF}

#: (s, nav_state, arming_state) at each change of vehicle_status
STATUS = [(2.0, 4, 1), (10.0, 17, 2), (15.0, 14, 2), (30.0, 18, 2), (38.5, 4, 1)]
#: (s, landed) at each change of vehicle_land_detected
LANDED = [(2.0, True), (11.0, False), (37.5, True)]
LOG_S = (2.0, 42.0)
#: when the offboard signal is lost (failsafe_flags): in AUTO_LAND, which does not need it
SIGNAL_LOST_S = 31.0
#: the origins of the estimate and of the truth (ref_lat, ref_lon, deg)
ORIGIN = (47.397742, 8.545594)
TRUTH_ORIGIN = (47.3977425, 8.5455935)
_US = 1_000_000


def setpoint(t: np.ndarray) -> np.ndarray:
    """The flight's position setpoints [N, 3] (NED, m) at t (s)."""
    climb = np.clip((t - 10.0) / 4.0, 0.0, 1.0)
    descend = np.clip((t - 30.0) / 7.5, 0.0, 1.0)
    z = -5.0 * climb * (1.0 - descend)
    s = np.clip(t - 15.0, 0.0, 15.0)
    return np.column_stack([10.0 * np.sin(0.1 * s), 0.5 * s, z])


def _estimate(t: np.ndarray) -> np.ndarray:
    return setpoint(t - 0.3) + 0.05 * np.column_stack(
        [np.sin(3 * t), np.cos(2 * t), np.sin(t)]) * (t > 10.0)[:, None]


def _truth(t: np.ndarray) -> np.ndarray:
    return _estimate(t) + 0.02 * np.column_stack([np.sin(1.3 * t), np.cos(1.1 * t),
                                                  np.sin(0.7 * t)])


def _euler(t: np.ndarray) -> np.ndarray:
    return np.column_stack([0.1 * np.sin(t), 0.05 * np.sin(0.5 * t), 0.3 + 0.01 * t])


def quaternion(euler: np.ndarray) -> np.ndarray:
    """Hamilton quaternions (w, x, y, z) [N, 4] of roll, pitch, yaw (ZYX) [N, 3]."""
    cr, sr = np.cos(euler[:, 0] / 2), np.sin(euler[:, 0] / 2)
    cp, sp = np.cos(euler[:, 1] / 2), np.sin(euler[:, 1] / 2)
    cy, sy = np.cos(euler[:, 2] / 2), np.sin(euler[:, 2] / 2)
    return np.column_stack([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])


def _stamps(rate_hz: float, phase_s: float = 0.0, span=LOG_S) -> np.ndarray:
    return np.arange(span[0] + phase_s, span[1], 1.0 / rate_hz)


def _us(t: np.ndarray) -> np.ndarray:
    return np.round(t * _US).astype(np.uint64)


def _position(t: np.ndarray, pos: np.ndarray, origin) -> dict[str, np.ndarray]:
    vel = np.gradient(pos, t, axis=0)
    n = len(t)
    return {"timestamp": _us(t + 0.004), "timestamp_sample": _us(t),
            "x": pos[:, 0], "y": pos[:, 1], "z": pos[:, 2],
            "vx": vel[:, 0], "vy": vel[:, 1], "vz": vel[:, 2], "xy_valid": np.ones(n),
            "z_valid": np.ones(n), "v_xy_valid": np.ones(n), "v_z_valid": np.ones(n),
            "ref_lat": np.full(n, origin[0]), "ref_lon": np.full(n, origin[1]),
            "eph": 0.4 + 0.1 * np.sin(t), "epv": np.full(n, 0.6),
            "evh": np.full(n, 0.15), "evv": np.full(n, 0.2)}


def _attitude(t: np.ndarray, euler: np.ndarray) -> dict[str, np.ndarray]:
    return {"timestamp": _us(t + 0.002), "timestamp_sample": _us(t),
            "q": quaternion(euler)}


def _status() -> dict[str, np.ndarray]:
    """At each change and once a second between, as commander publishes it."""
    t = np.union1d(_stamps(1.0), [s for s, _, _ in STATUS])
    k = np.searchsorted([s for s, _, _ in STATUS], t, side="right") - 1
    nav = np.array([STATUS[i][1] for i in k])
    arming = np.array([STATUS[i][2] for i in k])
    return {"timestamp": _us(t), "nav_state": nav, "arming_state": arming,
            "nav_state_user_intention": nav, "failsafe": np.zeros(len(t))}


def _columns(release: str, topic: str) -> dict[str, np.ndarray]:
    if topic == "vehicle_local_position":
        t = _stamps(10.0)
        return _position(t, _estimate(t), ORIGIN)
    if topic == "vehicle_local_position_groundtruth":
        t = _stamps(10.0, 0.05)
        return _position(t, _truth(t), TRUTH_ORIGIN)
    if topic == "vehicle_attitude":
        t = _stamps(20.0)
        return _attitude(t, _euler(t))
    if topic == "vehicle_attitude_groundtruth":
        t = _stamps(20.0, 0.01)
        return _attitude(t, _euler(t) + 0.003)
    if topic == "vehicle_attitude_setpoint":
        t = _stamps(20.0, 0.025, (10.0, 38.5))
        sp = _euler(t) + np.array([0.02, -0.01, 0.005])
        return {"timestamp": _us(t), "roll_body": sp[:, 0], "pitch_body": sp[:, 1],
                "yaw_body": sp[:, 2], "q_d": quaternion(sp), "q_d_valid": np.ones(len(t))}
    if topic in ("trajectory_setpoint", "vehicle_local_position_setpoint"):
        t = _stamps(5.0 if topic == "trajectory_setpoint" else 10.0, 0.0, (10.0, 38.5))
        sp = setpoint(t)
        return {"timestamp": _us(t), "position": sp, "x": sp[:, 0], "y": sp[:, 1],
                "z": sp[:, 2], "yaw": np.full(len(t), 0.3)}
    if topic == "vehicle_status":
        return _status()
    if topic == "vehicle_land_detected":
        t = np.array([s for s, _ in LANDED])
        return {"timestamp": _us(t), "landed": np.array([v for _, v in LANDED])}
    if topic == "failsafe_flags":
        t = _stamps(1.0)
        return {"timestamp": _us(t), "mode_req_offboard_signal": np.full(len(t), 1 << 14),
                "mode_req_local_position": np.full(len(t), (1 << 14) | (1 << 18)),
                "offboard_control_signal_lost": t >= SIGNAL_LOST_S}
    raise KeyError(topic)


def flight(release: str, drop: dict[str, tuple[str, ...]] | None = None) -> LogSpec:
    """The flight in ``release``'s shape; ``drop``: topic -> fields left out of it."""
    topics = []
    for name, fields in FORMATS[release].items():
        gone = set((drop or {}).get(name, ()))
        kept = ";".join(f for f in fields.split(";") if f and f.split()[-1] not in gone)
        topics.append(Topic(name, kept + ";", _columns(release, name)))
    texts = [Text(ord("6"), 11 * _US, "[commander] Takeoff detected"),
             Text(ord("4"), 30 * _US, "[navigator] Landing at current position")]
    return LogSpec(topics, start_us=int(1.5 * _US), texts=texts,
                   info={"sys_name": "PX4", "ver_hw": "PX4_SITL",
                         "ver_sw_release": RELEASE_NUMBERS[release]})
