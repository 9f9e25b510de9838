"""The campaign file: a mission and the lists whose Cartesian product is the campaign.

Example (``mintime campaign --help`` prints it)::

    mission = "paper_2d"              # a shipped mission or a path (relative to this file)
    method = "accurate"               # the planner: accurate (default) or paper
    seeds = { from = 1, count = 100 } # or a list: [1, 2, 3]
    profiles = ["mocap", "gnss"]      # sensor profiles
    wind_ned_m_s = [[0, 0, 0], [2, 0, 0]]   # steady wind, N E D (m/s)
    gust_std_m_s = [0.0, 0.5]         # gusts: standard deviation (m/s)
    params = [{}, { MT_K_PHI1 = 1.5 }]      # vehicle parameters, as PARAM_SET sets them
    replan_hz = [0, 10]               # replanning in flight: 0 = none (fly --replan HZ)
    airframes = ["iris", "px4_sih"]   # the vehicle: sim/airframe.py names, each flown
                                      # with its own autopilot tuning (px4_sih: PX4 SIH's)
    drag_ff = ["off", "auto"]         # the bridge's drag feed-forward (fly --drag-ff):
                                      # off, auto, or a drag in 1/s such as 0.9
    replan_latency_s = 0.02           # optional: charged per replan, for exact reruns
    stream_rates = "lean"             # optional: telemetry rates every flight asks for
                                      # (fly --stream-rates: NAME=HZ,... or lean)
    vehicle_time_limit_s = 900        # optional: a flight still going then has failed

Instead of the product of ``wind_ned_m_s`` and ``gust_std_m_s``, ``weather`` lists the
wind and gust pairs to fly (calm, 2 m/s steady, 2 m/s with 0.5 m/s gusts)::

    weather = [{ wind_ned_m_s = [0, 0, 0] }, { wind_ned_m_s = [2, 0, 0] },
               { wind_ned_m_s = [2, 0, 0], gust_std_m_s = 0.5 }]

Every key but ``mission`` is optional (one seed 0, mocap, calm, no overrides, iris,
no drag feed-forward). A bad file gets one line naming the key (``SpecError``), never a
half-run campaign.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import tomllib
from dataclasses import asdict, dataclass
from pathlib import Path

EXAMPLE = __doc__[__doc__.index("    mission ="):__doc__.index("\n\nInstead of")]

KEYS = {"mission", "method", "seeds", "profiles", "wind_ned_m_s", "gust_std_m_s", "weather",
        "params", "replan_hz", "replan_latency_s", "vehicle_time_limit_s", "airframes",
        "drag_ff", "stream_rates"}
MAX_REPLAN_HZ = 100.0
METHODS = ("accurate", "paper")
MAX_FLIGHTS = 1_000_000
MAX_WIND_M_S = 30.0
MAX_GUST_M_S = 10.0


class SpecError(ValueError):
    """A campaign file that cannot be run: the message names the file and the key."""


@dataclass(frozen=True)
class FlightCase:
    """One flight of the campaign: its id and its grid values."""

    flight_id: str
    seed: int
    profile: str
    wind_ned_m_s: tuple[float, float, float]
    gust_std_m_s: float
    params: tuple[tuple[str, float], ...]
    #: replans per vehicle second in flight (0: none)
    replan_hz: float = 0.0
    #: the vehicle's airframe and autopilot tuning (``sim.airframe.AIRFRAMES``)
    airframe: str = "iris"
    #: the bridge's drag feed-forward: "off", "auto" or a drag in 1/s ("0.9")
    drag_ff: str = "off"

    def as_row(self) -> dict:
        d = asdict(self)
        d["wind_ned_m_s"] = list(self.wind_ned_m_s)
        d["params"] = dict(self.params)
        return d


@dataclass(frozen=True)
class CampaignSpec:
    path: Path
    mission: str              # as written: a name or a path (resolved: ``mission_ref``)
    mission_ref: str
    method: str
    seeds: tuple[int, ...]
    profiles: tuple[str, ...]
    #: (wind N E D in m/s, gust standard deviation in m/s) pairs
    weather: tuple[tuple[tuple[float, float, float], float], ...]
    params: tuple[tuple[tuple[str, float], ...], ...]
    vehicle_time_limit_s: float | None
    replan_hz: tuple[float, ...] = (0.0,)
    #: charged per replan instead of the measured solve time (None: measured)
    replan_latency_s: float | None = None
    airframes: tuple[str, ...] = ("iris",)
    drag_ff: tuple[str, ...] = ("off",)
    #: telemetry rates every flight asks the vehicle for (``bridge.stream_rates``):
    #: (message name, Hz) pairs; empty: the vehicle's own
    stream_rates: tuple[tuple[str, float], ...] = ()

    def cases(self) -> list[FlightCase]:
        """The Cartesian product, in a fixed order: flight ids are stable across runs."""
        grid = itertools.product(self.airframes, self.drag_ff, self.replan_hz, self.profiles,
                                 self.weather, self.params, self.seeds)
        return [FlightCase(f"f{k:06d}", seed, prof, wind, gust, params, hz, frame, ff)
                for k, (frame, ff, hz, prof, (wind, gust), params, seed) in enumerate(grid)]

    @property
    def size(self) -> int:
        return len(self.seeds) * len(self.profiles) * len(self.weather) * len(self.params) \
            * len(self.replan_hz) * len(self.airframes) * len(self.drag_ff)

    def fingerprint(self) -> str:
        """What makes two runs the same campaign (resuming one into the other)."""
        doc = {"mission": self.mission_ref, "method": self.method, "seeds": self.seeds,
               "profiles": self.profiles, "weather": self.weather,
               "params": self.params, "limit": self.vehicle_time_limit_s}
        if self.replan_hz != (0.0,):  # older campaigns (no replanning) resume as before
            doc["replan_hz"] = self.replan_hz
            doc["replan_latency_s"] = self.replan_latency_s
        if self.airframes != ("iris",) or self.drag_ff != ("off",):   # likewise
            doc["airframes"], doc["drag_ff"] = self.airframes, self.drag_ff
        if self.stream_rates:   # likewise
            doc["stream_rates"] = self.stream_rates
        return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:16]


def load_spec(path: str | Path) -> CampaignSpec:
    """Read and check a campaign file (SpecError with one line on anything wrong)."""
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise SpecError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise SpecError(f"{path}: not valid TOML: {exc}") from None
    return parse_spec(doc, path)


def parse_spec(doc: dict, path: Path) -> CampaignSpec:
    def fail(key: str, why: str):
        raise SpecError(f"{path}: {key}: {why}")

    unknown = sorted(set(doc) - KEYS)
    if unknown:
        fail(unknown[0], f"unknown key (known: {', '.join(sorted(KEYS))})")
    mission = doc.get("mission")
    if not isinstance(mission, str) or not mission.strip():
        fail("mission", "required: a shipped mission name or a mission file path")
    method = doc.get("method", "accurate")
    if method not in METHODS:
        fail("method", f"must be one of {', '.join(METHODS)}, got {method!r}")
    seeds = _seeds(doc.get("seeds", [0]), fail)
    profiles = _profiles(doc.get("profiles", ["mocap"]), fail)
    weather = _weather(doc, fail)
    params = tuple(_params(p, fail) for p in _nonempty_list(doc, "params", [{}], fail))
    replan = tuple(_number(v, "replan_hz", 0.0, MAX_REPLAN_HZ, fail)
                   for v in _nonempty_list(doc, "replan_hz", [0.0], fail))
    if any(0.0 < v < 0.05 for v in replan):
        fail("replan_hz", "a rate is 0 (no replanning) or in 0.05..100 Hz")
    if len(set(replan)) != len(replan):
        fail("replan_hz", "a rate is listed twice")
    fixed = doc.get("replan_latency_s")
    if fixed is not None:
        fixed = _number(fixed, "replan_latency_s", 0.0, 10.0, fail)
    limit = doc.get("vehicle_time_limit_s")
    if limit is not None:
        limit = _number(limit, "vehicle_time_limit_s", 1.0, 1e6, fail)
    airframes = _airframes(_nonempty_list(doc, "airframes", ["iris"], fail), fail)
    drag_ff = _drag_ff(_nonempty_list(doc, "drag_ff", ["off"], fail), fail)
    rates = _stream_rates(doc.get("stream_rates"), fail)
    ref = _mission_ref(mission, path)
    _check_mission(ref, fail)
    spec = CampaignSpec(path, mission, ref, method, seeds, profiles, weather, params, limit,
                        replan, fixed, airframes, drag_ff, rates)
    if spec.size > MAX_FLIGHTS:
        fail("seeds", f"the campaign has {spec.size} flights; at most {MAX_FLIGHTS}")
    return spec


def _check_mission(ref: str, fail) -> None:
    """The mission file reads (a stored trajectory, .json, is read when flown)."""
    from planner import MissionError, load_mission

    if ref.endswith(".json"):
        if not Path(ref).is_file():
            fail("mission", f"no such trajectory file: {ref}")
        return
    try:
        load_mission(ref)
    except (MissionError, OSError) as exc:
        fail("mission", str(exc))


def _mission_ref(mission: str, spec_path: Path) -> str:
    """A shipped name as is; a path relative to the spec file made absolute."""
    if mission.endswith((".toml", ".json")) or "/" in mission:
        p = Path(mission)
        return str(p if p.is_absolute() else (spec_path.parent / p).resolve())
    return mission


def _nonempty_list(doc: dict, key: str, default: list, fail) -> list:
    value = doc.get(key, default)
    if not isinstance(value, list):
        fail(key, f"must be a list, got {type(value).__name__}")
    if not value:
        fail(key, "must not be empty")
    return value


def _number(value, key: str, lo: float, hi: float, fail) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        fail(key, f"must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value) or not lo <= value <= hi:
        fail(key, f"must be in {lo:g}..{hi:g}, got {value!r}")
    return value


def _weather(doc: dict, fail) -> tuple:
    """The (wind, gust) pairs: ``weather``'s list, or the product of the two lists."""
    if "weather" not in doc:
        winds = [_wind(w, fail) for w in _nonempty_list(doc, "wind_ned_m_s", [[0, 0, 0]],
                                                        fail)]
        gusts = [_number(g, "gust_std_m_s", 0.0, MAX_GUST_M_S, fail)
                 for g in _nonempty_list(doc, "gust_std_m_s", [0.0], fail)]
        return tuple(itertools.product(winds, gusts))
    for key in ("wind_ned_m_s", "gust_std_m_s"):
        if key in doc:
            fail(key, "give either weather or wind_ned_m_s/gust_std_m_s, not both")
    out = []
    for entry in _nonempty_list(doc, "weather", [], fail):
        if not isinstance(entry, dict) or set(entry) - {"wind_ned_m_s", "gust_std_m_s"}:
            fail("weather", "each entry is { wind_ned_m_s = [N, E, D], gust_std_m_s = S }, "
                            f"got {entry!r}")
        out.append((_wind(entry.get("wind_ned_m_s", [0, 0, 0]), fail),
                    _number(entry.get("gust_std_m_s", 0.0), "gust_std_m_s", 0.0,
                            MAX_GUST_M_S, fail)))
    return tuple(out)


