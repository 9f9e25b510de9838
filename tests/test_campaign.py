"""`mintime campaign`: the spec's checks, a campaign on the embedded Dask
cluster and on a real `dask scheduler` with two `dask worker` processes, resuming,
the report in headless Chromium, and the exact reproduction of a flight."""

from __future__ import annotations

import csv
import json
import signal
import socket
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest
from browser import chromium, console_errors, needs_chromium, render

from bridge.sitl_process import free_udp_port
from tools.analysis.summary import analyze
from tools.campaign.spec import EXAMPLE, SpecError, load_spec, parse_spec

#: a short mission at a small quadrotor's limits: 6 s of plan, ~22 s of vehicle time with
#: the start-up, the climb and the landing (a second of wall time in lockstep)
HOP = """
[mission]
name = "hop"
model = "2d"
altitude_m = 2.5
nodes_per_segment = 40
[limits]
speed_min_m_s = 0.001
speed_max_m_s = 3.0
heading_rate_max_deg_s = 60.0
accel_max_m_s2 = 2.0
[[configurations]]
name = "q0"
x_m = 0.0
y_m = 0.0
heading_deg = 0.0
speed_m_s = 0.01
[[configurations]]
name = "q1"
x_m = 6.0
y_m = 3.0
heading_deg = 60.0
speed_m_s = 0.01
"""
#: two seeds, calm and a storm the vehicle cannot hold: the storm's flights never reach
#: the start pose and fail at the 40 s vehicle-time limit
SPEC = """
mission = "hop.toml"
seeds = [1, 2]
profiles = ["mocap"]
wind_ned_m_s = [[0, 0, 0], [-25, 0, 0]]
vehicle_time_limit_s = 40
"""
ROW_KEYS_COMPARED = ("flight_id", "seed", "profile", "wind_ned_m_s", "status", "error",
                     "planned_time_s", "flown_time_s", "tracking_rms_m", "tracking_max_m",
                     "estimation_rms_m", "waypoints_reached", "vehicle_s")


def _spec(tmp_path: Path, text: str = SPEC) -> Path:
    (tmp_path / "hop.toml").write_text(HOP)
    path = tmp_path / "spec.toml"
    path.write_text(text)
    return path


# -- the spec (no process) -----------------------------------------------------------------

def test_the_help_example_is_a_valid_spec():
    spec = parse_spec(tomllib.loads(EXAMPLE), Path("example.toml"))
    assert spec.size == 100 * 2 * 2 * 2 * 2 * 2 * 2 * 2
    cases = spec.cases()
    assert len({c.flight_id for c in cases}) == spec.size
    assert cases[0].seed == 1 and cases[-1].params == (("MT_K_PHI1", 1.5),)
    assert (cases[0].replan_hz, cases[-1].replan_hz) == (0.0, 10.0)
    assert (cases[0].airframe, cases[0].drag_ff) == ("iris", "off")
    assert (cases[-1].airframe, cases[-1].drag_ff) == ("px4_sih", "auto")
    assert dict(spec.stream_rates)["HIGHRES_IMU"] == 0.0   # "lean"


def test_stream_rates_are_asked_for_by_every_flight(tmp_path):
    """A spec as ``fly --stream-rates`` takes it, or a table; it changes the campaign's
    fingerprint (not its flight ids), and the reproduction command carries it."""
    from tools.campaign.report import repro_command

    text = 'mission = "fast_2d"\nseeds = [1, 2]\n'
    spec = load_spec(_spec(tmp_path, text + 'stream_rates = "lean,ATTITUDE=10"'))
    table = load_spec(_spec(tmp_path, text + 'stream_rates = { HIGHRES_IMU = 0, ATTITUDE = 10 }'))
    exact = load_spec(_spec(tmp_path, text + 'stream_rates = { ATTITUDE = 33.333333333333336 }'))
    assert exact.stream_rates == (("ATTITUDE", 100.0 / 3.0),)
    plain = load_spec(_spec(tmp_path, text))
    assert dict(spec.stream_rates)["ATTITUDE"] == 10.0 and len(spec.stream_rates) == 11
    assert table.stream_rates == (("HIGHRES_IMU", 0.0), ("ATTITUDE", 10.0))
    assert plain.stream_rates == () and len({plain.fingerprint(), spec.fingerprint(),
                                             table.fingerprint()}) == 3
    assert [c.flight_id for c in spec.cases()] == [c.flight_id for c in plain.cases()]
    row = spec.cases()[0].as_row()
    assert "--stream-rates HIGHRES_IMU=0,ALTITUDE=0," in repro_command(spec, row)
    assert "--stream-rates" not in repro_command(plain, row)


