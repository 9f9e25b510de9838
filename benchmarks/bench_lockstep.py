"""Benchmark lockstep flights against the headless simulator; run by hand, outside the
test suite.

Usage (from the repo root)::

    python benchmarks/bench_lockstep.py                  # mocap, 3 alternated pairs
    python benchmarks/bench_lockstep.py --runs 5 --profile gnss --mission paper_2d
    python benchmarks/bench_lockstep.py --stream-rates lean   # and with the rates asked for

Each run measures, back to back on the same machine, the two figures the lockstep goal
is stated in (lockstep at least 0.5x headless):

- ``headless``: ``benchmarks/bench_sim.py``'s case (the full simulation loop, hovering, as
  fast as one core runs it), simulated seconds per wall second;
- ``lockstep``: a whole ``mintime demo --lockstep`` flight of ``--mission`` without the
  planning and the analysis (``tools.lockstep``: the vehicle serving MAVLink on an
  in-memory link, the bridge's flight code parsing, tracking and logging every message
  to MCAP), vehicle seconds per wall second.

With ``--stream-rates SPEC`` each run also flies the same flight asking the vehicle for
those telemetry rates (``mintime fly --stream-rates``: fewer messages), ``lockstep_rates``.

It prints one JSON line per run and a summary with the medians, their ratio, and the
lockstep flight's cost split per simulated second (the simulation, the vehicle's
MAVLink side, the companion), from one extra profiled flight.

It prints the ``in_situ`` split of one more flight, unprofiled, each part timed where it
runs (``perf_counter`` around every call): the vehicle's simulation (``Simulation.step``)
and the libraries' calls in the loop (pymavlink's ``parse_buffer`` at both ends, its
message constructors outside the parsers (the vehicle's telemetry, the companion's
setpoints and commands), the log's JSON, mcap's ``add_message``, the vehicle's framing),
the rest being our own code (with the timers' own overhead: a few tenths of a ms); and
the ``ceiling``, the ratio a flight would reach were all of our own code free (headless
over the flight's simulation plus those libraries).

It also prints the ``floor``: what the libraries alone cost per simulated second on that
flight's own bytes, unprofiled: pymavlink's ``decode`` of every frame the vehicle sent
(without the stream parser around it), the vehicle's framing of the same messages
(``sim.mavlink.link.frame_v2``: the payload from pymavlink's ``pack``), their JSON
(``bridge.schemas.mavlink_json``, orjson) and mcap's ``Writer.add_message`` of that
JSON; beside the ``budget`` the goal leaves for everything but the simulation (headless
ms per simulated second x (1/0.5 - 1)). When the floor is over the budget, no work on
our side of the loop meets the goal at these message rates. Figures are medians on a
shared, noisy machine; the runs alternate so that drift in the machine's speed falls on
both cases alike.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import pstats
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.bench_sim import headless  # noqa: E402
from planner import load_mission, plan_mission  # noqa: E402
from tools.lockstep import LockstepVehicle, fly_lockstep  # noqa: E402


def lockstep_flight(traj, profile: str, seed: int, log: Path, profiler=None,
                    datagrams: list | None = None, config=None) -> dict:
    """One flight (``config``: a ``FlyConfig``, None for the default); with ``datagrams``,
    every datagram the vehicle sent is appended."""
    vehicle = LockstepVehicle(profile=profile, seed=seed)
    if datagrams is not None:
        write = vehicle.api._write

        def recording_write(data: bytes) -> None:
            datagrams.append(data)
            write(data)

        vehicle.api._write = recording_write
    t0 = time.perf_counter()
    if profiler is not None:
        profiler.enable()
    result = fly_lockstep(traj, log, vehicle, config, mission_name="bench")
    if profiler is not None:
        profiler.disable()
    wall = time.perf_counter() - t0
    return {"case": "lockstep", "exit_code": int(result.code), "vehicle_s": vehicle.t_s,
            "wall_s": round(wall, 2), "sim_s_per_wall_s": round(vehicle.t_s / wall, 1)}


def cost_split(stats: pstats.Stats, vehicle_s: float) -> dict:
    """Cumulative profiled time (ms per simulated second) of the flight's parts."""
    def cum(suffix: str, name: str) -> float:
        return sum(v[3] for (f, _line, fn), v in stats.stats.items()
                   if f.endswith(suffix) and fn == name)

    sim = cum("sim/simulation.py", "step")
    server_step = cum("sim/mavlink/server.py", "step")
    server_poll = cum("sim/mavlink/server.py", "poll")
    total = cum("bridge/session.py", "fly_session")
    advance = cum("tools/lockstep.py", "advance")
    return {k: round(1000 * v / vehicle_s, 2) for k, v in (
        ("total_profiled", total), ("simulation", sim),
        ("vehicle_mavlink", server_step - sim + server_poll),
        ("companion", total - advance))}


