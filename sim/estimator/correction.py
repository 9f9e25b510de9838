"""Correction: gate the batch, fuse it in one Kalman update, inject the error and reset it.

**Batch.** The measurements waiting for a filter update are stacked into one Kalman
update: the same posterior as fusing them in turn (their noises are independent), at the
cost of one update instead of several, since the cost is in the 15x15 covariance algebra
of each update, not in its rows.

**Gate** (:func:`gate`), as EKF2's innovation consistency test: a component with
innovation ``y`` and innovation variance ``S = H P Hᵀ + R`` (its diagonal entry) is
rejected when its test ratio ``y² / (gate² S) > 1``, and one rejected component rejects
that measurement; the others of the batch are still fused. Gates (``EkfTuning``): 5 sigma
for position, velocity and baro, 3 sigma for the magnetometer.

**Update** (:func:`kalman_update`): filterpy's Joseph form, ``K = P Hᵀ S⁻¹``,
``δx = K y``, ``P ← (I - K H) P (I - K H)ᵀ + K R Kᵀ``, given the ``P Hᵀ`` and ``S`` the gate
computed.

**Inject and reset** (:func:`inject`; Solà 2017 §7.3.2-7.3.3): the nominal state takes
the correction, ``p ← p + δp``, ``v ← v + δv``, ``q ← Exp(δθ) ⊗ q`` (global angular
error), ``b ← b + δb``, and the error state goes back to zero. The reset Jacobian
``G = I + [δθ/2]x`` of P is dropped (``G = I``), as in EKF2: corrections are milliradians,
so it changes P by a part in a thousand of one step.
"""

from __future__ import annotations

import math

import numpy as np
from filterpy.kalman import KalmanFilter

from sim.attitude import quat_from_rotvec, quat_multiply
from sim.estimator.measurements import Observation
from sim.estimator.output import InnovationRecord
from sim.estimator.state import I15, POS, VEL, Quat, Vec3
from sim.sensors import PositionFix


def gate(batch: list[Observation], S: np.ndarray) -> list[InnovationRecord]:
    """The innovation test of each observation of a batch, in order.

    ``S`` is the batch's innovation covariance ``H P Hᵀ + R`` (its rows in the batch's
    order). Each record's ``fused`` says whether the observation passed. The two usual
    shapes, a scalar (baro, mag) and a position fix (three components, a hundred a second
    from motion capture), are written out: at that rate :func:`innovation_test`'s
    comprehensions would be a sizeable part of the update (``benchmarks/bench_sim.py
    --micro``).
    """
    s = S.tolist()
    records = []
    i0 = 0
    for obs in batch:
        y, gates = obs.y, obs.gates
        m = len(y)
        if m == 1:
            s0 = s[i0][i0]
            sd = (s0,)
            y0 = y[0]
            ratios = (y0 * y0 / (gates[0] * gates[0] * s0),)
            nis_ = y0 * y0 / s0
        elif m == 3:
            i3 = i0 + 3
            block = [s[i0][i0:i3], s[i0 + 1][i0:i3], s[i0 + 2][i0:i3]]
            sd = (block[0][0], block[1][1], block[2][2])
            (y0, y1, y2), (g0, g1, g2) = y, gates
            ratios = (y0 * y0 / (g0 * g0 * sd[0]), y1 * y1 / (g1 * g1 * sd[1]),
                      y2 * y2 / (g2 * g2 * sd[2]))
            nis_ = nis(y, block)
        else:
            sd, ratios, nis_ = innovation_test(y, gates, [row[i0:i0 + m] for row in s[i0:i0 + m]])
        records.append(InnovationRecord(obs.t_s, tuple(y), sd, ratios, nis_, max(ratios) <= 1.0))
        i0 += m
    return records


def innovation_test(y: list[float], gates: list[float], s: list[list[float]]
                    ) -> tuple[tuple[float, ...], tuple[float, ...], float]:
    """One observation's test, any number of components: ``(sd, ratios, nis)``, the
    diagonal of its ``S``, its test ratios ``y² / (gate² S)`` and its NIS."""
    sd = tuple([s[k][k] for k in range(len(y))])
    ratios = tuple([v * v / (g * g * d) for v, g, d in zip(y, gates, sd, strict=True)])
    return sd, ratios, nis(y, s)