def test_airframes_and_drag_ff_choose_the_vehicle_and_the_compensation(tmp_path):
    """Each entry as ``mintime fly --drag-ff`` takes it (a number as its text); the
    defaults (iris, off) leave a campaign's flight ids and fingerprint as they were."""
    spec = load_spec(_spec(tmp_path, 'mission = "fast_2d"\nseeds = [1, 2]\n'
                                     'airframes = ["px4_sih", "iris"]\n'
                                     'drag_ff = ["off", "AUTO", 0.9, 1]'))
    assert spec.size == 2 * 2 * 4
    assert spec.airframes == ("px4_sih", "iris") and spec.drag_ff == ("off", "auto", "0.9", "1")
    cases = spec.cases()
    assert [(c.airframe, c.drag_ff, c.seed) for c in cases[:3]] == [
        ("px4_sih", "off", 1), ("px4_sih", "off", 2), ("px4_sih", "auto", 1)]
    assert cases[-1].as_row()["airframe"] == "iris" and cases[-1].as_row()["drag_ff"] == "1"
    plain = load_spec(_spec(tmp_path, 'mission = "fast_2d"\nseeds = [1, 2]'))
    same = load_spec(_spec(tmp_path, 'mission = "fast_2d"\nseeds = [1, 2]\n'
                                     'airframes = ["iris"]\ndrag_ff = ["off"]'))
    assert plain.fingerprint() == same.fingerprint() != spec.fingerprint()
    assert [c.flight_id for c in plain.cases()] == [c.flight_id for c in same.cases()]


def test_weather_lists_wind_and_gust_pairs(tmp_path):
    spec = load_spec(_spec(tmp_path, 'mission = "fast_2d"\nseeds = [1, 2]\nweather = ['
                           '{ wind_ned_m_s = [0, 0, 0] }, { wind_ned_m_s = [2, 0, 0] }, '
                           '{ wind_ned_m_s = [2, 0, 0], gust_std_m_s = 0.5 }]'))
    assert spec.size == 6
    assert [(c.wind_ned_m_s, c.gust_std_m_s) for c in spec.cases()[::2]] == [
        ((0.0, 0.0, 0.0), 0.0), ((2.0, 0.0, 0.0), 0.0), ((2.0, 0.0, 0.0), 0.5)]


