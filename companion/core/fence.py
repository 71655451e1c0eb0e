"""A geofence in the mission frame: the water the boat may use and what it must keep clear of.

A :class:`Fence` is inclusion and exclusion :class:`Zone` s, polygons or circles, in metres
of the mission frame (x1, x2). As ArduPilot's AC_Fence reads its uploaded fence (FENCE_OPTIONS
0), a position is allowed when it is inside every inclusion zone and outside every exclusion
zone. Everything here is pure geometry, no I/O: the files and the MAVLink download that give a
fence are :mod:`companion.mission.fence_file` and the links.

The measure of a position is its **clearance** (:meth:`Zone.clearance`): the signed distance
to the zone's line, positive on the allowed side (inside an inclusion zone, outside an
exclusion zone), negative past it; a fence's is the least of its zones'. It takes one
position as floats or a batch as arrays, through :func:`companion.core.numeric.xp`, like the
rest of the core.

>>> pond = Zone.polygon([(0.0, 0.0), (100.0, 0.0), (100.0, 60.0), (0.0, 60.0)], inclusion=True)
>>> moored = Zone.circle((50.0, 30.0), 5.0, inclusion=False)
>>> fence = Fence((pond, moored))
>>> fence.clearance(50.0, 10.0), fence.clearance(50.0, 33.0), fence.clearance(-3.0, 20.0)
(10.0, -2.0, -3.0)
>>> pond.area, round(moored.area, 1)
(6000.0, 78.5)
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

from companion.core.numeric import Mask, Num, xp

__all__ = ["DEFAULT_HAND_BACK_AFTER_S", "DEFAULT_MARGIN_M", "Fence", "Point", "Zone",
           "orient", "polyline_clearance", "segments_cross"]

Point = tuple[float, float]
DEFAULT_MARGIN_M = 2.0  # [m] ArduPilot's FENCE_MARGIN default (AC_FENCE_MARGIN_DEFAULT)
DEFAULT_HAND_BACK_AFTER_S = 5.0  # [s] inside the margin this long: the live rule hands back
_EPS = 1e-9


@dataclass(frozen=True)
class Zone:
    """One fence zone: a polygon (``vertices``, in order, either way round, not closed) or a
    circle (``center``, ``radius``) [m, mission frame]; ``inclusion``: the boat stays inside,
    else outside. ``label`` says where it came from ("fence.polygons[0]", "F.plan polygon 2",
    "the autopilot's fence items 1-4", "FENCE_RADIUS round home")."""

    inclusion: bool
    vertices: tuple[Point, ...] = ()
    center: Point | None = None
    radius: float = 0.0
    label: str = ""

    @classmethod
    def polygon(cls, vertices: Sequence[Point], inclusion: bool, label: str = "") -> Zone:
        """A polygon zone; a vertex that repeats the one before it, or a last vertex that
        closes the ring on the first (as KML and older fence files write it), is dropped.

        >>> len(Zone.polygon([(0, 0), (1, 0), (1, 0), (1, 1), (0, 0)], True).vertices)
        3
        """
        points: list[Point] = []
        for a, b in vertices:
            p = (float(a), float(b))
            if not points or p != points[-1]:
                points.append(p)
        if len(points) > 1 and points[-1] == points[0]:
            points.pop()
        return cls(inclusion, tuple(points), label=label)

    @classmethod
    def circle(cls, center: Point, radius: float, inclusion: bool, label: str = "") -> Zone:
        return cls(inclusion, center=(float(center[0]), float(center[1])), radius=float(radius),
                   label=label)

    @property
    def kind(self) -> str:
        """"circle" or "polygon"."""
        return "circle" if self.center is not None else "polygon"

    @property
    def role(self) -> str:
        """"inclusion" or "exclusion"."""
        return "inclusion" if self.inclusion else "exclusion"

    @property
    def edges(self) -> list[tuple[Point, Point]]:
        """A polygon's sides, the last closing it (zero-length sides left out)."""
        v = self.vertices
        return [(a, b) for a, b in zip(v, (*v[1:], *v[:1]), strict=True) if a != b]

    @property
    def area(self) -> float:
        """[m^2]: the shoelace formula for a polygon, pi r^2 for a circle."""
        if self.center is not None:
            return math.pi * self.radius * self.radius
        return abs(_signed_area(self.vertices))

    def problem(self) -> str | None:
        """Why this zone is no fence, in words, or None: a circle of no radius, a polygon of
        fewer than 3 vertices, of no area, or one that crosses itself (AC_PolyFence_loader
        refuses these too)."""
        if self.center is not None:
            return (None if self.radius > 0.0
                    else f"a circle needs a radius > 0, got {self.radius:g}")
        n = len(self.vertices)
        if n < 3:
            return f"a polygon needs at least 3 vertices, got {n}"
        crossing = self.self_crossing()
        if crossing is not None:
            i, j = crossing
            return (f"the polygon crosses itself: its side from vertex {i} to {(i + 1) % n} "
                    f"crosses the side from vertex {j} to {(j + 1) % n}")
        if self.area < _EPS:
            return "the polygon encloses no area (its vertices lie on a line)"
        return None

    def self_crossing(self) -> tuple[int, int] | None:
        """The first two sides (by their first vertex's index) of a polygon that cross or
        touch, neighbours apart (they share a vertex); None for a simple polygon."""
        v, n = self.vertices, len(self.vertices)
        for i in range(n):
            for j in range(i + 1, n):
                if j == i + 1 or (i == 0 and j == n - 1):
                    continue  # neighbours share a vertex
                if segments_cross(v[i], v[(i + 1) % n], v[j], v[(j + 1) % n]):
                    return i, j
        return None

    def outside_by(self, x1: Num, x2: Num) -> Num:
        """[m] how far (x1, x2) is outside the zone's line (negative: inside, by that much)."""
        ns = xp(x1, x2)
        if self.center is not None:
            return ns.hypot(x1 - self.center[0], x2 - self.center[1]) - self.radius
        edge: Num | None = None
        inside: Mask = False
        for (a1, a2), (b1, b2) in self.edges:
            d = _segment_distance(x1, x2, a1, a2, b1, b2)
            edge = d if edge is None else ns.minimum(edge, d)
            if a2 != b2:  # even-odd rule: a ray along +x1 crosses this side
                crosses = ((a2 > x2) != (b2 > x2)) & (x1 < a1 + (x2 - a2) * (b1 - a1) / (b2 - a2))
                inside = inside != crosses
        assert edge is not None, "a polygon without sides: check problem() first"
        return ns.where(inside, -edge, edge)

    def clearance(self, x1: Num, x2: Num) -> Num:
        """[m] the signed distance to the zone's line, positive on the allowed side."""
        out = self.outside_by(x1, x2)
        return -out if self.inclusion else out

    def contains(self, x1: Num, x2: Num) -> Mask:
        """Whether (x1, x2) is inside the zone (its line counts as inside)."""
        return self.outside_by(x1, x2) <= 0.0

    def offset(self, distance: float) -> Zone:
        """The zone's line moved ``distance`` [m] outward (negative: inward). A circle's radius
        grows by it; each side of a polygon moves parallel to itself, each vertex to where its
        two neighbouring sides meet again (the mitre point, ``distance`` / cos(half the turn)
        from the old vertex), as AP_OADijkstra moves the vertices of a fence out by its margin
        to route round it. At a sharp or re-entrant corner, and for a distance near the size of
        the polygon, the result may cross itself: :meth:`problem` says so."""
        if self.center is not None:
            return Zone.circle(self.center, self.radius + distance, self.inclusion, self.label)
        v, n = self.vertices, len(self.vertices)
        turn = 1.0 if _signed_area(v) > 0.0 else -1.0  # counter-clockwise: outward is right
        moved = []
        for i in range(n):
            p, q, r = v[i - 1], v[i], v[(i + 1) % n]
            n1, n2 = _outward(p, q, turn), _outward(q, r, turn)
            cos_full = n1[0] * n2[0] + n1[1] * n2[1]  # 1 + cos: the mitre's length squared
            scale = distance / max(1.0 + cos_full, 1e-6)
            moved.append((q[0] + scale * (n1[0] + n2[0]), q[1] + scale * (n1[1] + n2[1])))
        return Zone.polygon(moved, self.inclusion, self.label)

    def kept_clear(self, margin: float) -> Zone:
        """The zone as a route must keep to it, ``margin`` [m] inside the allowed side: an
        exclusion zone grown by it, an inclusion zone shrunk by it."""
        return self.offset(-margin if self.inclusion else margin)


