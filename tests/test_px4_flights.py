"""Real flights against the real PX4 SITL firmware (SIH quadrotor), through the product's
command line as a user runs it: ``mintime fly ... --instance N --log X.mcap --json``.

Each test starts its own PX4 instance (tests/px4.py) and flies it; every wait has a
timeout and a bridge still running at the end is killed. What each flight must show:
exit 0 (armed, OFFBOARD, the plan flown to its end, landed and disarmed, said by the
summary, the events and the vehicle's own heartbeats); an MCAP log that reads back whole
with no record stamped 0; heartbeats only from system N+1, and the bridge saying it took
system N+1; ``mintime analyze X.mcap --json`` giving a flight time (armed) within a few
seconds of the flown time plus the climb and the landing; PX4's own ULog of the run.
How closely PX4 follows the plan depends on how the bridge meets it: fast_2d flies with
the drag identified (``--drag-ff auto``), the feed-forward scaled by PX4's own damping,
the heading settled and the outer tracking loop, at the default live abort (2 m), and
must stay within ``PX4_TRACKING_RMS_M`` of its plan, its waypoints within
``PX4_WAYPOINT_MISS_M`` (median). The other flights test the protocol, not the tracking: they run
with the abort at 4 m (``--max-tracking-error 4``) and the drag left to PX4.

PX4 runs at speed factor 5, which keeps the suite short; real time is measured by
``python -m tools.px4_starts``, outside the suite. (Flown at real time as soon as PX4
says it is ready, about 5 s after boot, PX4's heading estimate drifted 20-23 degrees
off its truth in two runs of two and the climb to the start pose took 39-52 s instead of
10-20; at 5x the bridge's start-up check alone gives PX4 25 s of its clock before arming.)
"""

from __future__ import annotations

import json
import math
import os
import re
import statistics
import subprocess
import sys
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import pytest
from lanes import alone
from mcap.reader import make_reader
from px4 import AUTOPILOT_PX4, MAV_TYPE_QUADROTOR, OFFBOARD_MODE

from bridge.sitl_process import free_udp_port
from planner.missions import MISSIONS_DIR
from tools.px4_sitl import Px4Sitl

# Against PX4's wall clock, in the realtime lane (tests/conftest.py), each flight alone
# (``fly``: tests/lanes.py): PX4 at 5x on a 2-core machine with a cpu-lane test beside it
# can stall its clock for most of a second, which the bridge's start-up check rightly
# refuses (exit 7) before arming. PX4's boot, the refusals before arming and the reading
# of the logs after the flight run beside the cpu lane.
pytestmark = [pytest.mark.slow, pytest.mark.realtime]

REPO = Path(__file__).resolve().parents[1]
WAYPOINTS_PLAN = MISSIONS_DIR / "table_ii_waypoints.plan"
#: analyze's flight time (armed) against the flown time plus climb and landing (s)
FLIGHT_TIME_TOLERANCE_S = 3.0
#: the live tracking abort the protocol flights run with (--max-tracking-error; default
#: 2 m): module docstring
TRACKING_ABORT_M = 4.0
#: fast_2d with the drag compensated, against PX4's flight-to-flight scatter: measured
#: 20-38 cm RMS at 1x and 5x (111 cm without compensation)
PX4_TRACKING_RMS_M = 0.45
#: the median waypoint miss (of PX4's estimate): measured 0.10-0.23 m on a development
#: machine (0.11-0.23 m in five flights in a row), 0.32 m in one CI run (misses 0.19,
#: 0.32, 0.06, 0.45, 0.32 m); the flight tracks 111 cm RMS off its plan without the drag
#: compensation. Not the worst: PX4's estimate is itself 38 cm RMS off SIH's truth (its
#: ULog), and in one flight of five its position ran 0.9 m/s ahead of its own velocity
#: for 3 s in a turn; the vehicle, following it, missed that waypoint by 0.90 m (the
#: others by 0.15 m at most)
PX4_WAYPOINT_MISS_M = 0.4