@pytest.mark.parametrize("text, key", [
    ('mission = "fast_2d"\nseed = [1]', "seed: unknown key"),
    ('seeds = [1]', "mission: required"),
    ('mission = "fast_2d"\nseeds = []', "seeds"),
    ('mission = "fast_2d"\nseeds = { from = 1 }', "seeds"),
    ('mission = "fast_2d"\nseeds = [1, 1]', "seeds: a seed is listed twice"),
    ('mission = "fast_2d"\nprofiles = ["lidar"]', "profiles: unknown sensor profile"),
    ('mission = "fast_2d"\nwind_ned_m_s = [[1, 2]]', "wind_ned_m_s"),
    ('mission = "fast_2d"\nwind_ned_m_s = [[nan, 0, 0]]', "wind_ned_m_s"),
    ('mission = "fast_2d"\nwind_ned_m_s = []', "wind_ned_m_s: must not be empty"),
    ('mission = "fast_2d"\ngust_std_m_s = [-1]', "gust_std_m_s"),
    ('mission = "fast_2d"\nparams = [{ NO_SUCH = 1 }]', "unknown parameter NO_SUCH"),
    ('mission = "fast_2d"\nparams = [{ MT_K_PHI1 = 1e9 }]', "MT_K_PHI1"),
    ('mission = "fast_2d"\nmethod = "fast"', "method"),
    ('mission = "fast_2d"\nreplan_hz = [0, 0.01]', "replan_hz: a rate is 0"),
    ('mission = "fast_2d"\nreplan_hz = [500]', "replan_hz: must be in"),
    ('mission = "fast_2d"\nreplan_hz = []', "replan_hz: must not be empty"),
    ('mission = "fast_2d"\nweather = [{ wind_ned_m_s = [2, 0, 0] }]\ngust_std_m_s = [0.5]',
     "gust_std_m_s: give either weather"),
    ('mission = "fast_2d"\nweather = [{ wind = [2, 0, 0] }]', "weather: each entry"),
    ('mission = "fast_2d"\nairframes = ["x500"]', "airframes: unknown airframe 'x500' "
                                                   "(known: iris, px4_sih)"),
    ('mission = "fast_2d"\nairframes = "iris"', "airframes: must be a list"),
    ('mission = "fast_2d"\nairframes = []', "airframes: must not be empty"),
    ('mission = "fast_2d"\nairframes = ["iris", "iris"]',
     "airframes: the airframe 'iris' is listed twice"),
    ('mission = "fast_2d"\ndrag_ff = ["on"]', "drag_ff: each entry is off, auto or a drag"),
    ('mission = "fast_2d"\ndrag_ff = [9]', "drag_ff: each entry is off, auto or a drag in 0..5"),
    ('mission = "fast_2d"\ndrag_ff = [-0.5]', "drag_ff: each entry"),
    ('mission = "fast_2d"\ndrag_ff = [true]', "drag_ff: each entry"),
    ('mission = "fast_2d"\ndrag_ff = "auto"', "drag_ff: must be a list"),
    ('mission = "fast_2d"\ndrag_ff = ["auto", "Auto"]', "drag_ff: an entry is listed twice"),
    ('mission = "fast_2d"\nstream_rates = "HIGHRES_IMU=fast"',
     "stream_rates: stream rate 'HIGHRES_IMU=fast'"),
    ('mission = "fast_2d"\nstream_rates = { NOPE = 1 }', "stream_rates: stream rate 'NOPE=1'"),
    ('mission = "fast_2d"\nstream_rates = { ATTITUDE = "10" }', "stream_rates: each rate"),
    ('mission = "fast_2d"\nstream_rates = 5', "stream_rates: a spec such as"),
    ('mission = "fast_2d"\nseeds = [1', "not valid TOML"),
    ('mission = "no_such_mission"', "mission: "),
    ('mission = "missing.toml"', "mission: "),
])
def test_a_bad_spec_gets_one_line_naming_the_key(tmp_path, text, key):
    with pytest.raises(SpecError) as err:
        load_spec(_spec(tmp_path, text))
    assert key in str(err.value) and "\n" not in str(err.value)


def test_a_bad_spec_exits_2_before_any_flight(tmp_path, capsys):
    from tools.cli import main

    code = main(["campaign", str(_spec(tmp_path, 'mission = "fast_2d"\nseeds = []')),
                 "--out", str(tmp_path / "out")])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "seeds" in err[0]
    assert not (tmp_path / "out" / "results").exists()


def test_a_campaign_flight_flies_its_airframe_and_drag_ff_and_records_them(tmp_path):
    """One flight as a worker runs it (``fly_case``, in this process): the PX4-like
    vehicle with the drag feed-forward on; the row says which, and what was identified
    and flown (its c/m, 1 /s)."""
    from planner import load_mission, plan_mission
    from tools.campaign.flight import fly_case
    from tools.campaign.results import COLUMNS

    spec = load_spec(_spec(tmp_path, 'mission = "hop.toml"\nairframes = ["px4_sih"]\n'
                                     'drag_ff = ["auto"]'))
    [case] = spec.cases()
    traj = plan_mission(load_mission(spec.mission_ref)).trajectory
    row = fly_case(case, traj, "hop", None, keep_log=True)
    assert row["status"] == "ok", row["error"]
    assert (row["airframe"], row["drag_ff"]) == ("px4_sih", "auto")
    assert row["drag_identified_per_s"] == pytest.approx(1.0, rel=0.05)
    assert row["drag_feed_forward_per_s"] == pytest.approx(1.0, rel=0.05)
    assert {"airframe", "drag_ff", "drag_identified_per_s", "drag_feed_forward_per_s"} \
        <= set(COLUMNS)
    log = tmp_path / "flight.mcap"
    log.write_bytes(row["log_bytes"])
    assert analyze(log).result["vehicle_response"]["mode"] == "auto"