def _seeds(value, fail) -> tuple[int, ...]:
    if isinstance(value, dict):
        extra = sorted(set(value) - {"from", "count"})
        if extra or "count" not in value:
            fail("seeds", "a table needs exactly 'from' and 'count' ({ from = 1, count = 100 })")
        start, count = value.get("from", 0), value["count"]
        if not all(isinstance(v, int) and not isinstance(v, bool) for v in (start, count)) \
                or start < 0 or not 1 <= count <= MAX_FLIGHTS:
            fail("seeds", f"'from' must be an integer >= 0 and 'count' in 1..{MAX_FLIGHTS}")
        return tuple(range(start, start + count))
    if not isinstance(value, list) or not value:
        fail("seeds", "must be a non-empty list of integers or { from = N, count = M }")
    if not all(isinstance(s, int) and not isinstance(s, bool) and 0 <= s < 2**32
               for s in value):
        fail("seeds", f"every seed must be an integer in 0..2^32-1, got {value!r}")
    if len(set(value)) != len(value):
        fail("seeds", "a seed is listed twice")
    return tuple(value)


def _profiles(value, fail) -> tuple[str, ...]:
    from sim.sensors import PROFILES

    if not isinstance(value, list) or not value:
        fail("profiles", "must be a non-empty list of sensor profiles")
    return _known_names(value, "profiles", PROFILES, "sensor profile", fail)


