"""Angle wrapping, one convention for the vehicle's controllers and the companion's
setpoints, so that a heading means the same on both sides of the wire."""

from __future__ import annotations

import math


def wrap_pi(angle: float) -> float:
    """``angle`` (rad) wrapped to [−π, π): the same direction, the smallest magnitude."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi
