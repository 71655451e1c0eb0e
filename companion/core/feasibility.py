"""Can a real sailboat sail this path? The paper's model (eq. 20) can point anywhere; a real
boat cannot head closer than about 40-50 degrees to the true wind (its no-go zone). A path
that asks for it is reported, with where.

>>> import math
>>> from companion.core.fields import SineSlalomField
>>> from companion.core.frames import Wind
>>> paper = SineSlalomField(10.0, 10.0, 0.1)
>>> round(math.degrees(closest_to_wind(paper, Wind(2.0, -math.pi / 2))[0]))  # A/L = 1: 45 deg
45
"""

from __future__ import annotations

import math

import numpy as np

from companion.core.fields import LineField, SineSlalomField, VectorField
from companion.core.frames import Wind, wrap_pi
from companion.core.gate_path import GatePathField

__all__ = ["NO_GO_DEG", "closest_to_wind", "path_headings"]

NO_GO_DEG = 45.0  # a fair figure for a small keelboat; the SITL's realistic boat is ~45


def path_headings(field: VectorField) -> tuple[np.ndarray, np.ndarray]:
    """(x1 along the path, heading [rad] of the path's tangent there) over one period (a
    path through gates: from the first gate to the last, the rays' headings included)."""
    if isinstance(field, SineSlalomField):
        x1 = np.linspace(0.0, 2.0 * math.pi * field.wavelength, 721)
        slope = (field.amplitude / field.wavelength) * np.cos(x1 / field.wavelength)
        return x1, np.arctan2(field.direction * slope, field.direction)
    if isinstance(field, LineField):
        (a1, a2), (b1, b2) = field.start, field.end
        return np.array([a1]), np.array([math.atan2(b2 - a2, b1 - a1)])
    if isinstance(field, GatePathField):
        points, heading = field.headings()
        return points[:, 0], heading
    cycle = field.limit_cycle()  # any closed path turns through every heading
    tangent = np.roll(cycle, -1, axis=0) - cycle
    return cycle[:, 0], np.arctan2(tangent[:, 1], tangent[:, 0])


def closest_to_wind(field: VectorField, wind: Wind) -> tuple[float, float]:
    """(smallest angle [rad] between a path heading and the direction the wind comes from,
    the x1 where it happens)."""
    x1, heading = path_headings(field)
    off = np.abs(wrap_pi(heading - (wind.toward + math.pi)))
    i = int(np.argmin(off))
    return float(off[i]), float(x1[i])
