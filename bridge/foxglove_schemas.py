"""Builders of the Foxglove messages beyond a pose: the vehicle on a map
(``foxglove.LocationFix``), the frame that stands the NED scene upright
(``foxglove.FrameTransform``), both with their schemas in ``bridge.schemas.FOXGLOVE``;
and the pilot's figures for a Plot panel (``FIGURES``, the live view's only: not logged).

A message built here validates against Foxglove's published schema
(https://docs.foxglove.dev/docs/visualization/message-schemas). Times are
``{"sec", "nsec"}`` of the vehicle's clock (``bridge.schemas.foxglove_time``).
"""

from __future__ import annotations

import math

from bridge.schemas import foxglove_time

_TIME = {"type": "object", "title": "time",
         "properties": {"sec": {"type": "integer", "minimum": 0},
                        "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}},
         "required": ["sec", "nsec"]}

#: where the pilot's figures go (``figures``), one message per tracking step or slower
FIGURES_TOPIC = "/live/figures"
_FIGURE = {"type": ["number", "null"]}
#: the pilot's figures: what a Plot panel draws during a flight; null where not known
FIGURES = {
    "title": "mintime.live_figures", "type": "object",
    "properties": {
        "timestamp": _TIME,
        "tracking_error_m": _FIGURE | {"description": "m, the estimate's distance from "
                                                     "the plan's position now"},
        "speed_m_s": _FIGURE | {"description": "m/s, the estimate's ground speed"},
        "v_max_m_s": _FIGURE | {"description": "m/s, the plan's speed limit"},
        "link_loss_fraction": _FIGURE | {"description": "0..1, MAVLink packets lost "
                                                       "(sequence gaps) over all expected"},
    },
    "required": ["timestamp", "tracking_error_m", "speed_m_s", "v_max_m_s",
                 "link_loss_fraction"],
}

#: the frame the 3D panel stands upright: x east, y north, z up (ENU)
WORLD_FRAME = "world"
#: NED's axes in ENU: a half turn about (x + y)/sqrt(2), quaternion (x, y, z, w)
_NED_IN_ENU = {"x": math.sqrt(0.5), "y": math.sqrt(0.5), "z": 0.0, "w": 0.0}


def location_fix(lat_deg: float, lon_deg: float, alt_m: float, time_ns: int) -> dict:
    """A ``foxglove.LocationFix`` at ``lat_deg``/``lon_deg`` (WGS-84) and ``alt_m`` (m
    AMSL) stamped ``time_ns`` (the vehicle's clock, ns), its covariance unknown (MAVLink's
    GLOBAL_POSITION_INT carries none)."""
    return {"timestamp": foxglove_time(time_ns), "frame_id": "wgs84",
            "latitude": float(lat_deg), "longitude": float(lon_deg), "altitude": float(alt_m),
            "position_covariance": [0.0] * 9, "position_covariance_type": 0}


def world_to_ned(time_ns: int = 0) -> dict:
    """The ``foxglove.FrameTransform`` placing frame ``ned`` (x north, y east, z down: the
    poses' and paths' frame) in ``world`` (ENU, z up), at the same origin, so a 3D panel
    showing ``world`` has the sky up and north where a map has it."""
    return {"timestamp": foxglove_time(time_ns), "parent_frame_id": WORLD_FRAME,
            "child_frame_id": "ned", "translation": {"x": 0.0, "y": 0.0, "z": 0.0},
            "rotation": dict(_NED_IN_ENU)}


def _figure(value: float | None) -> float | None:
    """A figure as JSON carries it: NaN and infinities (not known) as null."""
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def figures(tracking_error_m: float | None, speed_m_s: float | None, v_max_m_s: float | None,
            link_loss_fraction: float | None, time_ns: int) -> dict:
    """The pilot's figures on ``FIGURES_TOPIC`` stamped ``time_ns`` (the vehicle's clock,
    ns): units as the names say; None or NaN where a figure is not known (null)."""
    return {"timestamp": foxglove_time(time_ns),
            "tracking_error_m": _figure(tracking_error_m), "speed_m_s": _figure(speed_m_s),
            "v_max_m_s": _figure(v_max_m_s),
            "link_loss_fraction": _figure(link_loss_fraction)}