def _airframes(value: list, fail) -> tuple[str, ...]:
    from sim.airframe import AIRFRAMES

    return _known_names(value, "airframes", AIRFRAMES, "airframe", fail)


def _known_names(value: list, key: str, known, what: str, fail) -> tuple[str, ...]:
    """``value``'s names, each one of ``known`` (a ``what``) and none twice."""
    for name in value:
        if not isinstance(name, str) or name not in known:
            fail(key, f"unknown {what} {name!r} (known: {', '.join(sorted(known))})")
    twice = [name for name in value if value.count(name) > 1]
    if twice:
        fail(key, f"the {what} {twice[0]!r} is listed twice")
    return tuple(value)


def _drag_ff(value: list, fail) -> tuple[str, ...]:
    """Each entry as ``mintime fly --drag-ff`` takes it: "off", "auto" or a drag (1/s)."""
    from bridge.vehicle_response import MAX_DRAG_PER_S, drag_compensation

    out = []
    for v in value:
        if isinstance(v, bool) or not isinstance(v, (str, int, float)):
            fail("drag_ff", f"each entry is off, auto or a drag in 1/s, got {v!r}")
        text = f"{float(v):g}" if isinstance(v, (int, float)) else v.strip().lower()
        try:
            drag_compensation(text)
        except ValueError:
            fail("drag_ff", f"each entry is off, auto or a drag in 0..{MAX_DRAG_PER_S:g} /s, "
                            f"got {v!r}")
        out.append(text)
    if len(set(out)) != len(out):
        fail("drag_ff", "an entry is listed twice")
    return tuple(out)


