"""Noisy sensors of the simulated vehicle: IMU, GNSS or motion capture, barometer, magnetometer.

The simulation loop calls :meth:`SensorSuite.step` once per physics step with the
:class:`~sim.truth.KinematicTruth`; the suite returns the measurements due at that step,
IMU first (so an estimator can propagate to ``t`` before it fuses the others). Rates, noise
and delays come from a named :class:`SensorProfile` (``PROFILES``, ``profile(name)``).

Noise models (all Gaussian, all drawn from the one ``numpy.random.Generator`` passed in):

- Gyroscope and accelerometer: white noise of density N plus a bias random walk of
  density K, the continuous model of Kalibr / PX4's Gazebo IMU plugin. Sampled at rate f
  (interval dt = 1/f) the white part has std ``N * sqrt(f)`` per sample and the bias takes a
  step of std ``K * sqrt(dt)`` per sample. A turn-on bias (constant, drawn once) starts the
  walk. The Gazebo plugin uses a first-order Gauss-Markov bias with correlation times of
  1000 s (gyro) and 300 s (accel); over a flight of minutes that is a random walk, which
  is what is simulated (and what the EKF models).
- The accelerometer reads the *mean* specific force over its sample interval, the
  velocity change since its last sample divided by the interval (a delta-velocity
  IMU, as PX4's drivers deliver). An instantaneous sample would miss the impulse of a
  touchdown (the ground stops a 0.7 m/s descent within one physics step), and an
  estimator fed that would go on descending through the ground.
- Position (and velocity) fixes: white noise, horizontal and vertical std separately; a
  GNSS fix is released ``pos_delay_s`` after the instant it describes (receiver latency).
- Barometer: altitude above the NED origin (``-p_down``) plus white noise and, optionally,
  a slow random-walk drift (off in the stock profiles).
- Magnetometer: the constant Earth field (``sim.magnetic_field``) in body axes plus white
  noise; no hard or soft iron.

Timing is by integer sample indices computed from ``t`` (sample k of a sensor is due at
``k / rate_hz``), never by accumulating floats, so a run is bit-for-bit reproducible and a
physics rate that is a multiple of every sensor rate gives samples exactly on their
instants. At other physics rates a sample comes out at the first step at or after its
instant (jitter up to one physics step). Noise is pre-drawn per sensor one second at a time:
the stream depends only on the seed and on the sequence of ``step`` calls.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from sim.attitude import mat_t_vec
from sim.magnetic_field import EARTH_FIELD, MagneticField
from sim.records import record
from sim.truth import GRAVITY_M_S2, KinematicTruth

Vec3 = tuple[float, float, float]

# Tolerance, in sample periods, of the "is sample k due at time t" test: absorbs the
# rounding of t = n * dt so that a sample lands on the step at its instant.
_DUE_EPS = 1e-6


@dataclass(frozen=True, slots=True)
class SensorProfile:
    """A named set of sensor rates and noise figures (SI units, radians, gauss).

    IMU figures are PX4's Gazebo IMU plugin defaults (an ADIS16448): gyro noise density
    3.39e-4 rad/s/sqrt(Hz) (2 x 35 deg/h/sqrt(Hz)), gyro bias random walk 3.88e-5
    rad/s^2/sqrt(Hz), accel noise density 4e-3 m/s^2/sqrt(Hz), accel bias random walk
    6e-3 m/s^3/sqrt(Hz); turn-on bias std 0.5 deg/s = 8.73e-3 rad/s and 0.02 g = 0.196 m/s^2
    per axis, as the same plugin draws them.

    Attributes:
        name, description: registry key and one line for people.
        imu_rate_hz: accelerometer and gyroscope sample rate.
        gyro_noise_rad_s_rt_hz, gyro_bias_rw_rad_s2_rt_hz, gyro_turn_on_bias_rad_s:
            gyro white-noise density, bias random-walk density, turn-on bias std.
        accel_noise_m_s2_rt_hz, accel_bias_rw_m_s3_rt_hz, accel_turn_on_bias_m_s2:
            the same for the accelerometer.
        pos_rate_hz: position-fix rate.
        pos_std_h_m, pos_std_v_m: position noise std, per horizontal axis and vertical.
        vel_std_m_s: velocity noise std per axis, or None when the source gives no velocity.
        pos_delay_s: a fix released at t describes the truth at t - pos_delay_s.
        baro_rate_hz, baro_std_m: barometric altitude rate and white-noise std.
        baro_drift_m_rt_s: random-walk density of a slow baro offset (m/sqrt(s)); 0 = none.
        mag_rate_hz, mag_std_gauss: magnetometer rate and per-axis noise std.
        earth_field: the Earth field the magnetometer measures.
    """

    name: str
    description: str
    pos_rate_hz: float
    pos_std_h_m: float
    pos_std_v_m: float
    vel_std_m_s: float | None
    pos_delay_s: float
    imu_rate_hz: float = 250.0
    gyro_noise_rad_s_rt_hz: float = 3.39e-4
    gyro_bias_rw_rad_s2_rt_hz: float = 3.88e-5
    gyro_turn_on_bias_rad_s: float = math.radians(0.5)
    accel_noise_m_s2_rt_hz: float = 4.0e-3
    accel_bias_rw_m_s3_rt_hz: float = 6.0e-3
    accel_turn_on_bias_m_s2: float = 0.02 * 9.8
    baro_rate_hz: float = 50.0
    baro_std_m: float = 0.1
    baro_drift_m_rt_s: float = 0.0
    mag_rate_hz: float = 50.0
    mag_std_gauss: float = 0.005
    earth_field: MagneticField = EARTH_FIELD

    @property
    def gyro_white_std_rad_s(self) -> float:
        """Per-sample gyro white-noise std, N * sqrt(f) (rad/s)."""
        return self.gyro_noise_rad_s_rt_hz * math.sqrt(self.imu_rate_hz)

    @property
    def accel_white_std_m_s2(self) -> float:
        """Per-sample accelerometer white-noise std, N * sqrt(f) (m/s^2)."""
        return self.accel_noise_m_s2_rt_hz * math.sqrt(self.imu_rate_hz)

    def parameters(self) -> dict[str, float]:
        """The figures as a flat name -> value dict (units in ``PARAMETER_UNITS``).

        Names are at most 16 characters, as a MAVLink ``param_id`` allows.
        """
        return {
            "SIM_IMU_RATE": self.imu_rate_hz,
            "SIM_GYR_NOISE": self.gyro_noise_rad_s_rt_hz,
            "SIM_GYR_RW": self.gyro_bias_rw_rad_s2_rt_hz,
            "SIM_GYR_BIAS0": self.gyro_turn_on_bias_rad_s,
            "SIM_ACC_NOISE": self.accel_noise_m_s2_rt_hz,
            "SIM_ACC_RW": self.accel_bias_rw_m_s3_rt_hz,
            "SIM_ACC_BIAS0": self.accel_turn_on_bias_m_s2,
            "SIM_POS_RATE": self.pos_rate_hz,
            "SIM_POS_NOISE_H": self.pos_std_h_m,
            "SIM_POS_NOISE_V": self.pos_std_v_m,
            "SIM_VEL_NOISE": 0.0 if self.vel_std_m_s is None else self.vel_std_m_s,
            "SIM_POS_DELAY": self.pos_delay_s,
            "SIM_BARO_RATE": self.baro_rate_hz,
            "SIM_BARO_NOISE": self.baro_std_m,
            "SIM_BARO_DRIFT": self.baro_drift_m_rt_s,
            "SIM_MAG_RATE": self.mag_rate_hz,
            "SIM_MAG_NOISE": self.mag_std_gauss,
            "SIM_MAG_FIELD": self.earth_field.strength_gauss,
            "SIM_MAG_INCL": self.earth_field.inclination_rad,
            "SIM_MAG_DECL": self.earth_field.declination_rad,
        }


#: Unit (and meaning, where a value is special) of each ``SensorProfile.parameters()`` name.
PARAMETER_UNITS: dict[str, str] = {
    "SIM_IMU_RATE": "Hz",
    "SIM_GYR_NOISE": "rad/s/sqrt(Hz)",
    "SIM_GYR_RW": "rad/s^2/sqrt(Hz)",
    "SIM_GYR_BIAS0": "rad/s (turn-on bias std)",
    "SIM_ACC_NOISE": "m/s^2/sqrt(Hz)",
    "SIM_ACC_RW": "m/s^3/sqrt(Hz)",
    "SIM_ACC_BIAS0": "m/s^2 (turn-on bias std)",
    "SIM_POS_RATE": "Hz",
    "SIM_POS_NOISE_H": "m",
    "SIM_POS_NOISE_V": "m",
    "SIM_VEL_NOISE": "m/s (0: no velocity measured)",
    "SIM_POS_DELAY": "s",
    "SIM_BARO_RATE": "Hz",
    "SIM_BARO_NOISE": "m",
    "SIM_BARO_DRIFT": "m/sqrt(s)",
    "SIM_MAG_RATE": "Hz",
    "SIM_MAG_NOISE": "gauss",
    "SIM_MAG_FIELD": "gauss",
    "SIM_MAG_INCL": "rad",
    "SIM_MAG_DECL": "rad",
}

PROFILES: dict[str, SensorProfile] = {
    "gnss": SensorProfile(
        name="gnss",
        description="Outdoor: GNSS position+velocity at 10 Hz (0.5 m / 0.8 m, 0.1 m/s, "
                    "100 ms latency), baro, mag",
        pos_rate_hz=10.0, pos_std_h_m=0.5, pos_std_v_m=0.8, vel_std_m_s=0.1,
        pos_delay_s=0.1),
    "mocap": SensorProfile(
        name="mocap",
        description="Indoor: motion-capture position at 100 Hz (5 mm, no latency, no "
                    "velocity), baro, mag",
        pos_rate_hz=100.0, pos_std_h_m=0.005, pos_std_v_m=0.005, vel_std_m_s=None,
        pos_delay_s=0.0),
}


def profile(name: str) -> SensorProfile:
    """The registered profile ``name``; ValueError naming the known ones otherwise."""
    try:
        return PROFILES[name]
    except KeyError:
        raise ValueError(f"unknown sensor profile {name!r}; known profiles: "
                         f"{', '.join(sorted(PROFILES))}") from None


def _as_profile(p: SensorProfile | str) -> SensorProfile:
    return profile(p) if isinstance(p, str) else p


# The measurements are records (``sim.records``: frozen dataclasses built in one dict
# update): the loop builds ~450 of them a second.


@record
class ImuSample:
    """One accelerometer + gyroscope sample, body axes (x forward, y right, z down).

    ``accel_body_m_s2`` is specific force (level and at rest it reads (0, 0, -g));
    ``dt_s`` is the sample interval 1 / imu_rate_hz.
    """

    t_s: float
    accel_body_m_s2: Vec3
    gyro_body_rad_s: Vec3
    dt_s: float


@record
class PositionFix:
    """A position (and maybe velocity) fix in NED, released at ``t_s``.

    It describes the truth at ``t_s - delay_s``. ``pos_std_m`` / ``vel_std_m_s`` are the
    per-axis (N, E, D) noise std the source reports (as a GNSS receiver reports eph/epv);
    ``vel_ned_m_s`` and ``vel_std_m_s`` are None when the source measures no velocity.
    """

    t_s: float
    pos_ned_m: Vec3
    vel_ned_m_s: Vec3 | None
    pos_std_m: Vec3
    vel_std_m_s: Vec3 | None
    delay_s: float


@record
class BaroSample:
    """Barometric altitude above the NED origin (m, up positive) and its noise std."""

    t_s: float
    altitude_m: float
    std_m: float


@record
class MagSample:
    """Magnetic field in body axes (gauss) and its per-axis noise std."""

    t_s: float
    field_body_gauss: Vec3
    std_gauss: float


Measurement = ImuSample | PositionFix | BaroSample | MagSample


class _Schedule:
    """Sample k of a sensor at rate f is due at k / f; fires at the first step at or after.

    The index comes from ``t`` (``floor(t f + eps)``); ``next_t_s`` only skips that
    arithmetic on the steps where no sample can be due.
    """

    __slots__ = ("rate_hz", "next_index", "next_t_s")

    def __init__(self, rate_hz: float) -> None:
        if not rate_hz > 0.0:
            raise ValueError(f"sensor rate must be positive, got {rate_hz}")
        self.rate_hz = rate_hz
        self.next_index = 0
        self.next_t_s = -math.inf

    def due(self, t_s: float) -> bool:
        if t_s < self.next_t_s:
            return False
        k = math.floor(t_s * self.rate_hz + _DUE_EPS)
        if k >= self.next_index:
            self.next_index = k + 1
            self.next_t_s = (k + 1 - 2.0 * _DUE_EPS) / self.rate_hz
            return True
        return False


class _NormalBlocks:
    """Standard normal rows of ``cols`` values, drawn ``rows`` at a time from ``rng``."""

    __slots__ = ("_rng", "_shape", "_rows", "_i")

    def __init__(self, rng: np.random.Generator, rows: int, cols: int) -> None:
        self._rng = rng
        self._shape = (max(1, rows), cols)
        self._rows: list[list[float]] = []
        self._i = 0

    def next(self) -> list[float]:
        if self._i == len(self._rows):
            self._rows = self._rng.standard_normal(self._shape).tolist()
            self._i = 0
        row = self._rows[self._i]
        self._i += 1
        return row


class SensorSuite:
    """All the sensors of one vehicle, driven by the truth at every physics step.

    Args:
        profile: a :class:`SensorProfile` or the name of a registered one.
        rng: the generator every draw comes from (turn-on biases at construction, then
            the noise, in the order the sensors need it).
    """

    def __init__(self, profile: SensorProfile | str, rng: np.random.Generator) -> None:
        p = _as_profile(profile)
        self.profile: SensorProfile = p
        self._rng = rng
        self._imu = _Schedule(p.imu_rate_hz)
        self._pos = _Schedule(p.pos_rate_hz)
        self._baro = _Schedule(p.baro_rate_hz)
        self._mag = _Schedule(p.mag_rate_hz)
        turn_on = rng.standard_normal(6).tolist()
        self._gyro_bias = [p.gyro_turn_on_bias_rad_s * w for w in turn_on[:3]]
        self._accel_bias = [p.accel_turn_on_bias_m_s2 * w for w in turn_on[3:]]
        self._baro_drift_m = 0.0
        self._imu_dt_s = 1.0 / p.imu_rate_hz
        self._imu_last: tuple[float, float, float, float] | None = None  # t, v_ned
        self._gyro_sigma = p.gyro_white_std_rad_s
        self._accel_sigma = p.accel_white_std_m_s2
        self._gyro_step = p.gyro_bias_rw_rad_s2_rt_hz * math.sqrt(self._imu_dt_s)
        self._accel_step = p.accel_bias_rw_m_s3_rt_hz * math.sqrt(self._imu_dt_s)
        self._baro_step = p.baro_drift_m_rt_s * math.sqrt(1.0 / p.baro_rate_hz)
        self._has_vel = p.vel_std_m_s is not None
        self._pos_std: Vec3 = (p.pos_std_h_m, p.pos_std_h_m, p.pos_std_v_m)
        self._vel_std: Vec3 | None = ((p.vel_std_m_s,) * 3 if p.vel_std_m_s is not None
                                      else None)
        self._field_ned = p.earth_field.ned_gauss
        self._imu_noise = _NormalBlocks(rng, round(p.imu_rate_hz), 12)
        self._pos_noise = _NormalBlocks(rng, round(p.pos_rate_hz), 6 if self._has_vel else 3)
        self._baro_noise = _NormalBlocks(rng, round(p.baro_rate_hz),
                                         2 if p.baro_drift_m_rt_s > 0.0 else 1)
        self._mag_noise = _NormalBlocks(rng, round(p.mag_rate_hz), 3)
        # Fixes measured but not yet released: (sample index, pos, vel).
        self._pending: deque[tuple[int, Vec3, Vec3 | None]] = deque()

    @property
    def gyro_bias_rad_s(self) -> Vec3:
        """The true gyro bias of the latest IMU sample (rad/s)."""
        b = self._gyro_bias
        return (b[0], b[1], b[2])

    @property
    def accel_bias_m_s2(self) -> Vec3:
        """The true accelerometer bias of the latest IMU sample (m/s^2)."""
        b = self._accel_bias
        return (b[0], b[1], b[2])

    @property
    def baro_drift_m(self) -> float:
        """The true barometer offset of the latest baro sample (m)."""
        return self._baro_drift_m

    def next_due_s(self) -> float:
        """Earliest time at which ``step`` can return anything (s).

        The simulation loop builds the truth and calls ``step`` only from then on, so
        the physics steps between sensor samples cost nothing here.
        """
        # min() of the four, as comparisons: called after every step that sampled.
        due = self._imu.next_t_s
        for t in (self._pos.next_t_s, self._baro.next_t_s, self._mag.next_t_s):
            if t < due:
                due = t
        if self._pending:
            release = (self._pending[0][0] - 2.0 * _DUE_EPS) / self._pos.rate_hz \
                + self.profile.pos_delay_s
            due = min(due, release)
        return due

    def step(self, truth: KinematicTruth) -> list[Measurement]:
        """The measurements due at ``truth.t_s``: IMU first, then fix, baro, mag."""
        t = truth.t_s
        out: list[Measurement] = []
        if self._imu.due(t):
            out.append(self._imu_sample(truth))
        if self._pos.due(t):
            self._measure_fix(truth)
        if self._pending:
            self._release_fixes(t, out)
        if self._baro.due(t):
            out.append(self._baro_sample(truth))
        if self._mag.due(t):
            out.append(self._mag_sample(truth))
        return out

    def _imu_sample(self, truth: KinematicTruth) -> ImuSample:
        # 250 Hz: the noise row is unpacked once, and the sample is built positionally
        # (t, accel, gyro, dt: keywords cost more, ``benchmarks/bench_sim.py --micro``).
        nx, ny, nz, ax_, ay_, az_, rgx, rgy, rgz, rax, ray, raz = self._imu_noise.next()
        bg, ba = self._gyro_bias, self._accel_bias
        sg, sa = self._gyro_step, self._accel_step
        bgx, bgy, bgz = bg[0] + sg * rgx, bg[1] + sg * rgy, bg[2] + sg * rgz
        bax, bay, baz = ba[0] + sa * rax, ba[1] + sa * ray, ba[2] + sa * raz
        bg[0], bg[1], bg[2] = bgx, bgy, bgz
        ba[0], ba[1], ba[2] = bax, bay, baz
        # Mean acceleration over the interval since the last sample (delta velocity / dt).
        v = truth.vel_ned_m_s
        last = self._imu_last
        self._imu_last = (truth.t_s, v[0], v[1], v[2])
        if last is not None and truth.t_s > last[0]:
            inv = 1.0 / (truth.t_s - last[0])
            a = ((v[0] - last[1]) * inv, (v[1] - last[2]) * inv, (v[2] - last[3]) * inv)
        else:
            a = truth.acc_ned_m_s2
        fx, fy, fz = mat_t_vec(truth.rotation, a[0], a[1], a[2] - GRAVITY_M_S2)
        wx, wy, wz = truth.omega_body_rad_s
        ng, na = self._gyro_sigma, self._accel_sigma
        return ImuSample(truth.t_s,
                         (fx + bax + na * ax_, fy + bay + na * ay_, fz + baz + na * az_),
                         (wx + bgx + ng * nx, wy + bgy + ng * ny, wz + bgz + ng * nz),
                         self._imu_dt_s)

    def _measure_fix(self, truth: KinematicTruth) -> None:
        w = self._pos_noise.next()
        sp = self._pos_std
        p = truth.pos_ned_m
        pos = (p[0] + sp[0] * w[0], p[1] + sp[1] * w[1], p[2] + sp[2] * w[2])
        vel = None
        if self._vel_std is not None:
            sv = self._vel_std
            v = truth.vel_ned_m_s
            vel = (v[0] + sv[0] * w[3], v[1] + sv[1] * w[4], v[2] + sv[2] * w[5])
        self._pending.append((self._pos.next_index - 1, pos, vel))

    def _release_fixes(self, t_s: float, out: list[Measurement]) -> None:
        delay = self.profile.pos_delay_s
        released = math.floor((t_s - delay) * self._pos.rate_hz + _DUE_EPS)
        while self._pending and self._pending[0][0] <= released:
            _, pos, vel = self._pending.popleft()
            out.append(PositionFix(t_s, pos, vel, self._pos_std, self._vel_std, delay))

    def _baro_sample(self, truth: KinematicTruth) -> BaroSample:
        w = self._baro_noise.next()
        if self._baro_step > 0.0:
            self._baro_drift_m += self._baro_step * w[1]
        std = self.profile.baro_std_m
        return BaroSample(t_s=truth.t_s,
                          altitude_m=-truth.pos_ned_m[2] + self._baro_drift_m + std * w[0],
                          std_m=std)

    def _mag_sample(self, truth: KinematicTruth) -> MagSample:
        w = self._mag_noise.next()
        m = self._field_ned
        bx, by, bz = mat_t_vec(truth.rotation, m[0], m[1], m[2])
        s = self.profile.mag_std_gauss
        return MagSample(t_s=truth.t_s,
                         field_body_gauss=(bx + s * w[0], by + s * w[1], bz + s * w[2]),
                         std_gauss=s)