def test_the_summary_sets_the_vehicles_side_by_side():
    from tools.campaign.results import summarise, text_table

    def row(k, drag_ff, rms, reached):
        return {"flight_id": f"f{k:06d}", "seed": k, "profile": "mocap", "status": "ok",
                "airframe": "px4_sih", "drag_ff": drag_ff, "tracking_rms_m": rms,
                "waypoints": 5, "waypoints_reached": reached, "max_miss_m": rms / 2,
                "drag_identified_per_s": 1.0}

    rows = [row(0, "off", 1.1, 0), row(1, "off", 1.2, 1), row(2, "auto", 0.25, 5)]
    summary = summarise(rows, 3)
    off, auto = summary["by_vehicle"]
    assert (off["drag_ff"], off["flights"], off["all_waypoints_reached"]) == ("off", 2, 0)
    assert off["tracking_rms_m"] == {"median": pytest.approx(1.15), "max": 1.2}
    assert (auto["drag_ff"], auto["all_waypoints_reached"]) == ("auto", 1)
    table = text_table(summary)
    assert "px4_sih    off" in table and "px4_sih    auto" in table
    assert "airframe" not in text_table(summarise(rows[:2], 2))   # one vehicle: no table


# -- campaigns (processes: Dask workers) -----------------------------------------------------

def _campaign(spec: Path, out: Path, *extra: str, timeout: float = 400):
    return subprocess.run([sys.executable, "-m", "tools.cli", "campaign", str(spec), "--out",
                           str(out), "--json", *extra], capture_output=True, text=True,
                          timeout=timeout)


def _rows(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "flights.jsonl").read_text().splitlines()]


@pytest.fixture(scope="module")
def embedded(tmp_path_factory):
    """The campaign on the embedded cluster (2 workers), logs kept."""
    tmp = tmp_path_factory.mktemp("campaign")
    spec, out = _spec(tmp), tmp / "out"
    proc = _campaign(spec, out, "--workers", "2", "--keep-logs")
    assert proc.returncode == 0, proc.stderr[-3000:]
    return spec, out, json.loads(proc.stdout), proc.stderr


@pytest.mark.slow
def test_a_campaign_records_every_flight_and_goes_on_past_failures(embedded):
    _spec_path, out, summary, stderr = embedded
    rows = _rows(out)
    assert [r["flight_id"] for r in rows] == ["f000000", "f000001", "f000002", "f000003"]
    calm, storm = rows[:2], rows[2:]
    assert all(r["status"] == "ok" and r["waypoints_reached"] == r["waypoints"] == 1
               for r in calm)
    assert all(r["status"] == "failed" and "vehicle-time limit" in r["error"] for r in storm)
    assert summary["ok"] == 2 and summary["failed"] == 2 and summary["error"] == 0
    worst = summary["figures"]["tracking_max_m"]
    assert worst["max"] == max(r["tracking_max_m"] for r in calm)
    # every figure of a row is mintime analyze's on that flight's kept log
    for r in calm:
        a = analyze(out / r["log"]).result
        for key in ("tracking_rms_m", "tracking_max_m", "estimation_rms_m", "flown_time_s"):
            assert r[key] == a[key], key
    for r in storm:   # a failed flight's log is kept, whatever --keep-logs says
        assert (out / r["log"]).stat().st_size > 0
    with open(out / "flights.csv", newline="") as f:
        table = list(csv.DictReader(f))
    assert [t["status"] for t in table] == ["ok", "ok", "failed", "failed"]
    assert table[2]["wind_ned_m_s"] == "-25,0,0"
    assert "4/4 flights" in stderr


@pytest.mark.slow
def test_a_finished_campaign_run_again_flies_nothing(embedded):
    spec, out, summary, _ = embedded
    before = _rows(out)
    # No cluster is asked for: pointed at a scheduler that is not there (a TCP port just
    # closed), a campaign that had to fly would fail to connect; this one succeeds.
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        nobody = probe.getsockname()[1]
    proc = _campaign(spec, out, "--scheduler", f"tcp://127.0.0.1:{nobody}")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "resuming: 4 of 4 flights already done" in proc.stderr
    assert _rows(out) == before and json.loads(proc.stdout) == summary


