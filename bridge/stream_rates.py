"""The telemetry rates the companion asks the vehicle for (MAV_CMD_SET_MESSAGE_INTERVAL),
as MAVSDK's ``set_rate_*`` does: an option (``--stream-rates``, a campaign's
``stream_rates``), never the default, so that a flight logs what the vehicle sends of
itself unless told otherwise.

A spec is comma-separated items: ``NAME=HZ`` (a MAVLink message name, a rate in Hz of the
vehicle's clock; 0 stops the stream) or ``lean`` (``LEAN``: every stream neither the bridge
nor ``mintime analyze`` reads, stopped). Later items win: ``lean,GPS_RAW_INT=1``.

The requests go out once the vehicle is found, before its pre-flight checks; the
answers (MAV_RESULT) are said in one event, and the log's ``/bridge/stream_rates`` says
what was asked and what the vehicle answered, so that a log with fewer messages says
why. A rate not taken is said, not a reason to refuse the flight: that stream stays as
the vehicle sends it (or, FAILED, the vehicle does not send it at all).
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as m

from bridge.command_results import RESULT_NAMES
from bridge.link_errors import LinkError

#: The streams of PX4's onboard link (``docs/px4-wire.md``) and of our vehicle that
#: neither the bridge's flight code nor the analysis reads: the raw IMU, the altitude
#: summary, the raw GNSS fix, the barometer, the battery, the Unix time, and PX4's HUD,
#: vibration, actuator outputs and range finder (our vehicle sends none of these four,
#: and answers FAILED for them).
LEAN: dict[str, float] = dict.fromkeys(
    ("HIGHRES_IMU", "ALTITUDE", "GPS_RAW_INT", "SCALED_PRESSURE", "BATTERY_STATUS",
     "SYSTEM_TIME", "VFR_HUD", "VIBRATION", "SERVO_OUTPUT_RAW", "DISTANCE_SENSOR"), 0.0)
PRESETS = {"lean": LEAN}
#: the streams the bridge's flight cannot do without (``bridge.vehicle_link``: the
#: vehicle's liveness and mode, its estimate and attitude, landed state, pre-arm checks,
#: home): a spec may slow them, never stop them
NEEDED = frozenset(("HEARTBEAT", "LOCAL_POSITION_NED", "ATTITUDE_QUATERNION",
                    "EXTENDED_SYS_STATE", "SYS_STATUS", "HOME_POSITION"))

#: the log's record of the requests
SCHEMA = {"type": "object", "title": "mintime.stream_rates",
          "properties": {
              "asked_hz": {"type": "object", "additionalProperties": {"type": "number"},
                           "description": "message name -> rate asked for (Hz; 0: stopped)"},
              "results": {"type": "object", "additionalProperties": {"type": "string"},
                          "description": "message name -> the vehicle's MAV_RESULT, or "
                                         "NO_ANSWER"}}}


def parse_stream_rates(spec: str) -> dict[str, float]:
    """``spec`` as a mapping message name -> Hz (0: stop); ValueError naming what is
    wrong (an unknown message, a rate that is not a finite number >= 0, a stream the
    bridge needs stopped: ``NEEDED``)."""
    rates: dict[str, float] = {}
    for item in (part.strip() for part in spec.split(",")):
        if not item:
            continue
        if item.lower() in PRESETS:
            rates.update(PRESETS[item.lower()])
            continue
        name, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"stream rate {item!r}: expected NAME=HZ or one of "
                             f"{', '.join(PRESETS)}")
        try:
            hz = float(value)
        except ValueError:
            hz = None
        name, hz = checked_rate(item, name, hz, value)
        rates[name] = hz
    if not rates:
        raise ValueError(f"stream rates {spec!r}: no stream named")
    return rates


def checked_rate(item: str, name: str, hz: float | None, value: str = "") -> tuple[str, float]:
    """One stream's rate, as a spec's ``item`` (``NAME=HZ``, for the message) gives it:
    (the message name in capitals, Hz); ValueError naming what is wrong: a name that is
    no MAVLink message, a rate (``hz``, None when ``value`` is not a number) that is not a
    finite number >= 0, a stream the bridge needs stopped (``NEEDED``)."""
    name = name.strip().upper()
    if message_id(name) is None:
        raise ValueError(f"stream rate {item!r}: {name} is not a MAVLink message")
    if hz is None:
        raise ValueError(f"stream rate {item!r}: {value.strip()!r} is not a rate in Hz")
    if not (math.isfinite(hz) and hz >= 0.0):
        raise ValueError(f"stream rate {item!r}: the rate must be a finite number of "
                         "Hz, 0 or more (0 stops the stream)")
    if hz == 0.0 and name in NEEDED:
        raise ValueError(f"stream rate {item!r}: the bridge cannot fly without "
                         f"{name} (it may be slowed, not stopped)")
    return name, hz


def message_id(name: str) -> int | None:
    """The MAVLink message id of ``name`` (pymavlink's common), or None."""
    mid = getattr(m, f"MAVLINK_MSG_ID_{name}", None)
    return mid if isinstance(mid, int) and mid >= 0 else None


def interval_us(hz: float) -> float:
    """SET_MESSAGE_INTERVAL's param 2 for ``hz``: the interval in µs, -1 to stop."""
    return -1.0 if hz == 0.0 else 1e6 / hz


def format_rates(rates: dict[str, float]) -> str:
    """``NAME=HZ,...`` (the spec's own syntax, which reads back to the same rates), for
    messages and for the command that flies a campaign's flight again."""
    return ",".join(f"{name}={_hz_text(hz)}" for name, hz in rates.items())


def _hz_text(hz: float) -> str:
    """``hz`` short (``10``, ``0.5``) where that is exact, else every digit."""
    text = f"{hz:g}"
    return text if float(text) == hz else repr(hz)


def request_stream_rates(link, rates: dict[str, float], say) -> dict[str, str]:
    """Ask the vehicle on ``link`` (``bridge.vehicle_link.VehicleLink``, the vehicle found)
    for ``rates``; the answers said in one ``say(text, level)`` and written to the log's
    ``/bridge/stream_rates``. Returns message name -> MAV_RESULT name (NO_ANSWER
    if no ACK came)."""
    results: dict[str, str] = {}
    for name, hz in rates.items():
        if "NO_ANSWER" in results.values():   # a vehicle that answers no command: the
            results[name] = "NO_ANSWER"       # pre-flight checks say so next
            continue
        try:
            result, _reason = link.command(m.MAV_CMD_SET_MESSAGE_INTERVAL,
                                           message_id(name), interval_us(hz))
            results[name] = RESULT_NAMES.get(result, str(result))
        except LinkError:
            results[name] = "NO_ANSWER"
    taken = {n: rates[n] for n, r in results.items() if r == "ACCEPTED"}
    refused = [f"{n} ({r})" for n, r in results.items() if r != "ACCEPTED"]
    say(f"stream rates asked for: {format_rates(taken) or 'none'} taken (Hz; 0: stopped)"
        + (f"; not taken, sent as before or not sent at all: {', '.join(refused)}"
           if refused else ""), "info")
    if link.log is not None:
        link.log.document("/bridge/stream_rates", "mintime.stream_rates", SCHEMA,
                          {"asked_hz": rates, "results": results}, link.time_ns())
    return results