@dataclass(frozen=True)
class Fence:
    """The zones a course must keep to, the margin it keeps from their lines [m] (ArduPilot's
    FENCE_MARGIN), and how long the live rule lets the boat stay within the margin before it
    hands back [s]."""

    zones: tuple[Zone, ...] = ()
    margin: float = DEFAULT_MARGIN_M
    hand_back_after: float = DEFAULT_HAND_BACK_AFTER_S

    def __bool__(self) -> bool:
        return bool(self.zones)

    def clearance(self, x1: Num, x2: Num) -> Num:
        """[m] the least clearance over the zones (inf with no zone): negative outside the
        water the fence allows."""
        ns = xp(x1, x2)
        least: Num = ns.like(x1, math.inf)
        for zone in self.zones:
            least = ns.minimum(least, zone.clearance(x1, x2))
        return least

    def allows(self, x1: Num, x2: Num) -> Mask:
        """Inside every inclusion zone and outside every exclusion zone (lines included)."""
        return self.clearance(x1, x2) >= 0.0

    def nearest(self, x1: float, x2: float) -> tuple[Zone, float] | None:
        """The zone whose line is nearest the position on its allowed side or furthest past it
        (the least clearance), with that clearance; None without zones."""
        if not self.zones:
            return None
        return min(((z, float(z.clearance(x1, x2))) for z in self.zones), key=lambda t: t[1])

    def course_clearance(self, points: Sequence[Point]) -> list[float]:
        """For each zone, :func:`polyline_clearance` of the course ``points``."""
        return [polyline_clearance(zone, points) for zone in self.zones]