@pytest.mark.slow
def test_a_campaign_stopped_with_ctrl_c_resumes_where_it_stopped(tmp_path):
    spec = _spec(tmp_path, SPEC.replace("seeds = [1, 2]", "seeds = [1, 2, 3]")
                 .replace('[[0, 0, 0], [-25, 0, 0]]', '[[0, 0, 0]]'))
    out = tmp_path / "out"
    # Started with SIGINT ignored, as a shell's background job is (and CI's suite, once):
    # the campaign takes Ctrl-C all the same.
    proc = subprocess.Popen([sys.executable, "-m", "tools.cli", "campaign", str(spec),
                             "--out", str(out), "--workers", "1"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    try:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and not list((out / "results").glob("*.json")):
            time.sleep(0.2)   # polling the folder the campaign writes (bounded)
        assert list((out / "results").glob("*.json")), "no flight finished"
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=10)
    assert proc.returncode == 130, err[-3000:]
    assert "run the same command to resume" in err
    done = {p.stem for p in (out / "results").glob("*.json")}
    assert 1 <= len(done) < 3
    again = _campaign(spec, out, "--workers", "1")
    assert again.returncode == 0, again.stderr[-3000:]
    assert f"resuming: {len(done)} of 3 flights already done" in again.stderr
    assert [r["status"] for r in _rows(out)] == ["ok", "ok", "ok"]


@pytest.mark.slow
def test_the_same_campaign_on_a_dask_scheduler_and_two_workers(embedded, tmp_path):
    spec, _out, _, _ = embedded
    port = free_udp_port()   # a port free a moment ago (TCP and UDP share the range)
    address = f"tcp://127.0.0.1:{port}"
    dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    procs = [subprocess.Popen([*dask, "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard"], stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE, text=True)]
    try:
        for _ in range(2):
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads",
                 "1", "--nworkers", "1", "--host", "127.0.0.1", "--no-dashboard"],
                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True))
        proc = _campaign(spec, tmp_path / "out", "--scheduler", address)
        assert proc.returncode == 0, proc.stderr[-3000:]
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.communicate(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.communicate(timeout=10)
    remote = _rows(tmp_path / "out")
    local = _rows(_out)
    assert [{k: r[k] for k in ROW_KEYS_COMPARED} for r in remote] == \
        [{k: r[k] for k in ROW_KEYS_COMPARED} for r in local]


@pytest.mark.slow
def test_a_scheduler_that_does_not_answer_is_one_line_and_exit_2(tmp_path):
    # The default timeout, as a user meets it; the address is tried before the plan is
    # made (a plan of seconds would otherwise come first).
    proc = _campaign(_spec(tmp_path), tmp_path / "out", "--scheduler",
                     f"tcp://127.0.0.1:{free_udp_port()}", timeout=120)
    assert proc.returncode == 2, proc.stderr[-3000:]
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "does not answer within 5 s" in lines[0], lines


@pytest.mark.slow
def test_the_worst_flight_is_reproduced_exactly_by_its_command(embedded, tmp_path):
    spec_path, out, summary, _ = embedded
    from tools.campaign.report import repro_command

    spec = load_spec(spec_path)
    row = next(r for r in _rows(out) if r["flight_id"] ==
               summary["figures"]["tracking_max_m"]["worst_flight"])
    command = repro_command(spec, row)
    html = (out / "report.html").read_text()
    assert command.replace("'", "&#x27;") in html or command in html
    args = command.split()[1:]   # without "mintime": run it through the module
    proc = subprocess.run([sys.executable, "-m", "tools.cli", *args, "--out", str(tmp_path),
                           "--json"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    again = json.loads(proc.stdout)
    assert again["tracking_max_m"] == row["tracking_max_m"]
    assert again["tracking_rms_m"] == row["tracking_rms_m"]


@pytest.mark.slow
@needs_chromium
def test_the_campaign_report_renders_in_headless_chromium(embedded, tmp_path):
    _spec_path, out, _, _ = embedded
    browser = chromium()
    assert browser, "MINTIME_REQUIRE_BROWSER is set but no Chromium is installed"
    html = (out / "report.html").read_text()
    assert html.count("data:image/png;base64,") == 4
    assert "<script" not in html and "src='http" not in html
    _, stderr, shot = render(browser, out / "report.html", tmp_path)
    assert console_errors(stderr) == [], stderr[-2000:]
    assert shot.stat().st_size > 10_000
