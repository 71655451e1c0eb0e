"""Where a boat is against its course: the path's frame and the corridor to the gate ahead.

The guidance (:mod:`companion.core.guidance`) reads two things from the course each cycle:

* :func:`path_frame`: ``e``, the signed distance to the path (+ to the left of the way along
  it) and ``tau``, the way along it there;
* :class:`Corridor`: the corridor's half-width ``w`` where the boat is, and the gate ahead
  (:class:`GateView`). Its half-width is ``corridor / 2`` at each gate (default a quarter of
  the gate's width: the corridor is half as wide as the gate), opening by ``opening`` metres
  per metre before the gate up to ``widest`` (ArduPilot's SAIL_XTRACK_MAX, 10 m). A corridor
  narrower than the gate over a whole upwind leg would have the boat tack every couple of
  metres (a tack of the realistic boat costs about 6 s), so it narrows as the gate comes.
  On a long beat a 10 m corridor still costs a tack every ``2 w / tan(beta)`` metres made good
  (about 70 on 1.2 km). ``long_beat`` (the mission's ``sailing.corridor_max_m``) lets it grow
  to that: its edges are then the laylines through the corridor's edges at the gate (at the
  beating angle beta off the gate's way, ``inner + layline_slope along`` with ``layline_slope
  = tan(beta)``) up to ``long_beat``, so the boat tacks about ``L tan(beta) / (2 long_beat)``
  times on a beat of length L, and once more where the funnel's edge meets its course: on
  the layline, from which the other tack fetches the gate.

Both are written once for one boat (floats) and a batch (arrays), like the rest of the core.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from companion.core.fields import LineField, SineSlalomField, VectorField
from companion.core.gate_path import GatePathField
from companion.core.gates import Gate
from companion.core.numeric import Mask, Num, xp

__all__ = ["XTRACK_MAX", "Corridor", "GateIndex", "GateView", "path_frame"]

XTRACK_MAX = 10.0  # [m] ArduPilot Rover's SAIL_XTRACK_MAX: the corridor's default half-width

GateIndex = int | NDArray[np.int_]  # the next gate's index, of one boat or of each boat


def path_frame(field: VectorField, p1: Num, p2: Num) -> tuple[Num, Num]:
    """(e, tau): the signed distance to the path [m], positive to the left of the direction of
    travel, and the direction of travel along the path there [rad].

    Sine: the vertical offset e(p) of eq. 21 scaled to the normal distance, the tangent at the
    same x1. Line: exact. A path through gates: exact, the field's own foot point (the one
    its ``value`` just found, so no second search). Any other field: the distance
    ``cross_track`` with its side from the distance's gradient (finite differences) and the
    tangent from the field's direction with the gradient's part removed.

    >>> f = SineSlalomField(5.0, 10.0, 0.1)
    >>> [round(float(c), 6) for c in path_frame(f, 0.0, 1.0)]  # above the path: to its left
    [0.894427, 0.463648]
    """
    m = xp(p1, p2)
    if isinstance(field, SineSlalomField):
        s = float(field.direction)
        slope = (field.amplitude / field.wavelength) * m.cos(p1 / field.wavelength)
        e = -s * field.error(p1, p2) / (1.0 + slope * slope) ** 0.5
        return e, m.arctan2(s * slope, m.like(slope, s))
    if isinstance(field, LineField):
        (a1, a2), (b1, b2) = field.start, field.end
        return field.offset(p1, p2), m.like(p1 + 0.0 * p2, math.atan2(b2 - a2, b1 - a1))
    if isinstance(field, GatePathField):
        _, _, t1, t2, _, e = field.foot(p1, p2)
        return e, m.arctan2(t2, t1)
    return _generic_frame(field, p1, p2)


def path_straight(field: VectorField, p1: Num, p2: Num) -> Mask:
    """Whether the path is straight where :func:`path_frame` finds its nearest point: a
    line, or a straight leg of a path through gates (its curvature there 0: the foot point
    its ``value`` just found); a sine or any other field, nowhere."""
    m = xp(p1, p2)
    if isinstance(field, LineField):
        return m.like(p1 + 0.0 * p2, 1.0) > 0.0
    if isinstance(field, GatePathField):
        return m.abs(field.foot(p1, p2)[4]) < 1e-12
    return m.like(p1 + 0.0 * p2, 0.0) > 0.0


def _generic_frame(field: VectorField, p1: Num, p2: Num) -> tuple[Num, Num]:
    """:func:`path_frame` of a field of no known kind, from its distance and its direction."""
    m = xp(p1, p2)
    h = 0.05  # [m]
    d = field.cross_track(p1, p2)
    g1 = (field.cross_track(p1 + h, p2) - field.cross_track(p1 - h, p2)) / (2.0 * h)
    g2 = (field.cross_track(p1, p2 + h) - field.cross_track(p1, p2 - h)) / (2.0 * h)
    a, b = field.value(p1, p2)
    along = a * g1 + b * g2
    t1, t2 = a - along * g1, b - along * g2  # the field without its part toward the path
    off_path = d > 2.0 * h
    tau = m.where(off_path, m.arctan2(t2, t1), m.arctan2(b, a))
    left = -t2 * g1 + t1 * g2  # the gradient (away from the path) against the left normal
    return m.where(off_path & (left < 0.0), -d, d) * m.where(off_path, 1.0, 0.0), tau


class GateView(NamedTuple):
    """The corridor where a boat is, and the gate ahead of it (floats, or arrays).

    A NamedTuple, not a frozen dataclass: one boat builds two every cycle."""

    half_width: Num  # w [m]
    near: Mask  # inside the funnel of a gate ahead (where ``opening`` gives it under widest)
    along: Num  # [m] to the gate's line, along the way through it (> 0 before it)
    across: Num  # [m] from the gate's centre along its left normal
    direction: Num  # [rad] the way through the gate
    inner: Num  # [m] the corridor's half-width at the gate
    half_gate: Num  # [m] the gate's half-width
    cos_direction: Num  # cos and sin of ``direction``, which the guidance uses again
    sin_direction: Num
    laid: Mask  # the gate's laylines are sailed to: near, or a gate ahead on a long beat


@dataclass(frozen=True)
class Corridor:
    """The corridor's half-width around the path, narrower than each gate at the gate and
    opening toward the boat, and the gate ahead (see the module docstring).

    >>> from companion.core.gates import Gate
    >>> c = Corridor.from_gates((Gate((10.0, 0.0), 3.0, 0.0),))
    >>> [float(c.ahead(0, x, 0.0).half_width) for x in (10.0, 8.0, -40.0)]
    [0.75, 1.75, 10.0]
    >>> c.ahead(1, 0.0, 0.0).near  # no gate left
    False
    >>> wide = Corridor.from_gates((Gate((10.0, 0.0), 3.0, 0.0),), long_beat=100.0,
    ...                            layline_slope=1.0)  # the laylines at 45 deg
    >>> [float(wide.ahead(0, x, 0.0).half_width) for x in (8.0, -10.0, -500.0)]
    [2.75, 20.75, 100.0]
    """

    centers: NDArray[np.float64]  # (gates, 2) [m]
    directions: NDArray[np.float64]  # (gates,) [rad]
    inner: NDArray[np.float64]  # (gates,) half-width at each gate [m]
    half_gates: NDArray[np.float64]  # (gates,) each gate's half-width [m]
    opening: float = 0.5  # [m of half-width per m before the gate]
    widest: float = XTRACK_MAX  # [m], half-width far from the gates (and after the last one)
    long_beat: float = XTRACK_MAX  # [m] >= widest: the half-width far from a gate ahead
    layline_slope: float = 0.0  # [m per m] the opening beyond ``widest``: tan(beta)

    @classmethod
    def from_gates(cls, gates: Sequence[Gate], width: float | None = None, *,
                   fraction: float = 0.5, opening: float = 0.5,
                   widest: float = XTRACK_MAX, long_beat: float | None = None,
                   layline_slope: float = 0.0) -> Corridor:
        """``width``: the corridor's full width at every gate [m]; default ``fraction`` of
        each gate's width. ``long_beat`` (default ``widest``): how wide it grows far from a
        gate, opening at ``layline_slope`` beyond ``widest``."""
        inner = [0.5 * (width if width is not None else fraction * g.width) for g in gates]
        return cls(np.array([g.center for g in gates], dtype=float).reshape(-1, 2),
                   np.array([g.direction for g in gates], dtype=float),
                   np.array(inner, dtype=float), np.array([0.5 * g.width for g in gates]),
                   opening, widest, max(widest, long_beat or widest), layline_slope)

    def funnel(self, inner: Num, along: Num) -> Num:
        """The half-width ``along`` metres before a gate of corridor half-width ``inner``:
        ``inner + opening along`` up to ``widest``; on a long beat (``long_beat`` wider) the
        laylines through the corridor's edges at the gate, ``inner + layline_slope along``,
        where they are wider, up to ``long_beat``."""
        m = xp(inner, along)
        w = m.minimum(inner + self.opening * along, m.like(along, self.widest))
        if self.long_beat <= self.widest:
            return w
        return m.maximum(w, m.minimum(inner + self.layline_slope * along,
                                      m.like(along, self.long_beat)))

    @cached_property
    def _floats(self) -> tuple[tuple[float, float, float, float, float, float, float], ...]:
        """(centre x1, centre x2, direction, its cos and sin, inner, half gate) of each gate
        as Python floats: one boat's view reads them every cycle, and numpy scalars would turn
        everything computed from them into numpy arithmetic (several times slower)."""
        return tuple((cx, cy, g, math.cos(g), math.sin(g), inner, half) for cx, cy, g, inner, half
                     in zip(self.centers[:, 0].tolist(), self.centers[:, 1].tolist(),
                            self.directions.tolist(), self.inner.tolist(),
                            self.half_gates.tolist(), strict=True))

    def ahead(self, next_gate: GateIndex, x1: Num, x2: Num) -> GateView:
        """The view from (x1, x2) of a boat whose next gate is ``next_gate`` (an index, or an
        array of them): a gate whose line the boat is already past is skipped."""
        if isinstance(x1, np.ndarray) or isinstance(x2, np.ndarray):
            return self._ahead_batch(next_gate, x1, x2)
        # one boat, in Python floats (the live loop's path)
        k = next_gate if type(next_gate) is int else int(np.asarray(next_gate).reshape(-1)[0])
        gates = self._floats
        while k < len(gates):
            cx, cy, g, ux, uy, inner, half = gates[k]
            along = (cx - x1) * ux + (cy - x2) * uy
            if along >= 0.0:
                across = -(x1 - cx) * uy + (x2 - cy) * ux
                w = min(inner + self.opening * along, self.widest)
                near = w < self.widest
                if self.long_beat <= self.widest:
                    return GateView(w, near, along, across, g, inner, half, ux, uy, near)
                return GateView(float(self.funnel(inner, along)), near, along, across, g,
                                inner, half, ux, uy, True)
            k += 1
        return GateView(self.widest, False, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, False)

    def _ahead_batch(self, next_gate: GateIndex, x1: Num, x2: Num) -> GateView:
        """:meth:`ahead` for a batch, vectorised over the boats."""
        n = len(self.inner)
        x1, x2 = np.broadcast_arrays(np.asarray(x1, dtype=float), np.asarray(x2, dtype=float))
        k = np.broadcast_to(np.asarray(next_gate, dtype=int), x1.shape).copy()
        for j in range(n):  # skip the gates already behind
            (cx, cy), g = self.centers[j], self.directions[j]
            behind = (cx - x1) * math.cos(g) + (cy - x2) * math.sin(g) < 0.0
            k = np.where((k == j) & behind, j + 1, k)
        has = k < n
        kk = np.minimum(k, max(n - 1, 0))
        if n == 0:
            zero = np.zeros_like(x1)
            return GateView(zero + self.widest, zero > 0.0, zero, zero, zero, zero, zero,
                            zero + 1.0, zero, zero > 0.0)
        c, g = self.centers[kk], self.directions[kk]
        ux, uy = np.cos(g), np.sin(g)
        along = (c[..., 0] - x1) * ux + (c[..., 1] - x2) * uy
        across = -(x1 - c[..., 0]) * uy + (x2 - c[..., 1]) * ux
        inner = self.inner[kk]
        near = has & (inner + self.opening * along < self.widest)
        w = np.where(has, self.funnel(inner, along), self.widest)
        return GateView(w, near, along, across, g, inner, self.half_gates[kk], ux, uy,
                        near if self.long_beat <= self.widest else has)