@dataclass
class Flight:
    px4: Px4Sitl | None
    code: int
    stdout: str
    stderr: str
    log: Path

    @property
    def summary(self) -> dict:
        text = self.stdout
        assert "{" in text, f"no JSON summary on stdout:\n{text[-2000:]}\n{self.stderr[-3000:]}"
        return json.loads(text[text.index("{"):text.rindex("}") + 1])

    def why(self) -> str:
        """What to read when an assertion fails: the bridge's stderr and PX4's console."""
        console = self.px4.console_text()[-1500:] if self.px4 is not None else ""
        return f"exit {self.code}\n--- stderr ---\n{self.stderr[-4000:]}\n--- PX4 ---\n{console}"


def run_cli(args: list[str], timeout_s: float) -> tuple[int, str, str]:
    """``python -m tools.cli ARGS`` (the ``mintime`` entry point), bounded; killed if it
    outlives ``timeout_s``."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "tools.cli", *args], cwd=REPO, env=env,
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate(timeout=10)
        pytest.fail(f"mintime {' '.join(args)} did not end within {timeout_s:g} s; stderr:\n"
                    f"{err[-4000:]}", pytrace=False)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=10)
    return proc.returncode, out, err


def fly(px4: Px4Sitl, tmp_path: Path, *args: str, timeout_s: float = 120.0,
        abort: tuple[str, ...] = ("--max-tracking-error", f"{TRACKING_ABORT_M:g}")) -> Flight:
    """``mintime fly ARGS --instance N --log X.mcap --json``, alone (nothing of the cpu
    lane beside it), with the live tracking abort at ``TRACKING_ABORT_M`` unless ``abort``
    says otherwise (module docstring)."""
    log = tmp_path / "flight.mcap"
    with alone():
        code, out, err = run_cli(["fly", *args, "--instance", str(px4.instance), "--log",
                                  str(log), *abort, "--json"], timeout_s)
    return Flight(px4, code, out, err, log)


def read_log(path: Path) -> list[tuple[str, int, int, dict]]:
    """Every message of a complete MCAP log: (topic, log_time, publish_time, JSON)."""
    out = []
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None, f"{path}: no summary (not closed)"
        for _schema, channel, message in reader.iter_messages():
            out.append((channel.topic, message.log_time, message.publish_time,
                        json.loads(message.data)))
    return out


def analyze(path: Path) -> dict:
    code, out, err = run_cli(["analyze", str(path), "--json"], timeout_s=120.0)
    assert code == 0, err[-3000:]
    return json.loads(out[out.index("{"):out.rindex("}") + 1])


def event_time(events: list[tuple[float, str]], text: str) -> float:
    """The vehicle time (s) of the first bridge event containing ``text``."""
    for t, message in events:
        if text in message:
            return t
    raise AssertionError(f"no bridge event with {text!r}: {[m for _, m in events]}")


def check_flight(flight: Flight, replanned: bool = False) -> tuple[dict, list, dict]:
    """The checks every flight must pass (module docstring); (summary, log, analysis)."""
    px4, sid = flight.px4, flight.px4.system_id
    assert flight.code == 0, flight.why()
    s = flight.summary
    assert s["exit_code"] == 0 and s["message"].startswith("flight complete"), s["message"]
    assert s["log"] == str(flight.log)
    planned, flown = s["planned_time_s"], s["flown_time_s"]
    assert planned > 5.0
    if replanned:   # a replanned flight ends when its last plan does: later, not earlier
        assert planned - 0.1 <= flown <= 1.2 * planned, (planned, flown)
    else:
        assert abs(flown - planned) < 0.5, (planned, flown)
    assert s["setpoints_sent"] >= 45.0 * flown, s["setpoints_sent"]   # 50 Hz of its clock
    # tracking: only the live abort (exit 7), at TRACKING_ABORT_M (module docstring)
    assert {"tracking_worst_m", "timing_worst_s", "backlog_worst_s", "warnings"} <= \
        set(s["live_checks"]), s["live_checks"]
    assert abs(s["startup_check"]["clock_rate"] / px4.speed_factor - 1.0) < 0.2, \
        s["startup_check"]

    msgs = read_log(flight.log)
    unstamped = Counter(topic for topic, _, publish, _ in msgs if publish == 0)
    assert not unstamped, f"records with publish_time 0: {dict(unstamped)}"
    heartbeats = [(p, d) for topic, _, p, d in msgs if topic == "/mavlink/in/HEARTBEAT"]
    assert heartbeats
    assert {tuple(d["_src"])[0] for _, d in heartbeats} == {sid}, \
        Counter(tuple(d["_src"]) for _, d in heartbeats)
    autopilot = [(p / 1e9, d) for p, d in heartbeats if d["_src"][1] == 1]
    assert {(d["autopilot"], d["type"]) for _, d in autopilot} == {(AUTOPILOT_PX4,
                                                                    MAV_TYPE_QUADROTOR)}
    assert any(d["base_mode"] & 128 and d["custom_mode"] == OFFBOARD_MODE
               for _, d in autopilot)
    assert not autopilot[-1][1]["base_mode"] & 128, autopilot[-1]   # disarmed at the end
    # the vehicle's own word (1 Hz): armed from its first armed heartbeat to the last one
    armed_at = [t for t, d in autopilot if d["base_mode"] & 128]
    landed = [d["landed_state"] for topic, _, _, d in msgs
              if topic == "/mavlink/in/EXTENDED_SYS_STATE"]
    assert landed and landed[-1] == 1, landed[-5:]   # MAV_LANDED_STATE_ON_GROUND
    events = [(p / 1e9, d["message"]) for topic, _, p, d in msgs if topic == "/bridge/events"]
    event_time(events, f"vehicle found on {px4.url}: system {sid}, PX4 quadrotor (the first "
                       "autopilot on the link)")
    armed = event_time(events, "arm: accepted")
    event_time(events, "OFFBOARD: accepted")
    started = event_time(events, "flying the plan")
    ended = event_time(events, "plan flown in")
    disarmed = event_time(events, "landed and disarmed")
    assert armed < started < ended < disarmed
    assert armed_at[0] < started and ended < armed_at[-1] <= disarmed

    a = analyze(flight.log)
    assert a["complete"] and a["recovered_fraction"] == 1.0
    assert f"system {sid}" in a["flight"]["vehicle"], a["flight"]["vehicle"]
    assert abs(a["flown_time_s"] - flown) < 0.5, (a["flown_time_s"], flown)
    # climb: from the vehicle arming (its heartbeat: the bridge's "arm: accepted" waits for
    # an ACK, which lost datagrams can delay by seconds) to the plan's start; landing: from
    # the plan's end to the last armed heartbeat
    climb, landing = started - armed_at[0], armed_at[-1] - ended
    expected = flown + climb + landing
    assert abs(a["flight"]["flight_time_s"] - expected) < FLIGHT_TIME_TOLERANCE_S, \
        (a["flight"]["flight_time_s"], expected, flown, climb, landing)

    ulogs = px4.ulogs()
    assert ulogs and ulogs[-1].stat().st_size > 100_000, ulogs
    assert all(u.is_relative_to(px4.workdir) for u in ulogs)
    return s, msgs, a


# -- flights ---------------------------------------------------------------------------


def test_fast_2d_flies_on_px4_at_5x_within_its_plan(px4_start, tmp_path):
    """fast_2d with PX4's drag identified before the plan and fed forward: the drag found
    is SIH's (1 N per m/s on 1 kg), the feed-forward is scaled by PX4's MPC_XY_VEL_D_ACC,
    and the estimate follows the plan (it flew 111 cm RMS off without any of it)."""
    px4 = px4_start(speed_factor=5.0)
    flight = fly(px4, tmp_path, "fast_2d", "--drag-ff", "auto", abort=(), timeout_s=180.0)
    s, msgs, a = check_flight(flight)
    traj = next(d for topic, _, _, d in msgs if topic == "/plan/trajectory")
    assert abs(traj["duration_s"] - s["planned_time_s"]) < 1e-6
    assert "streamed 1.20x" in flight.stderr
    # SIH's drag is 1 /s. Fed forward: the manoeuvre's fit (measured 0.93-1.02);
    # identified: every sample, the plan's too (0.88-1.07: the plan's turns are further
    # from the fit's model), so each is held to the truth, not to the other
    assert a["drag_feed_forward_per_s"] == pytest.approx(1.0, rel=0.15)
    assert a["drag_identified_per_s"] == pytest.approx(1.0, rel=0.2)
    assert a["acceleration_feed_forward_gain"] == pytest.approx(1.2)
    assert a["estimate_tracking_rms_m"] <= PX4_TRACKING_RMS_M, a["estimate_tracking_rms_m"]
    misses = [seg["miss_m"] for seg in a["segments"]]
    reached = [m for m in misses if m is not None]   # after a miss past 0.5 m: None
    assert len(reached) >= 3 and statistics.median(reached) <= PX4_WAYPOINT_MISS_M, misses


def test_a_qgc_plan_file_flies_on_px4_at_5x(px4_start, tmp_path):
    """A QGroundControl .plan, flown asking PX4 for ``--stream-rates lean``: PX4 takes
    every rate, and none of those streams comes after the answers."""
    from bridge.stream_rates import LEAN

    px4 = px4_start(speed_factor=5.0)
    flight = fly(px4, tmp_path, str(WAYPOINTS_PLAN), "--stream-rates", "lean")
    _, msgs, a = check_flight(flight)
    [(asked_at, asked)] = [(p, d) for topic, _, p, d in msgs if topic == "/bridge/stream_rates"]
    assert asked["asked_hz"] == LEAN and set(asked["results"].values()) == {"ACCEPTED"}, asked
    late = [topic for topic, _, p, _ in msgs if p > asked_at
            and topic.removeprefix("/mavlink/in/") in LEAN]
    assert not late, sorted(set(late))
    assert a["link"]["stream_rates_asked"]["results"] == asked["results"]
    assert sum(topic == "/plan/mission" for topic, *_ in msgs) == 1
    mission = a["vehicle_mission"]
    assert (mission["source"], mission["items"], mission["end"]) == (str(WAYPOINTS_PLAN), 7,
                                                                     "land"), mission
    assert a["fence_margin_m"] > 1.0   # --fence-margin's default: the plan was checked


def upload_over_gcs_link(px4: Px4Sitl, plan: Path) -> tuple[int, int]:
    """Upload a QGC plan's mission and fence to PX4 as a ground station does, over its GCS
    link (udpout to 18570+N), and read both back; (mission items, fence items) stored."""
    from bridge.mission_transfer import FENCE, download
    from bridge.vehicle_link import VehicleLink
    from planner.qgc_files import read_waypoint_file
    from tools.mission_comparison import upload_file

    wf = read_waypoint_file(plan)
    gcs = VehicleLink(f"udpout:127.0.0.1:{18570 + px4.instance}", system_id=255,
                      component_id=190, target_system=px4.system_id)
    try:
        def heard() -> bool:
            gcs.heartbeat_if_due()   # PX4 answers a udpout peer once it has heard it
            return gcs.state.heartbeat_wall_s is not None

        gcs.wait_for(heard, 20.0, "PX4's heartbeat on its GCS link")
        upload_file(gcs, wf)
        mission, fence = download(gcs), download(gcs, FENCE)
    finally:
        gcs.close()
    def where(items) -> list[tuple[int, float | None, float | None]]:
        return [(i.command, *(None if math.isnan(x) else round(x, 6)
                              for x in (i.lat_deg, i.lon_deg))) for i in items]

    assert where(mission) == where(wf.items)   # a LAND "here" has no position: NaN
    return len(mission), len(fence)


def test_vehicle_mission_uploaded_over_mavlink_flies_on_px4_at_5x(px4_start, tmp_path):
    px4 = px4_start(speed_factor=5.0)
    n_items, n_fence = upload_over_gcs_link(px4, WAYPOINTS_PLAN)
    assert n_items >= 2 and n_fence >= 3
    flight = fly(px4, tmp_path, "--vehicle-mission")
    _, _, a = check_flight(flight)
    assert f"downloaded {n_items} mission items and {n_fence} fence items" in flight.stderr
    mission = a["vehicle_mission"]
    assert (mission["items"], mission["end"]) == (n_items, "land"), mission
    assert a["fence_margin_m"] > 1.0


def test_a_replanned_flight_on_px4(px4_start, tmp_path):
    """``--replan 10`` at 5x: the bridge measures a replan before arming and sets a rate
    the solver sustains, lowered in flight if replans come late (bridge.replanning), so
    most replans meet their deadline and are spliced in; PX4's own ULog (its analysis)
    agrees on the flight time."""
    speed_factor = 5.0
    px4 = px4_start(speed_factor=speed_factor)
    flight = fly(px4, tmp_path, "fast_2d", "--replan", "10",
                 timeout_s=120.0 + 100.0 / speed_factor)
    s, msgs, a = check_flight(flight, replanned=True)
    replanning = a["replanning"]
    assert s["replans"] > 0 and replanning["replans"] == s["replans"]
    said = [d["message"] for topic, _, _, d in msgs
            if topic == "/bridge/events" and "replan" in d["message"]]
    reasons = dict(list(replanning["failure_reasons"].items())[:5])
    assert replanning["accepted"] >= 0.5 * replanning["replans"], \
        (f"{replanning['accepted']} of {replanning['replans']} replans spliced in at "
         f"{speed_factor:g}x; failures (first 5): {reasons}; the bridge said: {said}")
    assert px4.stop() == 0   # its ULog closed
    ulog = analyze(px4.ulogs()[-1])
    assert ulog["format"] == "ulog" and ulog["complete"]
    assert abs(ulog["flight"]["flight_time_s"] - a["flight"]["flight_time_s"]) \
        < FLIGHT_TIME_TOLERANCE_S, (ulog["flight"]["flight_time_s"],
                                    a["flight"]["flight_time_s"])


# -- bad input ---------------------------------------------------------------------------


def test_no_vehicle_at_the_url_exits_4_naming_it(tmp_path):
    url = f"udpin:127.0.0.1:{free_udp_port()}"
    code, out, err = run_cli(["fly", "fast_2d", "--url", url, "--connect-timeout", "3",
                              "--log", str(tmp_path / "none.mcap")], timeout_s=60.0)
    assert code == 4, err[-3000:]
    assert "Traceback" not in err
    errors = [line for line in err.splitlines() if line.startswith("mintime fly: error:")]
    assert len(errors) == 1, err[-3000:]
    assert url in errors[0] and "within 3 s" in errors[0], errors


@pytest.mark.parametrize("pool", [tuple(range(1, 9)), tuple(range(40, 80))],
                         ids=["instance-1-8", "instance-40-79"])
def test_a_system_id_not_on_the_link_exits_4_naming_the_autopilot_heard(px4_start, tmp_path,
                                                                        pool):
    """``--instance N --system-id 99`` against PX4 instance N: no such vehicle, and the
    error names the autopilot that is there (N+1). Above instance 9 too: ``--instance N``
    must reach the instance it names (PX4 sends the onboard link of every instance above
    9 to 14549)."""
    px4 = px4_start(speed_factor=5.0, pool=pool, listen=pool[0] <= 9)
    log = tmp_path / "none.mcap"
    code, out, err = run_cli(["fly", "fast_2d", "--instance", str(px4.instance),
                              "--system-id", "99", "--connect-timeout", "3", "--log", str(log)],
                             timeout_s=60.0)
    errors = [line for line in err.splitlines() if line.startswith("mintime fly: error:")]
    assert code == 4 and len(errors) == 1, err[-3000:]
    assert "no heartbeat from system 99, component 1 within 3 s" in errors[0], errors
    heard = re.search(r"heard the autopilot of system ([\d, ]+) instead", errors[0])
    assert heard is not None, errors
    assert px4.system_id in {int(x) for x in heard.group(1).split(",")}, errors
    assert "Armed by external command" not in px4.console_text()
