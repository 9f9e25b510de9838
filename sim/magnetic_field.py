"""The Earth's magnetic field the simulated magnetometer sees and the EKF assumes.

A real vehicle looks its local field up in the World Magnetic Model (PX4 does, from the
GNSS position); over the few hundred metres a mission covers the field is constant, so
here it is one named constant vector in NED, given by strength, inclination and
declination. The sensor model (``sim.sensors``) and the estimator (``sim.estimator``)
both read it from here, which is exactly the "known declination" assumption PX4 makes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class MagneticField:
    """A constant Earth field.

    Attributes:
        strength_gauss: total intensity |B| (gauss; the Earth's is 0.25-0.65 G).
        inclination_rad: dip angle below the horizontal, positive down (northern
            hemisphere); mid-latitudes are 55-70 deg.
        declination_rad: angle of the horizontal component east of true north.
    """

    strength_gauss: float = 0.5
    inclination_rad: float = math.radians(60.0)
    declination_rad: float = 0.0

    @property
    def ned_gauss(self) -> tuple[float, float, float]:
        """The field vector in NED (gauss)."""
        h = self.strength_gauss * math.cos(self.inclination_rad)
        return (h * math.cos(self.declination_rad), h * math.sin(self.declination_rad),
                self.strength_gauss * math.sin(self.inclination_rad))


#: Default field: 0.5 G, 60 deg dip, no declination (a mid-latitude site).
EARTH_FIELD = MagneticField()
