"""How the vehicle answers the setpoint stream: the drag its autopilot leaves to its
feedback, identified in flight from the telemetry, and the feed-forward that carries it.

The plan's acceleration feed-forward is the point-mass model's (Eq. 8): it knows nothing
of the airframe's drag. An autopilot that does not add the drag itself (PX4: its
position controller takes the acceleration setpoint as it is) must build it from its
velocity error and integrator, which lags (``docs/px4.md`` has what it cost on PX4 SITL).

Identification (horizontal, NED). The thrust's specific force is along the body's −z
axis: from the attitude (ATTITUDE_QUATERNION) and the vertical balance, its horizontal
part is ``f_h = −T·z_b,h`` with ``T = (g − a_z) / z_b,z``. What the vehicle does not get
of it is drag (and wind): ``f_h − a_h = c·v_h + b``, ``a_h`` the estimate's acceleration
(LOCAL_POSITION_NED's velocity, central differences over ±``DIFF_S``). Least squares of
``c`` (1/s) and a constant ``b`` per axis (a steady wind, which the autopilot's
integrator already holds) over the samples where the vehicle moves faster than
``MIN_SPEED_M_S``. The estimate is used once it rests on ``MIN_SAMPLES`` samples with
a relative standard error below ``MAX_REL_ERROR``.

When: in a manoeuvre before the plan (``bridge.response_manoeuvres``: out along the
plan's first heading and back, 4 s at up to 1.5 m/s), so that the feed-forward is
known when the plan starts: switched on in flight instead, it meets the autopilot's
integrator already carrying the drag, and the two overshoot together.

Compensation: the streamed acceleration setpoint gets ``k·v_plan`` added (horizontal),
``k`` the identified ``c``, fading in over ``FADE_S`` once identified, so that the
setpoints do not step. It is the airframe's drag: an autopilot that already adds some of
it itself (ours does, knowing its airframe: ``sim/autopilot.py``) gets that much twice.

The plan's own acceleration is scaled by the autopilot's damping of it: a velocity loop
with a derivative term on the measured acceleration (PX4's position controller adds
``−D·v̇`` to the acceleration setpoint, ``D`` = MPC_XY_VEL_D_ACC, 0.2 by default) flies
a feed-forward ``a`` as ``a/(1 + D)``, and builds the rest from a velocity error: the
setpoints carry ``(1 + D)·a``. A vehicle that does not report such a gain gets 1.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

G = 9.80665
#: half-width (vehicle s) of the central difference of the velocity
DIFF_S = 0.2
#: vehicle seconds between two identification samples
SAMPLE_S = 0.05
#: horizontal speed (m/s) below which a sample says nothing of drag
MIN_SPEED_M_S = 0.5
#: samples (at ``SAMPLE_S``: 2 s of motion) and relative standard error for a usable c
MIN_SAMPLES = 40
MAX_REL_ERROR = 0.1
#: vehicle seconds over which the feed-forward fades in once identified
FADE_S = 1.0
#: the most drag (1/s) the feed-forward carries: beyond it the fit is not believed
MAX_DRAG_PER_S = 5.0


@dataclass
class DragFit:
    """The least-squares fit so far: ``c`` (1/s), its standard error, the samples."""

    c_per_s: float | None
    stderr_per_s: float | None
    samples: int

    @property
    def usable(self) -> bool:
        return self.c_per_s is not None and self.samples >= MIN_SAMPLES and \
            self.stderr_per_s is not None and \
            self.stderr_per_s <= MAX_REL_ERROR * max(abs(self.c_per_s), 0.05) and \
            -0.5 <= self.c_per_s <= MAX_DRAG_PER_S


class DragIdentifier:
    """Accumulates the drag regression from the vehicle's attitude and velocity."""

    def __init__(self) -> None:
        self._att: deque = deque(maxlen=400)     # (t, w, x, y, z)
        self._vel: deque = deque(maxlen=400)     # (t, vn, ve, vd)
        self._next_t: float | None = None
        # normal equations of [c, bN, bE] over the rows (vN | 1 0) and (vE | 0 1)
        self._ata = [[0.0] * 3 for _ in range(3)]
        self._aty = [0.0, 0.0, 0.0]
        self._yty = 0.0
        self.samples = 0

    def attitude(self, t_s: float, q_wxyz) -> None:
        self._att.append((t_s, *q_wxyz))

    def velocity(self, t_s: float, vel_ned) -> None:
        """A velocity estimate at its stamp; takes the samples that are due."""
        vel = self._vel
        if vel and t_s <= vel[-1][0]:
            return
        vel.append((t_s, *vel_ned))
        if self._next_t is None:
            self._next_t = t_s + DIFF_S
        while self._next_t + DIFF_S <= t_s:
            self._sample(self._next_t)
            self._next_t += SAMPLE_S

    def _sample(self, t: float) -> None:
        v0, v1, v = _interp(self._vel, t - DIFF_S), _interp(self._vel, t + DIFF_S), \
            _interp(self._vel, t)
        q = _interp(self._att, t)
        if v0 is None or v1 is None or v is None or q is None:
            return
        if math.hypot(v[0], v[1]) < MIN_SPEED_M_S:
            return
        a = [(v1[k] - v0[k]) / (2.0 * DIFF_S) for k in range(3)]
        w, x, y, z = q
        norm = math.sqrt(w * w + x * x + y * y + z * z) or 1.0
        w, x, y, z = w / norm, x / norm, y / norm, z / norm
        zb = (2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y))
        if zb[2] < 0.5:
            return   # past 60 degrees of tilt: not a flight this model describes
        thrust = (G - a[2]) / zb[2]
        for axis in (0, 1):
            row = (v[axis], 1.0 if axis == 0 else 0.0, 1.0 if axis == 1 else 0.0)
            y_obs = -thrust * zb[axis] - a[axis]
            for i in range(3):
                self._aty[i] += row[i] * y_obs
                for j in range(3):
                    self._ata[i][j] += row[i] * row[j]
            self._yty += y_obs * y_obs
        self.samples += 1

    def fit(self) -> DragFit:
        """The drag coefficient and its standard error from the samples so far."""
        n = self.samples
        ata, aty = np.array(self._ata), np.array(self._aty)
        if n < 5 or abs(np.linalg.det(ata)) < 1e-9:
            return DragFit(None, None, n)
        inv = np.linalg.inv(ata)
        sol = inv @ aty
        sigma2 = max(self._yty - float(sol @ aty), 0.0) / max(1, 2 * n - 3)
        return DragFit(float(sol[0]), math.sqrt(sigma2 * max(float(inv[0, 0]), 0.0)), n)


