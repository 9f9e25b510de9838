"""The planned reference: piecewise-constant controls and the exact flow between nodes.

A :class:`Trajectory` is a sequence of segments, each a start time, an interval length
h and the replayed node states and controls. ``sample(t)`` integrates the control of
the interval containing t exactly from its node (``planner.flow``), so a sample between
nodes is a true state of the point-mass model, not an interpolation.

Frames: the planner frame (x north, y east, z up) and NED for setpoints
(north = x, east = y, down = −z; yaw = ψ). This is the one place the conversion lives.
Outside [0, duration] the trajectory holds its end states' position and heading with
zero velocity, acceleration and yaw rate.

Files: ``save(path)`` writes JSON (format ``mintime.trajectory``, version 1); ``load``
validates it and raises TrajectoryFileError naming what is wrong.
"""

from __future__ import annotations

import bisect
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planner.errors import TrajectoryFileError
from planner.flow import propagate, propagate_one, rates, rates_one

FORMAT = "mintime.trajectory"
VERSION = 1


@dataclass(frozen=True)
class TrajectorySegment:
    """One segment: nodes t0_s + k·h_s, states [N, 6] ([x y z θ ψ V]), controls [N-1, 3]."""

    start: str
    end: str
    t0_s: float
    h_s: float
    states: np.ndarray
    controls: np.ndarray

    @property
    def duration_s(self) -> float:
        return self.h_s * len(self.controls)


@dataclass(frozen=True)
class TrajectorySample:
    """The reference at one time (arrays for many times: leading axis is time).

    Planner frame: ``pos_m`` (x north, y east, z up), ``vel_m_s``, ``acc_m_s2``.
    NED: ``pos_ned_m``, ``vel_ned_m_s``, ``acc_ned_m_s2``. Angles in radians:
    ``yaw_rad`` (= ψ, unwrapped), ``yaw_rate_rad_s``, ``pitch_rad`` (θ),
    ``speed_m_s`` (V), ``segment`` (index).
    """

    t_s: np.ndarray
    pos_m: np.ndarray
    vel_m_s: np.ndarray
    acc_m_s2: np.ndarray
    yaw_rad: np.ndarray
    yaw_rate_rad_s: np.ndarray
    pitch_rad: np.ndarray
    pitch_rate_rad_s: np.ndarray
    speed_m_s: np.ndarray
    accel_m_s2: np.ndarray
    segment: np.ndarray

    @property
    def pos_ned_m(self) -> np.ndarray:
        return self.pos_m * _NED

    @property
    def vel_ned_m_s(self) -> np.ndarray:
        return self.vel_m_s * _NED

    @property
    def acc_ned_m_s2(self) -> np.ndarray:
        return self.acc_m_s2 * _NED


_NED = np.array([1.0, 1.0, -1.0])


