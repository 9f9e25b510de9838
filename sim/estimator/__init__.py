"""Error-state EKF: position, velocity, attitude and IMU biases from the simulated sensors.

The vehicle's navigation filter, in the shape of PX4's EKF2 and of Solà's "Quaternion
kinematics for the error-state Kalman filter" (2017, arXiv:1711.02508; sections cited as
§), built on filterpy. Its parts, one a module:

- ``state``: the nominal state (plain floats, integrated at the IMU rate) and the
  15-dimensional error state ``[dp, dv, dtheta, db_g, db_a]`` with a *global* attitude
  error; :func:`attitude_error_ned` computes that error from two rotations (NEES, logs).
- ``tuning``: :class:`EkfTuning`, the noise model, gates, update rate and thresholds.
- ``alignment``: the initial attitude (TRIAD) and covariance from a window at rest.
- ``prediction``: the nominal state at every IMU sample; the covariance
  ``P ← F P Fᵀ + Q`` at the filter's update rate (25 Hz).
- ``measurements``: each sensor's innovation, H rows and noise (position fix, baro,
  magnetometer heading), for a measurement older than the state.
- ``correction``: the innovation gate, one Joseph-form Kalman update per batch, the
  injection of the error into the nominal state and its reset.
- ``output``: :class:`Estimate` (what the vehicle flies on), :class:`InnovationRecord`
  and :class:`FusionStats` (what ESTIMATOR_STATUS and the logs read).
- ``ekf``: :class:`Ekf`, which holds the state and sequences the parts.

``ekf.kf`` is the ``filterpy.kalman.KalmanFilter(dim_x=15)`` engine: its ``update``
conditions the alignment; the covariance propagation and the fusion update are its
``predict`` and its Joseph-form ``update`` written out (for an error state that is zero
between updates, and to reuse the innovation covariance the gate computed) and set the
same fields. ``kf.P``, ``x_prior``, ``P_prior``, ``y``, ``S``, ``SI``, ``K`` are its
plain public fields after each step. Its ``x`` is the error state: zero between updates,
the correction ``K y`` right after one (also kept in ``x_post``), injected into the
nominal state and reset to zero.

**Consistency** (``tests/test_estimator.py``): over seeded runs of a 3D flight the
average NEES of position, velocity and attitude and the NIS of the position fixes must
sit in their chi-square 95 % bounds, for both sensor profiles. **Known limit:** with
PX4's turn-on accelerometer bias (0.196 m/s² per axis) the horizontal bias enters the
specific-force magnitude at second order (``|b_xy|² / 2g``), which no linearisation sees
while that bias is unobservable (a hover at constant heading). The z accelerometer-bias
estimate then carries part of that error, and P correlates it with the horizontal bias
as the truth does not: the accelerometer-bias NEES runs high in a long hover. Position,
velocity and attitude are not affected, and a turn in yaw removes it by making the
horizontal bias observable.
"""

from sim.estimator.ekf import Ekf
from sim.estimator.output import (
    SENSOR_KINDS,
    Estimate,
    FusionStats,
    InnovationRecord,
    attitude_error_ned,
)
from sim.estimator.tuning import EkfTuning

__all__ = ["SENSOR_KINDS", "Ekf", "EkfTuning", "Estimate", "FusionStats", "InnovationRecord",
           "attitude_error_ned"]