def polyline_clearance(zone: Zone, points: Sequence[Point]) -> float:
    """[m] how close the polyline ``points`` (a course, sampled) comes to ``zone``'s line: the
    least distance between them when the polyline stays on the allowed side; else minus how
    far its furthest point lies past the line (0.0 when it only touches or crosses between
    its points)."""
    past = min(float(zone.clearance(p[0], p[1])) for p in points)
    segments = list(itertools.pairwise(points)) or [(points[0], points[0])]
    if zone.center is not None:
        c, r = zone.center, zone.radius
        if zone.inclusion:  # the furthest point of a segment from the centre is an end
            return past
        near = min(float(_segment_distance(c[0], c[1], a[0], a[1], b[0], b[1]))
                   for a, b in segments)
        return min(past, 0.0) if past < 0.0 else near - r
    if past < 0.0:
        return past
    if any(segments_cross(a, b, p, q) for a, b in segments for p, q in zone.edges):
        return 0.0
    return min(_segments_distance(a, b, p, q) for a, b in segments for p, q in zone.edges)


def segments_cross(a: Point, b: Point, c: Point, d: Point) -> bool:
    """Whether segments ab and cd meet (crossing, or touching at a point or along a part)."""
    d1, d2 = orient(c, d, a), orient(c, d, b)
    d3, d4 = orient(a, b, c), orient(a, b, d)
    if ((d1 > _EPS and d2 < -_EPS) or (d1 < -_EPS and d2 > _EPS)) and (
            (d3 > _EPS and d4 < -_EPS) or (d3 < -_EPS and d4 > _EPS)):
        return True
    return any(abs(o) <= _EPS and _on_segment(p, s, t) for o, p, s, t in
               ((d1, a, c, d), (d2, b, c, d), (d3, c, a, b), (d4, d, a, b)))


def orient(p: Point, q: Point, r: Point) -> float:
    """Twice the signed area of pqr: > 0 counter-clockwise."""
    return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])


def _on_segment(p: Point, s: Point, t: Point) -> bool:
    return (min(s[0], t[0]) - _EPS <= p[0] <= max(s[0], t[0]) + _EPS
            and min(s[1], t[1]) - _EPS <= p[1] <= max(s[1], t[1]) + _EPS)


def _signed_area(v: Sequence[Point]) -> float:
    """The shoelace formula: > 0 for vertices counter-clockwise."""
    return 0.5 * sum(a[0] * b[1] - b[0] * a[1] for a, b in zip(v, (*v[1:], *v[:1]), strict=True))


def _outward(p: Point, q: Point, turn: float) -> Point:
    """The unit normal of side pq pointing out of a polygon whose vertices turn ``turn``
    (+1 counter-clockwise: out is to the right)."""
    d1, d2 = q[0] - p[0], q[1] - p[1]
    length = math.hypot(d1, d2) or 1.0
    return turn * d2 / length, -turn * d1 / length


def _segment_distance(x1: Num, x2: Num, a1: float, a2: float, b1: float, b2: float) -> Num:
    """[m] from (x1, x2) to the segment from a to b."""
    ns = xp(x1, x2)
    d1, d2 = b1 - a1, b2 - a2
    length2 = d1 * d1 + d2 * d2
    if length2 == 0.0:
        return ns.hypot(x1 - a1, x2 - a2)
    t = ns.minimum(ns.maximum(((x1 - a1) * d1 + (x2 - a2) * d2) / length2, 0.0), 1.0)
    return ns.hypot(x1 - a1 - t * d1, x2 - a2 - t * d2)


def _segments_distance(a: Point, b: Point, c: Point, d: Point) -> float:
    """[m] between two segments that do not meet: the least of their ends' distances."""
    return float(min(_segment_distance(a[0], a[1], c[0], c[1], d[0], d[1]),
                     _segment_distance(b[0], b[1], c[0], c[1], d[0], d[1]),
                     _segment_distance(c[0], c[1], a[0], a[1], b[0], b[1]),
                     _segment_distance(d[0], d[1], a[0], a[1], b[0], b[1])))
