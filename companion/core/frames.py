"""Angle and frame conventions, converted in this one place.

Three conventions meet in this project; every angle's name says which one it is in.

* **Mission frame** (inside the core): a local Cartesian frame (x1, x2) in metres, with x2
  90 degrees counter-clockwise from x1 seen from above. Angles (``heading``, ``*_rad``) are
  radians, counter-clockwise from +x1. With no geographic origin, +x1 points east.
* **Compass / NED** (at the edges: YAML, MAVLink, the CLI): degrees or radians clockwise from
  north (``*_compass_deg``, ``yaw_ned``).
* **Wind**: sailors and ArduPilot give the direction the wind comes *from*
  (``wind_from_compass_deg``); the model of paper eq. 20 wants the direction it blows *toward*
  in the mission frame (``wind_toward_rad``).
* **Current** (a river, a tide): charts and the mission file give the direction the water
  sets *toward* (``toward_compass_deg``, a sailor's "set"); ArduPilot's ``SIM_TIDE_DIR`` the
  direction it comes *from*. The models want it *toward* in the mission frame.

The mission frame is tied to the compass by ``x1_bearing_deg``, the compass bearing of +x1
(90 = east, the default).

>>> float(compass_to_heading(math.radians(90.0), x1_bearing_deg=90.0))  # due east is +x1
0.0
>>> round(math.degrees(wind_from_to_toward(0.0, x1_bearing_deg=90.0)), 6)  # northerly -> -x2
-90.0
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Generic, TypeAlias, TypeVar, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from companion.core.numeric import Num

__all__ = [
    "DEFAULT_X1_BEARING_DEG",
    "Current",
    "Wind",
    "apparent_wind_angle_deg",
    "compass_deg",
    "compass_to_heading",
    "heading_rate_to_yaw_rate",
    "heading_to_compass",
    "mission_to_ned",
    "ned_direction",
    "ned_to_mission",
    "velocity_to_ned",
    "wind_from_to_toward",
    "wind_toward_to_from",
    "wind_vector_from",
    "wrap_pi",
    "wrap_two_pi",
]

DEFAULT_X1_BEARING_DEG = 90.0  # +x1 east, +x2 north
_TWO_PI = 2.0 * math.pi
# what the array forms of these functions take: arrays, or lists of numbers (a float is the
# scalar form, typed apart: a float in, a float out)
Values: TypeAlias = NDArray[Any] | Sequence[float]
# a wind's components: floats (one wind) or arrays (a wind per boat of a batch)
N = TypeVar("N", float, NDArray[np.float64])


@overload
def wrap_pi(angle: float) -> float: ...
@overload
def wrap_pi(angle: Values) -> NDArray[np.float64]: ...
def wrap_pi(angle: ArrayLike) -> Num:
    """Wrap to [-pi, pi): the sawtooth of paper §2.2, ``2 atan(tan(x/2))``; a float stays a
    float, anything else becomes an array.

    >>> wrap_pi(3 * math.pi / 2)
    -1.5707963267948966
    """
    if type(angle) is float:  # one boat: the guidance wraps several angles each cycle
        return (angle + math.pi) % _TWO_PI - math.pi
    if not isinstance(angle, float | np.ndarray):
        angle = np.asarray(angle, dtype=float)
    return (angle + math.pi) % _TWO_PI - math.pi  # floor modulo, as np.mod


def wrap_two_pi(angle: ArrayLike) -> NDArray[np.float64]:
    """Wrap to [0, 2 pi)."""
    return np.mod(np.asarray(angle, dtype=float), 2.0 * math.pi)


@overload
def compass_to_heading(yaw_ned: float, x1_bearing_deg: float = ...) -> float: ...
@overload
def compass_to_heading(yaw_ned: Values, x1_bearing_deg: float = ...) -> NDArray[np.float64]: ...
def compass_to_heading(yaw_ned: ArrayLike,
                       x1_bearing_deg: float = DEFAULT_X1_BEARING_DEG) -> Num:
    """Compass/NED yaw (rad, clockwise from north) -> mission heading (rad, CCW from +x1); a
    float stays a float (every live cycle converts one), anything else becomes an array."""
    if isinstance(yaw_ned, float):
        return wrap_pi(math.radians(x1_bearing_deg) - yaw_ned)
    return wrap_pi(math.radians(x1_bearing_deg) - np.asarray(yaw_ned, dtype=float))


def heading_to_compass(heading: ArrayLike,
                       x1_bearing_deg: float = DEFAULT_X1_BEARING_DEG) -> NDArray[np.float64]:
    """Mission heading (rad, CCW from +x1) -> compass/NED yaw (rad, clockwise from north, 0..2pi).

    The inverse of :func:`compass_to_heading`.
    """
    return wrap_two_pi(math.radians(x1_bearing_deg) - np.asarray(heading, dtype=float))


@overload
def ned_to_mission(north: float, east: float,
                   x1_bearing_deg: float = ...) -> tuple[float, float]: ...
@overload
def ned_to_mission(north: Num, east: Num, x1_bearing_deg: float = ...) -> tuple[Num, Num]: ...
def ned_to_mission(north: Num, east: Num,
                   x1_bearing_deg: float = DEFAULT_X1_BEARING_DEG) -> tuple[Num, Num]:
    """A vector (north, east) -> its mission-frame components (along x1, along x2).

    +x1 points at compass bearing b, so its unit vector is (north, east) = (cos b, sin b);
    +x2, 90 degrees counter-clockwise, is (sin b, -cos b).

    >>> [round(float(c), 9) for c in ned_to_mission(1.0, 0.0)]  # north is +x2 by default
    [0.0, 1.0]
    """
    b = math.radians(x1_bearing_deg)
    cb, sb = math.cos(b), math.sin(b)
    return north * cb + east * sb, north * sb - east * cb


@overload
def mission_to_ned(v1: float, v2: float,
                   x1_bearing_deg: float = ...) -> tuple[float, float]: ...
@overload
def mission_to_ned(v1: Num, v2: Num, x1_bearing_deg: float = ...) -> tuple[Num, Num]: ...
def mission_to_ned(v1: Num, v2: Num,
                   x1_bearing_deg: float = DEFAULT_X1_BEARING_DEG) -> tuple[Num, Num]:
    """Inverse of :func:`ned_to_mission`: mission components -> (north, east)."""
    b = math.radians(x1_bearing_deg)
    cb, sb = math.cos(b), math.sin(b)
    return v1 * cb + v2 * sb, v1 * sb - v2 * cb


@overload
def velocity_to_ned(speed: float, heading: float,
                    x1_bearing_deg: float = ...) -> tuple[float, float]: ...
@overload
def velocity_to_ned(speed: ArrayLike, heading: ArrayLike,
                    x1_bearing_deg: float = ...) -> tuple[Num, Num]: ...
def velocity_to_ned(speed: ArrayLike, heading: ArrayLike,
                    x1_bearing_deg: float = DEFAULT_X1_BEARING_DEG) -> tuple[Num, Num]:
    """Speed [m/s] along a mission heading (rad, CCW from +x1) -> velocity (north, east) [m/s].

    >>> [round(float(c), 9) for c in velocity_to_ned(2.0, math.pi / 2)]  # along +x2: north
    [2.0, 0.0]
    """
    if isinstance(speed, float) and isinstance(heading, float):  # one boat: stay in floats
        return mission_to_ned(speed * math.cos(heading), speed * math.sin(heading), x1_bearing_deg)
    v, theta = np.asarray(speed, dtype=float), np.asarray(heading, dtype=float)
    return mission_to_ned(v * np.cos(theta), v * np.sin(theta), x1_bearing_deg)


@overload
def heading_rate_to_yaw_rate(heading_rate: float) -> float: ...
@overload
def heading_rate_to_yaw_rate(heading_rate: Values) -> NDArray[np.float64]: ...
def heading_rate_to_yaw_rate(heading_rate: ArrayLike) -> Num:
    """Mission heading rate (rad/s, CCW positive) -> NED yaw rate (rad/s, clockwise positive).

    The bearing of +x1 is a constant offset, so it does not enter.

    >>> heading_rate_to_yaw_rate(0.25)
    -0.25
    """
    if isinstance(heading_rate, float):
        return -heading_rate
    return -np.asarray(heading_rate, dtype=float)


@overload
def yaw_rate_to_heading_rate(yaw_rate_ned: float) -> float: ...
@overload
def yaw_rate_to_heading_rate(yaw_rate_ned: Values) -> NDArray[np.float64]: ...
def yaw_rate_to_heading_rate(yaw_rate_ned: ArrayLike) -> Num:
    """NED yaw rate (rad/s, clockwise positive) -> mission heading rate (rad/s, CCW positive);
    the inverse of :func:`heading_rate_to_yaw_rate`.

    >>> yaw_rate_to_heading_rate(0.25)
    -0.25
    """
    if isinstance(yaw_rate_ned, float):
        return heading_rate_to_yaw_rate(yaw_rate_ned)  # the same sign flip, read the other way
    return heading_rate_to_yaw_rate(np.asarray(yaw_rate_ned, dtype=float))


@overload
def ned_direction(north: float, east: float) -> float: ...
@overload
def ned_direction(north: Values, east: Values) -> NDArray[np.float64]: ...
@overload
def ned_direction(north: Num, east: Num) -> Num: ...
def ned_direction(north: ArrayLike, east: ArrayLike) -> Num:
    """The compass direction a vector (north, east) points to: NED radians clockwise from
    north, in (-pi, pi] (e.g. a velocity's course over ground).

    >>> round(math.degrees(ned_direction(-1.0, -1.0)), 6)  # toward the south-west
    -135.0
    """
    if isinstance(north, float | int) and isinstance(east, float | int):
        return math.atan2(east, north)
    return np.arctan2(east, north)


@overload
def compass_deg(yaw_ned: float) -> float: ...
@overload
def compass_deg(yaw_ned: Values) -> NDArray[np.float64]: ...
def compass_deg(yaw_ned: ArrayLike) -> Num:
    """Compass/NED radians (clockwise from north) -> compass degrees in [0, 360), as MAVLink's
    headings and courses want them; a float stays a float.

    >>> compass_deg(-math.pi / 2)  # west
    270.0
    """
    if isinstance(yaw_ned, float | int):
        return math.degrees(yaw_ned) % 360.0
    return np.mod(np.degrees(np.asarray(yaw_ned, dtype=float)), 360.0)


def apparent_wind_angle_deg(air1: float, air2: float, heading: float) -> float:
    """The apparent wind as a wind vane gives it (ArduPilot's ``AppWndDir``).

    Takes the air's velocity over the boat (air1, air2) [m/s] in the mission frame, blowing
    TOWARD, and the boat's mission heading (rad, CCW from +x1); returns the direction the
    apparent wind comes FROM, degrees clockwise from the bow in [-180, 180): 0 = head to wind,
    + = over the starboard side. Floats only: it is on the SITL's per-message path.

    >>> apparent_wind_angle_deg(-1.0, 0.0, 0.0)  # heading +x1, air blowing at -x1: on the nose
    0.0
    >>> apparent_wind_angle_deg(0.0, 1.0, 0.0)  # air blowing toward +x2 (port): from starboard
    90.0
    """
    from_rad = math.atan2(-air2, -air1)  # where it comes FROM, mission frame, CCW
    from_bow_deg = -math.degrees(float(wrap_pi(from_rad - heading)))  # clockwise from the bow
    return ((from_bow_deg + 180.0) % 360.0) - 180.0


def wind_vector_from(north: float, east: float) -> tuple[float, float]:
    """A wind vector (m/s blowing toward north, east; MAVLink's WIND_COV) -> (speed, compass
    degrees it comes FROM, in [0, 360)).

    >>> wind_vector_from(-2.0, 0.0)  # blowing toward the south: a northerly
    (2.0, 0.0)
    >>> wind_vector_from(0.0, 3.0)[1]  # blowing toward the east comes from the west
    270.0
    """
    return math.hypot(north, east), compass_deg(ned_direction(-north, -east))


@overload
def wind_from_to_toward(wind_from_compass_deg: float, x1_bearing_deg: float = ...) -> float: ...
@overload
def wind_from_to_toward(wind_from_compass_deg: Values,
                        x1_bearing_deg: float = ...) -> NDArray[np.float64]: ...
def wind_from_to_toward(
    wind_from_compass_deg: ArrayLike, x1_bearing_deg: float = DEFAULT_X1_BEARING_DEG
) -> Num:
    """Wind direction FROM, compass degrees -> direction it blows TOWARD, mission radians; a
    float stays a float (the live loop converts the autopilot's WIND every cycle)."""
    if isinstance(wind_from_compass_deg, float):
        return compass_to_heading(math.radians(wind_from_compass_deg + 180.0), x1_bearing_deg)
    toward_compass = np.radians(np.asarray(wind_from_compass_deg, dtype=float) + 180.0)
    return compass_to_heading(toward_compass, x1_bearing_deg)


def wind_toward_to_from(
    wind_toward_rad: ArrayLike, x1_bearing_deg: float = DEFAULT_X1_BEARING_DEG
) -> NDArray[np.float64]:
    """Inverse of :func:`wind_from_to_toward`: mission 'toward' radians -> compass 'from' degrees
    in [0, 360)."""
    toward_compass = np.degrees(heading_to_compass(wind_toward_rad, x1_bearing_deg))
    return np.mod(toward_compass + 180.0, 360.0)


@dataclass(frozen=True)
class Wind(Generic[N]):
    """The true wind in the mission frame, as the model of paper eq. 20 takes it: floats, or
    arrays of a wind per boat (``Wind[float]``, ``Wind[NDArray[np.float64]]``).

    >>> w = Wind.from_compass(2.0, wind_from_compass_deg=0.0)  # 2 m/s from the north
    >>> round(w.toward, 6), round(w.from_compass_deg(), 6)
    (-1.570796, 0.0)
    """

    speed: N  # a_w [m/s]; arrays: a wind per boat of a batch (a sweep of winds)
    toward: N  # psi_w [rad], mission frame: the direction the wind blows TOWARD

    @classmethod
    def from_compass(
        cls,
        speed: float,
        wind_from_compass_deg: float,
        x1_bearing_deg: float = DEFAULT_X1_BEARING_DEG,
    ) -> Wind[float]:
        return Wind(speed, float(wind_from_to_toward(wind_from_compass_deg, x1_bearing_deg)))

    def from_compass_deg(self, x1_bearing_deg: float = DEFAULT_X1_BEARING_DEG) -> float:
        """The direction the wind comes FROM, compass degrees in [0, 360)."""
        return float(wind_toward_to_from(self.toward, x1_bearing_deg))


@dataclass(frozen=True)
class Current:
    """The water's velocity over the ground (a river, a tide) in the mission frame: its speed
    and the direction it sets TOWARD, as charts give a tidal stream's set and drift.

    >>> c = Current.from_compass(0.5, toward_compass_deg=0.0)  # 0.5 m/s setting north
    >>> [round(v, 9) for v in c.components], round(c.toward_compass_deg(), 6)
    ([0.0, 0.5], 0.0)
    """

    speed: float  # [m/s]
    toward: float  # [rad], mission frame: the direction the water moves TOWARD

    @classmethod
    def from_compass(cls, speed: float, toward_compass_deg: float,
                     x1_bearing_deg: float = DEFAULT_X1_BEARING_DEG) -> Current:
        return cls(float(speed), compass_to_heading(math.radians(toward_compass_deg),
                                                    x1_bearing_deg))

    @classmethod
    def from_ardupilot(cls, speed: float, from_compass_deg: float,
                       x1_bearing_deg: float = DEFAULT_X1_BEARING_DEG) -> Current:
        """ArduPilot's ``SIM_TIDE_SPEED`` and ``SIM_TIDE_DIR``, the direction the tide comes
        FROM (``SIM_Sailboat.cpp``: its velocity is ``-speed (cos dir, sin dir)`` north, east)."""
        return cls.from_compass(speed, from_compass_deg + 180.0, x1_bearing_deg)

    def toward_compass_deg(self, x1_bearing_deg: float = DEFAULT_X1_BEARING_DEG) -> float:
        """The direction the water sets TOWARD, compass degrees in [0, 360)."""
        return float(np.degrees(heading_to_compass(self.toward, x1_bearing_deg)))

    @property
    def components(self) -> tuple[float, float]:
        """(c1, c2) [m/s]: the current along x1 and x2."""
        return self.speed * math.cos(self.toward), self.speed * math.sin(self.toward)

    @property
    def still(self) -> bool:
        """No current: the models run exactly as without one."""
        return self.speed == 0.0
