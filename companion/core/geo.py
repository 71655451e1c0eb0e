"""WGS84 <-> the mission's local frame, around the mission's geographic origin.

Positions go through a local east-north-up tangent plane at the origin (pymap3d), then the
rotation of :func:`companion.core.frames.ned_to_mission`; metres are exact to millimetres over the
few hundred metres of a slalom course.
"""

from __future__ import annotations

from dataclasses import dataclass

import pymap3d

from companion.core.frames import DEFAULT_X1_BEARING_DEG, mission_to_ned, ned_to_mission

__all__ = ["DEFAULT_ORIGIN", "LocalFrame", "Origin"]


@dataclass(frozen=True)
class Origin:
    """Where the mission frame sits on the Earth (WGS84)."""

    latitude_deg: float
    longitude_deg: float
    x1_bearing_deg: float = DEFAULT_X1_BEARING_DEG  # compass bearing of +x1


# Brest harbour, where the paper's authors sail: the SITL's home and the demo's course when
# neither the mission nor the command line places one.
DEFAULT_ORIGIN = Origin(48.3904, -4.4861)


@dataclass(frozen=True)
class LocalFrame:
    origin: Origin

    @property
    def x1_bearing_deg(self) -> float:
        return self.origin.x1_bearing_deg

    def to_local(self, latitude_deg: float, longitude_deg: float) -> tuple[float, float]:
        """(latitude, longitude) in degrees -> (x1, x2) in metres."""
        o = self.origin
        east, north, _ = pymap3d.geodetic2enu(latitude_deg, longitude_deg, 0.0,
                                              o.latitude_deg, o.longitude_deg, 0.0)
        x1, x2 = ned_to_mission(north, east, o.x1_bearing_deg)
        return float(x1), float(x2)

    def to_geodetic(self, x1: float, x2: float) -> tuple[float, float]:
        """(x1, x2) in metres -> (latitude, longitude) in degrees."""
        o = self.origin
        north, east = mission_to_ned(x1, x2, o.x1_bearing_deg)
        lat, lon, _ = pymap3d.enu2geodetic(east, north, 0.0, o.latitude_deg, o.longitude_deg, 0.0)
        return float(lat), float(lon)