def nis(y: list[float], s: list[list[float]]) -> float:
    """yᵀ S⁻¹ y for the innovation ``y`` and its covariance ``S``.

    In closed form for one and three components (a position fix without velocity: one
    per motion-capture fix, a hundred a second), where ``np.linalg.solve``'s call
    overhead would be most of the gate's time (``benchmarks/bench_sim.py --micro``).
    """
    m = len(y)
    if m == 1:
        return y[0] * y[0] / s[0][0]
    if m == 3:
        (a, b, c), (d, e, f), (g, h, i) = s
        y0, y1, y2 = y
        ca, cb, cc = e * i - f * h, f * g - d * i, d * h - e * g  # cofactors: S⁻¹ = adj / det
        x0 = ca * y0 + (c * h - b * i) * y1 + (b * f - c * e) * y2
        x1 = cb * y0 + (a * i - c * g) * y1 + (c * d - a * f) * y2
        x2 = cc * y0 + (b * g - a * h) * y1 + (a * e - b * d) * y2
        return (y0 * x0 + y1 * x1 + y2 * x2) / (a * ca + b * cb + c * cc)
    yv = np.array(y)
    return float(yv @ np.linalg.solve(np.array(s), yv))


def kalman_update(kf: KalmanFilter, y: np.ndarray, H: np.ndarray, R: np.ndarray,
                  PHT: np.ndarray, S: np.ndarray) -> None:
    """filterpy's ``KalmanFilter.update`` (Joseph form), given the P Hᵀ and S the gate
    already computed (``update`` would compute both again).

    The error state is zero before an update, so the innovation is ``y = z``. It sets
    the engine's fields as ``update`` does: ``y``, ``S``, ``SI``, ``K``, ``x``, ``P``,
    ``z``, ``x_post`` and ``P_post``.
    """
    SI = np.linalg.inv(S)
    K = PHT @ SI
    kf.y, kf.z, kf.S, kf.SI, kf.K = y, y, S, SI, K
    kf.x = K @ y  # δx = 0 + K y
    I_KH = I15 - K @ H
    kf.P = I_KH @ kf.P @ I_KH.T + K @ R @ K.T
    kf.x_post = kf.x.copy()
    kf.P_post = kf.P.copy()


def inject(dx: list[float], p: Vec3, v: Vec3, q: Quat, b_g: Vec3,
           b_a: Vec3) -> tuple[Vec3, Vec3, Quat, Vec3, Vec3]:
    """The nominal state ``(p, v, q, b_g, b_a)`` corrected by the error state ``dx`` (15)."""
    d = dx
    qw, qx, qy, qz = quat_multiply(quat_from_rotvec(d[6], d[7], d[8]), q)
    r = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    return ((p[0] + d[0], p[1] + d[1], p[2] + d[2]), (v[0] + d[3], v[1] + d[4], v[2] + d[5]),
            (qw * r, qx * r, qy * r, qz * r),
            (b_g[0] + d[9], b_g[1] + d[10], b_g[2] + d[11]),
            (b_a[0] + d[12], b_a[1] + d[13], b_a[2] + d[14]))


def reset_to_fix(P: np.ndarray, fix: PositionFix, first_rejected: PositionFix | None,
                 tau: float) -> tuple[Vec3, Vec3]:
    """Position and velocity reset to a fix ``tau`` (s) old, after every fix was rejected
    for ``pos_reset_after_s`` (EKF2 resets to GNSS after its fusion timeout).

    Returns the new ``(p, v)``; ``P``'s position and velocity rows and columns are reset
    to the fix's variances, uncorrelated. A source without velocity (motion capture)
    resets the velocity to the fixes' own mean velocity since ``first_rejected``, with a
    variance that lets the next fixes correct it: keeping the diverged velocity would
    diverge again at once.
    """
    v = fix.vel_ned_m_s
    first = first_rejected
    if v is None and first is not None and fix.t_s - first.t_s > 0.5:
        span = fix.t_s - first.t_s
        v = tuple((fix.pos_ned_m[i] - first.pos_ned_m[i]) / span for i in range(3))
        v_std = tuple(max(0.1, 3.0 * math.hypot(fix.pos_std_m[i], first.pos_std_m[i])
                          / span) for i in range(3))
    elif v is None:
        v, v_std = (0.0, 0.0, 0.0), (1.0, 1.0, 1.0)
    else:
        v_std = fix.vel_std_m_s
    for block, std in ((POS, fix.pos_std_m), (VEL, v_std)):
        P[block, :] = 0.0
        P[:, block] = 0.0
        P[block, block] = np.diag([s * s for s in std])
    return tuple(fix.pos_ned_m[i] + v[i] * tau for i in range(3)), tuple(v)
