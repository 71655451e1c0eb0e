"""A boat's polar: its steady speed at each true wind angle, at its best trim, in one true wind
speed; and what follows from it, the speed made good toward a bearing and the best angles to
beat and to run at.

A polar ``V(TWA, TWS)`` is the steady speed sailing straight at the true wind angle TWA (off
the wind's eye, 0 = head to wind, pi = dead downwind) at the sheet that makes it fastest
(Stelzer and Proell, "Autonomous sailboat navigation for short course racing", Robotics and
Autonomous Systems 56, 2008: the racing sailor's polar diagram). Toward a bearing ``b`` off
the wind the velocity made good on heading ``h`` is ``VMG(h) = V(h) cos(h - b)`` (Marchaj,
*Aero-Hydrodynamics of Sailing*); the best of it, on one tack or both, is what a boat can make
good along a leg. Upwind (and dead downwind) it is at an angle off the wind, sailed on both
tacks: the optimal beating (and running) angle.

A :class:`Polar` holds one wind speed's table; building it from a boat model (hold a heading,
sweep the sheet, keep the fastest steady speed) is :func:`companion.sim.sailing.best_polar`.

>>> p = Polar(3.0, tuple(math.radians(a) for a in (0, 45, 90, 135, 180)),
...           (0.0, 1.0, 2.0, 1.8, 1.2), (0.0,) * 5, (0.0,) * 5)
>>> round(p.speed(math.radians(-90.0)), 3), round(p.speed(math.radians(112.5)), 3)
(2.0, 1.9)
>>> round(math.degrees(p.best_beat()[0])), round(p.best_beat()[1], 3)
(45, 0.707)
>>> round(math.degrees(p.best_run()[0])), round(p.best_run()[1], 3)
(135, 1.273)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

__all__ = ["Polar"]


@dataclass(frozen=True)
class Polar:
    """The steady best-trim speed at each true wind angle in one true wind speed.

    Tuples (hashable, so a polar can key a cache) of the same length, ``angles`` increasing
    from 0 to pi."""

    wind_speed: float  # TWS [m/s]
    angles: tuple[float, ...]  # TWA [rad], 0 (head to wind) .. pi (dead downwind)
    speeds: tuple[float, ...]  # V [m/s], steady, at the best sheet
    sheets: tuple[float, ...]  # [rad] the sheet (max boom angle) that makes V
    apparent: tuple[float, ...]  # |AWA| [rad] there: where the air comes from, off the bow

    @cached_property
    def _table(self) -> tuple[np.ndarray, np.ndarray]:
        return np.asarray(self.angles, dtype=float), np.asarray(self.speeds, dtype=float)

    def speed(self, twa: float) -> float:
        """V [m/s] at the true wind angle ``twa`` [rad] (either side), interpolated."""
        a, v = self._table
        return float(np.interp(abs(math.remainder(twa, 2.0 * math.pi)), a, v))

    def made_good(self, bearing: float) -> tuple[float, float]:
        """(the best speed made good [m/s] toward ``bearing`` [rad off the wind's eye, either
        side], the heading off the eye [rad, signed as ``bearing``'s side] that makes it):
        ``max_h V(h) cos(h - bearing)`` over the table's headings on both tacks. A leg that
        is best sailed straight gives its own angle and ``V(bearing)``."""
        b = abs(math.remainder(bearing, 2.0 * math.pi))
        a, v = self._table
        vmg = v * np.cos(a - b)
        i = int(np.argmax(vmg))
        best, heading = float(vmg[i]), float(a[i])
        direct = self.speed(b)
        if direct >= best - 1e-12:  # straight along the leg is as good as the table's best
            best, heading = direct, b
        return best, math.copysign(heading, bearing if bearing != 0.0 else 1.0)

    def best_beat(self) -> tuple[float, float]:
        """(the optimal beating angle off the wind [rad], the VMG straight upwind [m/s])."""
        heading, vmg = self._best(1.0)
        return heading, vmg

    def best_run(self) -> tuple[float, float]:
        """(the best running angle off the wind's eye [rad], near pi, the VMG straight
        downwind [m/s]); pi when dead downwind is the fastest way down."""
        return self._best(-1.0)

    def _best(self, way: float) -> tuple[float, float]:
        a, v = self._table
        vmg = way * v * np.cos(a)
        i = int(np.argmax(vmg))
        return float(a[i]), float(vmg[i])

    def lines(self, step_deg: float = 15.0) -> list[str]:
        """The polar as text, every ``step_deg``: angle, speed, sheet, apparent wind."""
        out = [f"polar in {self.wind_speed:g} m/s of true wind (best steady trim):",
               "  TWA [deg]  V [m/s]  sheet [deg]  |AWA| [deg]"]
        for twa in np.arange(0.0, 180.0 + 1e-9, step_deg):
            i = int(np.argmin(np.abs(np.degrees(self._table[0]) - twa)))
            out.append(f"  {twa:9.0f}  {self.speeds[i]:7.2f}  {math.degrees(self.sheets[i]):11.0f}"
                       f"  {math.degrees(self.apparent[i]):11.0f}")
        return out
