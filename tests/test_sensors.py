"""Sensor models: registry, determinism, exact rates, noise statistics, geometry, delay, bias walk.

The truth here is simple and analytic (at rest, tilted, in uniform acceleration); the
noise statistics subtract the true biases the suite exposes, so they test the white
noise alone.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from sim.attitude import mat_t_vec, rotation_from_euler
from sim.sensors import (
    PARAMETER_UNITS,
    PROFILES,
    BaroSample,
    ImuSample,
    MagSample,
    PositionFix,
    SensorSuite,
    profile,
)
from sim.truth import GRAVITY_M_S2, KinematicTruth

LEVEL = rotation_from_euler(0.0, 0.0, 0.0)


def at_rest(t: float, rotation=LEVEL, pos=(1.0, 2.0, -3.0)) -> KinematicTruth:
    return KinematicTruth(t_s=t, pos_ned_m=pos, vel_ned_m_s=(0.0, 0.0, 0.0),
                          acc_ned_m_s2=(0.0, 0.0, 0.0), rotation=rotation,
                          omega_body_rad_s=(0.0, 0.0, 0.0))


def accelerating(t: float) -> KinematicTruth:
    """Uniform acceleration (0.5, -0.3, 0.2) m/s² from (1, 2, -3) m at rest at t = 0."""
    a = (0.5, -0.3, 0.2)
    return KinematicTruth(t_s=t, pos_ned_m=tuple(p + 0.5 * ai * t * t
                                                 for p, ai in zip((1.0, 2.0, -3.0), a,
                                                                  strict=True)),
                          vel_ned_m_s=tuple(ai * t for ai in a), acc_ned_m_s2=a,
                          rotation=LEVEL, omega_body_rad_s=(0.0, 0.0, 0.0))


def noiseless(name: str):
    """The profile ``name`` with every noise, bias and drift set to zero."""
    p = profile(name)
    return dataclasses.replace(
        p, gyro_noise_rad_s_rt_hz=0.0, gyro_bias_rw_rad_s2_rt_hz=0.0,
        gyro_turn_on_bias_rad_s=0.0, accel_noise_m_s2_rt_hz=0.0, accel_bias_rw_m_s3_rt_hz=0.0,
        accel_turn_on_bias_m_s2=0.0, pos_std_h_m=0.0, pos_std_v_m=0.0,
        vel_std_m_s=None if p.vel_std_m_s is None else 0.0, baro_std_m=0.0, mag_std_gauss=0.0)


def stream(prof, seed: int, truth, duration_s: float, rate_hz: int = 500):
    suite = SensorSuite(prof, np.random.default_rng(seed))
    out = []
    for n in range(round(duration_s * rate_hz)):
        out.extend(suite.step(truth(n / rate_hz)))
    return out


# ------------------------------------------------------------------------------------------
# Registry


def test_registry_and_parameters():
    assert set(PROFILES) == {"gnss", "mocap"}
    assert profile("gnss").pos_delay_s == pytest.approx(0.1)
    assert profile("mocap").vel_std_m_s is None
    with pytest.raises(ValueError, match="gnss, mocap"):
        profile("rtk")
    with pytest.raises(ValueError, match="known profiles"):
        SensorSuite("rtk", np.random.default_rng(0))
    for p in PROFILES.values():
        params = p.parameters()
        assert set(params) == set(PARAMETER_UNITS)
        assert all(len(k) <= 16 and isinstance(v, float) for k, v in params.items())
    g = PROFILES["gnss"].parameters()
    assert g["SIM_GYR_NOISE"] == 3.39e-4 and g["SIM_ACC_RW"] == 6e-3
    assert g["SIM_POS_DELAY"] == 0.1 and PROFILES["mocap"].parameters()["SIM_VEL_NOISE"] == 0.0


# ------------------------------------------------------------------------------------------
# Determinism and rates


@pytest.mark.parametrize("name", ["gnss", "mocap"])
def test_same_seed_same_stream_different_seed_different(name):
    a = stream(name, 7, accelerating, 3.0)
    b = stream(name, 7, accelerating, 3.0)
    c = stream(name, 8, accelerating, 3.0)
    assert a == b  # bit for bit: frozen dataclasses of floats compare exactly
    assert len(a) == len(c) and a != c


@pytest.mark.parametrize("name, physics_hz", [("gnss", 500), ("mocap", 500), ("mocap", 1000),
                                              ("gnss", 400)])
def test_rates_are_exact(name, physics_hz):
    """Over 10 s each sensor gives exactly rate x 10 samples, at any physics rate >= its rate.

    At 400 Hz (not a multiple of the 250 Hz IMU) the count is still exact: each sample
    comes at the first step at or after its instant.
    """
    p = profile(name)
    ms = [m for m in stream(name, 1, at_rest, 10.6, physics_hz) if 0.5 <= m.t_s < 10.5 - 1e-9]
    counts = {k: sum(type(m) is k for m in ms)
              for k in (ImuSample, PositionFix, BaroSample, MagSample)}
    assert counts == {ImuSample: round(10 * p.imu_rate_hz),
                      PositionFix: round(10 * p.pos_rate_hz),
                      BaroSample: round(10 * p.baro_rate_hz),
                      MagSample: round(10 * p.mag_rate_hz)}
    if physics_hz % 250 == 0:
        imu_t = [m.t_s for m in ms if type(m) is ImuSample]
        assert np.allclose(np.diff(imu_t), 1.0 / p.imu_rate_hz, rtol=0, atol=1e-12)


def test_measurements_come_imu_first():
    suite = SensorSuite("mocap", np.random.default_rng(0))
    ms = suite.step(at_rest(0.0))
    assert [type(m) for m in ms] == [ImuSample, PositionFix, BaroSample, MagSample]


# ------------------------------------------------------------------------------------------
# Noise statistics


def _residual_stats(name: str, duration_s: float = 60.0):
    """White-noise residuals (measurement - truth - true bias) of a suite at rest."""
    p = profile(name)
    suite = SensorSuite(p, np.random.default_rng(3))
    rot = rotation_from_euler(0.4, 0.1, -0.2)
    g_body = mat_t_vec(rot, 0.0, 0.0, -GRAVITY_M_S2)
    m_body = mat_t_vec(rot, *p.earth_field.ned_gauss)
    res = {k: [] for k in ("gyro", "accel", "pos", "vel", "baro", "mag")}
    pos = (1.0, 2.0, -3.0)
    for n in range(round(duration_s * 500)):
        for m in suite.step(at_rest(n / 500, rot, pos)):
            if type(m) is ImuSample:
                bg, ba = suite.gyro_bias_rad_s, suite.accel_bias_m_s2
                res["gyro"].append(np.subtract(m.gyro_body_rad_s, bg))
                res["accel"].append(np.subtract(m.accel_body_m_s2, g_body) - ba)
            elif type(m) is PositionFix:
                res["pos"].append(np.subtract(m.pos_ned_m, pos))
                if m.vel_ned_m_s is not None:
                    res["vel"].append(np.array(m.vel_ned_m_s))
            elif type(m) is BaroSample:
                res["baro"].append([m.altitude_m + pos[2]])
            else:
                res["mag"].append(np.subtract(m.field_body_gauss, m_body))
    return p, {k: np.array(v) for k, v in res.items() if v}


@pytest.mark.parametrize("name", ["gnss", "mocap"])
def test_white_noise_matches_the_profile(name):
    """Sample std within 3 % (≥ 5 standard errors for these sample sizes), mean ~ 0."""
    p, res = _residual_stats(name)
    expected = {
        "gyro": [p.gyro_noise_rad_s_rt_hz * math.sqrt(p.imu_rate_hz)] * 3,
        "accel": [p.accel_noise_m_s2_rt_hz * math.sqrt(p.imu_rate_hz)] * 3,
        "pos": [p.pos_std_h_m, p.pos_std_h_m, p.pos_std_v_m],
        "baro": [p.baro_std_m],
        "mag": [p.mag_std_gauss] * 3,
    }
    if p.vel_std_m_s is not None:
        expected["vel"] = [p.vel_std_m_s] * 3
    else:
        assert "vel" not in res
    assert expected["gyro"][0] == pytest.approx(5.36e-3, rel=1e-3)  # 3.39e-4 * sqrt(250)
    for k, sigma in expected.items():
        x = res[k]
        tol = max(0.03, 5.0 / math.sqrt(2.0 * len(x)))
        np.testing.assert_allclose(x.std(axis=0), sigma, rtol=tol, err_msg=k)
        assert np.all(np.abs(x.mean(axis=0)) < 5.0 * np.array(sigma) / math.sqrt(len(x))), k


def test_bias_random_walk_grows_like_sqrt_t():
    """Across 150 suites, var(b(t) - b(0)) = K² t at t = 1 s and at t = 4 s.

    Pooled over the three axes of each sensor (450 samples: a variance's standard error is
    6.7 %), each ratio to K² t must be within 25 %, and the 4 s / 1 s ratio near 4.
    """
    p = profile("gnss")
    truths = [at_rest(n / 250) for n in range(1001)]
    d1, d4 = [], []
    for seed in range(150):
        suite = SensorSuite(p, np.random.default_rng(seed))  # 250 Hz steps: one IMU sample each
        suite.step(truths[0])
        b0 = np.array(suite.gyro_bias_rad_s + suite.accel_bias_m_s2)
        for n in range(1, 1001):
            suite.step(truths[n])
            if n == 250:
                d1.append(np.array(suite.gyro_bias_rad_s + suite.accel_bias_m_s2) - b0)
        d4.append(np.array(suite.gyro_bias_rad_s + suite.accel_bias_m_s2) - b0)
    d1, d4 = np.array(d1), np.array(d4)
    for cols, k in ((slice(0, 3), p.gyro_bias_rw_rad_s2_rt_hz),
                    (slice(3, 6), p.accel_bias_rw_m_s3_rt_hz)):
        v1, v4 = (d1[:, cols] ** 2).mean(), (d4[:, cols] ** 2).mean()
        assert v1 / (k * k * 1.0) == pytest.approx(1.0, abs=0.25)
        assert v4 / (k * k * 4.0) == pytest.approx(1.0, abs=0.25)
        assert v4 / v1 == pytest.approx(4.0, rel=0.35)


def test_turn_on_biases_come_from_the_generator():
    p = profile("gnss")
    b = np.array([SensorSuite(p, np.random.default_rng(s)).gyro_bias_rad_s
                  + SensorSuite(p, np.random.default_rng(s)).accel_bias_m_s2
                  for s in range(400)])
    sigma = np.array([p.gyro_turn_on_bias_rad_s] * 3 + [p.accel_turn_on_bias_m_s2] * 3)
    np.testing.assert_allclose(b.std(axis=0), sigma, rtol=0.15)
    assert np.all(np.abs(b.mean(axis=0)) < 4 * sigma / 20)


# ------------------------------------------------------------------------------------------
# Geometry and delay (noise off)


def test_accelerometer_level_at_rest_reads_minus_g():
    suite = SensorSuite(noiseless("mocap"), np.random.default_rng(0))
    imu = suite.step(at_rest(0.0))[0]
    assert imu.accel_body_m_s2 == pytest.approx((0.0, 0.0, -GRAVITY_M_S2), abs=1e-12)
    assert imu.gyro_body_rad_s == (0.0, 0.0, 0.0)
    assert imu.dt_s == pytest.approx(1 / 250)


def test_accelerometer_and_magnetometer_rotate_with_the_attitude():
    p = noiseless("gnss")
    # Pure nose-up pitch: the specific force (up) has a forward component g sin(theta).
    theta = 0.3
    suite = SensorSuite(p, np.random.default_rng(0))
    f = suite.step(at_rest(0.0, rotation_from_euler(0.0, theta, 0.0)))[0].accel_body_m_s2
    assert f == pytest.approx((GRAVITY_M_S2 * math.sin(theta), 0.0,
                               -GRAVITY_M_S2 * math.cos(theta)), abs=1e-12)
    # Right wing down: specific force leans to the left wing, -y.
    suite = SensorSuite(p, np.random.default_rng(0))
    f = suite.step(at_rest(0.0, rotation_from_euler(0.0, 0.0, 0.25)))[0].accel_body_m_s2
    assert f == pytest.approx((0.0, -GRAVITY_M_S2 * math.sin(0.25),
                               -GRAVITY_M_S2 * math.cos(0.25)), abs=1e-12)
    # A general attitude, accelerating: f = Rᵀ (a - g e_z); the mag reads Rᵀ m.
    rot = rotation_from_euler(1.0, 0.2, -0.3)
    truth = KinematicTruth(t_s=0.0, pos_ned_m=(0.0, 0.0, 0.0), vel_ned_m_s=(0.0, 0.0, 0.0),
                           acc_ned_m_s2=(1.0, -2.0, 0.5), rotation=rot,
                           omega_body_rad_s=(0.1, -0.2, 0.3))
    suite = SensorSuite(p, np.random.default_rng(0))
    imu, _, mag = suite.step(truth)  # the GNSS fix of t = 0 comes out at 0.1 s
    r = np.array(rot).reshape(3, 3)
    np.testing.assert_allclose(imu.accel_body_m_s2, r.T @ [1.0, -2.0, 0.5 - GRAVITY_M_S2],
                               atol=1e-12)
    assert imu.gyro_body_rad_s == pytest.approx((0.1, -0.2, 0.3), abs=1e-15)
    np.testing.assert_allclose(mag.field_body_gauss, r.T @ p.earth_field.ned_gauss, atol=1e-15)
    assert np.linalg.norm(mag.field_body_gauss) == pytest.approx(0.5)


def test_barometer_reads_altitude_up():
    suite = SensorSuite(noiseless("gnss"), np.random.default_rng(0))
    baro = [m for m in suite.step(at_rest(0.0, pos=(0.0, 0.0, -12.5)))
            if type(m) is BaroSample][0]
    assert baro.altitude_m == pytest.approx(12.5) and suite.baro_drift_m == 0.0


def test_gnss_fix_describes_the_truth_one_delay_earlier():
    p = noiseless("gnss")
    fixes = [m for m in stream(p, 0, accelerating, 3.0) if type(m) is PositionFix]
    assert len(fixes) == 29  # 0.0 ... 2.8 released at 0.1 ... 2.9
    for fix in fixes:
        assert fix.delay_s == 0.1
        then = accelerating(fix.t_s - fix.delay_s)
        assert fix.pos_ned_m == pytest.approx(then.pos_ned_m, abs=1e-12)
        assert fix.vel_ned_m_s == pytest.approx(then.vel_ned_m_s, abs=1e-12)
        now = accelerating(fix.t_s)
        assert abs(fix.vel_ned_m_s[0] - now.vel_ned_m_s[0]) == pytest.approx(0.05, abs=1e-9)
    assert fixes[0].t_s == pytest.approx(0.1)
    assert fixes[0].pos_std_m == (0.0, 0.0, 0.0)


def test_mocap_fix_has_no_delay_and_no_velocity():
    fixes = [m for m in stream(noiseless("mocap"), 0, accelerating, 1.0)
             if type(m) is PositionFix]
    assert len(fixes) == 100
    for fix in fixes:
        assert fix.delay_s == 0.0 and fix.vel_ned_m_s is None and fix.vel_std_m_s is None
        assert fix.pos_ned_m == pytest.approx(accelerating(fix.t_s).pos_ned_m, abs=1e-12)
