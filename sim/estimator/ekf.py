"""The navigation filter: measurements in, in time order; the estimate out.

:class:`Ekf` holds the nominal state and the filterpy engine, and sequences the parts:
before the alignment every measurement feeds the at-rest window (``alignment``); after
it, each IMU sample propagates the nominal state (``prediction.integrate_imu``) and every
other measurement waits in a queue. At the first IMU sample at or after each multiple of
``update_interval_s`` a filter update falls due; it runs lazily, at the next measurement
or when the estimate is read: the covariance is propagated over the interval
(``prediction.CovariancePropagation``), the queued measurements are modelled
(``measurements``), gated and fused in one update, injected and reset (``correction``).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from filterpy.kalman import KalmanFilter

from sim.attitude import Mat3, rotation_from_quat
from sim.estimator.alignment import RestWindow, align
from sim.estimator.correction import gate, inject, kalman_update, reset_to_fix
from sim.estimator.measurements import (
    MagHeading,
    MotionHistory,
    Observation,
    check,
    observe_baro,
    observe_fix,
)
from sim.estimator.output import (
    SENSOR_KINDS,
    Estimate,
    FusionStats,
    InnovationRecord,
    euler_and_rates,
    unaligned_estimate,
)
from sim.estimator.prediction import CovariancePropagation, integrate_imu
from sim.estimator.state import DIM, Quat, Vec3
from sim.estimator.tuning import EkfTuning
from sim.sensors import BaroSample, ImuSample, MagSample, Measurement, PositionFix
from sim.truth import GRAVITY_M_S2

# The most rows one Kalman update stacks: a longer wait is fused in several updates.
_MAX_BATCH_ROWS = 64


class Ekf:
    """The navigation filter. Feed it every measurement, in time order, with :meth:`process`.

    Args:
        tuning: an :class:`EkfTuning`; the default suits both stock sensor profiles
            (``EkfTuning.from_profile(name)`` states the same choices explicitly).

    Public state (read it, do not write it): ``kf`` (the filterpy engine), ``t_s`` (time
    of the state, None before alignment), ``fuse_baro`` and ``max_pos_std_m`` (the
    tuning's, or as chosen at the alignment), ``pos_ned_m``, ``vel_ned_m_s``, ``q``,
    ``gyro_bias_rad_s``, ``accel_bias_m_s2`` (nominal state), ``stats`` (a
    :class:`FusionStats` per kind in ``SENSOR_KINDS``), ``initialized``, ``t_init_s``.
    ``on_innovation`` may be set to a callable that receives every innovation test.
    """

    def __init__(self, tuning: EkfTuning | None = None) -> None:
        self.tuning = tuning = tuning or EkfTuning()
        # The source-dependent choices; those left at None are made at the alignment.
        self.fuse_baro: bool | None = tuning.fuse_baro
        self.max_pos_std_m: float | None = tuning.max_pos_std_m
        self.kf = KalmanFilter(dim_x=DIM, dim_z=6)
        self.t_s: float | None = None
        self.t_init_s: float | None = None
        self.initialized = False
        self.pos_ned_m: Vec3 = (0.0, 0.0, 0.0)
        self.vel_ned_m_s: Vec3 = (0.0, 0.0, 0.0)
        self.q: Quat = (1.0, 0.0, 0.0, 0.0)
        self.gyro_bias_rad_s: Vec3 = (0.0, 0.0, 0.0)
        self.accel_bias_m_s2: Vec3 = (0.0, 0.0, 0.0)
        self.stats: dict[str, FusionStats] = {k: FusionStats() for k in SENSOR_KINDS}
        #: Called as ``on_innovation(kind, record)`` for every gated measurement (logging).
        self.on_innovation: Callable[[str, InnovationRecord], None] | None = None
        self._rot: Mat3 = rotation_from_quat(self.q)
        self._omega: Vec3 = (0.0, 0.0, 0.0)  # latest bias-corrected gyro
        self._acc: Vec3 = (0.0, 0.0, 0.0)  # latest kinematic acceleration, NED
        self._acc_mean: Vec3 = (0.0, 0.0, 0.0)  # its mean over the last update interval
        self._raw_imu: tuple[Vec3, Vec3] | None = None  # last finite sample (held on NaN)
        self._t_raw_imu = 0.0
        # Update interval being accumulated: duration and integral of the specific force
        # in NED (its mean enters dv/dtheta); measurements waiting for the update.
        self._pend_dt = 0.0
        self._pend_sf = [0.0, 0.0, 0.0]
        self._update_due = False
        self._next_update_k = 0  # updates at multiples of update_interval_s (IMU time)
        self._queue: list[Measurement] = []
        self._propagate_covariance = CovariancePropagation(tuning)
        self._history = MotionHistory(tuning.delay_buffer_s or 0.0)
        self._mag = MagHeading(tuning.earth_field)
        self._h_stack = np.zeros((_MAX_BATCH_ROWS, DIM))  # a batch's H, row by row
        self._r_cache: dict[tuple[float, ...], np.ndarray] = {}  # R of the usual batches
        self._window = RestWindow()
        # Fix bookkeeping for health and the rejection reset.
        self._t_last_fix_fused: float | None = None
        self._t_first_rejected: float | None = None
        self._first_rejected_fix: PositionFix | None = None
        # Caches, invalidated when the state or P changes.
        self._estimate: Estimate | None = None
        self._std: tuple[Vec3, Vec3, Vec3] | None = None
        self._std_ok = False

    # ----------------------------------------------------------------------------------
    # Input

    def process(self, m: Measurement) -> None:
        """Propagate with an IMU sample, or queue any other measurement for the next update.

        Non-finite measurements (and non-positive noise std) are counted in
        ``stats[kind].rejected_nonfinite`` and dropped; a non-finite IMU sample is
        replaced by the last good one for its interval.
        """
        if type(m) is ImuSample:
            if self._update_due:
                self._update()
            self._imu(m)
            return
        kind, ok = check(m)
        if not ok:
            self.stats[kind].rejected_nonfinite += 1
        elif not self.initialized:
            self._estimate = None
            self._window.add(m)
            self._try_align()
        elif type(m) is not BaroSample or self.fuse_baro:
            self._queue.append(m)

    def process_all(self, measurements: list[Measurement]) -> None:
        """:meth:`process` each of ``measurements`` (one ``SensorSuite.step``), in order."""
        for m in measurements:
            self.process(m)
        if self._update_due:
            self._update()

    # ----------------------------------------------------------------------------------
    # Output

    @property
    def converged(self) -> bool:
        """Aligned for ``settle_time_s`` and every posterior std below its threshold."""
        if not self.initialized or self.t_s - self.t_init_s < self.tuning.settle_time_s:
            return False
        self._stds()
        return self._std_ok

    @property
    def healthy(self) -> bool:
        """Converged, fixes being fused (none older than ``fix_timeout_s``), no rejection streak.

        This is what the vehicle's arming check asks.
        """
        return (self.converged
                and self.stats["position"].rejection_streak < self.tuning.max_rejection_streak
                and self._t_last_fix_fused is not None
                and self.t_s - self._t_last_fix_fused <= self.tuning.fix_timeout_s)

    def estimate(self) -> Estimate:
        """The current :class:`Estimate` (cached until the state changes).

        A filter update that fell due at the latest IMU sample is run first. Before the
        alignment it is a placeholder with ``aligned`` and ``healthy`` False.
        """
        if self._update_due:
            self._update()
        if self._estimate is None:
            self._estimate = (self._make_estimate() if self.initialized
                              else self._unaligned_estimate())
        return self._estimate

    def control_inputs(self) -> tuple[Vec3, Vec3, float, float, float, float, float, float,
                                      bool]:
        """What the control tick reads of :meth:`estimate`, without building an Estimate.

        ``(pos_ned_m, vel_ned_m_s, psi_rad, theta_rad, phi_rad, psi_dot_rad_s,
        theta_dot_rad_s, phi_dot_rad_s, healthy)``: the same values as ``estimate()``'s
        fields. The simulation loop asks at every control tick, and the state has changed
        since the last tick (an IMU sample) every time: building a 20-field Estimate that
        nobody else reads would be a large part of the tick (``benchmarks/bench_sim.py
        --micro``).
        """
        if self._update_due:
            self._update()
        e = self._estimate
        if e is None:
            if self.initialized:
                psi, theta, phi, psi_dot, theta_dot, phi_dot = euler_and_rates(self._rot,
                                                                               self._omega)
                return (self.pos_ned_m, self.vel_ned_m_s, psi, theta, phi, psi_dot, theta_dot,
                        phi_dot, self.healthy)
            e = self.estimate()
        return (e.pos_ned_m, e.vel_ned_m_s, e.psi_rad, e.theta_rad, e.phi_rad, e.psi_dot_rad_s,
                e.theta_dot_rad_s, e.phi_dot_rad_s, e.healthy)

    def innovation(self, kind: str) -> InnovationRecord | None:
        """The latest innovation test of ``kind`` (``position``, ``baro``, ``mag``)."""
        return self.stats[kind].last

    def _stds(self) -> tuple[Vec3, Vec3, Vec3]:
        """Posterior std of position, velocity and attitude (cached until P changes), and
        whether all are below the ``converged`` thresholds (``_std_ok``)."""
        if self._std is None:
            d = np.sqrt(np.abs(self.kf.P.diagonal()[0:9])).tolist()
            self._std = ((d[0], d[1], d[2]), (d[3], d[4], d[5]), (d[6], d[7], d[8]))
            tu = self.tuning
            self._std_ok = (max(d[0:3]) < self.max_pos_std_m
                            and max(d[3:6]) < tu.max_vel_std_m_s
                            and max(d[6], d[7]) < tu.max_tilt_std_rad
                            and d[8] < tu.max_yaw_std_rad)
        return self._std

    def _unaligned_estimate(self) -> Estimate:
        fix = self._window.fix
        return unaligned_estimate(self._t_raw_imu, fix.pos_ned_m if fix is not None else None,
                                  self._raw_imu[1] if self._raw_imu is not None else None)

    def _make_estimate(self) -> Estimate:
        psi, theta, phi, psi_dot, theta_dot, phi_dot = euler_and_rates(self._rot, self._omega)
        ps, vs, att = self._stds()
        return Estimate(self.t_s, self.pos_ned_m, self.vel_ned_m_s, self._acc, self._rot,
                        self.q, psi, theta, phi, self._omega, psi_dot, theta_dot, phi_dot, ps,
                        vs, att, self.gyro_bias_rad_s, self.accel_bias_m_s2, self.healthy, True)

    # ----------------------------------------------------------------------------------
    # Prediction

    def _imu(self, s: ImuSample) -> None:
        f, w = s.accel_body_m_s2, s.gyro_body_rad_s
        st = self.stats["imu"]
        if not (math.isfinite(f[0] + f[1] + f[2] + w[0] + w[1] + w[2] + s.dt_s)
                and s.dt_s > 0.0):
            st.rejected_nonfinite += 1
            if self._raw_imu is None or not (math.isfinite(s.dt_s) and s.dt_s > 0.0
                                             and math.isfinite(s.t_s)):
                return
            f, w = self._raw_imu  # hold the last good sample for this interval
        else:
            self._raw_imu = (f, w)
            self._t_raw_imu = s.t_s
        if not self.initialized:
            self._estimate = None
            self._window.add_imu(s.t_s, f, w, s.dt_s, self.tuning)
            self._try_align()
            return
        st.fused += 1
        t_s, dt, v = s.t_s, s.dt_s, self.vel_ned_m_s
        (self.q, self._rot, self.pos_ned_m, self.vel_ned_m_s, self._omega, self._acc, sf,
         dp) = integrate_imu(self.q, self.pos_ned_m, v, self.gyro_bias_rad_s,
                             self.accel_bias_m_s2, self._omega, self._acc, w, f, dt)
        self.t_s = t_s
        self._estimate = None
        history = self._history
        if history.span_s > 0.0:
            nv = self.vel_ned_m_s
            history.add(t_s, dp, (nv[0] - v[0], nv[1] - v[1], nv[2] - v[2]))
        pend = self._pend_sf
        pend[0] += sf[0] * dt
        pend[1] += sf[1] * dt
        pend[2] += sf[2] * dt
        self._pend_dt += dt
        k = math.floor(t_s / self.tuning.update_interval_s + 1e-6)
        if k >= self._next_update_k:
            self._next_update_k = k + 1
            self._update_due = True

    # ----------------------------------------------------------------------------------
    # Filter update

    def _update(self) -> None:
        """One filter update: propagate P to the state's time, fuse what is queued."""
        self._update_due = False
        dt = self._pend_dt
        if dt > 0.0:
            sf_dt = self._pend_sf  # integral of the specific force = its mean times dt
            self._propagate_covariance(self.kf, sf_dt, self._rot, dt)
            self._acc_mean = (sf_dt[0] / dt, sf_dt[1] / dt, sf_dt[2] / dt + GRAVITY_M_S2)
            self._pend_dt = 0.0
            self._pend_sf = [0.0, 0.0, 0.0]
            self._std = None
            self._estimate = None
        if not self._queue:
            return
        tu = self.tuning
        history = self._history
        batch: list[Observation] = []
        row = 0
        H = self._h_stack
        for m in self._queue:
            if row + 6 > _MAX_BATCH_ROWS:  # a long wait: fuse in several updates
                self._fuse(batch, H[:row])
                batch, row = [], 0
            # Each measurement against the state at its own instant, its H rows from row on.
            kind = type(m)
            if kind is PositionFix:
                t_valid = m.t_s - m.delay_s
                tau = self.t_s - t_valid
                p, v = history.state_at(self.pos_ned_m, self.vel_ned_m_s, self._acc_mean,
                                        t_valid, tau)
                n = 6 if m.vel_ned_m_s is not None else 3
                obs = observe_fix(m, tau, p, v, self._acc, self._rot, tu.gate_pos_sigma,
                                  tu.gate_vel_sigma, H[row:row + n])
            elif kind is MagSample:
                obs = self._mag.observe(m, self.t_s - m.t_s, self._omega, self._rot,
                                        tu.gate_mag_sigma, H, row)
            else:
                tau = self.t_s - m.t_s
                p, _ = history.state_at(self.pos_ned_m, self.vel_ned_m_s, self._acc_mean,
                                        m.t_s, tau)
                obs = observe_baro(m, tau, p, tu.gate_baro_sigma, H, row)
            batch.append(obs)
            row += len(obs.y)
        self._queue = []
        if batch:
            self._fuse(batch, H[:row])

    def _fuse(self, batch: list[Observation], H: np.ndarray) -> None:
        """Gate each observation, fuse the accepted ones in one Kalman update, inject.

        ``H`` holds the batch's stacked rows, in order.
        """
        kf = self.kf
        y = [v for o in batch for v in o.y]
        R = self._noise_covariance(tuple([v for o in batch for v in o.r_diag]))
        PHT = kf.P @ H.T
        S = H @ PHT + R
        records = gate(batch, S)
        keep: list[int] = []  # rows of the observations the gate accepts
        i0 = 0
        stats, hook = self.stats, self.on_innovation
        for obs, rec in zip(batch, records, strict=True):
            st = stats[obs.kind]
            st.last = rec
            if hook is not None:
                hook(obs.kind, rec)
            m = len(obs.y)
            if rec.fused:
                st.fused += 1
                st.rejection_streak = 0
                keep.extend(range(i0, i0 + m))
            else:
                st.rejected_gate += 1
                st.rejection_streak += 1
            i0 += m
        if keep:
            if len(keep) < len(y):
                H, PHT = H[keep], PHT[:, keep]
                both = np.ix_(keep, keep)
                R, S = R[both], S[both]
                y = [y[i] for i in keep]
            kalman_update(kf, np.array(y).reshape(len(y), 1), H, R, PHT, S)
            self._inject()
        for obs, rec in zip(batch, records, strict=True):
            if obs.fix is not None:
                self._after_fix(rec.fused, obs.fix, obs.tau)

    def _noise_covariance(self, r_diag: tuple[float, ...]) -> np.ndarray:
        """R = diag(r_diag) of a batch (read only: cached, the usual batches repeat)."""
        R = self._r_cache.get(r_diag)
        if R is None:
            R = np.diag(r_diag)
            if len(self._r_cache) < 64:
                self._r_cache[r_diag] = R
        return R

    def _inject(self) -> None:
        """Nominal ← nominal ⊕ error state; error state ← 0."""
        (self.pos_ned_m, self.vel_ned_m_s, self.q, self.gyro_bias_rad_s,
         self.accel_bias_m_s2) = inject(
            self.kf.x.ravel().tolist(), self.pos_ned_m, self.vel_ned_m_s, self.q,
            self.gyro_bias_rad_s, self.accel_bias_m_s2)
        self._rot = rotation_from_quat(self.q)
        self.kf.x.fill(0.0)
        self._std = None
        self._estimate = None

    def _after_fix(self, fused: bool, fix: PositionFix, tau: float) -> None:
        """Fix bookkeeping: the last fused fix (health), and the reset after every fix was
        rejected for ``pos_reset_after_s``."""
        if fused:
            self._t_last_fix_fused = self.t_s
            self._t_first_rejected = None
        elif self._t_first_rejected is None:
            self._t_first_rejected = self.t_s
            self._first_rejected_fix = fix
        elif self.t_s - self._t_first_rejected >= self.tuning.pos_reset_after_s:
            self.pos_ned_m, self.vel_ned_m_s = reset_to_fix(
                self.kf.P, fix, self._first_rejected_fix, tau)
            self.stats["position"].rejection_streak = 0
            self._t_first_rejected = None
            self._first_rejected_fix = None
            self._t_last_fix_fused = self.t_s
            self._std = None
            self._estimate = None

    # ----------------------------------------------------------------------------------
    # Alignment

    def _try_align(self) -> None:
        window, tu = self._window, self.tuning
        if not window.complete(tu.init_duration_s):
            return
        self.q, self._rot = align(self.kf, window, tu, self._mag)
        # The source-dependent choices left open, from what the fix and the baro report.
        fix = window.fix
        if self.fuse_baro is None:
            self.fuse_baro = window.baro_std is not None and window.baro_std < fix.pos_std_m[2]
        if self.max_pos_std_m is None:
            self.max_pos_std_m = 3.0 * max(fix.pos_std_m)
        if tu.delay_buffer_s is None:
            self._history.span_s = 2.0 * fix.delay_s + 0.05 if fix.delay_s > 0.0 else 0.0
        self.pos_ned_m = tuple(fix.pos_ned_m)
        self.vel_ned_m_s = (0.0, 0.0, 0.0)
        self.gyro_bias_rad_s = (0.0, 0.0, 0.0)
        self.accel_bias_m_s2 = (0.0, 0.0, 0.0)
        self._inject()
        self.t_s = self.t_init_s = window.t_s
        bg = self.gyro_bias_rad_s
        raw_w = self._raw_imu[1]
        self._omega = (raw_w[0] - bg[0], raw_w[1] - bg[1], raw_w[2] - bg[2])
        self._acc = (0.0, 0.0, 0.0)
        self._pend_dt = 0.0
        self._pend_sf = [0.0, 0.0, 0.0]
        self._next_update_k = math.floor(self.t_s / tu.update_interval_s + 1e-6) + 1
        self.initialized = True

