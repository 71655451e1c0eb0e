"""A course of gates and marks sailed in order, lap after lap, and the boat's progress along it.

The course is a list of items, gates (:class:`GateSpec`: passed through, forward) and marks
(:class:`~companion.core.marks.Mark`: left on a side), sailed ``laps`` times. Its path is the
:class:`~companion.core.gate_path.GatePathField` through every item of every lap: a gate's
centre crossed along its direction, a mark's arc (:func:`~companion.core.marks.rounding`).
Each passage of an item is one *judge*, the line that counts it: a gate's own segment, a mark's
outward ray; the tracker (:class:`~companion.core.gates.GateTracker`) takes them in order.

**Progress.** The paper's field follows the nearest point of one curve. On a course that comes
back near itself (a loop, a windward-leeward, legs that cross, a gate passed twice) the
nearest point can lie on another leg, and the boat would follow that one. So the field the
law follows is that of the part of the path between the last item passed and the next one
(:meth:`RaceCourse.field_for`): while judge k is expected, the foot point is searched from the
point where judge k - 1 was judged to one segment past judge k's own point (a mark's apex),
never elsewhere; the lead-in ray only before the first item, the lead-out only from the last.
The window moves as the tracker passes items, never backwards; inside it the field is the
paper's, so eq. 13's anticipation term is unchanged. A boat that leaves the window by its far
end without passing the item has missed it (:meth:`RaceCourse.missed`); the tracker then
expects the next one, as the judge would.

**The approach.** A live boat starts where it is, not at the mission's start:
:meth:`RaceCourse.approach_from` lays the path from the boat's position to the first item.
Behind the first gate within 14 deg of its axis, the lead-in ray is the approach (the course is
unchanged); elsewhere behind it, the path goes from the boat to a point behind the gate on its
axis; beside or ahead of it, round the gate's end on the boat's side first, so that it is
crossed forward. A first item that is a mark is approached along the tangent from the boat.

Pure: no I/O. Floats for one boat, arrays for a batch (the windows are per boat).

>>> loop = [GateSpec((0.0, 0.0), 4.0), Mark((60.0, 30.0), PORT, 6.0), GateSpec((20.0, 40.0), 4.0)]
>>> course = lay_race(loop, laps=2, min_turn_radius=2.0)
>>> course.count, course.describe(4), course.verb(4), course.describe(5)
(6, 'lap 2/2, mark 2/3 (port)', 'rounded', 'lap 2/2, gate 3/3')
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from companion.core.fence import Fence, Zone
from companion.core.gate_path import (
    DEFAULT_GAIN,
    SAME_PLACE_M,
    CoincidentGates,
    GatePathField,
    TurnTooTight,
    check_places,
    default_directions,
    fit_segments,
    segment_lengths,
)
from companion.core.gates import Gate
from companion.core.legs import BULB_GROWTH, Knot, bulb, straight_legs, turn_side
from companion.core.marks import PORT, STARBOARD, Mark, clearance_that_works, rounding
from companion.core.route import obstacles, route, route_length

__all__ = ["APPROACH_BEHIND_M", "BEYOND_M", "PORT", "STARBOARD", "CourseItemError", "GateSpec",
           "Mark", "RaceCourse", "WideTurn", "lay_race", "turned_at"]

APPROACH_BEHIND_M = 15.0  # [m] at least: the approach joins a gate's axis this far behind it
BEYOND_M = 10.0  # [m]: this far past the end of its window, the boat has missed the item
# the tacking corridor aims at the middle of each gate: a beat that fetches the gate's end
# on paper misses it on the water (a tack's course is not the heading's)
AIM_FRACTION = 0.6
_CONE = 0.25  # behind the first gate within atan(0.25) = 14 deg of its axis: the lead-in will do
_TRIES = 4  # an approach that turns too tight is laid again wider, this many times
_WIDE_TRIES = 12  # a bulb the boat cannot turn is laid larger, up to BULB_GROWTH ** 11
_WIDE_ROUNDS = 2 * _WIDE_TRIES  # rounds of refits, each laying the bulbs that change


class CourseItemError(ValueError):
    """A course that cannot be laid, in one line. ``kind``: "laps", "count", "same_place",
    "turn", "clearance" (a gate inside a mark's), "inside" (a neighbour inside a mark's
    clearance) or "fence" (a leg or a wide turn that does not fit inside the fence);
    ``items``: the items it is about (indices within a lap); ``lap``: the lap (0-based) where
    that matters."""

    def __init__(self, kind: str, items: tuple[int, ...], message: str, lap: int = 0):
        self.kind, self.items, self.message, self.lap = kind, items, message, lap
        super().__init__(message)


@dataclass(frozen=True)
class GateSpec:
    """A gate as the course lists it: its direction None is along the course there."""

    center: tuple[float, float]  # [m], mission frame
    width: float  # [m]
    direction: float | None = None  # [rad] CCW from +x1; None: from its neighbours' chord


Item = GateSpec | Mark


@dataclass(frozen=True, eq=False)
class RaceCourse:
    """The laid course (build it with :func:`lay_race`); see the module docstring."""

    items: tuple[Item, ...]  # one lap
    laps: int
    field: GatePathField  # the whole path, the approach (if any) included
    judges: tuple[Gate, ...]  # one per item per lap, in sailing order
    keys: tuple[int, ...]  # per judge: the index of the path's point where it is judged
    corridor_gates: tuple[Gate, ...]  # per judge: what the tacking corridor narrows to
    min_turn_radius: float
    gain: float
    approach: int = 0  # points of the path before the first item's
    wide: tuple[WideTurn, ...] = ()  # the turns sailed wide, in course order
    # the items (in the lap) crossed on the bisector of their legs, not along the chord of
    # their neighbours, where along it the course could not be laid (:func:`lay_race`)
    turned: tuple[int, ...] = ()
    # the exclusion zones its legs are routed round (companion.core.route), the margin kept
    # from them [m], and the legs so routed, in course order
    avoid: tuple[Zone, ...] = ()
    margin: float = 0.0
    routes: tuple[RoutedLeg, ...] = ()
    _views: dict[int, GatePathField] = dataclasses.field(default_factory=dict, repr=False)
    _bounds: list[np.ndarray] = dataclasses.field(default_factory=list, repr=False)

    @property
    def count(self) -> int:
        """Judges in all: items per lap times laps."""
        return len(self.judges)

    def window(self, next_item: int) -> tuple[int, int]:
        """(first, last) segment of the path searched while judge ``next_item`` is expected
        (``count`` once all are behind: from the last one to the end)."""
        last_segment = len(self.field.controls) - 1
        lo = 0 if next_item == 0 else min(self.keys[min(next_item, self.count) - 1],
                                          last_segment)
        if next_item >= self.count:
            return lo, last_segment
        hi = last_segment if next_item == self.count - 1 else min(self.keys[next_item],
                                                                   last_segment)
        return lo, hi

    def field_for(self, next_item: ArrayLike,
                  hint: tuple[ArrayLike, ArrayLike] | None = None,
                  hold: ArrayLike | None = None) -> GatePathField:
        """The field of the part of the course ahead of a boat that expects ``next_item`` (an
        int, or an array of one per boat of a batch); ``hint``: the boat's foot point of the
        cycle before (:meth:`GatePathField.progress`), which the foot point continues, not
        going behind it where ``hold`` (:meth:`GatePathField.within`)."""
        if type(next_item) is int:
            if hint is not None:
                return self.field.within(*self.window(next_item), hint=hint, hold=hold)
            view = self._views.get(next_item)
            if view is None:
                view = self._views[next_item] = self.field.within(*self.window(next_item))
            return view
        k = np.minimum(np.asarray(next_item, dtype=int), self.count)
        bounds = self._bounds_table()
        return self.field.within(bounds[k, 0], bounds[k, 1], hint=hint, hold=hold)

    def _bounds_table(self) -> np.ndarray:
        """(count + 1, 2): the window of each judge expected, and of none left."""
        if not self._bounds:
            self._bounds.append(np.array([self.window(j) for j in range(self.count + 1)],
                                         dtype=int))
        return self._bounds[0]

    def cross_track(self, x1: ArrayLike, x2: ArrayLike, next_item: ArrayLike) -> Any:
        """The distance [m] to the part of the path a boat expecting ``next_item`` follows."""
        return self.field_for(next_item).cross_track(x1, x2)

    def missed(self, next_item: ArrayLike, x1: ArrayLike, x2: ArrayLike,
               hint: tuple[ArrayLike, ArrayLike] | None = None) -> Any:
        """Whether a boat has left its window by the far end, :data:`BEYOND_M` past it,
        without passing the item it expects (never for the last item: its window runs on to
        the lead-out)."""
        k = np.minimum(np.asarray(next_item, dtype=int), self.count)
        end = self._bounds_table()[k, 1] + 1
        pts, units = self._path_points
        e1, e2 = pts[end, 0], pts[end, 1]
        t1, t2 = units[end, 0], units[end, 1]
        past = (np.asarray(x1) - e1) * t1 + (np.asarray(x2) - e2) * t2 > BEYOND_M
        if type(next_item) is int and not (past and next_item < self.count - 1):
            return False  # one boat, not past the end: no foot point to look for
        c1, c2, *_ = self.field_for(next_item, hint).foot(x1, x2)
        at_end = np.hypot(c1 - e1, c2 - e2) < 1e-6
        out = at_end & past & (k < self.count - 1)
        return bool(out) if type(next_item) is int else out

    @cached_property
    def through_next(self) -> frozenset[int]:
        """The judges whose own part of the path, a wide turn's loop, passes within a turn
        radius of the next judge's edge (a keyhole past a waypoint, round and back into it,
        beside the next waypoint on the same survey line). A boat on that loop, beating up
        its way back in the corridor, may cross the next one first; a tracker that looks
        one ahead would count it passed and this one missed (Ulysse's survey on a 16 m
        turning circle, waypoint 33), so it looks at this one only there
        (:class:`~companion.core.gates.GateTracker`'s ``no_lookahead``). A boat that misses
        it is counted so at the window's end (:meth:`missed`), as before."""
        if not self.wide:
            return frozenset()
        bounds = self._bounds_table()
        out: set[int] = set()
        for turn in self.wide:
            first, last = turn.segments
            loop, _ = self.field.headings(per_segment=24, segments=(first, last))
            for k in np.flatnonzero((bounds[:-2, 0] <= first) & (bounds[:-2, 1] >= last - 1)):
                gate = self.judges[k + 1]
                reach = 0.5 * gate.width + self.min_turn_radius
                if (np.hypot(*(loop - np.asarray(gate.center)).T) <= reach).any():
                    out.add(int(k))
        return frozenset(out)

    @cached_property
    def _path_points(self) -> tuple[np.ndarray, np.ndarray]:
        """(points, unit tangents) of the path's points: ``missed`` reads them every cycle."""
        gates = self.field.gates
        pts = np.array([g.center for g in gates], dtype=float)
        return pts, np.array([g.unit for g in gates], dtype=float)

    @cached_property
    def noun(self) -> str:
        """What a person calls the course's items: "gates", or "items" when some are marks."""
        return "gates" if all(isinstance(it, GateSpec) for it in self.items) else "items"

    def describe(self, judge: int) -> str:
        """How a person reads judge ``judge`` (0-based): 'gate 2/6', 'mark 1/3 (port)', with
        its lap on a course of several ('lap 2/3, gate 1/3'); numbered from 1."""
        n = len(self.items)
        item = self.items[judge % n]
        what = (f"gate {judge % n + 1}/{n}" if isinstance(item, GateSpec)
                else f"mark {judge % n + 1}/{n} ({item.side_name})")
        return what if self.laps == 1 else f"lap {judge // n + 1}/{self.laps}, {what}"

    def verb(self, judge: int) -> str:
        """'passed' for a gate, 'rounded' for a mark."""
        return "passed" if isinstance(self.items[judge % len(self.items)], GateSpec) else \
            "rounded"

    def approach_from(self, x1: float, x2: float) -> RaceCourse:
        """The course laid again from a boat at (x1, x2) [m]: see the module docstring; this
        course as it is (its lead-in the approach, ``approach`` 0) where none can be laid
        from there (a boat inside the first mark's clearance, a turn it cannot make)."""
        try:
            return dataclasses.replace(
                lay_race(self.items, self.laps, self.min_turn_radius, self.gain,
                         start=(x1, x2), avoid=self.avoid, margin=self.margin),
                turned=self.turned)
        except CourseItemError:
            return self

    def routed(self, zones: Sequence[Zone], margin: float,
               label: Callable[[int], str] | None = None) -> RaceCourse:
        """This course laid again with its legs routed round the exclusion zones of
        ``zones`` (``margin`` [m] kept from them: :mod:`companion.core.route`). Raises
        :class:`CourseItemError`."""
        course = lay_race(self.items, self.laps, self.min_turn_radius, self.gain, label=label,
                          avoid=zones, margin=margin)
        return course if course.turned else dataclasses.replace(course, turned=self.turned)

    def length(self) -> float:
        """[m] of path from the first item to the last (the approach and the rays excluded)."""
        return self.field.length(first=self.approach)


def lay_race(items: Sequence[Item], laps: int = 1, min_turn_radius: float = 2.0,
             gain: float = DEFAULT_GAIN, start: tuple[float, float] | None = None,
             label: Callable[[int], str] | None = None, avoid: Sequence[Zone] = (),
             margin: float = 0.0) -> RaceCourse:
    """Lay ``items`` (one lap, in sailing order) ``laps`` times, from ``start`` (the boat's
    position: an approach is laid from there, see the module docstring) or, with None, from
    the lead-in ray. ``label`` names an item (its index in the lap) in messages; default
    'gate 2', 'mark 3'. A leg that crosses an exclusion zone of ``avoid`` or its ``margin``
    goes round it (:func:`_routed`). Raises :class:`CourseItemError`.

    A gate with no direction of its own is crossed along the chord between its neighbours
    (a slalom's gates); where the course cannot be laid so for its turns, the gates between
    two others are crossed on the bisector of their legs instead (:func:`turned_at`: each
    is turned at), and :attr:`RaceCourse.turned` lists them. Only if that fails too is the
    course refused, as laid along the chords. Not from a ``start``: an approach laid from the
    boat keeps the gates' ways of the course it joins."""
    items = tuple(items)
    try:
        return _lay_race(items, laps, min_turn_radius, gain, start, label, avoid, margin)
    except CourseItemError as exc:
        bisected = turned_at(items)
        if exc.kind != "turn" or bisected == items or start is not None:
            raise  # (an approach from the boat: the course as checked, or none)
        try:
            course = _lay_race(bisected, laps, min_turn_radius, gain, start, label, avoid,
                               margin)
        except CourseItemError:
            raise exc from None
    return dataclasses.replace(course, turned=tuple(
        i for i, (a, b) in enumerate(zip(items, bisected, strict=True)) if a is not b))


def turned_at(items: Sequence[Item]) -> tuple[Item, ...]:
    """``items`` with each gate that has no direction of its own, between two gates, crossed
    on the bisector of its two legs (turned at, the turn as sharp on both sides of it), not
    along the chord between its neighbours, which at a corner between a short leg and a long
    one lies far off the short one; a gate where the course reverses (no bisector) as it is.
    """
    out = list(items)
    for i in range(1, len(items) - 1):
        it, a, b = items[i], items[i - 1], items[i + 1]
        if not (isinstance(it, GateSpec) and it.direction is None
                and isinstance(a, GateSpec) and isinstance(b, GateSpec)):
            continue
        ax, ay = it.center[0] - a.center[0], it.center[1] - a.center[1]
        bx, by = b.center[0] - it.center[0], b.center[1] - it.center[1]
        la, lb = math.hypot(ax, ay), math.hypot(bx, by)
        if la < 1e-9 or lb < 1e-9:
            continue
        sx, sy = ax / la + bx / lb, ay / la + by / lb
        if math.hypot(sx, sy) > 1e-6:
            out[i] = GateSpec(it.center, it.width, math.atan2(sy, sx))
    return tuple(out)


def _lay_race(items: tuple[Item, ...], laps: int, min_turn_radius: float, gain: float,
              start: tuple[float, float] | None, label: Callable[[int], str] | None,
              avoid: Sequence[Zone], margin: float) -> RaceCourse:
    """:func:`lay_race` with the items' directions as they are."""
    name = _namer(items, label)
    if laps < 1:
        raise CourseItemError("laps", (), f"laps must be at least 1, got {laps}")
    if len(items) * laps < 2:
        raise CourseItemError("count", (), "a course needs at least 2 items to sail through, got "
                                  f"{len(items) * laps}")
    _check_places(items, name)
    seq = items * laps
    directions = _directions(items, laps)
    plan = _Plan.of(seq, directions, name, min_turn_radius, gain, laps)
    approach: list[Gate] = []
    if start is not None:
        approach = _approach(plan, start, min_turn_radius, gain)
        plan = _Plan.of(seq, directions, name, min_turn_radius, gain, laps,
                        before=approach[-1].center if approach else None)
        if approach and plan.points[0].width == 0.0 and len(approach) == 1:
            # a first mark: its tangent point moved with the boat, the way to it with it
            approach = [_toward(start, plan.points[0].center)]
    knots = [Knot(g, None, -1, i) for i, g in enumerate(approach)] + [
        Knot(g, c, plan.owners[i], len(approach) + i)
        for i, (g, c) in enumerate(zip(plan.points, plan.curvatures, strict=True))]
    knots, routes = _routed(knots, obstacles(avoid, margin), items, name)
    try:
        path, full, wide = _lay_path(knots, min_turn_radius, gain)
        if wide and avoid:  # a loop past a turn kept inside the fence (issue 22, item 4)
            path, full, wide = _kept_inside(knots, min_turn_radius, gain, (path, full, wide),
                                            Fence(tuple(avoid), margin), items, name)
    except CoincidentGates as exc:
        a, b = exc.first, exc.second
        raise CourseItemError("same_place", _in_lap(items, (b, a)),
                              f"{name(b)} is at the same place as {name(a)} "
                              f"({exc.distance:.2f} m apart, less than {SAME_PLACE_M:g} m)",
                              b // len(items)) from None
    except TurnTooTight as exc:
        turns = [(a, b, needed) for a, b, needed in exc.turns]
        a, b = turns[0][0], turns[0][1]
        listed = "; ".join(f"{_where(name, x, y)} needs {r:.2f} m" for x, y, r in turns[:5])
        more = f" and {len(turns) - 5} more" if len(turns) > 5 else ""
        raise CourseItemError("turn", _in_lap(items, tuple(x for t in turns for x in t[:2])),
                              f"{len(turns)} turn{'s' * (len(turns) != 1)} tighter than the "
                              f"boat's {exc.allowed:g} m, the tightest first: {listed}{more}",
                              max(b, 0) // len(items)) from None
    index = {k.laid: i for i, k in enumerate(full) if k.laid >= 0}
    keys = tuple(index[len(approach) + k] for k in plan.keys)
    first = index[len(approach)] if plan.points else 0
    return RaceCourse(items, laps, path, tuple(plan.judges), keys, tuple(plan.corridor),
                      float(min_turn_radius), float(gain), first, wide=tuple(wide),
                      avoid=tuple(avoid), margin=float(margin), routes=tuple(routes))


class RoutedLeg(NamedTuple):
    """A leg routed round exclusion zones: between judges ``after`` and ``before`` (-1: the
    approach), the points of the path it goes from and to and the vertices it turns at
    between them [m], and the metres it adds to the straight leg."""

    after: int
    before: int
    via: tuple[tuple[float, float], ...]
    extra_m: float
    ends: tuple[tuple[float, float], tuple[float, float]]


def _routed(knots: list[Knot], polygons: Sequence[tuple[tuple[float, float], ...]],
            items: Sequence[Item], name: Callable[[int], str]
            ) -> tuple[list[Knot], list[RoutedLeg]]:
    """``knots`` with the vertices of the shortest way round ``polygons`` (the grown
    exclusion zones and shrunk concave inclusion ones: :func:`companion.core.route.route`)
    added between each two whose chord leaves their water: pass-through points (a gate of
    no width, across the bisector of the route's two legs there) of the knot before them, so
    :mod:`companion.core.legs` lays straight legs between them and its turns at them.
    Raises :class:`CourseItemError` ("fence") for a leg with no way at all."""
    if not polygons or not knots:
        return knots, []
    out, routes = [knots[0]], []
    for k, nxt in itertools.pairwise(knots):
        a, b = k.gate.center, nxt.gate.center
        via = route(a, b, polygons)
        if via is None:
            where = " to ".join("the start" if j < 0 else name(j) for j in (k.owner, nxt.owner))
            raise CourseItemError("fence", _in_lap(items, (k.owner, nxt.owner)),
                                  f"the leg from {where} has no way inside the fence: a "
                                  "passage too narrow for the margin; move the buoys or the "
                                  "fence, or make fence.margin_m smaller",
                                  max(nxt.owner, 0) // len(items))
        pts = [a, *via, b]
        for i in range(1, len(pts) - 1):
            d1 = _unit2(pts[i][0] - pts[i - 1][0], pts[i][1] - pts[i - 1][1])
            d2 = _unit2(pts[i + 1][0] - pts[i][0], pts[i + 1][1] - pts[i][1])
            way = math.atan2(d1[1] + d2[1], d1[0] + d2[0])
            out.append(Knot(Gate(pts[i], 0.0, way), None, k.owner))
        if via:
            routes.append(RoutedLeg(k.owner, nxt.owner, tuple(via),
                                    route_length(a, via, b) - math.dist(a, b), (a, b)))
        out.append(nxt)
    return out, routes


def _unit2(dx: float, dy: float) -> tuple[float, float]:
    norm = math.hypot(dx, dy) or 1.0
    return dx / norm, dy / norm


def _where(name: Callable[[int], str], a: int, b: int) -> str:
    """Where a turn is, for a person: 'the turn from gate 1 to gate 2', 'the turn round mark
    3', 'the approach to gate 1'."""
    return (f"the approach to {name(b)}" if a < 0 else f"the turn from {name(a)} to {name(b)}"
            if a != b else f"the turn round {name(a)}")


@dataclass(frozen=True)
class WideTurn:
    """A turn tighter than the boat can make, sailed wide (a bulb past it, :func:`bulb`):
    between judges ``after`` and ``before`` (-1: the approach), and the path it adds [m]
    over the turn as it would be laid tight."""

    after: int
    before: int
    extra_m: float
    needed_m: float  # [m] the radius the tight turn would need
    segments: tuple[int, int] = (0, 0)  # (first, last + 1): its loop's segments of the path
    at: int = -1  # the segment of the straight-legged knots it replaces (_lay_path's base)
    # the way its loop turns (+1 counter-clockwise, to port; -1 clockwise), and where that is
    # the other way (the default loop came within a fence's margin), that fence's zone
    sense: int = 1
    kept_from: str = ""


def _lay_path(knots: list[Knot], radius: float, gain: float,
              other: frozenset[int] = frozenset()
              ) -> tuple[GatePathField, list[Knot], list[WideTurn]]:
    """The path through ``knots``: straight legs between them (:func:`straight_legs`), and a
    bulb on every turn the boat cannot make, laid wider until it can (at most
    :data:`_WIDE_TRIES` times); ``other``: the bulbs that loop the other way (:func:`bulb`),
    by the index of their segment (:attr:`WideTurn.at`). Raises :class:`CoincidentGates`
    (owners' judges in ``first``/``second``) and :class:`TurnTooTight` (turns as judges)
    when it cannot."""
    try:
        check_places([k.gate for k in knots])
    except CoincidentGates as exc:
        raise CoincidentGates(knots[exc.first].owner, knots[exc.second].owner,
                              exc.distance) from None
    base = straight_legs(knots, radius)
    tight_controls, worst = fit_segments([k.gate for k in base], [k.curvature for k in base])
    # the path is laid as chunks, one per segment of ``base``: its first knot and the bulb's
    # knots after it; a round lays again only the chunks a new or larger bulb touches (its
    # own and its neighbours', whose end curvatures it changes): linear in the course's size
    chunks: list[list[Knot]] = [[k] for k in base[:-1]]
    fitted = [(tight_controls[i:i + 1], worst[i:i + 1]) for i in range(len(chunks))]
    rungs = _Rungs()
    needed: dict[int, float] = {}
    failing = sorted(set(np.flatnonzero(worst * radius > 1.0 + 1e-9).tolist()))

    def fails(c: int) -> bool:  # too tight, or a loop's point on another (loops abreast)
        return bool((fitted[c][1] * radius > 1.0 + 1e-9).any()) or _crowded(
            chunks[c] + [base[c + 1]])

    for round_ in range(_WIDE_ROUNDS):
        grow = rungs.next(failing, lambda b: float(fitted[b][1].max()) * radius,
                          probe=round_ < _WIDE_ROUNDS - 2)  # the last: back up, not down
        if not grow:
            break
        for b, rung in grow.items():
            needed.setdefault(b, 1.0 / float(worst[b]))
            chunks[b] = [base[b]] + [Knot(g, c, base[b].owner) for g, c in zip(
                *bulb(base[b].gate, base[b + 1].gate, radius, _scale(rung), b in other),
                strict=True)]
        touched = sorted({c for b in grow for c in (b - 1, b, b + 1) if 0 <= c < len(chunks)})
        _refit(base, chunks, fitted, touched)
        failing = sorted({c for c in touched if fails(c)} | (set(failing) - set(touched)))
    if failing:
        turns = [(k.owner, (chunks[c] + [base[c + 1]])[j + 1].owner, 1.0 / float(w))
                 for c in failing for j, (k, w) in enumerate(zip(chunks[c], fitted[c][1],
                                                                 strict=True))
                 if w * radius > 1.0 + 1e-9]
        raise TurnTooTight.of(sorted(turns, key=lambda t: t[2]), radius)
    full = [k for chunk in chunks for k in chunk] + [base[-1]]
    gates = [k.gate for k in full]
    try:
        check_places(gates)
    except CoincidentGates as exc:  # (two loops' chunks meeting: named by their judges)
        raise CoincidentGates(full[exc.first].owner, full[exc.second].owner,
                              exc.distance) from None
    controls = np.concatenate([c for c, _ in fitted])
    path = GatePathField(tuple(gates), float(radius), float(gain), controls)
    if not rungs.laid:
        return path, full, []
    widened = sorted(rungs.laid)
    starts = list(itertools.accumulate((len(c) for c in chunks), initial=0))
    tight = segment_lengths(tight_controls[widened])  # those only: a long course's would fill
    wide = [WideTurn(base[b].owner, base[b + 1].owner,  # memory (65 points a segment)
                     float(segment_lengths(fitted[b][0]).sum() - tight[j]), needed[b],
                     (starts[b], starts[b + 1]), b,
                     turn_side(base[b].gate, base[b + 1].gate) * (-1 if b in other else 1))
            for j, b in enumerate(widened)]
    return path, full, wide


def _crowded(knots: list[Knot]) -> bool:
    """Whether two successive ``knots`` lie at one place (a wide turn's loop laid onto a
    knot of its own or of the next: it is laid wider, as a turn too tight is)."""
    try:
        check_places([k.gate for k in knots])
    except CoincidentGates:
        return True
    return False


@dataclasses.dataclass
class _Rungs:
    """The rungs of the wide turns as :func:`_lay_path` searches them, by segment: a bulb's
    scale is BULB_GROWTH ** rung (:func:`_scale`), and each is laid at the lowest rung that
    the boat can turn (within :data:`_WIDE_TRIES`).

    A rung failed, the next one tried is one below where its curvature would pass if it
    fell as 1 / scale (:func:`_rungs_short`), at least the next. A bulb's circles scale with
    it while its two knots stay put, so its curvature falls about that fast: on a survey's
    hairpins, which need five rungs, the tries are 0, 4, 5 (three rounds of refits, where a
    rung a round took six). Where it falls faster (a turn that changes form as it grows, two
    circles to one loop) the rung tried may pass with a lower one passing too: the rungs
    below it are then tried down to one that fails, so the rung kept is the lowest passing
    above the highest failing: where a larger bulb never fails where a smaller one passed,
    the one a climb of a rung a round keeps (the same path to the bit on the surveys and
    race courses tried; two random courses in 300, whose bulbs are next to each other and
    so change each other's curvature, kept a rung or two more)."""

    laid: dict[int, int] = dataclasses.field(default_factory=dict)
    failed: dict[int, int] = dataclasses.field(default_factory=dict)  # the highest known
    passed: dict[int, int] = dataclasses.field(default_factory=dict)  # below it: being tried

    def next(self, failing: Sequence[int], excess: Callable[[int], float], probe: bool = True
             ) -> dict[int, int]:
        """The rung to lay each bulb at next ({} when none changes), and the segments
        ``failing`` the last fit (``excess(b)``: segment b's largest curvature over the
        boat's) marked failed; with ``probe`` False, no rung below one that passed is
        tried."""
        grow: dict[int, int] = {}
        for b in failing:
            if b not in self.laid:
                grow[b] = 0
                continue
            self.failed[b] = self.laid[b]
            if b in self.passed:
                grow[b] = self.passed.pop(b)  # back up to the lowest that passed
            elif self.laid[b] < _WIDE_TRIES - 1:
                grow[b] = min(self.laid[b] + max(1, _rungs_short(excess(b)) - 1),
                              _WIDE_TRIES - 1)
        gone = set(failing)
        for b, rung in self.laid.items():
            if probe and b not in gone and rung > self.failed.get(b, -1) + 1:  # above a gap
                self.passed[b] = rung
                grow[b] = rung - 1
        self.laid.update(grow)
        return grow


def _rungs_short(excess: float) -> int:
    """How many rungs of :data:`BULB_GROWTH` a wide turn whose largest curvature is
    ``excess`` times the boat's is short of one it can turn, if its curvature fell as
    1 / scale: at least 1."""
    rungs = 1
    while excess / BULB_GROWTH**rungs > 1.0 + 1e-9 and rungs < _WIDE_TRIES:
        rungs += 1
    return rungs


def _scale(rung: int) -> float:
    """BULB_GROWTH ** rung as a climb of a rung a round multiplies it (the same bits)."""
    scale = 1.0
    for _ in range(rung):
        scale *= BULB_GROWTH
    return scale


def _kept_inside(knots: list[Knot], radius: float, gain: float,
                 laid: tuple[GatePathField, list[Knot], list[WideTurn]], fence: Fence,
                 items: Sequence[Item], name: Callable[[int], str]
                 ) -> tuple[GatePathField, list[Knot], list[WideTurn]]:
    """The path ``laid`` by :func:`_lay_path`, with each wide turn whose loop comes within
    ``fence``'s margin of its line (:func:`_loop_near`) laid again to loop the other way
    (:func:`companion.core.legs.bulb`). Raises :class:`CourseItemError` ("fence") naming
    the turn and the zone when that one does not keep clear either: the passage is too
    narrow for the boat's turns and the margin."""
    near = {w.at: hit for w in laid[2] if (hit := _loop_near(laid[0], w, fence)) is not None}
    if not near:
        return laid
    still: dict[int, tuple[Zone, float] | None] = dict.fromkeys(near)
    try:
        path, full, wide = _lay_path(knots, radius, gain, frozenset(near))
        still = {w.at: hit for w in wide if (hit := _loop_near(path, w, fence)) is not None}
    except TurnTooTight:  # the other way cannot be laid: refused as the default
        pass
    if not still:
        return path, full, [dataclasses.replace(w, kept_from=near[w.at][0].label)
                            if w.at in near else w for w in wide]
    at = next((at for at in still if at in near), next(iter(near)))
    (zone, clearance), other = near[at], still.get(at)
    turn = next(w for w in laid[2] if w.at == at)
    plain = _where(_namer(items, None), turn.after, turn.before).replace("the turn ", "")
    numbered = "" if plain in _where(name, turn.after, turn.before) else f" ({plain})"
    also = (f" (the other way {_how_near(other[1])} {other[0].label})" if other is not None
            else " (the other way cannot be laid)")
    raise CourseItemError(
        "fence", _in_lap(items, (turn.after, turn.before)),
        f"{_where(name, turn.after, turn.before)}{numbered} is tighter than the boat's "
        f"{radius:g} m and its wide loop comes {_how_near(clearance)} {zone.label}{also}, "
        f"inside the fence's {fence.margin:g} m margin whichever way it loops: move the buoys "
        "away from that line, make min_turn_radius_m smaller, or move the fence",
        max(turn.before, 0) // len(items))


def _loop_near(path: GatePathField, turn: WideTurn, fence: Fence
               ) -> tuple[Zone, float] | None:
    """The zone whose line the wide ``turn``'s loop comes within ``fence``'s margin of (or
    nearer than the items it joins lie), with that least clearance [m]; None if it keeps
    clear."""
    pts, _ = path.headings(per_segment=24, segments=turn.segments)
    clearance = np.asarray(fence.clearance(pts[:, 0], pts[:, 1]), dtype=float)
    allowed = min(fence.margin, float(clearance[0]), float(clearance[-1])) - 1e-6
    worst = int(np.argmin(clearance))
    if clearance[worst] >= allowed:
        return None
    hit = fence.nearest(float(pts[worst, 0]), float(pts[worst, 1]))
    assert hit is not None
    return hit


def _how_near(clearance: float) -> str:
    return (f"{-clearance:.1f} m past the line of" if clearance < 0.0
            else f"within {clearance:.1f} m of")


def _refit(base: list[Knot], chunks: list[list[Knot]],
           fitted: list[tuple[np.ndarray, np.ndarray]], touched: list[int]) -> None:
    """Lay the chunks ``touched`` again (in place in ``fitted``), in one fit: each run of
    successive chunks with the knot before it and the two after, so that the curvature at
    each of its knots comes from its true neighbours."""
    runs: list[list[int]] = []
    for c in touched:
        if runs and c == runs[-1][-1] + 1:
            runs[-1].append(c)
        else:
            runs.append([c])
    listed: list[Knot] = []
    keep: list[tuple[int, list[int]]] = []  # (offset of the run's first chunk, its chunks)
    for run in runs:
        first, last = run[0], run[-1]
        if first > 0 and not (listed and listed[-1] is chunks[first - 1][-1]):
            listed.append(chunks[first - 1][-1])  # (the run before may have put it last)
        keep.append((len(listed), run))
        for c in run:
            listed += chunks[c]
        listed.append(base[last + 1])
        if last + 1 < len(chunks):
            after = chunks[last + 1]
            listed.append(after[1] if len(after) > 1 else base[last + 2])
    kept = np.concatenate([np.arange(offset, offset + sum(len(chunks[c]) for c in run))
                           for offset, run in keep])  # the runs' joints: never kept, not fitted
    with np.errstate(divide="ignore", invalid="ignore"):
        controls, worst = fit_segments([k.gate for k in listed],
                                       [k.curvature for k in listed], only=kept)
    for offset, run in keep:
        at = offset
        for c in run:
            n = len(chunks[c])
            fitted[c] = (controls[at:at + n], worst[at:at + n])
            at += n


def _namer(items: Sequence[Item], label: Callable[[int], str] | None
           ) -> Callable[[int], str]:
    """A judge's name in messages: its item's label, and its lap past the first."""
    n = len(items)

    def default(i: int) -> str:
        return f"{'gate' if isinstance(items[i], GateSpec) else 'mark'} {i + 1}"

    named = label or default
    return lambda judge: named(judge % n) + (f" (lap {judge // n + 1})" if judge >= n else "")


def _in_lap(items: Sequence[Item], judges: tuple[int, ...]) -> tuple[int, ...]:
    """The judges' items (indices within a lap), in the order given, once each."""
    return tuple(dict.fromkeys(j % len(items) for j in judges if j >= 0))


def _check_places(items: Sequence[Item], name: Callable[[int], str]) -> None:
    """A gate inside a mark's clearance (a mark and a gate at one place among them) cannot be
    laid: the path would have to pass through the gate's centre and keep off the mark. The
    gates near each mark are found on a grid of cells as large as the widest clearance:
    linear in the number of items, and nothing to do without marks."""
    marks = [(i, it) for i, it in enumerate(items) if isinstance(it, Mark)]
    if not marks:
        return
    cell = max(max(m.clearance for _, m in marks), SAME_PLACE_M)
    grid: dict[tuple[int, int], list[int]] = {}
    for j, it in enumerate(items):
        if isinstance(it, GateSpec):
            grid.setdefault((math.floor(it.center[0] / cell), math.floor(it.center[1] / cell)),
                            []).append(j)
    for i, a in marks:
        cx, cy = math.floor(a.center[0] / cell), math.floor(a.center[1] / cell)
        near = sorted(j for dx in (-1, 0, 1) for dy in (-1, 0, 1)
                      for j in grid.get((cx + dx, cy + dy), ()))
        for j in near:
            d = math.dist(a.center, items[j].center)
            if d < max(a.clearance, SAME_PLACE_M):
                fix = (f": a clearance_m of {clearance_that_works(d)} m works"
                       if d >= SAME_PLACE_M else "")
                raise CourseItemError("clearance", tuple(sorted((i, j))),
                                      f"{name(j)} is {d:.2f} m from the mark {name(i)}, "
                                      f"inside its clearance of {a.clearance:g} m{fix}")


def _directions(items: Sequence[Item], laps: int) -> list[float]:
    """Each item's way through, the same in every lap: a gate's own, else the chord between
    its neighbours; on a course of several laps the neighbours of the first and the last item
    are each other (one lap leads into the next), on one lap the ends take their only chord."""
    centers = [it.center for it in items]
    defaults = default_directions(centers)
    n = len(centers)
    if laps > 1:
        for i in range(n):
            dx = centers[(i + 1) % n][0] - centers[i - 1][0]
            dy = centers[(i + 1) % n][1] - centers[i - 1][1]
            if math.hypot(dx, dy) > SAME_PLACE_M:  # else (2 items a lap): the chord to the next
                defaults[i] = math.atan2(dy, dx)
    one_lap = [it.direction if isinstance(it, GateSpec) and it.direction is not None
               else defaults[i] for i, it in enumerate(items)]
    return one_lap * laps


@dataclass
class _Plan:
    """The path's points for a sequence of items, and what each is."""

    points: list[Gate]
    curvatures: list[float | None]
    keys: list[int]  # per judge: its point
    judges: list[Gate]
    corridor: list[Gate]
    owners: list[int]  # per point: its judge

    def owner(self, point: int) -> int:
        """The judge a point belongs to (-1: the approach)."""
        return -1 if point < 0 else self.owners[point]

    @classmethod
    def of(cls, seq: Sequence[Item], directions: Sequence[float], name: Callable[[int], str],
           radius: float, gain: float, laps: int,
           before: tuple[float, float] | None = None) -> _Plan:
        ends = _mark_ends(seq, before)
        per_lap = len(seq) // laps
        plan = cls([], [], [], [], [], [])
        for j, item in enumerate(seq):
            if isinstance(item, GateSpec):
                gate = Gate(item.center, item.width, directions[j])
                entry = plan._entry(gate, radius, gain)
                aim = Gate(gate.center, AIM_FRACTION * gate.width, gate.direction)
                plan._add(j, [*entry, gate], [None] * (len(entry) + 1), len(entry), gate, aim)
                continue
            prev, nxt = ends[j]
            try:
                r = rounding(item, prev, nxt)
            except ValueError as exc:
                raise CourseItemError("inside", (j % per_lap,), f"{name(j)}: {exc}",
                                      j // per_lap) from None
            apex = r.points[r.apex]
            aim = Gate(apex.center, item.clearance, apex.direction)
            plan._add(j, list(r.points), list(r.curvatures), r.apex, r.judge, aim)
        return plan

    def _entry(self, gate: Gate, radius: float, gain: float) -> list[Gate]:
        """Points before ``gate`` when the path comes to it from beyond its line (a U-turn
        into it, as from a leeward gate back to the start line: :func:`_entry`); none
        otherwise."""
        if not self.points:
            return []
        before = self.points[-1]
        along, _ = _gate_frame(gate, before.center)
        if along <= 0.0 or math.dist(before.center, gate.center) < SAME_PLACE_M:
            return []  # the path comes from behind the gate's line (or is refused as such)
        return _entry(before, before.center, gate, radius, gain, ())

    def _add(self, judge: int, points: list[Gate], curvatures: list[float | None], key: int,
             line: Gate, aim: Gate) -> None:
        self.keys.append(len(self.points) + key)
        self.points += points
        self.curvatures += curvatures
        self.owners += [judge] * len(points)
        self.judges.append(line)
        self.corridor.append(aim)


def _mark_ends(seq: Sequence[Item], before: tuple[float, float] | None
               ) -> dict[int, tuple[tuple[float, float], tuple[float, float]]]:
    """(the path's point before, after) each mark: the neighbours' centres, or where their
    own arcs leave and join, found by a few rounds of fixed-point iteration."""
    entry: dict[int, tuple[float, float]] = {j: it.center for j, it in enumerate(seq)}
    exit_: dict[int, tuple[float, float]] = dict(entry)
    ends: dict[int, tuple[tuple[float, float], tuple[float, float]]] = {}
    for _ in range(3):
        for j, item in enumerate(seq):
            if not isinstance(item, Mark):
                continue
            prev = exit_[j - 1] if j > 0 else before
            nxt = entry[j + 1] if j + 1 < len(seq) else None
            (mx, my) = item.center
            if prev is None:  # the course opens with this mark: come from opposite the next
                prev = (2 * mx - nxt[0], 2 * my - nxt[1]) if nxt else (mx - 1e3, my)
            if nxt is None:  # it closes the course: go on the way it came
                nxt = (2 * mx - prev[0], 2 * my - prev[1])
            ends[j] = (prev, nxt)
            try:
                r = rounding(item, prev, nxt)
            except ValueError:
                continue  # said when the plan is made
            entry[j], exit_[j] = r.points[0].center, r.points[-1].center
    return ends


def _approach(plan: _Plan, start: tuple[float, float], radius: float, gain: float
              ) -> list[Gate]:
    """The points of the path from ``start`` to the first item (none: the lead-in will do)."""
    first = plan.points[0]
    if first.width == 0.0:  # a mark's arc: straight from the boat to its tangent
        return [_toward(start, first.center)]
    along, lat = _gate_frame(first, start)
    if along < 0.0 and abs(lat) <= _CONE * -along + 0.5 * first.width:
        return []
    entry = _entry(None, start, first, radius, gain, plan.points[1:2])
    return [_toward(start, entry[0].center if entry else first.center), *entry]


def _gate_frame(gate: Gate, p: tuple[float, float]) -> tuple[float, float]:
    """(along, lat) [m] of ``p`` from the gate's centre: along its way through, and to the
    left of it."""
    (cx, cy), (ux, uy) = gate.center, gate.unit
    return ((p[0] - cx) * ux + (p[1] - cy) * uy, -(p[0] - cx) * uy + (p[1] - cy) * ux)


def _entry(before: Gate | None, at: tuple[float, float], gate: Gate, radius: float,
           gain: float, after: Sequence[Gate]) -> list[Gate]:
    """The points that bring a path from ``at`` (the point ``before``, or the boat where it
    is) round to a gate it is beside or ahead of: a point behind the gate on its axis and,
    if ``at`` is near the axis ahead of the gate, one abeam of the gate's end first, so that
    the gate is crossed forward. Laid wider until the boat can turn it; none if it never can.
    """
    along, lat = _gate_frame(gate, at)
    (cx, cy), (ux, uy) = gate.center, gate.unit
    behind = max(APPROACH_BEHIND_M, 4.0 * radius)
    side_off = 0.5 * gate.width + 2.5 * radius + 5.0
    side = 1.0 if lat >= 0.0 else -1.0
    for _ in range(_TRIES):
        points = [Gate((cx - behind * ux, cy - behind * uy), 0.0, gate.direction)]
        heading_back = before is not None and (before.unit[0] * ux + before.unit[1] * uy) < 0.0
        if heading_back:  # already on its way back: past the gate's end, then round behind it
            points.insert(0, Gate((cx - behind * ux - side * side_off * uy,
                                   cy - behind * uy + side * side_off * ux), 0.0,
                                  gate.direction + math.pi))
        elif along >= -behind and abs(lat) < side_off:  # round the gate's end first
            ahead = max(along, 0.0)
            points.insert(0, Gate((cx + ahead * ux - side * side_off * uy,
                                   cy + ahead * uy + side * side_off * ux), 0.0,
                                  gate.direction + math.pi))
        start = before if before is not None else _toward(at, points[0].center)
        try:
            GatePathField.through([start, *points, gate, *after], radius, gain)
            return points
        except (TurnTooTight, CoincidentGates):
            behind, side_off = 1.5 * behind, 1.5 * side_off
    return []


def _toward(start: tuple[float, float], to: tuple[float, float]) -> Gate:
    """The boat's position as the path's first point, heading for ``to``."""
    return Gate((float(start[0]), float(start[1])), 0.0,
                math.atan2(to[1] - start[1], to[0] - start[0]))
