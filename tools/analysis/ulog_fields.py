"""The fields of PX4's topics as the analysis reads them across PX4's releases, and the
figures each one feeds.

PX4's message definitions (``msg/*.msg``) changed over the releases since v1.5, the first
to log ULog; every field below is read where the log has it, and one the log lacks drops
only the figures it feeds, which ``absent`` names in ``missing``:

- ``vehicle_local_position`` (and SITL's ``_groundtruth``, the same message): ``x y z``,
  ``vx vy vz``, ``eph epv``, ``ref_lat ref_lon`` since v1.5; ``evh evv`` since v1.6
  (2017-03); ``timestamp_sample`` since v1.12 (2020-09; before it, ``timestamp``; SITL's
  ground truth of some releases leaves it 0);
- ``vehicle_attitude`` (and ``_groundtruth``): ``q[4]`` in every release;
- ``trajectory_setpoint``: none before v1.9 (the position setpoint is then
  ``vehicle_local_position_setpoint``'s ``x y z``, in every release); v1.9 to v1.13 a
  ``vehicle_local_position_setpoint`` message (``x y z``); from v1.14 its own message
  (``position[3]``, 2022-05) (``SETPOINT_FIELDS``);
- ``vehicle_attitude_setpoint``: ``q_d[4]`` in every release, with ``q_d_valid`` until
  v1.10 (2020-02: a row it marks invalid is not a setpoint); ``roll_body pitch_body
  yaw_body`` until v1.15 (2024-08), read where ``q_d`` is not valid;
- ``vehicle_status``: ``nav_state``, ``arming_state``, ``failsafe`` in every release;
  ``vehicle_land_detected``: ``landed``; ``failsafe_flags`` from v1.14 (2022-10).
"""

from __future__ import annotations

import math

import numpy as np

#: topic -> [(fields, the figures they feed)], each group named in ``missing`` when a
#: field of it is absent
FIGURES: dict[str, list[tuple[tuple[str, ...], str]]] = {
    "vehicle_local_position": [
        (("x", "y", "z"), "the estimated position (distance, setpoint tracking, position "
                          "estimation error)"),
        (("vx", "vy", "vz"), "the estimated velocity (speeds, velocity estimation error)"),
        (("eph", "epv"), "the position's 1-sigma (its 2-sigma share: "
                         "estimation_inside_2sigma)"),
        (("evh", "evv"), "the velocity's 1-sigma (its 2-sigma share in estimation."
                         "velocity)")],
    "vehicle_local_position_groundtruth": [
        (("x", "y", "z"), "the true position (tracking and estimation against the truth)"),
        (("vx", "vy", "vz"), "the true velocity (velocity estimation error)")],
    "vehicle_status": [(("failsafe",), "vehicle_status's failsafe events")],
    "vehicle_land_detected": [
        (("landed",), "the landed state (tracking counts the ground too)")],
}

#: (topic, the position setpoint's fields), newest release first
SETPOINT_FIELDS = (("trajectory_setpoint", ("position[0]", "position[1]", "position[2]")),
                   ("trajectory_setpoint", ("x", "y", "z")),
                   ("vehicle_local_position_setpoint", ("x", "y", "z")))
#: vehicle_attitude_setpoint's Euler angles (until v1.15)
EULER_SETPOINT = ("roll_body", "pitch_body", "yaw_body")
#: a quaternion this far from unit norm is not an attitude (an unset or invalid row)
UNIT_TOLERANCE = 0.1


def columns(data: dict, *names: str) -> np.ndarray:
    """The columns ``names`` [N, k] as floats; a column the topic lacks is NaN."""
    n = len(data["timestamp"])
    with np.errstate(invalid="ignore", over="ignore"):
        cols = [np.asarray(data[k], dtype=float) if k in data else np.full(n, math.nan)
                for k in names]
    return np.column_stack(cols).reshape(n, len(names))


def absent(topic: str, data: dict) -> str | None:
    """What ``topic``'s missing fields drop (``FIGURES``), or None if it has them all."""
    gone = [(tuple(k for k in fields if k not in data), what)
            for fields, what in FIGURES.get(topic, []) if any(k not in data for k in fields)]
    if not gone:
        return None
    return (f"{topic} has no {', '.join(k for fields, _ in gone for k in fields)}: not "
            "computed: " + "; ".join(what for _, what in gone))


def quaternions(data: dict, prefix: str, valid: str | None = None) -> np.ndarray | None:
    """``prefix[0..3]`` [N, 4] (w, x, y, z); NaN rows where not a unit quaternion or
    marked invalid by field ``valid``; None if the topic has no such quaternion."""
    names = [f"{prefix}[{k}]" for k in range(4)]
    if not all(n in data for n in names):
        return None
    q = columns(data, *names)
    bad = ~(np.abs(np.linalg.norm(q, axis=1) - 1.0) <= UNIT_TOLERANCE)
    if valid is not None and valid in data:
        bad |= np.asarray(data[valid]) == 0
    q[bad] = math.nan
    return q


def stamps_key(data: dict) -> str:
    """The stamp of the sample (``timestamp_sample``, v1.12 on, where set), else the
    stamp of publication (``timestamp``)."""
    t = data.get("timestamp_sample")
    return "timestamp_sample" if t is not None and np.any(t) else "timestamp"