class DragCompensation:
    """The feed-forward ``g·a + k·v`` streamed as the acceleration setpoint: ``k`` the
    drag a ``DragIdentifier`` finds in flight, or a given one (``fixed_per_s``); ``g``
    the autopilot's damping of the acceleration feed-forward (``accel_gain``, 1 until
    set). ``on=False`` identifies and logs, and adds nothing (the identification
    manoeuvre, ``ResponseManoeuvres.identify_drag``, is flown in "auto" only)."""

    def __init__(self, fixed_per_s: float | None = None, on: bool = True) -> None:
        self.identifier = DragIdentifier()
        self.fixed_per_s = fixed_per_s
        self.on = on
        self.gain_per_s = 0.0 if fixed_per_s is None else fixed_per_s
        #: the plan acceleration's scale (1 + the autopilot's velocity-loop D gain)
        self.accel_gain = 1.0
        #: vehicle time (s) the gain took effect (fading in from it); None: not yet
        self.identified_at_s: float | None = None
        self.fit = DragFit(None, None, 0)

    @property
    def mode(self) -> str:
        return "off" if not self.on else "fixed" if self.fixed_per_s is not None else "auto"

    def damping(self, velocity_d_gain: float | None) -> None:
        """The autopilot's velocity-loop derivative gain on the measured acceleration
        (1/s·s = dimensionless: m/s² of setpoint per m/s² measured), None when it does
        not report one; out of 0..2 it is not believed."""
        if velocity_d_gain is not None and math.isfinite(velocity_d_gain) and \
                0.0 <= velocity_d_gain <= 2.0:
            self.accel_gain = 1.0 + velocity_d_gain

    def observe(self, msg, state) -> bool:
        """The identification's samples from one telemetry message (pymavlink), read off
        ``state`` (the link's ``VehicleState``, already updated with it): the attitude of
        an ATTITUDE_QUATERNION, the velocity of a LOCAL_POSITION_NED. True for a
        LOCAL_POSITION_NED (what the flight's live tracking check measures)."""
        kind = msg.get_type()
        if kind == "ATTITUDE_QUATERNION":
            self.identifier.attitude(msg.time_boot_ms / 1000.0, state.q_wxyz)
        elif kind == "LOCAL_POSITION_NED":
            self.identifier.velocity(state.pos_stamp_s, state.vel_ned_m_s)
            return True
        return False

    def update(self, t_s: float) -> bool:
        """Refit; True when the drag was identified just now (once). Once identified the
        feed-forward stays as it was said and checked against the plan's limits
        (``bridge.response_manoeuvres``): a later refit (more manoeuvres) is logged in
        ``summary``'s fit, and does not step the setpoints unannounced."""
        self.fit = self.identifier.fit()
        if self.fixed_per_s is not None or not self.fit.usable or \
                self.identified_at_s is not None:
            return False
        self.gain_per_s = max(0.0, self.fit.c_per_s)
        self.identified_at_s = t_s
        return True

    def acceleration(self, t_s: float, acc, vel) -> tuple[float, float, float] | None:
        """The acceleration setpoint with the feed-forward at ``t_s`` (horizontal axes 0
        and 1 of ``acc`` and ``vel``, m/s² and m/s, in any frame whose first two axes
        are north and east); None when it adds nothing."""
        if not self.on:
            return None
        if self.fixed_per_s is not None:
            k = self.gain_per_s
        elif self.identified_at_s is None:
            k = 0.0
        else:
            k = self.gain_per_s * min(1.0, max(0.0, (t_s - self.identified_at_s) / FADE_S))
        g = self.accel_gain
        if k == 0.0 and g == 1.0:
            return None
        return (g * float(acc[0]) + k * float(vel[0]), g * float(acc[1]) + k * float(vel[1]),
                float(acc[2]))

    def summary(self, t0_plan_s: float | None, when: str) -> dict:
        """The ``/vehicle/response`` document: the fit of every sample so far, and the
        feed-forward flown."""
        fit = self.identifier.fit()
        at = self.identified_at_s
        return {"when": when, "mode": self.mode, "drag_per_s": fit.c_per_s,
                "stderr_per_s": fit.stderr_per_s, "samples": fit.samples,
                "feed_forward_per_s": self.gain_per_s if self.on else 0.0,
                "accel_gain": self.accel_gain if self.on else 1.0,
                "identified_plan_s": None if at is None or t0_plan_s is None
                else at - t0_plan_s}


