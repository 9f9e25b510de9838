"""Attitude conventions of the simulator, written once.

The paper's Eq. 2 (m ẍ = −u sin θ, m ÿ = u cos θ sin φ, m z̈ = u cos θ cos φ − mg) is the
thrust −u·e_z rotated by R = Rz(ψ)·Rx(φ)·Ry(θ): pitch first, then roll, then heading.
That is the body → NED rotation everywhere in ``sim/`` ("paper Euler angles"
η = (ψ, θ, φ)); the classic aerospace Z-Y-X angles that MAVLink's ATTITUDE carries are
derived from the same matrix (``zyx_from_rotation``).

Body axes: x forward, y right, z down. θ > 0 is nose up, φ > 0 right wing down.
Rotation matrices are row-major 9-tuples of floats (hot loops avoid small numpy arrays).
"""

from __future__ import annotations

import math

Mat3 = tuple[float, float, float, float, float, float, float, float, float]


def rotation_from_euler(psi: float, theta: float, phi: float) -> Mat3:
    """R = Rz(ψ)·Rx(φ)·Ry(θ), body → NED."""
    return rotation_from_trig(math.cos(psi), math.sin(psi), math.cos(theta), math.sin(theta),
                              math.cos(phi), math.sin(phi))


def rotation_from_trig(cps: float, sps: float, cth: float, sth: float, cph: float,
                       sph: float) -> Mat3:
    """``rotation_from_euler`` from the cosines and sines of ψ, θ, φ (the physics has them)."""
    # Rx(φ)·Ry(θ)
    a00, a01, a02 = cth, 0.0, sth
    a10, a11, a12 = sph * sth, cph, -sph * cth
    a20, a21, a22 = -cph * sth, sph, cph * cth
    return (cps * a00 - sps * a10, cps * a01 - sps * a11, cps * a02 - sps * a12,
            sps * a00 + cps * a10, sps * a01 + cps * a11, sps * a02 + cps * a12,
            a20, a21, a22)


def euler_from_rotation(r: Mat3) -> tuple[float, float, float]:
    """(ψ, θ, φ) of R = Rz(ψ)·Rx(φ)·Ry(θ); φ in [−π/2, π/2]."""
    # Clamped against rounding without min/max (a builtin call costs several times the
    # comparison, ``benchmarks/bench_sim.py --micro``; the EKF converts its attitude at every
    # IMU sample).
    s = r[7]
    s = s if s < 1.0 else 1.0
    phi = math.asin(s if s > -1.0 else -1.0)
    theta = math.atan2(-r[6], r[8])
    psi = math.atan2(-r[1], r[4])
    return psi, theta, phi


def body_rates_from_euler_rates(theta: float, phi: float, psi_dot: float, theta_dot: float,
                                phi_dot: float) -> tuple[float, float, float]:
    """Body angular velocity (p, q, r) (rad/s) from the paper Euler rates."""
    return body_rates_from_trig(math.cos(theta), math.sin(theta), math.cos(phi), math.sin(phi),
                                psi_dot, theta_dot, phi_dot)


def body_rates_from_trig(cth: float, sth: float, cph: float, sph: float, psi_dot: float,
                         theta_dot: float, phi_dot: float) -> tuple[float, float, float]:
    """``body_rates_from_euler_rates`` from the cosines and sines of θ and φ."""
    return (cth * phi_dot - sth * cph * psi_dot,
            theta_dot + sph * psi_dot,
            sth * phi_dot + cth * cph * psi_dot)


def euler_rates_from_body_rates(theta: float, phi: float, p: float, q: float,
                                r: float) -> tuple[float, float, float]:
    """(ψ̇, θ̇, φ̇) from body rates; the inverse of ``body_rates_from_euler_rates``."""
    cth, sth = math.cos(theta), math.sin(theta)
    cph, sph = math.cos(phi), math.sin(phi)
    psi_dot = (cth * r - sth * p) / cph
    phi_dot = cth * p + sth * r
    theta_dot = q - sph * psi_dot
    return psi_dot, theta_dot, phi_dot


def zyx_from_rotation(r: Mat3) -> tuple[float, float, float]:
    """Aerospace (roll, pitch, yaw) of R = Rz(yaw)·Ry(pitch)·Rx(roll), as MAVLink uses."""
    pitch = math.asin(max(-1.0, min(1.0, -r[6])))
    roll = math.atan2(r[7], r[8])
    yaw = math.atan2(r[3], r[0])
    return roll, pitch, yaw


def quat_from_rotation(r: Mat3) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z), Hamilton convention, of a rotation matrix."""
    tr = r[0] + r[4] + r[8]
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        w, x, y, z = 0.25 * s, (r[7] - r[5]) / s, (r[2] - r[6]) / s, (r[3] - r[1]) / s
    elif r[0] > r[4] and r[0] > r[8]:
        s = 2.0 * math.sqrt(1.0 + r[0] - r[4] - r[8])
        w, x, y, z = (r[7] - r[5]) / s, 0.25 * s, (r[1] + r[3]) / s, (r[2] + r[6]) / s
    elif r[4] > r[8]:
        s = 2.0 * math.sqrt(1.0 + r[4] - r[0] - r[8])
        w, x, y, z = (r[2] - r[6]) / s, (r[1] + r[3]) / s, 0.25 * s, (r[5] + r[7]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + r[8] - r[0] - r[4])
        w, x, y, z = (r[3] - r[1]) / s, (r[2] + r[6]) / s, (r[5] + r[7]) / s, 0.25 * s
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    return w, x, y, z


def rotation_from_quat(q: tuple[float, float, float, float]) -> Mat3:
    """Rotation matrix (body → NED) of a unit quaternion (w, x, y, z)."""
    w, x, y, z = q
    return (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y))


def quat_multiply(a, b) -> tuple[float, float, float, float]:
    """Hamilton product a ⊗ b."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def quat_from_rotvec(rx: float, ry: float, rz: float) -> tuple[float, float, float, float]:
    """Quaternion of a rotation vector (axis × angle, rad)."""
    angle = math.sqrt(rx * rx + ry * ry + rz * rz)
    if angle < 1e-9:
        return 1.0, 0.5 * rx, 0.5 * ry, 0.5 * rz
    s = math.sin(0.5 * angle) / angle
    return math.cos(0.5 * angle), rx * s, ry * s, rz * s


def mat_vec(r: Mat3, x: float, y: float, z: float) -> tuple[float, float, float]:
    """R·v."""
    return (r[0] * x + r[1] * y + r[2] * z, r[3] * x + r[4] * y + r[5] * z,
            r[6] * x + r[7] * y + r[8] * z)


def mat_t_vec(r: Mat3, x: float, y: float, z: float) -> tuple[float, float, float]:
    """Rᵀ·v."""
    return (r[0] * x + r[3] * y + r[6] * z, r[1] * x + r[4] * y + r[7] * z,
            r[2] * x + r[5] * y + r[8] * z)
