"""A solver's "success" is not proof: replay the controls and measure what they do.

Every segment's piecewise-constant controls are replayed from the start configuration
through the continuous dynamics (exactly, ``planner.flow``). Reported per segment:

- ``replay_error_m``: distance between where the replay ends and the end
  configuration's position.
- ``max_node_deviation_m``: largest distance between the transcription's own node
  states and the replay (for ``paper``, the error of Euler's recursion, Eq. 22).
- ``max_bound_violation``: the worst excess over any bound (V, θ at every node, which
  covers the intervals since both are affine there; every control; the interval cap),
  in SI units (m/s, rad, rad/s, m/s², s), with the name of the bound.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.flow import replay
from planner.limits import Limits


@dataclass(frozen=True)
class ReplayCheck:
    states: np.ndarray          # [N, 6] replayed node states, 3D layout
    replay_error_m: float
    end_heading_error_rad: float
    end_speed_error_m_s: float
    max_node_deviation_m: float
    max_bound_violation: float
    worst_bound: str


def replay_check(x0_3d: np.ndarray, xf_3d: np.ndarray, controls_3d: np.ndarray, h: float,
                 transcription_states_3d: np.ndarray, limits: Limits,
                 max_interval_s: float) -> ReplayCheck:
    """Replay ``controls_3d`` (held ``h`` s each) from ``x0_3d`` and check the result."""
    states = replay(x0_3d, controls_3d, h)
    end = states[-1]
    excess = {
        "speed_max_m_s": np.max(states[:, 5] - limits.speed_max_m_s),
        "speed_min_m_s": np.max(limits.speed_min_m_s - states[:, 5]),
        "pitch_max": np.max(np.abs(states[:, 3]) - limits.pitch_max_rad),
        "pitch_rate_max": np.max(np.abs(controls_3d[:, 0]) - limits.pitch_rate_max_rad_s),
        "heading_rate_max": np.max(np.abs(controls_3d[:, 1]) - limits.heading_rate_max_rad_s),
        "accel_max_m_s2": np.max(np.abs(controls_3d[:, 2]) - limits.accel_max_m_s2),
        "max_interval_s": h - max_interval_s,
    }
    worst = max(excess, key=lambda k: excess[k])
    return ReplayCheck(
        states=states,
        replay_error_m=float(np.linalg.norm(end[:3] - xf_3d[:3])),
        end_heading_error_rad=float(abs(end[4] - xf_3d[4])),
        end_speed_error_m_s=float(abs(end[5] - xf_3d[5])),
        max_node_deviation_m=float(np.max(np.linalg.norm(
            states[:, :3] - transcription_states_3d[:, :3], axis=1))),
        max_bound_violation=float(max(0.0, excess[worst])),
        worst_bound=worst if excess[worst] > 0 else "",
    )
