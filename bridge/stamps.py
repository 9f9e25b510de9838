"""What each MAVLink message's time stamp means, as PX4 sends it.

PX4 stamps most of its telemetry with the time (µs since boot, ``hrt_absolute_time``)
of the uORB sample the stream sends, which is not the same as "now" for every message
(PX4-Autopilot ``src/modules/mavlink/streams/*.hpp``; measured on PX4 SITL's onboard link,
``docs/px4-wire.md``). The companion must read each the way PX4 means it:

=====================  ==============================  =================================
kind                   messages (field)                 what the bridge does with it
=====================  ==============================  =================================
``NOW``                ATTITUDE, ATTITUDE_QUATERNION,   boot time of a sample published
                       LOCAL_POSITION_NED,              at tens of Hz: within a few ms
                       GLOBAL_POSITION_INT, ODOMETRY,   of the vehicle's clock when it
                       HIGHRES_IMU, SYSTEM_TIME         was sent. The only stamps that
                       (time_boot_ms), ...              measure the clock
                                                        (``VehicleClock``), its lead and
                                                        a reboot; the log's publish_time
``SAMPLE``             SCALED_PRESSURE (the baro        boot time of a measurement that
                       sample: ~0.2 s old at 1 Hz),     may be old: the log's publish
                       ESTIMATOR_STATUS, VIBRATION,     time (when it was measured),
                       BATTERY_STATUS ...               never the clock
``EVENT``              HOME_POSITION (when home was     neither: stamped with the clock
                       set)                             estimate at its arrival
``UTC`` / unknown      GPS_RAW_INT (UTC, 0 when the     neither
                       receiver has no time: always in
                       SIH), SYSTEM_TIME.time_unix_usec
=====================  ==============================  =================================

A message this table does not list is read as having no stamp (the clock estimate at its
arrival stands for it): a stamp of unknown meaning never moves the clock.
"""

from __future__ import annotations

from enum import Enum


class StampKind(Enum):
    NOW = "boot time, sent at once"
    SAMPLE = "boot time of a measurement, maybe old"
    EVENT = "boot time of a past event"


#: message type -> (field, units per second, kind)
STAMPS: dict[str, tuple[str, float, StampKind]] = {}


def _add(kind: StampKind, field: str, *names: str) -> None:
    scale = 1000.0 if field == "time_boot_ms" else 1e6
    for name in names:
        STAMPS[name] = (field, scale, kind)


_add(StampKind.NOW, "time_boot_ms", "ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED",
     "GLOBAL_POSITION_INT", "ATTITUDE_TARGET", "POSITION_TARGET_LOCAL_NED",
     "POSITION_TARGET_GLOBAL_INT", "SYSTEM_TIME", "SCALED_IMU", "RAW_IMU_TIME")
_add(StampKind.NOW, "time_usec", "HIGHRES_IMU", "ODOMETRY", "ALTITUDE", "SERVO_OUTPUT_RAW",
     "ACTUATOR_OUTPUT_STATUS")
_add(StampKind.SAMPLE, "time_boot_ms", "SCALED_PRESSURE", "SCALED_PRESSURE2",
     "DISTANCE_SENSOR")
_add(StampKind.SAMPLE, "time_usec", "ESTIMATOR_STATUS", "VIBRATION", "WIND_COV",
     "RAW_IMU", "UTM_GLOBAL_POSITION")
_add(StampKind.EVENT, "time_usec", "HOME_POSITION")


def _value(msg, entry) -> float | None:
    field, scale, _kind = entry
    raw = getattr(msg, field, None)
    if raw is None or raw <= 0:
        return None   # 0: the sender did not know the time
    return raw / scale


def clock_stamp_s(msg) -> float | None:
    """The vehicle's clock (s since its boot) when ``msg`` was sent, if its stamp says
    (kind ``NOW``); None otherwise."""
    entry = STAMPS.get(msg.get_type())
    if entry is None or entry[2] is not StampKind.NOW:
        return None
    return _value(msg, entry)


def sample_stamp_s(msg) -> float | None:
    """The vehicle-clock time (s) ``msg``'s content refers to (kinds ``NOW`` and
    ``SAMPLE``): what the log stamps it with. None: the message has no such stamp."""
    entry = STAMPS.get(msg.get_type())
    if entry is None or entry[2] is StampKind.EVENT:
        return None
    return _value(msg, entry)
