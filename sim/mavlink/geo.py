"""The vehicle's home and map projection: ``planner.geodetic``'s ``Home``, under its
``sim.mavlink`` name."""

from planner.geodetic import EARTH_RADIUS_M, Home

__all__ = ["EARTH_RADIUS_M", "Home"]
