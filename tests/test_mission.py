"""Mission files: the shipped ones parse; broken ones fail with a message naming the place."""

import math
import subprocess
import sys

import pytest

from planner import InfeasibleMissionError, MissionError, load_mission, parse_mission
from planner.feasibility import check_feasible

GOOD_2D = """
[mission]
name = "t"
model = "2d"
nodes_per_segment = 20
[[configurations]]
x_m = 0.0
y_m = 0.0
heading_deg = 0.0
speed_m_s = 0.05
[[configurations]]
name = "goal"
x_m = 5.0
y_m = 0.0
heading_deg = 0.0
speed_m_s = 0.05
"""


def test_shipped_missions_parse():
    m2 = load_mission("paper_2d")
    assert m2.dim == 2 and len(m2.configurations) == 6 and m2.nodes_per_segment == 84
    assert math.isclose(m2.configurations[1].heading_rad, math.pi / 2)
    m3 = load_mission("paper_3d_v02")
    assert m3.dim == 3 and len(m3.configurations) == 13 and m3.nodes_per_segment == 70
    # Headings are never wrapped: Table III turns through 1080 deg.
    assert math.isclose(math.degrees(m3.configurations[-1].heading_rad), 1080.0)
    check_feasible(m2)
    check_feasible(m3)


def test_table_iii_as_printed_is_rejected_naming_q1_and_v():
    mission = load_mission("paper_3d")
    with pytest.raises(InfeasibleMissionError) as err:
        check_feasible(mission)
    text = str(err.value)
    assert "q1: speed V = 1 m/s" in text and "speed_max_m_s = 0.2" in text
    assert "q0" not in text  # q0 asks 0.01 m/s, which is fine


@pytest.mark.parametrize("edit, expected", [
    (lambda t: t.replace('model = "2d"', 'model = "2d"\nbogus = 1'),
     "[mission]: unknown key(s) 'bogus'"),
    (lambda t: t.replace("x_m = 5.0", "x_m = nan"), "configurations[1] (goal): x_m must be"
                                                    " finite, got nan"),
    (lambda t: t.replace("x_m = 5.0", "x_m = inf"), "x_m must be finite"),
    (lambda t: t.replace("x_m = 5.0", 'x_m = "five"'), "x_m must be a number, got 'five'"),
    (lambda t: t.replace("speed_m_s = 0.05\n[[", "[["), "configurations[0] (q0): missing "
                                                        "required key 'speed_m_s'"),
    (lambda t: t.replace("y_m = 0.0\nheading_deg = 0.0\nspeed_m_s = 0.05\n[[",
                         "y_m = 0.0\nz_m = 1.0\nheading_deg = 0.0\nspeed_m_s = 0.05\n[["),
     "unknown key(s) 'z_m'"),
    (lambda t: t.replace('model = "2d"', 'model = "4d"'), 'model must be "2d" or "3d"'),
    (lambda t: t.replace("nodes_per_segment = 20", "nodes_per_segment = 2"),
     "nodes_per_segment must be an integer in 3..5000"),
    (lambda t: t.replace("x_m = 5.0", "x_m = = 5.0"), "not valid TOML"),
    (lambda t: t.replace('name = "goal"', 'name = "q0"'), "duplicate configuration name"),
    (lambda t: t + "[limits]\nspeed_max_m_s = -1.0\n", "[limits]: limit speed_max_m_s must be"),
    (lambda t: t + "[limits]\nspeed_max = 1.0\n", "[limits]: unknown key(s) 'speed_max'"),
    (lambda t: t.split("[[configurations]]\nname")[0], "need at least two [[configurations]]"),
])
def test_broken_missions_name_the_place(edit, expected):
    with pytest.raises(MissionError) as err:
        parse_mission(edit(GOOD_2D), "broken.toml")
    assert str(err.value).startswith("broken.toml: ")
    assert expected in str(err.value)


def test_limits_override_table_i():
    m = parse_mission(GOOD_2D + "[limits]\nspeed_max_m_s = 0.5\nheading_rate_max_deg_s = 20\n")
    assert m.limits.speed_max_m_s == 0.5
    assert math.isclose(m.limits.heading_rate_max_rad_s, math.radians(20))
    assert math.isclose(m.limits.accel_max_m_s2, 0.01)  # untouched: Table I


def test_unreadable_and_non_utf8_files(tmp_path):
    with pytest.raises(MissionError, match="cannot read mission file"):
        load_mission(tmp_path / "missing.toml")
    binary = tmp_path / "bin.toml"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(MissionError, match="not UTF-8"):
        load_mission(binary)
    with pytest.raises(MissionError, match="no shipped mission 'nope'"):
        load_mission("nope")


@pytest.mark.parametrize("content, expected", [
    ("[mission\nname=1", "not valid TOML"),
    (GOOD_2D.replace("x_m = 5.0", "x_m = nan"), "x_m must be finite"),
])
@pytest.mark.slow
def test_cli_reports_bad_files_without_traceback(tmp_path, content, expected):
    path = tmp_path / "bad.toml"
    path.write_text(content)
    proc = subprocess.run([sys.executable, "-m", "tools.cli", "plan", str(path)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert expected in proc.stderr
    assert "Traceback" not in proc.stderr


@pytest.mark.slow
def test_cli_rejects_table_iii_as_printed():
    proc = subprocess.run([sys.executable, "-m", "tools.cli", "plan", "paper_3d"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "q1: speed V = 1 m/s is above the limit speed_max_m_s = 0.2 m/s" in proc.stderr
    assert "Traceback" not in proc.stderr