def _stream_rates(value, fail) -> tuple[tuple[str, float], ...]:
    """``stream_rates``: a spec as ``mintime fly --stream-rates`` takes it (a string), or
    a table of NAME = Hz; absent, none."""
    from bridge.stream_rates import checked_rate, parse_stream_rates

    if value is None:
        return ()
    if isinstance(value, dict):
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                   for v in value.values()):
            fail("stream_rates", f"each rate is a number of Hz, got {value!r}")
        if not value:
            fail("stream_rates", "the table names no stream")
        try:
            return tuple(dict(checked_rate(f"{k}={v}", str(k), float(v))
                              for k, v in value.items()).items())
        except ValueError as exc:
            fail("stream_rates", str(exc))
    if not isinstance(value, str):
        fail("stream_rates", f"a spec such as \"lean\" or \"HIGHRES_IMU=0\", or a table of "
                             f"NAME = Hz, got {value!r}")
    try:
        return tuple(parse_stream_rates(value).items())
    except ValueError as exc:
        fail("stream_rates", str(exc))


def _wind(value, fail) -> tuple[float, float, float]:
    if not isinstance(value, list) or len(value) != 3:
        fail("wind_ned_m_s", f"each wind is [north, east, down] in m/s, got {value!r}")
    w = tuple(_number(c, "wind_ned_m_s", -MAX_WIND_M_S, MAX_WIND_M_S, fail) for c in value)
    if math.hypot(*w) > MAX_WIND_M_S:
        fail("wind_ned_m_s", f"a wind of {math.hypot(*w):.1f} m/s is beyond {MAX_WIND_M_S:g} m/s")
    return w


def _params(value, fail) -> tuple[tuple[str, float], ...]:
    """One set of vehicle parameter overrides, checked against the vehicle's own table
    (the names and ranges PARAM_SET accepts)."""
    if not isinstance(value, dict):
        fail("params", f"each entry is a table of NAME = value, got {value!r}")
    out = []
    for name, v in value.items():
        key = str(name).upper()
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            fail("params", f"{name}: must be a number, got {v!r}")
        why = _param_table().check(key, float(v))   # a vehicle is built for the first
        if why:
            fail("params", why)
        out.append((key, float(v)))
    return tuple(sorted(out))


_TABLE = None


def _param_table():
    """A vehicle's parameter table, to check overrides against (built once)."""
    global _TABLE
    if _TABLE is None:
        from tools.lockstep import LockstepVehicle

        _TABLE = LockstepVehicle().server.params
    return _TABLE