class _Timed:
    """Wall time spent in the calls of one function, installed as ``owner.name``. Only
    the outermost of nested timed calls counts (a message built inside pymavlink's
    ``parse_buffer`` is the parser's time, not construction's)."""

    #: timed calls under way (all instances): one inside another is not counted
    depth = 0

    def __init__(self, owner, name: str) -> None:
        self.owner, self.name, self.seconds, self.calls = owner, name, 0.0, 0
        #: the owner's own attribute (restored by ``remove``), or None where it inherits it
        self.original = vars(owner).get(name)
        clock, original = time.perf_counter, getattr(owner, name)

        def timed(*args, **kwargs):
            if _Timed.depth:
                return original(*args, **kwargs)
            _Timed.depth += 1
            t0 = clock()
            try:
                return original(*args, **kwargs)
            finally:
                self.seconds += clock() - t0
                self.calls += 1
                _Timed.depth -= 1

        setattr(owner, name, timed)

    def remove(self) -> None:
        if self.original is None:
            delattr(self.owner, self.name)
        else:
            setattr(self.owner, self.name, self.original)


def in_situ(traj, profile: str, log: Path) -> dict:
    """One flight with the simulation and the libraries' calls timed where they run (ms
    per simulated second; module docstring)."""
    import mcap.writer
    from pymavlink.dialects.v20 import common

    import bridge.flight_log
    import sim.mavlink.link
    import sim.simulation
    from planner.mavlink_dialect import plan_ids_dialect

    dialect = plan_ids_dialect()
    parts = {"simulation": [(sim.simulation.Simulation, "step")],
             "pymavlink_parse": [(common.MAVLink, "parse_buffer"),
                                 (dialect.MAVLink, "parse_buffer")],
             # every message object built outside the parsers: telemetry, setpoints
             "pymavlink_construct": [(cls, "__init__") for cls in {
                 *common.mavlink_map.values(), *dialect.mavlink_map.values()}],
             "json": [(bridge.flight_log, "mavlink_json")],
             "mcap_add_message": [(mcap.writer.Writer, "add_message")],
             "vehicle_frame": [(sim.mavlink.link, "frame_v2")]}
    timers = {k: [_Timed(owner, name) for owner, name in places]
              for k, places in parts.items()}
    try:
        t0 = time.perf_counter()
        flight = lockstep_flight(traj, profile, 0, log)
        wall = time.perf_counter() - t0
    finally:
        for ts in timers.values():
            for t in ts:
                t.remove()
    per = 1000.0 / flight["vehicle_s"]
    out = {k: round(per * sum(t.seconds for t in ts), 2) for k, ts in timers.items()}
    out["libraries"] = round(sum(v for k, v in out.items() if k != "simulation"), 2)
    out["our_code"] = round(per * wall - out["simulation"] - out["libraries"], 2)
    out["total"] = round(per * wall, 2)
    return out


def _frames(datagrams: list[bytes]) -> list[bytearray]:
    """The MAVLink frames of the vehicle's datagrams, as pymavlink's parser splits them
    (each message's own bytes, ``get_msgbuf``)."""
    from planner.mavlink_dialect import plan_ids_dialect

    parser = plan_ids_dialect().MAVLink(None)
    return [bytearray(msg.get_msgbuf()) for data in datagrams
            for msg in parser.parse_buffer(data) or ()]


