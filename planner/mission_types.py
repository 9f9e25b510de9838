"""The planner's mission: configurations q_i (Eq. 3) plus limits, in SI units.

The types every mission reader builds (the TOML files of ``planner.mission``, the
ground-station waypoint files through ``planner.waypoint_mission``) and the planner
solves. They import no reader, so that every reader can import them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from planner.limits import TABLE_I, Limits
from planner.model import PointMassModel

#: height above home (m) a 2d mission is flown at when its file gives none
DEFAULT_ALTITUDE_M = 2.5
#: cap on the node interval h = t_f / (N - 1) (s) when the file gives none
DEFAULT_MAX_INTERVAL_S = 5.0


@dataclass(frozen=True)
class Configuration:
    """A configuration q_i (Eq. 3) in the planner frame, SI units.

    Attributes:
        name: label used in messages ("q1").
        x_m, y_m, z_m: position, x north, y east, z up (m).
        pitch_rad: flight-path angle θ (= pitch, Eq. 5).
        heading_rad: ψ from north toward east (Eq. 6), not wrapped.
        speed_m_s: V.
    """

    name: str
    x_m: float
    y_m: float
    z_m: float
    pitch_rad: float
    heading_rad: float
    speed_m_s: float

    @property
    def position_m(self) -> np.ndarray:
        """[x, y, z] in the planner frame (m)."""
        return np.array([self.x_m, self.y_m, self.z_m])

    def state(self, model: PointMassModel) -> np.ndarray:
        """This configuration as a state vector of ``model`` (Eq. 13, or its 2D form)."""
        if model.dim == 2:
            return np.array([self.x_m, self.y_m, self.heading_rad, self.speed_m_s])
        return np.array([self.x_m, self.y_m, self.z_m, self.pitch_rad, self.heading_rad,
                         self.speed_m_s])

    def to_file_units(self, dim: int) -> dict[str, Any]:
        out: dict[str, Any] = {"name": self.name, "x_m": self.x_m, "y_m": self.y_m}
        if dim == 3:
            out["z_m"] = self.z_m
            out["pitch_deg"] = math.degrees(self.pitch_rad)
        out["heading_deg"] = math.degrees(self.heading_rad)
        out["speed_m_s"] = self.speed_m_s
        return out


@dataclass(frozen=True)
class Mission:
    """A parsed, validated mission (not yet checked against its limits: see feasibility)."""

    name: str
    dim: int
    configurations: tuple[Configuration, ...]
    limits: Limits = TABLE_I
    nodes_per_segment: int = 84
    altitude_m: float = DEFAULT_ALTITUDE_M
    max_interval_s: float = DEFAULT_MAX_INTERVAL_S
    description: str = ""
    source: str = field(default="", compare=False)
    source_text: str = field(default="", compare=False, repr=False)
    #: the interior headings and speeds are guesses, not requirements (a waypoint
    #: mission: ``planner.waypoint_mission``): ``plan_mission`` then plans jointly
    free_interior: bool = False
    #: per-segment caps on V_max (a DO_CHANGE_SPEED), or () for the limits' everywhere
    segment_speed_max_m_s: tuple[float, ...] = ()
    #: what the reader left out, one line each (items of a ground-station file the
    #: planner cannot use)
    notes: tuple[str, ...] = field(default=(), compare=False)

    @property
    def model(self) -> PointMassModel:
        return PointMassModel(self.dim)

    @property
    def segments(self) -> list[tuple[Configuration, Configuration]]:
        c = self.configurations
        return list(zip(c[:-1], c[1:], strict=True))

    def with_nodes(self, n: int) -> Mission:
        return replace(self, nodes_per_segment=n)

    def segment_limits(self, i: int) -> Limits:
        """The limits of segment ``i`` (0-based): the mission's, with its speed cap."""
        caps = self.segment_speed_max_m_s
        if not caps or caps[i] >= self.limits.speed_max_m_s:
            return self.limits
        return replace(self.limits, speed_max_m_s=caps[i])

    def configuration_speed_max_m_s(self, k: int) -> float:
        """The highest speed configuration ``k`` may have: the lower cap of the segments
        it joins."""
        n_seg = len(self.configurations) - 1
        near = [i for i in (k - 1, k) if 0 <= i < n_seg]
        return min(self.segment_limits(i).speed_max_m_s for i in near)
