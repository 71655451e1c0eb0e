"""The simulated world of the SITL: one boat model at a fixed physics step, the wind with its
scripted faults, and the geodetic view the vehicle's sensors report. No sockets, no clock.

A current (a river, a tide: ``SIM_TIDE_SPEED`` and ``SIM_TIDE_DIR``, ArduPilot's names) carries
the boat (:class:`companion.sim.models.InCurrent`): the velocity the GPS reports is over the
ground, the hull's through the water plus the current; the wind vane's apparent wind is the
air over the boat, the wind less that velocity over the ground.

Frames (decided with the core, see ``companion/core/frames.py``): the world is the mission frame
with its origin at home, x1 = east, x2 = north (``X1_BEARING_DEG`` = 90); latitude/longitude
come from its NED components by pymap3d's ENU conversion; yaw is reported NED (clockwise from
north). Every change of convention goes through ``companion.core.frames``.

>>> from companion.sim.models import PaperSailboat
>>> w = World(PaperSailboat(), Home(48.0, -4.5, 0.0, heading_deg=90.0), WindModel(2.0, 0.0))
>>> for _ in range(100):
...     w.step(0.0, math.pi / 4)
>>> round(w.t, 6), bool(w.state[3] > 0.5)        # 1 s of a beam reach east, wind from north
(1.0, True)
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

import numpy as np
import pymap3d

from companion.core.frames import (
    DEFAULT_X1_BEARING_DEG,
    Current,
    Wind,
    apparent_wind_angle_deg,
    compass_to_heading,
    heading_rate_to_yaw_rate,
    heading_to_compass,
    mission_to_ned,
)
from companion.sim.models import BoatModel, rk4_step, with_current
from sitl.vehicle.messages import BoatView

__all__ = ["X1_BEARING_DEG", "Home", "WindModel", "World"]

X1_BEARING_DEG = DEFAULT_X1_BEARING_DEG  # the world's +x1 points east, +x2 north


@dataclass(frozen=True)
class Home:
    """Where the boat boots: like ArduPilot SITL's ``--home LAT,LON,ALT,HEADING``."""

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0
    heading_deg: float = 0.0  # compass, clockwise from north


@dataclass
class WindModel:
    """The true wind over time: a base wind, an optional shift at a given time and optional
    gusts (a sine on the speed with a phase drawn from the seed, so runs repeat)."""

    speed: float  # [m/s]
    from_deg: float  # compass, the direction it comes FROM
    shift_at_s: float | None = None
    shift_to_from_deg: float = 0.0
    gust_amplitude: float = 0.0  # [m/s]
    gust_period_s: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        self._phase = random.Random(self.seed).uniform(0.0, 2.0 * math.pi)

    def at(self, t: float) -> tuple[float, float]:
        """(speed [m/s], from [compass deg]) at sim time t."""
        from_deg = self.from_deg
        if self.shift_at_s is not None and t >= self.shift_at_s:
            from_deg = self.shift_to_from_deg
        speed = self.speed
        if self.gust_amplitude and self.gust_period_s > 0:
            speed += self.gust_amplitude * math.sin(
                2 * math.pi * t / self.gust_period_s + self._phase
            )
        return max(speed, 0.0), from_deg % 360.0


class World:
    """One boat integrated with RK4 at a fixed step, inputs held over each step."""

    def __init__(
        self,
        model: BoatModel,
        home: Home,
        wind: WindModel,
        dt: float = 0.01,
        start_speed: float = 0.0,
        gps_dropout: tuple[float, float] | None = None,
        current: Current | None = None,
    ) -> None:
        # the water's motion, if any, carries the boat (InCurrent); still water: the model
        self.current = current if current is not None and not current.still else None
        self.model = with_current(model, self.current)
        self.home = home
        self.wind = wind
        self.dt = dt
        self.gps_dropout = gps_dropout
        self.t = 0.0
        self._steps = 0
        theta = float(compass_to_heading(math.radians(home.heading_deg), X1_BEARING_DEG))
        # one boat: a tuple of floats, the models' fast scalar path
        self.state: tuple = tuple(
            float(c) for c in model.initial_state(0.0, 0.0, theta, start_speed)
        )
        self._thetadot = 0.0
        self._geo_cache: tuple[int, tuple[float, float, float]] | None = None

    def wind_now(self) -> Wind:
        speed, from_deg = self.wind.at(self.t)
        return Wind.from_compass(speed, from_deg, X1_BEARING_DEG)

    def step(self, rudder: float, sail: float) -> None:
        """Advance one physics step with rudder u1 [rad] and sail u2 [rad]."""
        theta0 = self.state[2]
        self.state = tuple(
            rk4_step(self.model, self.state, (rudder, sail), self.wind_now(), self.dt)
        )
        self._thetadot = (self.state[2] - theta0) / self.dt
        self._steps += 1
        self.t = self._steps * self.dt

    def gps_ok(self) -> bool:
        if self.gps_dropout is None:
            return True
        start, duration = self.gps_dropout
        return not start <= self.t < start + duration

    def _ned(self) -> tuple[float, float]:
        """(north, east) [m] of the boat from home."""
        return mission_to_ned(float(self.state[0]), float(self.state[1]), X1_BEARING_DEG)

    def _geodetic(self) -> tuple[float, float, float]:
        if self._geo_cache is None or self._geo_cache[0] != self._steps:
            north, east = self._ned()
            lat, lon, alt = pymap3d.enu2geodetic(
                east, north, 0.0, self.home.lat_deg, self.home.lon_deg, self.home.alt_m
            )
            self._geo_cache = (self._steps, (float(lat), float(lon), float(alt)))
        return self._geo_cache[1]

    def view(self, unix_time_s: float = 0.0) -> BoatView:
        theta, v = float(self.state[2]), float(self.state[3])
        north, east = self._ned()
        lat, lon, alt = self._geodetic()
        speed, from_deg = self.wind.at(self.t)
        wind = Wind.from_compass(speed, from_deg, X1_BEARING_DEG)
        # the boat's velocity over the ground: through the water along the hull, plus the
        # current; the air over the boat (blowing toward, mission frame) is the wind less it
        g1, g2 = v * math.cos(theta), v * math.sin(theta)
        if self.current is not None:
            c1, c2 = self.current.components
            g1, g2 = g1 + c1, g2 + c2
        ax = wind.speed * math.cos(wind.toward) - g1
        ay = wind.speed * math.sin(wind.toward) - g2
        vn, ve = mission_to_ned(g1, g2, X1_BEARING_DEG)
        return BoatView(
            t=self.t,
            lat_deg=lat,
            lon_deg=lon,
            alt_m=alt,
            north_m=north,
            east_m=east,
            vn=vn,
            ve=ve,
            yaw_ned=float(heading_to_compass(theta, X1_BEARING_DEG)),
            yaw_rate_ned=float(np.asarray(heading_rate_to_yaw_rate(self._thetadot))),
            wind_from_deg=from_deg,
            wind_speed=speed,
            app_wind_speed=math.hypot(ax, ay),
            app_wind_dir_deg=apparent_wind_angle_deg(ax, ay, theta),
            gps_ok=self.gps_ok(),
            home_lat_deg=self.home.lat_deg,
            home_lon_deg=self.home.lon_deg,
            home_alt_m=self.home.alt_m,
            unix_time_s=unix_time_s,
        )
