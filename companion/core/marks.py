"""Marks: buoys the boat must leave on one side, and the arc its path takes around one.

A mark is its centre, the side it is left on and the clearance the boat keeps from it. Left to
port (:data:`PORT`), the boat goes round it counter-clockwise seen from above, the mark on its
left; to starboard (:data:`STARBOARD`), clockwise. Angles are the mission frame's (radians,
counter-clockwise from +x1).

**The arc.** The path reaches the circle of radius ``clearance`` round the mark along the
tangent from where the boat comes from, follows the circle in the rounding sense, and leaves it
along the tangent toward where it goes next: with d the distance from the point P before to
the centre M, the way in is ``bearing(P -> M) - side asin(r / d)``, the way out
``bearing(M -> Q) + side asin(r / d)``, and a point of the circle where the way is h lies at the
polar angle ``h - side pi/2``. The arc is given as points on the circle no more than 60 deg
apart with the circle's curvature ``side / r`` prescribed there (the path through gates then
joins them with the same curvature continuity as anywhere else), its middle point the apex. A
course that barely turns at the mark passes it at the apex alone.

**When it counts** (the Racing Rules' string rule, as a judge sees one mark): the boat crosses,
going the course's way, the ray from the mark outward through the apex, the direction that
bisects the way in and the way out pointing away from the course. A boat that touches the ray
from the wrong side, or turns back before reaching it, has not rounded: the crossing must be
forward (:func:`companion.core.gates.crosses`). The ray is a gate of the tracker: the segment
from the mark to ``reach`` metres out, crossed along the circle's tangent at the apex.

>>> r = rounding(Mark((0.0, 0.0), PORT, 5.0), before=(0.0, -50.0), after=(-10.0, -50.0))
>>> [round(math.degrees(g.direction)) % 360 for g in r.points]  # up the east side, round, down
[84, 113, 144, 174, 205, 236, 264]
>>> r.apex, [round(c, 2) for c in r.judge.center], round(math.degrees(r.judge.direction)) % 360
(3, [1.24, 12.44], 174)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.core.gates import Gate

__all__ = ["MIN_ARC", "PORT", "SIDES", "STARBOARD", "Mark", "Rounding", "clearance_that_works",
           "rounding"]

PORT, STARBOARD = 1, -1  # the side the mark is left on: +1 counter-clockwise round it
SIDES = {"port": PORT, "starboard": STARBOARD}
MIN_ARC = math.radians(15.0)  # a turn smaller than this passes the mark at its apex alone
_ARC_STEP = math.radians(60.0)  # the largest angle between two points of the arc
_BACK_TURN = math.radians(30.0)  # a turn the other way up to this is a pass, not a loop
_SPIRAL = 0.5  # [rad] turned by each spiral between a leg and the circle (at most)
_MIN_GAP = 1.0  # [m]: points of the arc at least this far apart (twice the same-place distance)


@dataclass(frozen=True)
class Mark:
    """A buoy the boat leaves on ``side`` (PORT or STARBOARD), ``clearance`` metres off."""

    center: tuple[float, float]  # [m], mission frame
    side: int  # PORT (+1) or STARBOARD (-1)
    clearance: float  # [m]: the radius of the path's arc round it

    def __post_init__(self) -> None:
        if self.side not in (PORT, STARBOARD):
            raise ValueError(f"a mark's side is PORT (+1) or STARBOARD (-1), got {self.side}")
        if not self.clearance > 0.0:
            raise ValueError(f"a mark's clearance must be positive, got {self.clearance}")

    @property
    def side_name(self) -> str:
        return "port" if self.side == PORT else "starboard"


@dataclass(frozen=True)
class Rounding:
    """How the path goes round one mark, and the line that counts it."""

    points: tuple[Gate, ...]  # on the arc, in order (width 0: points of the path)
    apex: int  # the index in ``points`` of the apex
    curvatures: tuple[float | None, ...]  # [1/m] prescribed at each point (None: not)
    judge: Gate  # the outward ray: crossed forward, the mark is rounded
    turn: float  # [rad] how far the course turns round the mark, in the rounding sense


def rounding(mark: Mark, before: tuple[float, float], after: tuple[float, float],
             reach: float | None = None) -> Rounding:
    """The arc round ``mark`` for a boat coming from ``before`` and going on to ``after`` (the
    points of the path on either side), and its judge: the ray from the mark out to ``reach``
    metres (default: the clearance plus 20 m). ValueError when ``before`` or ``after`` is
    within the clearance of the mark (no tangent)."""
    (mx, my), r, side = mark.center, mark.clearance, mark.side
    d_in, d_out = math.dist(before, mark.center), math.dist(mark.center, after)
    if min(d_in, d_out) <= r:
        d = min(d_in, d_out)
        works = clearance_that_works(d)
        raise ValueError(f"a point of the path is {d:.2f} m from the mark, inside its "
                         f"clearance of {r:g} m: a clearance_m of {works} m works")
    way_in = math.atan2(my - before[1], mx - before[0]) - side * math.asin(r / d_in)
    way_out = math.atan2(after[1] - my, after[0] - mx) + side * math.asin(r / d_out)
    phi_in = way_in - side * 0.5 * math.pi
    phi_out = way_out - side * 0.5 * math.pi
    turn = (side * (phi_out - phi_in) + _BACK_TURN) % (2.0 * math.pi) - _BACK_TURN
    phi_apex = phi_in + side * 0.5 * turn
    if turn < MIN_ARC:
        points: tuple[Gate, ...] = (_on_circle(mark, phi_apex),)
        apex, curvatures = 0, (None,)  # type: tuple[int, tuple[float | None, ...]]
    else:
        points, apex, curvatures = _arc(mark, phi_in, way_in, way_out, turn)
    length = r + 20.0 if reach is None else reach
    ux, uy = math.cos(phi_apex), math.sin(phi_apex)
    judge = Gate((mx + 0.5 * length * ux, my + 0.5 * length * uy), length,
                 phi_apex + side * 0.5 * math.pi)
    return Rounding(points, apex, curvatures, judge, turn)


def clearance_that_works(distance: float) -> str:
    """A clearance [m] that keeps a point ``distance`` metres from the mark outside it: 80 %
    of that distance, rounded down to 0.1 m (the path's tangent then has room)."""
    return f"{max(math.floor(8.0 * distance) / 10.0, 0.1):g}"


def _on_circle(mark: Mark, phi: float) -> Gate:
    """The point of the circle round ``mark`` at polar angle ``phi``, heading round it."""
    (mx, my), r = mark.center, mark.clearance
    return Gate((mx + r * math.cos(phi), my + r * math.sin(phi)), 0.0,
                phi + mark.side * 0.5 * math.pi)


def _arc(mark: Mark, phi_in: float, way_in: float, way_out: float, turn: float
         ) -> tuple[tuple[Gate, ...], int, tuple[float | None, ...]]:
    """The arc's points, its apex's index and the curvature prescribed at each: the circle
    from ``phi_in`` through ``turn`` [rad], entered and left by a spiral (curvature 0 on the
    legs, 1/r on the circle: a clothoid's way, so that a long leg stays straight) that turns
    ``spiral`` radians over a length of about r, half of it on the leg before the tangent point
    (the circle then lies r/24 inside the clearance, 4 %, a clothoid's shift)."""
    side, r = mark.side, mark.clearance
    spiral = min(_SPIRAL, turn / 3.0)
    length = 2.0 * r * spiral  # a clothoid from curvature 0 to 1/r turns L / 2r
    first, sweep = phi_in + side * spiral, turn - 2.0 * spiral
    n = 2 * math.ceil(sweep / (2.0 * _ARC_STEP))
    if r * sweep / n < _MIN_GAP:  # a small bend: its apex alone (points apart, issue 21)
        first, sweep, n = first + side * 0.5 * sweep, 0.0, 1
    circle = [_on_circle(mark, first + side * sweep * i / n) for i in range(n + 1)][:n + 1]
    if sweep == 0.0:
        circle = circle[:1]
        n = 0
    tangent_in = _on_circle(mark, phi_in).center
    tangent_out = _on_circle(mark, phi_in + side * turn).center
    lead = Gate((tangent_in[0] - 0.5 * length * math.cos(way_in),
                 tangent_in[1] - 0.5 * length * math.sin(way_in)), 0.0, way_in)
    trail = Gate((tangent_out[0] + 0.5 * length * math.cos(way_out),
                  tangent_out[1] + 0.5 * length * math.sin(way_out)), 0.0, way_out)
    k = side / r
    return ((lead, *circle, trail), 1 + n // 2, (0.0, *([k] * len(circle)), 0.0))