#: ``/vehicle/response``'s schema (``DragCompensation.summary``)
RESPONSE_SCHEMA = {
    "title": "mintime.vehicle_response", "type": "object",
    "properties": {
        "when": {"type": "string", "description": "identified, or the plan flown"},
        "mode": {"type": "string", "description": "auto, off (identified only), fixed"},
        "drag_per_s": {"type": ["number", "null"],
                       "description": "drag identified: m/s² of acceleration lost per m/s"},
        "stderr_per_s": {"type": ["number", "null"]},
        "samples": {"type": "integer"},
        "feed_forward_per_s": {"type": "number",
                               "description": "what the acceleration setpoints carry per m/s"},
        "accel_gain": {"type": "number",
                       "description": "the plan acceleration's scale in the setpoints "
                                      "(1 + the autopilot's velocity-loop D gain)"},
        "track_kp_per_s2": {"type": "number", "description": "the outer tracking loop's "
                            "position gain (bridge.tracking_loop; 0: off)"},
        "track_kv_per_s": {"type": "number",
                           "description": "the outer tracking loop's velocity gain"},
        "identified_plan_s": {"type": ["number", "null"],
                              "description": "plan time the feed-forward took effect"}}}


def drag_compensation(spec: str | float | None) -> DragCompensation:
    """``--drag-ff``: "auto" (identify in a manoeuvre before the plan, then add it),
    "off" (identify from the plan's motion and log only: the default, None), or a drag
    (1/s) added from the start. ValueError for anything else."""
    text = "off" if spec is None else str(spec).strip().lower()
    if text == "auto":
        return DragCompensation()
    if text == "off":
        return DragCompensation(on=False)
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"--drag-ff must be auto, off or a drag in 1/s, got {spec!r}") \
            from None
    if not (math.isfinite(value) and 0.0 <= value <= MAX_DRAG_PER_S):
        raise ValueError(f"--drag-ff must be in 0..{MAX_DRAG_PER_S:g} /s, got {spec!r}")
    return DragCompensation(fixed_per_s=value)


def _interp(samples: deque, t: float):
    """Linear interpolation of ``(t, *values)`` rows at ``t``; None outside them."""
    if not samples or t < samples[0][0] or t > samples[-1][0]:
        return None
    lo, hi = 0, len(samples) - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if samples[mid][0] <= t:
            lo = mid
        else:
            hi = mid
    a, b = samples[lo], samples[hi]
    if b[0] == a[0]:
        return a[1:]
    w = (t - a[0]) / (b[0] - a[0])
    return tuple(a[k] + w * (b[k] - a[k]) for k in range(1, len(a)))
