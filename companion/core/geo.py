"""WGS84 <-> the mission's local frame, around the mission's geographic origin.

Positions go through a local east-north-up tangent plane at the origin, then the rotation of
:func:`companion.core.frames.ned_to_mission`. ``to_local``, which every control cycle calls, is
the WGS84 geodetic -> ECEF -> ENU conversion that pymap3d performs, with everything that depends
only on the origin computed once; it agrees with pymap3d to well under a millimetre
(tests/test_geo.py). ``to_geodetic``, used only to place a course, calls pymap3d.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import pymap3d

from companion.core.frames import DEFAULT_X1_BEARING_DEG, mission_to_ned

__all__ = ["DEFAULT_ORIGIN", "LocalFrame", "Origin"]

WGS84_A = 6378137.0  # [m] semi-major axis
WGS84_F = 1.0 / 298.257223563  # flattening
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)  # first eccentricity squared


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
    """The mission frame at ``origin``: WGS84 to local metres and back (ECEF/ENU)."""
    origin: Origin

    @property
    def x1_bearing_deg(self) -> float:
        return self.origin.x1_bearing_deg

    @cached_property
    def _ecef_to_mission(self) -> tuple[float, ...]:
        """The origin's ECEF position and the rows taking an ECEF offset to (x1, x2)."""
        o = self.origin
        lat, lon = math.radians(o.latitude_deg), math.radians(o.longitude_deg)
        x0, y0, z0 = _ecef(lat, lon)
        slat, clat, slon, clon = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
        east = (-slon, clon, 0.0)  # ENU rotation at the origin (pymap3d's uvw2enu)
        north = (-slat * clon, -slat * slon, clat)
        b = math.radians(o.x1_bearing_deg)
        cb, sb = math.cos(b), math.sin(b)  # as ned_to_mission: x1 = n cb + e sb, x2 = n sb - e cb
        row1 = tuple(n * cb + e * sb for n, e in zip(north, east, strict=True))
        row2 = tuple(n * sb - e * cb for n, e in zip(north, east, strict=True))
        return (x0, y0, z0, *row1, *row2)

    def to_local(self, latitude_deg: float, longitude_deg: float) -> tuple[float, float]:
        """(latitude, longitude) in degrees -> (x1, x2) in metres."""
        x0, y0, z0, a1, b1, c1, a2, b2, c2 = self._ecef_to_mission
        x, y, z = _ecef(math.radians(latitude_deg), math.radians(longitude_deg))
        dx, dy, dz = x - x0, y - y0, z - z0
        return a1 * dx + b1 * dy + c1 * dz, a2 * dx + b2 * dy + c2 * dz

    def to_geodetic(self, x1: float, x2: float) -> tuple[float, float]:
        """(x1, x2) in metres -> (latitude, longitude) in degrees."""
        o = self.origin
        north, east = mission_to_ned(x1, x2, o.x1_bearing_deg)
        lat, lon, _ = pymap3d.enu2geodetic(east, north, 0.0, o.latitude_deg, o.longitude_deg, 0.0)
        return float(lat), float(lon)


def _ecef(lat: float, lon: float) -> tuple[float, float, float]:
    """A point on the WGS84 ellipsoid (height 0) at (lat, lon) [rad] -> ECEF [m]."""
    slat, clat = math.sin(lat), math.cos(lat)
    n = WGS84_A / math.sqrt(1.0 - WGS84_E2 * slat * slat)  # prime vertical radius
    return n * clat * math.cos(lon), n * clat * math.sin(lon), n * (1.0 - WGS84_E2) * slat
