"""Straight legs between the items of a course, turns at them, and turns that go wide (issue 20).

The path through gates (:class:`~companion.core.gate_path.GatePathField`) is a G2 chain of
quintic segments between *knots*: points with a direction and a curvature. Joined directly, two
gates far apart make one long quintic that bows off the straight line between them (167 m on a
1.5 km leg), because the curve must leave each gate along the gate's direction, not along the
leg. A sailor sails straight from buoy to buoy and turns at each. So:

**Straight legs** (:func:`straight_legs`). Each knot whose curvature is not prescribed (a gate,
a point of an approach) gets a *turn length* L: where the chord to a neighbour is long enough
for a straight part, two knots are added on the chord, at L from each end, heading along it
with curvature 0. The segment between them is exactly the straight chord (a quintic Hermite
segment reproduces a line: its controls are collinear with no normal part), and the turn at
the knot runs from the knot L before it to the one L after, through the gate's centre along its
direction, with continuous curvature (its curvature is the mean of the two circles through the
added knots, as at any knot). The turn's shape depends only on the two angles between the
knot's direction and the chords, and its curvature scales as 1 / L, so L is the boat's turn
radius times the largest curvature of the same turn laid with L = 1 (with a margin of
:data:`TURN_MARGIN`), at least :data:`MIN_TURN_LENGTH` radii. Outside L of each end the path
is on the straight line; L is at most a few radii for turns up to 90 deg off the chord.

**Turns that go wide** (:func:`bulb`). Two knots whose segment turns tighter than the boat can
(a hairpin between survey lines closer than the turning diameter, a buoy a few metres beside
the last) are joined through a loop instead: the path goes on past the first knot, rounds one
or two *virtual marks* (circles a little wider than the boat's radius, laid as a mark's arc
is, :func:`~companion.core.marks.rounding`) on the outside, and comes back into the second
knot (a keyhole). A loop the boat still cannot turn is laid :data:`BULB_GROWTH` times larger.

Pure: no I/O. Linear in the number of knots.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from companion.core.gate_path import fit_points
from companion.core.gates import Gate
from companion.core.marks import Mark, rounding

__all__ = ["BULB_GROWTH", "MIN_TURN_LENGTH", "TURN_MARGIN", "Knot", "bulb", "straight_legs",
           "turn_lengths", "turn_side"]

TURN_MARGIN = 1.15  # the turn laid this much longer than the boat's radius strictly needs
MIN_TURN_LENGTH = 2.0  # [turn radii]: the shortest turn length (a knot already on its legs)
STRAIGHT_MIN = 1.0  # [turn radii]: a leg gets straight knots only with this much straight part
BULB_RADIUS = 1.3  # [turn radii]: the circle of a bulb
BULB_AHEAD = 2.5  # [turn radii]: how far beyond the pair the bulb's circle begins
BULB_GROWTH = 1.3  # a bulb the boat cannot turn is laid this much larger
_JOIN_ROUNDS = 12  # rounds of finding where a wide turn's two arcs leave and join
_JOINED_DEG = math.radians(5.0)  # a straight between two arcs off their ways by more: no join


class Knot(NamedTuple):
    """A point of the path: where, which way, the curvature prescribed there (None: the
    circles through its neighbours), and the judge (item passage) it belongs to."""

    gate: Gate
    curvature: float | None
    owner: int
    laid: int = -1  # its index among the points the course laid (-1: added here)


def turn_lengths(knots: Sequence[Knot], radius: float) -> np.ndarray:
    """[m] per knot: the turn length L of the module docstring; 0 for a knot whose curvature
    is prescribed (on a mark's arc, or its legs: already laid)."""
    n = len(knots)
    out = np.zeros(n)
    free = [i for i, k in enumerate(knots) if k.curvature is None]
    if n < 2 or not free:
        return out
    centres = np.array([k.gate.center for k in knots], dtype=float)
    chord = np.diff(centres, axis=0)
    chord = (chord / np.hypot(chord[:, 0], chord[:, 1])[:, None]).tolist()  # unit, each leg
    points: list[tuple[float, float]] = []
    units: list[tuple[float, float]] = []
    curv: list[float | None] = []
    cos, sin, atan2 = math.cos, math.sin, math.atan2
    for row, i in enumerate(free):
        u = knots[i].gate.unit
        a_in = chord[i - 1] if i > 0 else u
        a_out = chord[i] if i + 1 < n else u
        ox = 10.0 * row  # each turn laid apart from the others: one fit for them all
        d_in, d_out = atan2(a_in[1], a_in[0]), atan2(a_out[1], a_out[0])
        points += [(ox - a_in[0], 0.0 - a_in[1]), (ox, 0.0), (ox + a_out[0], 0.0 + a_out[1])]
        units += [(cos(d_in), sin(d_in)), u, (cos(d_out), sin(d_out))]  # as Gate.unit has them
        curv += [0.0, 0.0 if i in (0, n - 1) else None, 0.0]
    halves = np.sort(np.concatenate([3 * np.arange(len(free)), 3 * np.arange(len(free)) + 1]))
    _, worst = fit_points(points, units, curv, only=halves, fine=False)  # the margin covers it
    per = np.maximum(worst[0::3], worst[1::3])  # the two halves of each turn, L = 1
    out[free] = radius * np.maximum(TURN_MARGIN * per, MIN_TURN_LENGTH)
    return out


def straight_legs(knots: Sequence[Knot], radius: float) -> list[Knot]:
    """``knots`` with two knots added on each chord long enough for a straight part (see the
    module docstring); an added knot belongs to the judge of the knot before it. A live
    boat's approach (knots of owner -1, laid to be sailed as one curve) is left as it is."""
    lengths = turn_lengths(knots, radius)
    out: list[Knot] = []
    for i, k in enumerate(knots):
        out.append(k)
        if i + 1 == len(knots):
            break
        nxt = knots[i + 1]
        a, b = k.gate.center, nxt.gate.center
        chord = math.dist(a, b)
        la, lb = float(lengths[i]), float(lengths[i + 1])
        if chord < la + lb + STRAIGHT_MIN * radius or min(k.owner, nxt.owner) < 0:
            continue
        ux, uy = (b[0] - a[0]) / chord, (b[1] - a[1]) / chord
        way = math.atan2(uy, ux)
        for at in ([la] if la > 0.0 else []) + ([chord - lb] if lb > 0.0 else []):
            out.append(Knot(Gate((a[0] + at * ux, a[1] + at * uy), 0.0, way), 0.0, k.owner))
    return out


def turn_side(a: Gate, b: Gate) -> int:
    """The side of ``a``'s way ``b`` is on: +1 left (a turn to port, counter-clockwise), -1
    right; the sense a wide turn from ``a`` to ``b`` loops in (:func:`bulb`)."""
    ua, dx, dy = a.unit, b.center[0] - a.center[0], b.center[1] - a.center[1]
    return 1 if ua[0] * dy - ua[1] * dx >= 0.0 else -1


def bulb(a: Gate, b: Gate, radius: float, scale: float = 1.0, other: bool = False
         ) -> tuple[list[Gate], list[float | None]]:
    """The knots (and their curvatures) of a wide turn from ``a`` to ``b``: the path rounds
    one or two *virtual marks* (:func:`~companion.core.marks.rounding`), circles of radius
    ``rho`` (:data:`BULB_RADIUS` radii, or wider than the gap; times ``scale``).

    A turn that reverses (a hairpin) rounds one, :data:`BULB_AHEAD` radii beyond the pair
    on the outward axis (beyond the knot farther out along it: the second may lie behind the
    first, where the course comes back the way it came), as wide as their gap across it, in
    the sense of the turn: past the first knot, round, back into the second (a keyhole).
    Any other turn (a step sideways, a sharp corner between buoys a few metres apart) rounds
    one ahead of ``a`` on the side ``b`` is on, then one behind ``b``, so that ``b`` is
    reached from behind along its direction.

    With ``other``, the loop turns the other way (issue 22, item 4: where the default loop
    would leave the fence): a hairpin's virtual mark is rounded against the turn's sense
    (the path crosses itself between the pair and the loop, a smaller loop than the keyhole:
    it turns through 540 deg instead of 180, no further out than the keyhole's), any other
    turn's first virtual mark lies on the side away from ``b`` and is rounded that way.
    """
    for _ in range(8):
        try:
            return _bulb(a, b, radius, scale, other)
        except ValueError:  # a knot inside a virtual mark's circle: further out
            scale *= BULB_GROWTH
    return [], []  # none found: the turn stays as tight as it is (and is refused)


def _bulb(a: Gate, b: Gate, radius: float, scale: float, other: bool = False
          ) -> tuple[list[Gate], list[float | None]]:
    ua, ub = a.unit, b.unit
    dx, dy = b.center[0] - a.center[0], b.center[1] - a.center[1]
    toward = turn_side(a, b)  # the side of a's way b is on
    sense = -toward if other else toward  # the way the loop turns
    rho = max(BULB_RADIUS, min(0.6 * math.hypot(dx, dy) / radius, 3.0)) * radius * scale
    ahead = BULB_AHEAD * radius * scale
    if ua[0] * ub[0] + ua[1] * ub[1] < -0.5:  # a hairpin: one mark beyond the pair
        wx, wy = ua[0] - ub[0], ua[1] - ub[1]
        norm = math.hypot(wx, wy)
        wx, wy = wx / norm, wy / norm  # the outward axis
        # beyond the knot farther out along it, the circle as wide as their gap across it:
        # two knots abreast (survey lines side by side) as the mid; a course that comes back
        # the way it came (b in line behind a) had its mark between them, round a knot
        along, across = dx * wx + dy * wy, abs(dx * wy - dy * wx)
        rho = max(BULB_RADIUS, min(0.6 * across / radius, 3.0)) * radius * scale
        # and, past each knot, a turn radius clear of the circle, so that the boat can turn
        # from the knot onto it: in line (across small), a circle wider than ``ahead`` would
        # take the farther knot in, whatever the scale
        clear, half = rho + radius * scale, 0.5 * across
        beyond = max(ahead + 0.5 * abs(along),
                     0.5 * abs(along) + math.sqrt(max(clear * clear - half * half, 0.0)))
        mid = (a.center[0] + 0.5 * dx, a.center[1] + 0.5 * dy)
        mark = Mark((mid[0] + beyond * wx, mid[1] + beyond * wy), sense, rho)
        r = rounding(mark, a.center, b.center)
        return list(r.points), list(r.curvatures)
    cross = ua[0] * ub[1] - ua[1] * ub[0]
    second = toward if abs(cross) < 0.3 else (1 if -cross < 0.0 else -1)
    first = Mark((a.center[0] + ahead * ua[0] - sense * rho * ua[1],
                  a.center[1] + ahead * ua[1] + sense * rho * ua[0]), sense, rho)
    last = Mark((b.center[0] - ahead * ub[0] - second * rho * ub[1],
                 b.center[1] - ahead * ub[1] + second * rho * ub[0]), second, rho)
    out = last.center
    try:
        # where each arc leaves and joins depends on the other's: a fixed point, most
        # often met in two rounds; where the circles lie nearly abreast (a long sideways
        # step) it creeps, and stopping early would take the loop below for a step that
        # has a tangent
        for round_ in range(_JOIN_ROUNDS):
            r1 = rounding(first, a.center, out)
            r2 = rounding(last, r1.points[-1].center, b.center)
            out = r2.points[0].center
            if round_ >= 1 and _joined(r1.points[-1], r2.points[0]):
                return [*r1.points, *r2.points], [*r1.curvatures, *r2.curvatures]
    except ValueError:
        pass
    # the two circles too close to be joined by a tangent (a sharp corner a few metres past
    # the last knot): one loop on the outside of the corner instead, as for a hairpin
    wx, wy = ua[0] - ub[0], ua[1] - ub[1]
    norm = math.hypot(wx, wy)
    if norm < 1e-9:  # a step sideways along one way has no outside: wider circles may join
        raise ValueError("the two circles of a sideways step do not join")
    mid = (a.center[0] + 0.5 * dx, a.center[1] + 0.5 * dy)
    sense = 1 if cross >= 0.0 else -1  # the way the corner turns
    loop = Mark((mid[0] + (ahead + rho) * wx / norm, mid[1] + (ahead + rho) * wy / norm),
                sense, rho)
    r = rounding(loop, a.center, b.center)
    return list(r.points), list(r.curvatures)


def _joined(p: Gate, q: Gate) -> bool:
    """Whether the straight from ``p`` to ``q`` leaves ``p`` and reaches ``q`` along their
    directions (the tangent between two arcs; else the two arcs do not join)."""
    vx, vy = q.center[0] - p.center[0], q.center[1] - p.center[1]
    d = math.hypot(vx, vy)
    if d < 1e-9:
        return True
    cos = math.cos(_JOINED_DEG)
    return ((p.unit[0] * vx + p.unit[1] * vy) / d > cos
            and (q.unit[0] * vx + q.unit[1] * vy) / d > cos)
