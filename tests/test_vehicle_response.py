"""The drag the vehicle's autopilot leaves to its feedback, identified from what it sends
(bridge/vehicle_response.py): attitude and velocity, as PX4 streams them."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bridge.exit_codes import ExitCode
from bridge.vehicle_response import (
    FADE_S,
    MIN_SAMPLES,
    DragIdentifier,
    drag_compensation,
)

G = 9.80665


def _quaternion_with_body_z(zb: np.ndarray, yaw: float) -> tuple[float, float, float, float]:
    """A unit quaternion (w, x, y, z) whose body z axis (NED) is ``zb``, heading ``yaw``."""
    zb = zb / np.linalg.norm(zb)
    xc = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    yb = np.cross(zb, xc)
    yb /= np.linalg.norm(yb)
    xb = np.cross(yb, zb)
    r = np.column_stack([xb, yb, zb])
    w = math.sqrt(max(0.0, 1.0 + r[0, 0] + r[1, 1] + r[2, 2])) / 2.0
    return (w, (r[2, 1] - r[1, 2]) / (4 * w), (r[0, 2] - r[2, 0]) / (4 * w),
            (r[1, 0] - r[0, 1]) / (4 * w))


def _fly(drag_per_s: float, wind_ne=(0.0, 0.0), seconds: float = 20.0, rng=None):
    """A point mass in NED flying circles and straights at up to 3 m/s, its thrust
    pushing against drag ``c (v - wind)``: (t, velocity, quaternion) at 50 Hz, the
    velocity with the noise of an estimate (2 cm/s)."""
    rng = rng or np.random.default_rng(1)
    t = np.arange(0.0, seconds, 0.02)
    speed = np.minimum(3.0, 1.5 * t)
    heading = 0.6 * np.sin(0.4 * t) + 0.3 * t
    v = np.column_stack([speed * np.cos(heading), speed * np.sin(heading), 0.1 * np.sin(t)])
    a = np.gradient(v, t, axis=0)
    wind = np.array([*wind_ne, 0.0])
    f = a + drag_per_s * (v - wind) - np.array([0.0, 0.0, G])   # specific force of thrust
    out = []
    for k in range(len(t)):
        zb = -f[k] / np.linalg.norm(f[k])
        out.append((t[k], tuple(v[k] + rng.normal(0.0, 0.02, 3)),
                    _quaternion_with_body_z(zb, heading[k])))
    return out


def _identify(samples) -> DragIdentifier:
    ident = DragIdentifier()
    for t, vel, q in samples:
        ident.attitude(t, q)
        ident.velocity(t, vel)
    return ident


@pytest.mark.parametrize("drag", [0.0, 0.3, 1.0, 2.0])
def test_the_drag_is_identified_from_attitude_and_velocity(drag):
    fit = _identify(_fly(drag)).fit()
    assert fit.usable, fit
    assert fit.c_per_s == pytest.approx(drag, abs=0.03), fit
    assert fit.stderr_per_s < 0.03


def test_a_steady_wind_is_no_drag():
    """A steady wind pushes as a constant (held by the autopilot's integrator), not in
    proportion to the vehicle's velocity: the fit's constant takes it."""
    fit = _identify(_fly(1.0, wind_ne=(2.0, -1.0))).fit()
    assert fit.c_per_s == pytest.approx(1.0, abs=0.03), fit


def test_a_vehicle_at_rest_says_nothing_of_its_drag():
    rest = [(t, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)) for t in np.arange(0.0, 10.0, 0.02)]
    ident = _identify(rest)
    assert ident.samples == 0 and not ident.fit().usable


def test_the_feed_forward_fades_in_once_identified_and_off_adds_nothing():
    comp = drag_compensation("auto")
    acc, vel = (0.5, 0.0, 0.0), (3.0, 1.0, 0.0)
    assert comp.acceleration(0.0, acc, vel) is None          # nothing identified yet
    for t, v, q in _fly(1.0):
        comp.identifier.attitude(t, q)
        comp.identifier.velocity(t, v)
    assert comp.identifier.samples >= MIN_SAMPLES
    assert comp.update(20.0) is True and comp.update(20.5) is False   # said once
    half = comp.acceleration(20.0 + FADE_S / 2, acc, vel)
    full = comp.acceleration(20.0 + FADE_S, acc, vel)
    k = comp.gain_per_s
    assert half == pytest.approx((0.5 + 0.5 * k * 3.0, 0.5 * k * 1.0, 0.0))
    assert full == pytest.approx((0.5 + k * 3.0, k * 1.0, 0.0))
    off = drag_compensation("off")
    off.identifier = comp.identifier
    off.update(20.0)
    assert off.fit.usable and off.acceleration(25.0, acc, vel) is None
    assert off.summary(0.0, "the plan flown")["feed_forward_per_s"] == 0.0
    fixed = drag_compensation("0.8")
    assert fixed.acceleration(0.0, acc, vel) == pytest.approx((0.5 + 2.4, 0.8, 0.0))


@pytest.mark.parametrize("bad", ["fast", "-1", "nan", "9"])
def test_a_bad_drag_ff_is_refused(bad):
    with pytest.raises(ValueError, match="--drag-ff"):
        drag_compensation(bad)


@pytest.mark.slow
def test_a_lockstep_flight_identifies_the_drag_before_the_plan_and_flies_it(tmp_path):
    """``--drag-ff auto`` on our vehicle: the manoeuvre before the plan finds the
    airframe's drag (its c/m), the plan is flown with it, the log says what was found,
    ``mintime analyze`` shows it, and the tracking stays that of our vehicle (<= 10 cm
    RMS on fast_2d). The default identifies from the plan's motion and adds nothing."""
    from bridge.fly_config import FlyConfig, ResponseConfig
    from planner import load_mission, plan_mission
    from sim.airframe import airframe
    from tools.analysis.summary import analyze
    from tools.lockstep import LockstepVehicle, fly_lockstep

    traj = plan_mission(load_mission("fast_2d")).trajectory
    af = airframe("iris")
    drag = af.drag_n_per_m_s / af.mass_kg
    results = {}
    for mode in ("auto", "off"):
        log = tmp_path / f"{mode}.mcap"
        result = fly_lockstep(traj, log, LockstepVehicle(),
                              FlyConfig(response=ResponseConfig(drag_ff=mode)),
                              mission_name="fast_2d")
        assert result.message == "flight complete", result.message
        results[mode] = analyze(log).result
    auto, off = results["auto"], results["off"]
    assert auto["vehicle_response"]["mode"] == "auto"
    assert auto["drag_identified_per_s"] == pytest.approx(drag, rel=0.15)
    assert auto["drag_feed_forward_per_s"] == pytest.approx(auto["drag_identified_per_s"],
                                                            rel=0.15)
    assert auto["vehicle_response"]["identified_plan_s"] < 0.0   # known before the plan
    assert auto["tracking_rms_m"] <= 0.10, auto["tracking_rms_m"]
    assert off["drag_feed_forward_per_s"] == 0.0 and off["vehicle_response"]["mode"] == "off"
    assert off["drag_identified_per_s"] == pytest.approx(drag, rel=0.25)
    events = [e["text"] for e in auto["timeline"] if e.get("kind") != "mode"]
    assert any("identifying the vehicle's drag" in e for e in events), events
    assert not any("identifying" in e["text"] for e in off["timeline"])


def test_the_plan_acceleration_is_scaled_by_the_autopilots_damping_of_it():
    """A velocity loop that subtracts D times the measured acceleration (PX4's
    MPC_XY_VEL_D_ACC) flies a feed-forward a as a/(1 + D): the setpoints carry (1 + D) a
    horizontally, with the drag on top; a gain the vehicle does not report, or one out
    of 0..2, leaves the plan's acceleration as it is; "off" adds nothing at all."""
    acc, vel = (0.5, -1.0, 0.3), (3.0, 1.0, 0.0)
    fixed = drag_compensation("1.0")
    fixed.damping(0.2)
    assert fixed.accel_gain == pytest.approx(1.2)
    assert fixed.acceleration(0.0, acc, vel) == pytest.approx((0.6 + 3.0, -1.2 + 1.0, 0.3))
    assert fixed.summary(0.0, "the plan flown")["accel_gain"] == pytest.approx(1.2)
    auto = drag_compensation("auto")     # drag not identified yet: the scale alone
    auto.damping(0.2)
    assert auto.acceleration(0.0, acc, vel) == pytest.approx((0.6, -1.2, 0.3))
    for unknown in (None, float("nan"), -0.1, 3.0):
        c = drag_compensation("auto")
        c.damping(unknown)
        assert c.accel_gain == 1.0 and c.acceleration(0.0, acc, vel) is None
    off = drag_compensation("off")
    off.damping(0.2)
    assert off.acceleration(0.0, acc, vel) is None
    assert off.summary(0.0, "the plan flown")["accel_gain"] == 1.0


@pytest.mark.slow
def test_a_plan_the_vehicle_cannot_fly_against_its_drag_is_refused_before_arming(tmp_path):
    """The tilt a plan needs is that of its acceleration and of the drag at its speed:
    fast_2d (3 m/s) needs 20.6 deg on its own; with a drag of 3 /s given, 9 m/s2 more
    at cruise, far past our vehicle's tilt limit: refused before arming, saying why."""
    from bridge.fly_config import FlyConfig, ResponseConfig
    from planner import load_mission, plan_mission
    from tools.lockstep import LockstepVehicle, fly_lockstep

    traj = plan_mission(load_mission("fast_2d")).trajectory
    result = fly_lockstep(traj, tmp_path / "refused.mcap", LockstepVehicle(),
                          FlyConfig(response=ResponseConfig(drag_ff="3")), mission_name="fast_2d")
    assert result.code == ExitCode.REFUSED, result.message
    assert "with its drag of 3.00 /s" in result.message and "deg of tilt" in result.message
    assert result.phase == "pre-flight checks"
