"""One campaign flight, the unit of work a Dask worker runs: a lockstep flight of the
plan (``tools.lockstep``), then the analysis of its log (``tools.analysis``).

``fly_case`` never raises: whatever happens (the flight ends early, the vehicle
diverges, the analysis fails, our own bug) becomes the row's ``status`` and ``error``,
so one flight never stops a campaign. The log is written in the worker's own temporary
folder; its bytes come back with the row when asked for (``keep_log``) and always for a
flight that did not end ``ok``, so the client (which may be on another machine) keeps it.
"""

from __future__ import annotations

import tempfile
import time
import traceback
from pathlib import Path

#: the row's figures from ``mintime analyze --json`` (same keys)
FIGURES = ("planned_time_s", "flown_time_s", "tracking_rms_m", "tracking_max_m",
           "vertical_rms_m", "estimation_rms_m", "setpoint_rate_hz", "replans",
           "replan_failures", "replan_latency_p95_ms", "drag_identified_per_s",
           "drag_feed_forward_per_s")
#: limit checks kept as the flown worst over the bound, less one (0.05: 5 % over)
EXCESS = {"speed_max_m_s": "speed_excess", "accel_max_m_s2": "accel_excess",
          "heading_rate_max_deg_s": "heading_rate_excess"}


def default_time_limit_s(planned_s: float) -> float:
    """Vehicle seconds after which a flight is called failed: the plan twice over, plus
    the start-up, the climb and the landing."""
    return 2.0 * planned_s + 180.0


def fly_case(case, trajectory, mission_name: str, time_limit_s: float | None,
             keep_log: bool, replan_latency_s: float | None = None,
             stream_rates: tuple[tuple[str, float], ...] = ()) -> dict:
    """The row of one flight (``FlightCase``), with ``log_bytes`` when kept."""
    from bridge.fly_config import FlyConfig, ReplanConfig, ResponseConfig
    from tools.analysis.summary import analyze
    from tools.lockstep import LockstepVehicle, VehicleTimeLimit, fly_lockstep

    row = {**case.as_row(), "status": "error", "error": "", "exit_code": None,
           **dict.fromkeys(FIGURES), **dict.fromkeys(EXCESS.values()),
           "waypoints_reached": None, "waypoints": None, "max_miss_m": None,
           "wall_s": None, "vehicle_s": None}
    limit = default_time_limit_s(trajectory.duration_s) if time_limit_s is None \
        else time_limit_s
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="mintime-flight-") as tmp:
        log = Path(tmp) / "flight.mcap"
        vehicle = None
        try:
            vehicle = LockstepVehicle(profile=case.profile, seed=case.seed,
                                      params=case.params, wind_ned_m_s=case.wind_ned_m_s,
                                      gust_std_m_s=case.gust_std_m_s, time_limit_s=limit,
                                      airframe=case.airframe)
            hz = getattr(case, "replan_hz", 0.0) or None
            config = FlyConfig(
                replan=ReplanConfig(rate_hz=hz, latency_s=replan_latency_s if hz else None),
                response=ResponseConfig(drag_ff=case.drag_ff),
                stream_rates=dict(stream_rates))
            result = fly_lockstep(trajectory, log, vehicle, config, mission_name=mission_name,
                                  extra_metadata={"campaign_flight": case.flight_id},
                                  argv=["mintime", "campaign"])
            row["exit_code"] = int(result.code)
            row["status"] = "ok" if result.code == 0 else "failed"
            row["error"] = "" if result.code == 0 else result.message
        except VehicleTimeLimit as exc:
            row["status"], row["error"] = "failed", str(exc)
        except Exception as exc:  # noqa: BLE001 - recorded; the campaign goes on
            row["error"] = f"{type(exc).__name__}: {exc} ({_where(exc)})"
        if vehicle is not None:
            row["vehicle_s"] = vehicle.t_s
        row["wall_s"] = time.perf_counter() - t0
        if log.exists():
            _add_analysis(row, log, analyze)
        if log.exists() and (keep_log or row["status"] != "ok"):
            row["log_bytes"] = log.read_bytes()
    return row


def _add_analysis(row: dict, log: Path, analyze) -> None:
    try:
        r = analyze(log).result
    except Exception as exc:  # noqa: BLE001 - a log that cannot be analysed is a finding
        if row["status"] == "ok":
            row["status"] = "error"
        row["error"] = (row["error"] + "; " if row["error"] else "") + \
            f"analysis failed: {type(exc).__name__}: {exc}"
        return
    for key in FIGURES:
        row[key] = r.get(key)
    segments = r.get("segments") or []
    row["waypoints"] = len(segments)
    row["waypoints_reached"] = r.get("waypoints_reached") or 0
    misses = [s["miss_m"] for s in segments if isinstance(s.get("miss_m"), (int, float))]
    row["max_miss_m"] = max(misses) if misses else None
    for c in r.get("constraints") or []:
        key = EXCESS.get(c.get("limit"))
        if key and isinstance(c.get("worst"), (int, float)) and c.get("bound"):
            row[key] = c["worst"] / c["bound"] - 1.0


def _where(exc: BaseException) -> str:
    """The innermost frame of ``exc``, as file:line."""
    tb = traceback.extract_tb(exc.__traceback__)
    return f"{Path(tb[-1].filename).name}:{tb[-1].lineno}" if tb else "?"