class Trajectory:
    """A planned minimum-time reference, sampled at any time (s since its start)."""

    def __init__(self, segments: list[TrajectorySegment], metadata: dict | None = None):
        if not segments:
            raise ValueError("a trajectory needs at least one segment")
        self.segments = list(segments)
        self.metadata = dict(metadata or {})
        self._t0 = np.array([s.t0_s for s in self.segments])
        self._h = np.array([s.h_s for s in self.segments])
        self._states = np.vstack([s.states[:-1] for s in self.segments])
        self._controls = np.vstack([s.controls for s in self.segments])
        self._offset = np.concatenate([[0], np.cumsum([len(s.controls) for s in self.segments])])
        last = self.segments[-1]
        self._end_state = last.states[-1]
        # Plain-float copies for the one-sample path.
        self._t0_list = self._t0.tolist()
        self._offset_list = self._offset.tolist()
        self._states_list = [tuple(r) for r in self._states.tolist()]
        self._controls_list = [tuple(r) for r in self._controls.tolist()]
        self._end_state_list = tuple(self._end_state.tolist())

    @property
    def duration_s(self) -> float:
        last = self.segments[-1]
        return last.t0_s + last.duration_s

    @property
    def segment_times_s(self) -> list[float]:
        return [s.duration_s for s in self.segments]

    def sample(self, t) -> TrajectorySample:
        """The reference at time(s) ``t`` (s): scalar in, scalars out; array in, arrays out."""
        t_arr = np.asarray(t, dtype=float)
        scalar = t_arr.ndim == 0
        if scalar:
            return self._sample_one(float(t_arr))
        t_arr = np.atleast_1d(t_arr)
        if not np.all(np.isfinite(t_arr)):
            raise ValueError("sample times must be finite")
        tc = np.clip(t_arr, 0.0, self.duration_s)
        seg = np.clip(np.searchsorted(self._t0, tc, side="right") - 1, 0, len(self.segments) - 1)
        local = tc - self._t0[seg]
        n_int = np.diff(self._offset)[seg]
        k = np.clip(np.floor(local / self._h[seg]).astype(int), 0, n_int - 1)
        tau = local - k * self._h[seg]
        idx = self._offset[seg] + k
        node, ctrl = self._states[idx], self._controls[idx].copy()
        state = propagate(node, ctrl, tau)
        outside = (t_arr < 0.0) | (t_arr > self.duration_s)
        if np.any(t_arr > self.duration_s):
            state[t_arr > self.duration_s] = self._end_state
        ctrl[outside] = 0.0
        vel, acc = rates(state, ctrl)
        vel[outside] = 0.0
        acc[outside] = 0.0
        out = TrajectorySample(
            t_s=t_arr, pos_m=state[:, :3], vel_m_s=vel, acc_m_s2=acc, yaw_rad=state[:, 4],
            yaw_rate_rad_s=ctrl[:, 1], pitch_rad=state[:, 3], pitch_rate_rad_s=ctrl[:, 0],
            speed_m_s=np.where(outside, 0.0, state[:, 5]), accel_m_s2=ctrl[:, 2], segment=seg)
        return out

    def _sample_one(self, t: float) -> TrajectorySample:
        """``sample`` for one time in plain floats: the bridge samples the plan once per
        setpoint, and numpy's per-call overhead dominates arrays of one element
        (``benchmarks/bench_bridge.py`` prints both costs)."""
        pos, vel, acc, yaw, yaw_rate, pitch, pitch_rate, speed, accel, seg = \
            self.sample_floats(t)
        return TrajectorySample(
            t_s=t, pos_m=np.array(pos), vel_m_s=np.array(vel), acc_m_s2=np.array(acc),
            yaw_rad=yaw, yaw_rate_rad_s=yaw_rate, pitch_rad=pitch,
            pitch_rate_rad_s=pitch_rate, speed_m_s=speed, accel_m_s2=accel, segment=seg)

    def sample_floats(self, t: float) -> tuple:
        """One sample as plain floats: (pos, vel, acc) 3-tuples (planner frame), then yaw,
        yaw rate, pitch, pitch rate, speed, tangential acceleration, segment index (the
        fields of ``TrajectorySample``, in its order)."""
        if not math.isfinite(t):
            raise ValueError("sample times must be finite")
        duration = self.duration_s
        outside = t < 0.0 or t > duration
        tc = min(max(t, 0.0), duration)
        seg = min(max(bisect.bisect_right(self._t0_list, tc) - 1, 0), len(self.segments) - 1)
        segment = self.segments[seg]
        n_int = len(segment.controls)
        local = tc - segment.t0_s
        k = min(max(int(local // segment.h_s), 0), n_int - 1)
        tau = local - k * segment.h_s
        idx = self._offset_list[seg] + k
        node = self._states_list[idx]
        ctrl = self._controls_list[idx]
        if t > duration:
            state = self._end_state_list
        else:
            state = propagate_one(node, ctrl, tau)
        if outside:
            ctrl = (0.0, 0.0, 0.0)
            vel = acc = (0.0, 0.0, 0.0)
            speed = 0.0
        else:
            vel, acc = rates_one(state, ctrl)
            speed = state[5]
        return (state[:3], vel, acc, state[4], ctrl[1], state[3], ctrl[0], speed, ctrl[2],
                seg)

    def nodes(self) -> tuple[np.ndarray, np.ndarray]:
        """All node times (s) and states [M, 6], segment joins included once per segment."""
        times = np.concatenate([s.t0_s + s.h_s * np.arange(len(s.states))
                                for s in self.segments])
        return times, np.vstack([s.states for s in self.segments])

    # -- files ---------------------------------------------------------------------------

    def to_dict(self) -> dict:
        return {
            "format": FORMAT,
            "version": VERSION,
            "frame": "planner: x north, y east, z up (m); angles rad; state [x y z theta psi V]"
                     ", control [theta_dot psi_dot V_dot]",
            "duration_s": self.duration_s,
            "metadata": self.metadata,
            "segments": [
                {"start": s.start, "end": s.end, "t0_s": s.t0_s, "h_s": s.h_s,
                 "states": s.states.tolist(), "controls": s.controls.tolist()}
                for s in self.segments
            ],
        }

    def save(self, path: str | Path) -> None:
        """Write the trajectory as JSON (atomically: a temporary file, then a rename)."""
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(self.to_dict(), indent=1, allow_nan=False))
        tmp.replace(path)

    @classmethod
    def from_dict(cls, doc: dict, source: str = "<trajectory>") -> Trajectory:
        def bad(msg: str) -> TrajectoryFileError:
            return TrajectoryFileError(f"{source}: {msg}")

        if not isinstance(doc, dict) or doc.get("format") != FORMAT:
            raise bad(f"not a mintime trajectory (expected format {FORMAT!r})")
        if doc.get("version") != VERSION:
            raise bad(f"unsupported version {doc.get('version')!r} (this reads {VERSION})")
        raw = doc.get("segments")
        if not isinstance(raw, list) or not raw:
            raise bad("no segments")
        segments = []
        t_expected = 0.0
        for i, s in enumerate(raw):
            where = f"segments[{i}]"
            try:
                states = np.asarray(s["states"], dtype=float)
                controls = np.asarray(s["controls"], dtype=float)
                t0, h = float(s["t0_s"]), float(s["h_s"])
                start, end = str(s["start"]), str(s["end"])
            except (KeyError, TypeError, ValueError) as exc:
                raise bad(f"{where}: missing or malformed field ({exc})") from None
            if states.ndim != 2 or states.shape[1] != 6 or controls.ndim != 2 \
                    or controls.shape[1] != 3 or len(states) != len(controls) + 1 \
                    or len(controls) < 1:
                raise bad(f"{where}: need states [N, 6] and controls [N-1, 3], got "
                          f"{states.shape} and {controls.shape}")
            if not (np.all(np.isfinite(states)) and np.all(np.isfinite(controls))
                    and math.isfinite(t0) and math.isfinite(h) and h > 0):
                raise bad(f"{where}: non-finite values or a non-positive h_s")
            if abs(t0 - t_expected) > 1e-6 * max(1.0, t_expected):
                raise bad(f"{where}: starts at {t0} s, expected {t_expected} s")
            segments.append(TrajectorySegment(start, end, t0, h, states, controls))
            t_expected = t0 + h * len(controls)
        meta = doc.get("metadata", {})
        return cls(segments, meta if isinstance(meta, dict) else {})

    @classmethod
    def load(cls, path: str | Path) -> Trajectory:
        path = Path(path)
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except OSError as exc:
            raise TrajectoryFileError(f"{path}: cannot read: {exc.strerror or exc}") from None
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise TrajectoryFileError(f"{path}: not a JSON trajectory file: {exc}") from None
        return cls.from_dict(doc, str(path))
