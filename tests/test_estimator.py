"""EKF tests: alignment, gating, robustness, and Monte-Carlo consistency (NEES / NIS).

The truth is analytic (no vehicle dynamics): a hover at rest, and a smooth 3D motion that
starts at rest — sinusoids in position ramped in by a septic smoothstep, the heading
turning at a steady rate, and the tilt that a quadrotor needs for that acceleration
(thrust along -body z) with the body rates that follow from it analytically (position
jerk in, Euler rates out). Sampled at 500 Hz it drives ``SensorSuite``.

Run as a script (``PYTHONPATH=. .venv/bin/python tests/test_estimator.py``) it prints the
EKF's wall-clock cost per simulated second for each profile.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np
import pytest
from scipy.stats import chi2

from sim.attitude import body_rates_from_euler_rates, rotation_from_euler
from sim.estimator import Ekf, EkfTuning, attitude_error_ned
from sim.sensors import BaroSample, ImuSample, MagSample, PositionFix, SensorSuite
from sim.sensors import profile as profile_of
from sim.truth import GRAVITY_M_S2, KinematicTruth

PHYSICS_HZ = 500


# ------------------------------------------------------------------------------------------
# Analytic truth


def _smoothstep(t: float, t0: float, t1: float) -> tuple[float, float, float, float, float]:
    """Septic ramp 0 -> 1 on [t0, t1]: value, 1st-3rd derivatives, and its integral.

    Its first three derivatives vanish at both ends, so the position jerk, hence the
    tilt rate, hence the body rates are continuous: a quintic ramp steps the jerk and the
    gyro would see a 0.3 rad/s step, which no airframe produces and no IMU integration
    (nor EKF) follows within one sample.
    """
    span = t1 - t0
    if t <= t0:
        return 0.0, 0.0, 0.0, 0.0, 0.0
    if t >= t1:
        return 1.0, 0.0, 0.0, 0.0, 0.5 * span + (t - t1)
    x = (t - t0) / span
    r = x ** 4 * (35.0 - 84.0 * x + 70.0 * x * x - 20.0 * x ** 3)
    r1 = 140.0 * x ** 3 * (1.0 - x) ** 3 / span
    r2 = 420.0 * x * x * (1.0 - x) ** 2 * (1.0 - 2.0 * x) / span ** 2
    r3 = 840.0 * x * (1.0 - x) * (5.0 * x * x - 5.0 * x + 1.0) / span ** 3
    integral = span * x ** 5 * (7.0 - 14.0 * x + 10.0 * x * x - 2.5 * x ** 3)
    return r, r1, r2, r3, integral


class MotionTruth:
    """Smooth 3D flight that starts at rest (for the alignment) and ramps in over [t0, t1].

    Position p0 + r(t)·s(t), s a sinusoid per axis (2, 1.5, 0.5 m at 0.6, 0.8, 1.0 rad/s:
    horizontal acceleration up to 2.6 m/s², tilt up to 15 deg, body rates up to 0.5 rad/s);
    heading psi0 + yaw_rate · ∫r, so the horizontal accelerometer bias becomes observable.
    ``still=True`` is the hover at rest (constant heading).
    """

    def __init__(self, t0: float = 1.0, t1: float = 4.0, yaw_rate: float = 0.35,
                 still: bool = False) -> None:
        self.t0, self.t1, self.yaw_rate = t0, t1, yaw_rate
        self.p0 = (3.0, -2.0, -1.5)
        self.psi0 = 0.7
        self.amp = (0.0, 0.0, 0.0) if still else (2.0, 1.5, 0.5)
        self.omega = (0.6, 0.8, 1.0)
        self.phase = (0.0, 0.5, 1.0)
        if still:
            self.yaw_rate = 0.0

    def __call__(self, t: float) -> KinematicTruth:
        r, r1, r2, r3, ri = _smoothstep(t, self.t0, self.t1)
        pos, vel, acc, jerk = [], [], [], []
        for a, w, ph, c in zip(self.amp, self.omega, self.phase, self.p0, strict=True):
            sn, cs = math.sin(w * t + ph) - math.sin(ph), math.cos(w * t + ph)
            s0, s1, s2, s3 = a * sn, a * w * cs, -a * w * w * (sn + math.sin(ph)), \
                -a * w ** 3 * cs
            pos.append(c + r * s0)
            vel.append(r1 * s0 + r * s1)
            acc.append(r2 * s0 + 2.0 * r1 * s1 + r * s2)
            jerk.append(r3 * s0 + 3.0 * r2 * s1 + 3.0 * r1 * s2 + r * s3)
        psi = self.psi0 + self.yaw_rate * ri
        psi_dot = self.yaw_rate * r
        # Body z axis along -(specific force): b = (g e_z - a) / |g e_z - a|.
        fx, fy, fz = acc[0], acc[1], acc[2] - GRAVITY_M_S2
        fn = math.sqrt(fx * fx + fy * fy + fz * fz)
        b = (-fx / fn, -fy / fn, -fz / fn)
        fd = (jerk[0] / fn, jerk[1] / fn, jerk[2] / fn)
        bf = b[0] * fd[0] + b[1] * fd[1] + b[2] * fd[2]
        bd = tuple(-(fd[i] - b[i] * bf) for i in range(3))  # d/dt of -f/|f|
        # d = Rz(-psi) b = Rx(phi) Ry(theta) e_z = (s theta, -s phi c theta, c phi c theta)
        cp, sp = math.cos(psi), math.sin(psi)
        d = (cp * b[0] + sp * b[1], -sp * b[0] + cp * b[1], b[2])
        dd = (cp * bd[0] + sp * bd[1] + psi_dot * (-sp * b[0] + cp * b[1]),
              -sp * bd[0] + cp * bd[1] + psi_dot * (-cp * b[0] - sp * b[1]), bd[2])
        theta = math.asin(d[0])
        phi = math.atan2(-d[1], d[2])
        theta_dot = dd[0] / math.cos(theta)
        phi_dot = (d[1] * dd[2] - d[2] * dd[1]) / (d[1] * d[1] + d[2] * d[2])
        omega = body_rates_from_euler_rates(theta, phi, psi_dot, theta_dot, phi_dot)
        return KinematicTruth(t_s=t, pos_ned_m=tuple(pos), vel_ned_m_s=tuple(vel),
                              acc_ned_m_s2=tuple(acc),
                              rotation=rotation_from_euler(psi, theta, phi),
                              omega_body_rad_s=omega)


def truth_series(truth, duration_s: float) -> list[KinematicTruth]:
    """The truth at every physics step t = n / PHYSICS_HZ, n < duration · PHYSICS_HZ."""
    return [truth(n / PHYSICS_HZ) for n in range(round(duration_s * PHYSICS_HZ))]


# ------------------------------------------------------------------------------------------
# Running the filter


@dataclass
class Run:
    """What one seeded run recorded."""

    ekf: Ekf
    suite: SensorSuite
    samples: list[tuple]  # (truth, estimate, P copy, true gyro bias, true accel bias)
    fixes: list  # InnovationRecord of every position fix, in order


def run(profile, seed: int, truths: list[KinematicTruth], sample_times=(), edit=None,
        inject=None, **tuning) -> Run:
    """Sensors -> EKF over ``truths``, sampling after the steps at ``sample_times``.

    ``edit(t, measurements)`` may replace a step's measurements (to corrupt them);
    ``inject(t, ekf)`` is called after each step (to add outliers); ``tuning`` overrides
    ``EkfTuning`` fields.
    """
    suite = SensorSuite(profile, np.random.default_rng(seed))
    ekf = Ekf(EkfTuning.from_profile(profile, **tuning))
    fixes = []
    ekf.on_innovation = lambda kind, rec: fixes.append(rec) if kind == "position" else None
    wanted = {round(t * PHYSICS_HZ) for t in sample_times}
    samples = []
    for n, truth in enumerate(truths):
        ms = suite.step(truth)
        if edit is not None:
            ms = edit(truth.t_s, ms)
        ekf.process_all(ms)
        if inject is not None:
            inject(truth.t_s, ekf)
        if n in wanted:
            samples.append((truth, ekf.estimate(), ekf.kf.P.copy(), suite.gyro_bias_rad_s,
                            suite.accel_bias_m_s2))
    return Run(ekf, suite, samples, fixes)


def nees_terms(truth: KinematicTruth, est, P: np.ndarray) -> tuple[float, float, float]:
    """Position, velocity and attitude NEES of one estimate against the truth."""
    ep = np.subtract(truth.pos_ned_m, est.pos_ned_m)
    ev = np.subtract(truth.vel_ned_m_s, est.vel_ned_m_s)
    ea = np.array(attitude_error_ned(truth.rotation, est.rotation))
    return (float(ep @ np.linalg.solve(P[0:3, 0:3], ep)),
            float(ev @ np.linalg.solve(P[3:6, 3:6], ev)),
            float(ea @ np.linalg.solve(P[6:9, 6:9], ea)))


def chi2_bounds(dof_per_sample: int, n: int) -> tuple[float, float]:
    """Two-sided 95 % bounds of the mean of n chi-square(dof_per_sample) variables."""
    lo, hi = chi2.ppf([0.025, 0.975], dof_per_sample * n)
    return lo / n, hi / n


@pytest.fixture(scope="module")
def motion():
    return truth_series(MotionTruth(), MC_DURATION_S)


@pytest.fixture(scope="module")
def hover():
    return truth_series(MotionTruth(still=True), 14.0)


# ------------------------------------------------------------------------------------------
# The synthetic truth itself


def test_synthetic_truth_is_self_consistent():
    """Velocity, acceleration and body rates are the derivatives of position and attitude
    (central differences), and the thrust axis carries all the specific force."""
    truth, h = MotionTruth(), 1e-5
    for t in np.linspace(0.51, 20.0, 150):  # off the ramp ends, where the snap jumps
        a, b, c = truth(t - h), truth(t), truth(t + h)
        np.testing.assert_allclose(np.subtract(c.pos_ned_m, a.pos_ned_m) / (2 * h),
                                   b.vel_ned_m_s, atol=1e-7)
        np.testing.assert_allclose(np.subtract(c.vel_ned_m_s, a.vel_ned_m_s) / (2 * h),
                                   b.acc_ned_m_s2, atol=1e-7)
        r = np.array(b.rotation).reshape(3, 3)
        w = r.T @ (np.array(c.rotation) - np.array(a.rotation)).reshape(3, 3) / (2 * h)
        np.testing.assert_allclose([w[2, 1], w[0, 2], w[1, 0]], b.omega_body_rad_s, atol=1e-7)
        f_body = r.T @ (np.array(b.acc_ned_m_s2) - [0.0, 0.0, GRAVITY_M_S2])
        assert abs(f_body[0]) < 1e-9 and abs(f_body[1]) < 1e-9 and f_body[2] < 0.0


# ------------------------------------------------------------------------------------------
# Alignment, output, hover


def test_alignment_at_rest_then_converged(hover):
    times = (0.4, 0.5, 1.0, 2.4, 2.6)
    r = run("mocap", 11, hover, sample_times=times)
    before, first, _, settling, settled = (s[1] for s in r.samples)
    # Still collecting the 0.5 s at-rest window: a placeholder that says so.
    assert not before.aligned and not before.healthy and before.t_s == pytest.approx(0.4)
    assert before.pos_ned_m == pytest.approx(r.samples[0][0].pos_ned_m, abs=0.03)  # the fix
    assert all(math.isinf(v) for v in before.pos_std_m + before.att_std_rad)
    assert first.aligned
    assert first is not None and first.t_s == pytest.approx(0.5)
    assert r.ekf.t_init_s == pytest.approx(0.496)  # the 125th sample at rest
    assert not first.healthy and not settling.healthy  # settle_time_s = 2 s after alignment
    assert settled.healthy and r.ekf.converged
    truth, est, P = r.samples[2][:3]
    err = attitude_error_ned(truth.rotation, est.rotation)
    std = np.sqrt(np.diag(P)[6:9])
    assert np.all(np.abs(err) < 4 * std)
    # Levelled to the accel-bias-limited tilt (0.196 / g = 0.02 rad), heading from the mag.
    assert std[0] == pytest.approx(0.02, rel=0.2) and std[2] < 0.05


def test_estimate_fields_follow_sim_attitude(motion):
    from sim.attitude import euler_from_rotation, euler_rates_from_body_rates, rotation_from_quat

    r = run("gnss", 5, motion[:5000], sample_times=(9.0,))
    est = r.samples[0][1]
    assert est.t_s == pytest.approx(9.0)
    assert est.rotation == pytest.approx(rotation_from_quat(est.q), abs=1e-12)
    assert (est.psi_rad, est.theta_rad, est.phi_rad) == euler_from_rotation(est.rotation)
    p, q, rr = est.omega_body_rad_s
    assert (est.psi_dot_rad_s, est.theta_dot_rad_s, est.phi_dot_rad_s) == \
        euler_rates_from_body_rates(est.theta_rad, est.phi_rad, p, q, rr)
    true_omega = r.samples[0][0].omega_body_rad_s
    assert np.allclose(est.omega_body_rad_s, true_omega, atol=0.03)  # gyro noise 5e-3
    assert est.healthy and min(est.pos_std_m + est.vel_std_m_s + est.att_std_rad) > 0.0
    with pytest.raises(AttributeError):
        est.t_s = 0.0  # frozen
    assert r.ekf.estimate() is r.ekf.estimate()  # cached until the state changes


def test_same_seed_same_estimates_bit_for_bit(motion):
    a = run("gnss", 12, motion[:3000], sample_times=(5.96,))
    b = run("gnss", 12, motion[:3000], sample_times=(5.96,))
    c = run("gnss", 13, motion[:3000], sample_times=(5.96,))
    assert a.samples[0][1] == b.samples[0][1] and np.array_equal(a.samples[0][2], b.samples[0][2])
    assert a.fixes == b.fixes
    assert a.samples[0][1].pos_ned_m != c.samples[0][1].pos_ned_m
    with pytest.raises(TypeError, match="not a measurement"):
        a.ekf.process("fix")


def test_process_one_by_one_equals_process_all(motion):
    """A loop that feeds measurements one at a time and asks for the estimate each step
    (as the simulation loop does) gets exactly what ``process_all`` gives."""
    suite = SensorSuite("mocap", np.random.default_rng(2))
    ekf = Ekf(EkfTuning.from_profile("mocap"))
    for truth in motion[:3000]:
        for m in suite.step(truth):
            ekf.process(m)
        est = ekf.estimate()
    ref = run("mocap", 2, motion[:3000], sample_times=(5.998,))
    assert est == ref.samples[0][1]


@pytest.mark.parametrize("profile, fuse_baro, max_pos_std_m", [("gnss", True, 2.4),
                                                              ("mocap", False, 0.015)])
def test_default_tuning_configures_itself_like_from_profile(motion, profile, fuse_baro,
                                                             max_pos_std_m):
    suite = SensorSuite(profile, np.random.default_rng(4))
    ekf = Ekf()
    for truth in motion[:2500]:
        ekf.process_all(suite.step(truth))
    assert ekf.fuse_baro is fuse_baro and ekf.max_pos_std_m == pytest.approx(max_pos_std_m)
    ref = run(profile, 4, motion[:2500], sample_times=(4.998,))
    assert ekf.estimate() == ref.samples[0][1]


def test_hover_holds_position_within_millimetres_on_mocap(hover):
    times = [3.0 + 0.04 * k for k in range(275)]
    r = run("mocap", 21, hover, sample_times=times)
    err = np.array([np.subtract(t.pos_ned_m, e.pos_ned_m) for t, e, *_ in r.samples])
    horiz = np.hypot(err[:, 0], err[:, 1])
    print(f"\nmocap hover: horizontal error RMS {1e3 * np.sqrt(np.mean(horiz ** 2)):.2f} mm, "
          f"max {1e3 * horiz.max():.2f} mm; vertical max {1e3 * np.abs(err[:, 2]).max():.2f} mm")
    assert horiz.max() < 0.01 and np.abs(err[:, 2]).max() < 0.01
    assert all(e.healthy for _, e, *_ in r.samples)


# ------------------------------------------------------------------------------------------
# Gating and bad input


@pytest.mark.parametrize("profile, offset_m", [("mocap", 0.5), ("gnss", 30.0)])
def test_gate_rejects_an_outlier_fix_without_touching_the_estimate(hover, profile, offset_m):
    truths = hover[:6000]

    def outlier(t, ekf):
        if abs(t - 10.0) < 1e-9:
            p = truths[5000].pos_ned_m
            ekf.process(PositionFix(t_s=t, pos_ned_m=(p[0] + offset_m, p[1], p[2]),
                                    vel_ned_m_s=None, pos_std_m=(0.005,) * 3,
                                    vel_std_m_s=None, delay_s=0.0))

    ref = run(profile, 3, truths, sample_times=(11.98,))
    bad = run(profile, 3, truths, sample_times=(11.98,), inject=outlier)
    st = bad.ekf.stats["position"]
    assert st.rejected_gate == 1 and ref.ekf.stats["position"].rejected_gate == 0
    assert st.fused == ref.ekf.stats["position"].fused and st.rejection_streak == 0
    rejected = [rec for rec in bad.fixes if not rec.fused]
    assert len(rejected) == 1 and max(rejected[0].test_ratio) > 1.0
    assert rejected[0].innovation[0] == pytest.approx(offset_m, abs=0.05 + 0.1 * offset_m)
    # The rejected rows leave the same update to the others: the estimate is untouched.
    a, b = ref.samples[0][1], bad.samples[0][1]
    assert np.max(np.abs(np.subtract(a.pos_ned_m, b.pos_ned_m))) < 1e-9
    assert np.max(np.abs(np.subtract(a.rotation, b.rotation))) < 1e-9
    assert b.healthy


def test_non_finite_measurements_are_counted_never_fused(hover):
    nan = math.nan

    def corrupt(t, ms):
        out = []
        for m in ms:
            if abs(t - 8.0) < 1e-9 and isinstance(m, PositionFix):
                m = dataclasses.replace(m, pos_ned_m=(nan, 0.0, 0.0))
            elif abs(t - 8.02) < 1e-9 and isinstance(m, MagSample):
                m = dataclasses.replace(m, field_body_gauss=(0.0, math.inf, 0.0))
            elif abs(t - 8.04) < 1e-9 and isinstance(m, BaroSample):
                m = dataclasses.replace(m, altitude_m=nan)
            elif abs(t - 8.1) < 1e-9 and isinstance(m, ImuSample):
                m = dataclasses.replace(m, gyro_body_rad_s=(nan, 0.0, 0.0))
            elif abs(t - 8.2) < 1e-9 and isinstance(m, PositionFix):
                m = dataclasses.replace(m, pos_std_m=(0.0, 0.5, 0.8))  # no information
            out.append(m)
        return out

    ref = run("gnss", 4, hover[:5000], sample_times=(9.96,))
    bad = run("gnss", 4, hover[:5000], sample_times=(9.96,), edit=corrupt)
    counts = {k: st.rejected_nonfinite for k, st in bad.ekf.stats.items()}
    assert counts == {"imu": 1, "position": 2, "baro": 1, "mag": 1}
    assert all(st.rejected_nonfinite == 0 for st in ref.ekf.stats.values())
    a, b = ref.samples[0][1], bad.samples[0][1]
    assert all(math.isfinite(v) for v in b.pos_ned_m + b.vel_ned_m_s + b.q + b.pos_std_m)
    assert np.max(np.abs(np.subtract(a.pos_ned_m, b.pos_ned_m))) < 0.05
    assert b.healthy
    assert bad.ekf.stats["position"].fused == ref.ekf.stats["position"].fused - 2


def test_losing_the_fixes_makes_it_unhealthy_until_they_return(hover):
    def drop(t, ms):
        return [m for m in ms if not (8.0 <= t < 11.0 and isinstance(m, PositionFix))]

    times = (7.96, 8.8, 9.2, 10.96, 11.2)
    r = run("mocap", 6, hover[:6000], sample_times=times, edit=drop)
    healthy = [s[1].healthy for s in r.samples]
    assert healthy == [True, True, False, False, True]  # fix_timeout_s = 1 s
    std = [max(s[1].pos_std_m) for s in r.samples]
    assert std[3] > 5 * std[0] and std[4] < 2 * std[0]  # dead reckoning, then back
    assert r.ekf.stats["position"].rejected_gate == 0  # the P growth covered the drift


def test_a_persistent_jump_is_rejected_then_reset_to(hover):
    """A source that jumps 3 m for good (a mocap re-origin): 5 s of rejections, then reset."""

    def shift(t, ms):
        return [dataclasses.replace(m, pos_ned_m=(m.pos_ned_m[0] + 3.0, *m.pos_ned_m[1:]))
                if t >= 5.0 and isinstance(m, PositionFix) else m for m in ms]

    r = run("mocap", 8, hover, sample_times=(6.0, 13.96), edit=shift)
    assert not r.samples[0][1].healthy  # rejection streak
    truth, est = r.samples[1][:2]
    assert est.healthy and est.pos_ned_m[0] - truth.pos_ned_m[0] == pytest.approx(3.0, abs=0.01)
    assert r.ekf.stats["position"].rejected_gate >= 500


def test_a_reset_without_velocity_aiding_resets_the_velocity_too(hover):
    """A velocity gone wrong by 0.7 m/s at once (a touchdown the IMU did not see): the
    mocap fixes are rejected, and the reset after 5 s puts position *and* velocity back,
    so the estimate stays with the truth instead of diverging again."""

    def kick(t, ekf):
        if abs(t - 5.0) < 1e-9:
            v = ekf.vel_ned_m_s
            ekf.vel_ned_m_s = (v[0], v[1], v[2] + 0.7)
            ekf._estimate = None

    r = run("mocap", 8, hover, sample_times=(7.0, 13.96), inject=kick)
    assert r.ekf.stats["position"].rejected_gate >= 100  # it did diverge and gate
    truth, est = r.samples[1][:2]
    assert est.healthy
    assert math.dist(est.pos_ned_m, truth.pos_ned_m) < 0.02
    assert math.dist(est.vel_ned_m_s, truth.vel_ned_m_s) < 0.05


def test_a_long_update_interval_fuses_everything_in_several_updates(hover):
    """0.5 s between filter updates: 75 measurements (175 rows) wait, fused in chunks."""
    r = run("mocap", 9, hover[:4000], sample_times=(7.5,), update_interval_s=0.5)
    truth, est = r.samples[0][:2]
    pos, mag = r.ekf.stats["position"], r.ekf.stats["mag"]
    assert (pos.fused, pos.rejected_gate) == (701, 0)  # every fix of 0.50 ... 7.50 s
    assert mag.fused + mag.rejected_gate == 351
    assert np.max(np.abs(np.subtract(truth.pos_ned_m, est.pos_ned_m))) < 0.01


# ------------------------------------------------------------------------------------------
# Monte-Carlo consistency


MC_RUNS = 30  # seeds 0 .. 29
MC_DURATION_S = 25.0
UPDATE_S = 0.04  # EkfTuning.update_interval_s: the estimate's P is the posterior there
NEES_AFTER_S = 6.0  # converged: the motion ramps in over 1-4 s
NEES_TIMES = (8.0, 16.0, 24.96)  # the instants the test asserts, fixed a priori
NIS_AFTER_S = 5.0


@pytest.fixture(scope="module")
def monte_carlo(motion):
    cache = {}
    times = [UPDATE_S * k for k in range(round(NEES_AFTER_S / UPDATE_S),
                                         round(MC_DURATION_S / UPDATE_S))]

    def get(profile):
        if profile not in cache:
            runs = [run(profile, seed, motion, sample_times=times) for seed in range(MC_RUNS)]
            nees = np.array([[nees_terms(t, e, P) for t, e, P, *_ in r.samples] for r in runs])
            cache[profile] = runs, np.array([s[0].t_s for s in runs[0].samples]), nees
        return cache[profile]

    return get


@pytest.mark.slow
@pytest.mark.parametrize("profile", ["gnss", "mocap"])
def test_average_nees_is_inside_the_chi2_bounds(monte_carlo, profile):
    """Average NEES over 30 seeded runs of position, velocity, attitude (3 dof each).

    Asserted at three instants fixed beforehand, and for the mean over every filter
    update after convergence. Each instant is a 95 % test, so a perfectly consistent
    filter lands outside at about 5 % of the instants (printed: the fraction inside over
    all of them); the errors are correlated over seconds, so that fraction varies from
    one set of seeds to another and is not asserted.
    """
    _, t, nees = monte_carlo(profile)
    anees = nees.mean(axis=0)  # (instant, quantity)
    lo, hi = chi2_bounds(3, MC_RUNS)
    inside = ((anees > lo) & (anees < hi)).mean(axis=0)
    rows = [int(np.flatnonzero(np.isclose(t, ti))[0]) for ti in NEES_TIMES]
    fmt = "  {:<36s}" + "{:>12s}" * 3
    print(f"\n{profile}: ANEES over {MC_RUNS} runs (3 dof), 95 % bounds [{lo:.2f}, {hi:.2f}]")
    print(fmt.format("", "position", "velocity", "attitude"))
    for i in rows:
        print(fmt.format(f"t = {t[i]:.2f} s", *(f"{v:.2f}" for v in anees[i])))
    print(fmt.format(f"mean over {len(t)} updates after {NEES_AFTER_S} s",
                     *(f"{v:.2f}" for v in anees.mean(axis=0))))
    print(fmt.format("min - max over them", *(f"{a:.2f}-{b:.2f}" for a, b in
                                              zip(anees.min(axis=0), anees.max(axis=0),
                                                  strict=True))))
    print(fmt.format("fraction of them inside", *(f"{v:.2f}" for v in inside)))
    assert np.all((anees[rows] > lo) & (anees[rows] < hi)), anees[rows]
    assert np.all((anees.mean(axis=0) > lo) & (anees.mean(axis=0) < hi))


@pytest.mark.slow
@pytest.mark.parametrize("profile", ["gnss", "mocap"])
def test_average_nis_of_the_position_fixes_is_inside_the_chi2_bounds(monte_carlo, profile):
    """NIS yᵀS⁻¹y of the position fixes, S = H P_prior Hᵀ + R (filterpy's S).

    The innovations of a consistent filter are white, so the NIS of the N fixes after
    convergence in M runs are independent: their average has the chi-square bounds of
    N·M·dim dof, a sharp test (±1.5 % for mocap). Per fix instant, the average over the M
    runs has the bounds of M·dim dof; a 95 % interval, it must hold at about 95 % of the
    instants (Bar-Shalom, Li & Kirubarajan 2001, §5.4), at least 90 % asserted.
    """
    runs = monte_carlo(profile)[0]
    dim = len(runs[0].fixes[-1].innovation)
    assert dim == (6 if profile == "gnss" else 3)
    fixes = [rec for r in runs for rec in r.fixes if rec.t_s > NIS_AFTER_S]
    assert all(rec.fused for rec in fixes)
    every = np.array([rec.nis for rec in fixes])
    lo, hi = chi2_bounds(dim, len(every))
    by_instant: dict[float, list[float]] = {}
    for rec in fixes:
        by_instant.setdefault(round(rec.t_s, 6), []).append(rec.nis)
    assert {len(v) for v in by_instant.values()} == {MC_RUNS}
    means = np.array([np.mean(v) for v in by_instant.values()])
    lo_i, hi_i = chi2_bounds(dim, MC_RUNS)
    inside = np.mean((means > lo_i) & (means < hi_i))
    print(f"\n{profile}: NIS of the position fixes ({dim} dof)\n"
          f"  all {len(every)} fixes after {NIS_AFTER_S} s: average {every.mean():.3f}, "
          f"95 % bounds [{lo:.3f}, {hi:.3f}]\n"
          f"  per instant ({len(means)} instants, bounds [{lo_i:.2f}, {hi_i:.2f}]): "
          f"{100 * inside:.1f} % inside, range {means.min():.2f}-{means.max():.2f}")
    assert lo < every.mean() < hi
    assert inside >= 0.90


@pytest.mark.slow
@pytest.mark.parametrize("profile", ["gnss", "mocap"])
def test_biases_converge_toward_the_truth(monte_carlo, profile):
    """From the turn-on std (8.7e-3 rad/s, 0.196 m/s²) to a fraction of it, consistently."""
    runs = monte_carlo(profile)[0]
    p = profile_of(profile)
    eg = np.array([np.subtract(r.samples[-1][3], r.samples[-1][1].gyro_bias_rad_s)
                   for r in runs])
    ea = np.array([np.subtract(r.samples[-1][4], r.samples[-1][1].accel_bias_m_s2)
                   for r in runs])
    rms_g, rms_a = np.sqrt((eg ** 2).mean(axis=0)), np.sqrt((ea ** 2).mean(axis=0))
    print(f"\n{profile}: bias error RMS at {NEES_TIMES[-1]} s: gyro {rms_g} rad/s "
          f"(turn-on {p.gyro_turn_on_bias_rad_s:.2e}), accel {rms_a} m/s² "
          f"(turn-on {p.accel_turn_on_bias_m_s2:.3f})")
    assert np.all(rms_g < 0.05 * p.gyro_turn_on_bias_rad_s)
    assert np.all(rms_a < 0.2 * p.accel_turn_on_bias_m_s2)
    nees_b = np.array([[e @ np.linalg.solve(r.samples[-1][2][k:k + 3, k:k + 3], e)
                        for e, k in ((g, 9), (a, 12))] for r, g, a in zip(runs, eg, ea,
                                                                          strict=True)])
    lo, hi = chi2_bounds(3, MC_RUNS)
    print(f"  bias ANEES gyro {nees_b[:, 0].mean():.2f}  accel {nees_b[:, 1].mean():.2f}  "
          f"bounds [{lo:.2f}, {hi:.2f}]")
    assert np.all((nees_b.mean(axis=0) > lo) & (nees_b.mean(axis=0) < hi))


# ------------------------------------------------------------------------------------------
# Cost


def main() -> None:
    """Print the EKF's cost per simulated second (wall clock, this machine, one core)."""
    duration = 30.0
    truths = truth_series(MotionTruth(), duration)
    for prof in ("gnss", "mocap"):
        suite = SensorSuite(prof, np.random.default_rng(1))
        stream = [suite.step(t) for t in truths]
        for with_estimate in (False, True):
            times = []
            for _ in range(7):
                ekf = Ekf(EkfTuning.from_profile(prof))
                t0 = time.perf_counter()
                for ms in stream:
                    ekf.process_all(ms)
                    if with_estimate:
                        ekf.estimate()
                times.append(time.perf_counter() - t0)
            what = "process_all + estimate() every step" if with_estimate else "process_all"
            print(f"{prof:5s}: EKF {1e3 * min(times) / duration:.2f} ms per simulated second "
                  f"(best of 7; median {1e3 * sorted(times)[3] / duration:.2f}) - {what}")


if __name__ == "__main__":
    main()