def floor(datagrams: list[bytes], vehicle_s: float) -> dict:
    """The libraries' own cost (ms per simulated second) of the flight's messages."""
    from mcap.writer import CompressionType, Writer

    from bridge.schemas import mavlink_json
    from planner.mavlink_dialect import plan_ids_dialect
    from sim.mavlink.link import frame_v2

    frames = _frames(datagrams)
    decoder = plan_ids_dialect().MAVLink(None)
    t0 = time.perf_counter()
    msgs = [decoder.decode(f) for f in frames]
    t1 = time.perf_counter()
    for i, msg in enumerate(msgs):
        frame_v2(msg, i & 0xFF, 1, 1)
    t2 = time.perf_counter()
    payloads = [mavlink_json(msg) for msg in msgs]
    t3 = time.perf_counter()
    writer = Writer(io.BytesIO(), chunk_size=256 * 1024, compression=CompressionType.ZSTD)
    writer.start()
    channel = writer.register_channel("/t", "json", writer.register_schema("s", "jsonschema",
                                                                           b"{}"))
    t4 = time.perf_counter()
    for i, payload in enumerate(payloads):
        writer.add_message(channel, i, payload, i, sequence=i)
    writer.finish()
    t5 = time.perf_counter()
    parts = {"pymavlink_decode": t1 - t0, "vehicle_frame": t2 - t1,
             "json": t3 - t2, "mcap_add_message": t5 - t4}
    out = {k: round(1000 * v / vehicle_s, 2) for k, v in parts.items()}
    out["total"] = round(sum(out.values()), 2)
    out["messages_per_sim_s"] = round(len(msgs) / vehicle_s, 1)
    out["us_per_message"] = round(1e6 * sum(parts.values()) / len(msgs), 1)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--profile", default="mocap")
    ap.add_argument("--mission", default="fast_2d")
    ap.add_argument("--seconds", type=float, default=30.0,
                    help="simulated seconds per headless run (default 30)")
    ap.add_argument("--stream-rates", metavar="SPEC",
                    help="also fly each run asking for these rates (fly --stream-rates)")
    args = ap.parse_args(argv)
    traj = plan_mission(load_mission(args.mission)).trajectory
    rates_config = None
    if args.stream_rates:
        from bridge.fly_config import FlyConfig
        from bridge.stream_rates import parse_stream_rates

        rates_config = FlyConfig(stream_rates=parse_stream_rates(args.stream_rates))
    heads, locks, rated = [], [], []
    with tempfile.TemporaryDirectory() as d:
        for run in range(args.runs):
            h = headless(args.profile, args.seconds, 1)
            h["run"] = run
            print(json.dumps(h), flush=True)
            heads.append(h["real_time_factor"])
            ls = lockstep_flight(traj, args.profile, run, Path(d) / f"run{run}.mcap")
            ls["run"] = run
            print(json.dumps(ls), flush=True)
            locks.append(ls["sim_s_per_wall_s"])
            if rates_config is not None:
                lr = lockstep_flight(traj, args.profile, run, Path(d) / f"rates{run}.mcap",
                                     config=rates_config)
                lr.update(case="lockstep_rates", run=run, stream_rates=args.stream_rates)
                print(json.dumps(lr), flush=True)
                rated.append(lr["sim_s_per_wall_s"])
        # One more flight, profiled, its datagrams kept: where the time goes, and the
        # libraries' floor on its bytes (measured unprofiled). Kept out of the timed runs,
        # which fly alike with and without the rates.
        prof = cProfile.Profile()
        datagrams: list[bytes] = []
        profiled = lockstep_flight(traj, args.profile, 0, Path(d) / "profiled.mcap", prof,
                                   datagrams=datagrams)
        split = cost_split(pstats.Stats(prof), profiled["vehicle_s"])
        lib_floor = floor(datagrams, profiled["vehicle_s"])
        situ = in_situ(traj, args.profile, Path(d) / "in_situ.mcap")
    h, ls = statistics.median(heads), statistics.median(locks)
    with_rates = {}
    if rated:
        lr = statistics.median(rated)
        with_rates = {"stream_rates": args.stream_rates, "lockstep_rates_sim_s_per_wall_s": lr,
                      "lockstep_rates_over_headless": round(lr / h, 3)}
    print(json.dumps({"case": "lockstep_summary", "mission": args.mission,
                      "profile": args.profile, "runs": args.runs,
                      "headless_sim_s_per_wall_s": h, "lockstep_sim_s_per_wall_s": ls,
                      "lockstep_over_headless": round(ls / h, 3), **with_rates,
                      "target": 0.5,
                      # what the goal leaves to all but the simulation, and what the
                      # libraries alone take of it
                      "budget_ms_per_sim_s": round(1000 / h * (1 / 0.5 - 1), 2),
                      "floor_ms_per_sim_s": lib_floor,
                      "lockstep_overhead_ms_per_sim_s": round(1000 / ls - 1000 / h, 2),
                      "in_situ_ms_per_sim_s": situ,
                      # the ratio with all of our own code free: what the flight's own
                      # simulation and the libraries leave
                      "ceiling_over_headless": round(
                          1000 / h / (situ["simulation"] + situ["libraries"]), 3),
                      "profiled_ms_per_sim_s": split}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
