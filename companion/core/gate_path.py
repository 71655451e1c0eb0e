"""A path through an ordered list of gates, and the field that follows it (issue 8).

The paper's method carried to any course: a smooth curve through the gate centres, crossing
each gate along the gate's direction (square to the gate's line), with its curvature bounded by
what the boat can turn, and a vector field around it behind the same
:class:`~companion.core.fields.VectorField` interface, so the anticipation term of eq. 13 works
unchanged.

**The curve.** Between two successive gates (or points of the path: a course's straight legs
and wide turns add some, :mod:`companion.core.legs`) it is a quintic Hermite segment: it
leaves gate i at its centre along its direction with curvature k_i and reaches gate i+1 the
same way, so the whole curve has continuous tangent and curvature (G2). The curvature at an
inner gate is the mean of the two circles through the gate, tangent to its direction, and
through each neighbour's centre; at the first and last gate it is 0, where the curve joins
two straight rays: the lead-in behind the first gate and the lead-out past the last. The
tangent lengths of each segment are chosen to make its largest curvature smallest. A gate
without a direction of its own is crossed along the chord from its previous to its next
neighbour (the first and last along their only chord).

**The field.** With s the foot point of p on the curve (the nearest point), T and N the unit
tangent and left normal there, kappa the curvature and e = (p - c(s)) . N the signed distance,

    psi(p) = T(s) - g e N(s)

so on the curve the boat is sent along it, and off it toward it as on the paper's line
(``LineField`` is the case kappa = 0, g = 1). Its Jacobian is exact: grad e = N and
grad s = T / (1 - kappa e), hence

    J = kappa / (1 - kappa e) N T^T  -  g N N^T  +  g e kappa / (1 - kappa e) T T^T.

The foot point is found by a search over a fine polyline of the curve and Newton on the
segment's polynomial. The field is smooth within a distance 1 / kappa of the curve (inside a
turn: up to its centre) and wherever the nearest point is unique; the true cross-track error is
|e|.

Floats or same-shape numpy arrays, one boat or a batch (see :mod:`companion.core.numeric`).

>>> f = GatePathField.through([Gate((0.0, 0.0), 3.0, 0.0), Gate((10.0, 0.0), 3.0, 0.0)], 2.0)
>>> [round(float(c), 9) for c in f.value(5.0, 1.0)]  # 1 m left of a straight leg: back right
[1.0, -0.3]
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from companion.core.fields import Jacobian, Vector
from companion.core.gates import Gate
from companion.core.numeric import SCALAR, xp
from companion.core.progress import report

__all__ = ["DEFAULT_GAIN", "SAME_PLACE_M", "CoincidentGates", "GatePathField", "TurnTooTight",
           "check_places", "default_directions", "fit_points", "fit_segments", "knot_curvatures",
           "segment_lengths", "straight_segments"]

DEFAULT_GAIN = 0.3  # g [1/m]: the heading correction is atan(g e) off the curve's tangent
SAME_PLACE_M = 0.5  # [m]: two gate centres closer than this are one place (GPS scale)
_SAMPLES = 48  # polyline points per segment for the foot-point search
_SEARCH_SAMPLE_U = (np.arange(_SAMPLES) + 0.5) / _SAMPLES  # where on each segment
_NEWTON = 8  # Newton steps at most, per pass (a second pass after handing over to a neighbour)
_CHUNK = 2048  # boats (or samples) per block of the batch search: memory stays small
_LAMBDAS = np.linspace(0.3, 1.6, 27)  # tangent length / chord tried per segment
_CHECK_U = np.linspace(0.0, 1.0, 201)
_STRAIGHT_BEND = 1e-5  # [rad]: |curvature| x chord at both ends under which a leg is straight


class CoincidentGates(ValueError):
    """Two successive gates at the same place: no direction joins them."""

    def __init__(self, first: int, second: int, distance: float):
        self.first, self.second, self.distance = first, second, distance
        super().__init__(f"gates {first} and {second} are at the same place "
                         f"({distance:.3f} m apart)")


class TurnTooTight(ValueError):
    """The curve between two gates turns tighter than the boat can. ``turns``: every such
    segment as (first, second, needed radius [m]), the tightest first; ``first``, ``second``
    and ``needed`` are the tightest one's."""

    def __init__(self, first: int, second: int, needed: float, allowed: float,
                 turns: Sequence[tuple[int, int, float]] = ()):
        self.first, self.second, self.needed, self.allowed = first, second, needed, allowed
        self.turns = tuple(turns) or ((first, second, needed),)
        super().__init__(f"the turn from gate {first} to gate {second} needs a radius of "
                         f"{needed:.2f} m; the boat turns no tighter than {allowed:g} m")

    @classmethod
    def of(cls, turns: Sequence[tuple[int, int, float]], allowed: float) -> TurnTooTight:
        """The error for ``turns``, given the tightest first."""
        first, second, needed = turns[0]
        return cls(first, second, needed, allowed, turns)


def default_directions(centres: Sequence[tuple[float, float]]) -> list[float]:
    """The direction [rad, CCW from +x1] each gate is crossed in when it has none of its own:
    along the chord from its previous to its next neighbour (the ends: their only chord).

    >>> [round(math.degrees(d)) for d in default_directions([(0, 0), (10, -5), (20, 0)])]
    [-27, 0, 27]
    """
    n = len(centres)
    out = []
    for i in range(n):
        a, b = centres[max(i - 1, 0)], centres[min(i + 1, n - 1)]
        out.append(math.atan2(b[1] - a[1], b[0] - a[0]))
    return out


def _hermite(u: np.ndarray) -> np.ndarray:
    """Quintic Hermite basis, rows (p0, v0, a0, a1, v1, p1), and its two derivatives:
    shape (3, 6, len(u))."""
    u2, u3, u4, u5 = u**2, u**3, u**4, u**5
    h = [1 - 10 * u3 + 15 * u4 - 6 * u5, u - 6 * u3 + 8 * u4 - 3 * u5,
         0.5 * u2 - 1.5 * u3 + 1.5 * u4 - 0.5 * u5, 0.5 * u3 - u4 + 0.5 * u5,
         -4 * u3 + 7 * u4 - 3 * u5, 10 * u3 - 15 * u4 + 6 * u5]
    dh = [-30 * u2 + 60 * u3 - 30 * u4, 1 - 18 * u2 + 32 * u3 - 15 * u4,
          u - 4.5 * u2 + 6 * u3 - 2.5 * u4, 1.5 * u2 - 4 * u3 + 2.5 * u4,
          -12 * u2 + 28 * u3 - 15 * u4, 30 * u2 - 60 * u3 + 30 * u4]
    ddh = [-60 * u + 180 * u2 - 120 * u3, -36 * u + 96 * u2 - 60 * u3,
           1 - 9 * u + 18 * u2 - 10 * u3, 3 * u - 12 * u2 + 10 * u3,
           -24 * u + 84 * u2 - 60 * u3, 60 * u - 180 * u2 + 120 * u3]
    return np.array([h, dh, ddh], dtype=float).reshape(3, 6, -1)


@functools.lru_cache(maxsize=8)
def _even_basis(n: int) -> np.ndarray:
    """:func:`_hermite` at ``n`` points evenly from u = 0 to 1 (a long course's headings ask
    it once a block)."""
    return _hermite(np.linspace(0.0, 1.0, n))


# power-basis coefficients (u^0..u^5) of each Hermite basis function
_POWER = np.linalg.solve(np.vander(np.linspace(0.0, 1.0, 6), 6, increasing=True),
                         _hermite(np.linspace(0.0, 1.0, 6))[0].T).T  # (6 basis, 6 powers)


def _segment_controls(p0, t0, k0, p1, t1, k1, length: float) -> np.ndarray:
    """(6, 2) Hermite controls (p0, v0, a0, a1, v1, p1) of a segment with end tangents of
    ``length`` and end curvatures k0, k1 (no tangential acceleration)."""
    n0, n1 = (-t0[1], t0[0]), (-t1[1], t1[0])
    return np.array([p0, (length * t0[0], length * t0[1]),
                     (k0 * length**2 * n0[0], k0 * length**2 * n0[1]),
                     (k1 * length**2 * n1[0], k1 * length**2 * n1[1]),
                     (length * t1[0], length * t1[1]), p1], dtype=float)


def _curvatures(controls: np.ndarray, basis: np.ndarray) -> np.ndarray:
    """Signed curvature of a segment at the basis' u (controls (..., 6, 2))."""
    # six multiply-adds over the basis in einsum's own loop (no BLAS: its threads cost more
    # than they give on arrays of this shape, and contend with the simulation's): the same
    # sums, in the same order, as adding the six products, at half the time (no temporaries)
    d = np.einsum("...kc,kn->...cn", controls, basis[1])
    dd = np.einsum("...kc,kn->...cn", controls, basis[2])
    d1, d2, dd1, dd2 = d[..., 0, :], d[..., 1, :], dd[..., 0, :], dd[..., 1, :]
    speed2 = np.maximum(d1 * d1 + d2 * d2, 1e-24)
    return (d1 * dd2 - d2 * dd1) / (speed2 * np.sqrt(speed2))


def knot_curvatures(gates: Sequence[Gate], curvatures: Sequence[float | None] | None = None
                    ) -> np.ndarray:
    """The curvature [1/m, positive turning left] of the curve at each gate: the one
    prescribed (``curvatures``, None where not), else the mean of the two circles through the
    gate, tangent to its direction, and through each neighbour's centre; 0 at the ends."""
    return _knot_curvatures([g.center for g in gates], [g.unit for g in gates], curvatures)


def _knot_curvatures(centres: Sequence[tuple[float, float]],
                     units: Sequence[tuple[float, float]],
                     curvatures: Sequence[float | None] | None) -> np.ndarray:
    """:func:`knot_curvatures` of the gates' centres and unit directions, in one loop (a long
    course has 200,000 knots). The circle through p tangent to t and through q a chord
    (dx, dy) ahead has the curvature 2 (t x (dx, dy)) / |(dx, dy)|^2, positive turning left."""
    kappa = [0.0] * len(centres)
    hypot = math.hypot
    for i in range(1, len(centres) - 1):
        (p1, p2), (t1, t2) = centres[i], units[i]
        (a1, a2), (b1, b2) = centres[i - 1], centres[i + 1]
        dx, dy = p1 - a1, p2 - a2  # the chord behind, turned to point ahead
        d = hypot(a1 - p1, a2 - p2)
        back = 2.0 * -(t1 * dy - t2 * dx) / (d * d)
        dx, dy = b1 - p1, b2 - p2
        d = hypot(dx, dy)
        kappa[i] = 0.5 * (back + 2.0 * (t1 * dy - t2 * dx) / (d * d))
    for i, k in enumerate(curvatures or ()):
        if k is not None:
            kappa[i] = float(k)
    return np.array(kappa, dtype=float)


def check_places(gates: Sequence[Gate]) -> None:
    """Raise :class:`CoincidentGates` for the first two successive gates at one place."""
    centres = np.array([g.center for g in gates], dtype=float)
    gaps = np.hypot(*np.diff(centres, axis=0).T)
    close = np.flatnonzero(gaps < SAME_PLACE_M)
    if len(close):
        raise CoincidentGates(int(close[0]), int(close[0]) + 1, float(gaps[close[0]]))


def straight_segments(controls: np.ndarray) -> np.ndarray:
    """Whether each segment of ``controls`` (n, 6, 2) is a straight line: no normal part at
    either end (what :func:`fit_segments` lays on a straight leg) and both end tangents along
    the chord, to within the 1.4e-6 rad it accepts of a survey's lines (their heading varies
    along the segment by no more than that)."""
    chord = controls[:, 5] - controls[:, 0]
    norm = np.hypot(chord[:, 0], chord[:, 1])
    out = (controls[:, 2] == 0.0).all(axis=1) & (controls[:, 3] == 0.0).all(axis=1) & (norm > 0)
    for v in (controls[:, 1], controls[:, 4]):
        size = np.hypot(v[:, 0], v[:, 1]) * norm
        cross = v[:, 0] * chord[:, 1] - v[:, 1] * chord[:, 0]
        dot = v[:, 0] * chord[:, 0] + v[:, 1] * chord[:, 1]
        out &= (np.abs(cross) <= 2e-6 * size) & (dot > 0.0)
    return out


def segment_lengths(controls: np.ndarray, samples: int = 64) -> np.ndarray:
    """[m] the length of each segment of ``controls`` (n, 6, 2), from ``samples`` chords."""
    pts = np.einsum("kn,skc->snc", _even_basis(samples + 1)[0], controls)
    return np.hypot(*np.diff(pts, axis=1).transpose(2, 0, 1)).sum(axis=1)


# segments fitted at once: (64, 27 tangent lengths, 41 samples) of each temporary, 550 kB,
# stay in the processor's cache (256 at once took twice as long: the same sums, from memory)
_FIT_CHUNK = 64
_LENGTH_CHUNK = 256  # segments measured at once by GatePathField.length
# the tangent lengths are searched on a coarse grid of the curve, then the few best of them
# compared on the fine one (a length the coarse grid misjudges by a little is still among them)
_SEARCH_U = np.linspace(0.0, 1.0, 41)
_REFINE = 4


_BASES = (_hermite(_CHECK_U), _hermite(_SEARCH_U))
# every 5th point of the coarse grid and every 10th of the fine one: the largest curvature
# on them is a lower bound of the largest on the whole grid (the same numbers: einsum gives
# each point's sums whatever else it is given), which rules most tangent lengths out
_COARSE_BOUND = _hermite(_SEARCH_U[::5])
_FINE_BOUND = _hermite(_CHECK_U[::10])
_MORE = 3  # tries measured at a time once the first are
# a long course's blocks of segments are fitted on two threads (each block's sums are the
# same whichever thread does them: the same path); a short one's alone, with no pool to start.
# Two: the machines this runs on have 2 (the CI's) to 4 (a Raspberry Pi) cores, and the
# simulation or a second job has the others; on one core the pool costs next to nothing
_WORKERS = 2
_THREADED = 16


def _smallest(tries: np.ndarray, basis: np.ndarray, tie: np.ndarray, wanted: int,
              bound: np.ndarray, first: int) -> np.ndarray:
    """(m, k): the largest |curvature| on ``basis``' points of each of the ``tries``
    (m, k, 6, 2) that may be among the ``wanted`` smallest of its row (those plus ``tie``,
    ties to the first), +inf for the others: the ``wanted`` smallest are those of measuring
    every try, for a fraction of the work. Each try's largest curvature on ``bound`` (a
    subset of the points) is a lower bound of its own: the ``first`` tries of the smallest
    bounds are measured, then, a few at a time in the order of their bounds, those whose
    bound does not exceed the ``wanted``-th smallest measured."""
    m, k = tries.shape[:2]
    tie = np.broadcast_to(tie, (m, k))
    out = np.full((m, k), np.inf)
    low = np.abs(_curvatures(tries, bound)).max(axis=-1) + tie
    order = np.argsort(low, axis=1, kind="stable")
    low = np.take_along_axis(low, order, axis=1)
    rows, at, n = np.arange(m), 0, first
    while len(rows):
        cols = order[rows, at:at + n]
        out[rows[:, None], cols] = np.abs(_curvatures(tries[rows[:, None], cols], basis)
                                          ).max(axis=-1)
        at, n = at + n, _MORE
        if at >= k:
            break
        edge = np.sort(out[rows] + tie[rows], axis=1)[:, wanted - 1]
        rows = rows[low[rows, at] <= edge]
    return out


def fit_segments(gates: Sequence[Gate], curvatures: Sequence[float | None] | None = None,
                 only: np.ndarray | None = None, fine: bool = True
                 ) -> tuple[np.ndarray, np.ndarray]:
    """(controls (n - 1, 6, 2), largest |curvature| [1/m] of each segment): the quintic
    between each two successive gates, its tangent lengths (a fraction of the chord from
    ``_LAMBDAS``) chosen to make its largest curvature smallest, ties going to the chord's
    own length: searched on 41 points of each curve, the best few compared on 201 (not with
    ``fine`` False: then the coarse search's, a few per cent under). ``only``: the indices of
    the segments wanted (the others are left zero). Vectorised over segments: linear in
    their number."""
    return fit_points([g.center for g in gates], [g.unit for g in gates], curvatures, only,
                      fine)


def fit_points(centre_list: Sequence[tuple[float, float]],
               unit_list: Sequence[tuple[float, float]],
               curvatures: Sequence[float | None] | None = None, only: np.ndarray | None = None,
               fine: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """:func:`fit_segments` of gates given by their centres and unit directions (a caller with
    many points makes no :class:`Gate` for each)."""
    centres, units = np.array(centre_list, dtype=float), np.array(unit_list, dtype=float)
    kappa = _knot_curvatures(centre_list, unit_list, curvatures)
    normals = np.stack([-units[:, 1], units[:, 0]], axis=1)
    chords = np.hypot(*np.diff(centres, axis=0).T)
    basis, coarse = _BASES
    out = np.zeros((len(chords), 6, 2))
    worst_all = np.zeros(len(chords))
    tie = 1e-9 * np.abs(_LAMBDAS - 1.0)
    # a straight leg (both ends along the chord, curvature 0 at both) is the chord itself
    # with tangents of its length: nothing to search (most of a long course's segments). A
    # leg bent less than _STRAIGHT_BEND over its chord is one too: the lines of a survey
    # planned in latitude and longitude bend by about 1e-6 in the local frame, a sagitta of
    # micrometres, and searching them was most of a long course's laying
    along = np.diff(centres, axis=0) / np.maximum(chords, 1e-12)[:, None]
    straight = ((np.abs(kappa[:-1]) * chords <= _STRAIGHT_BEND)
                & (np.abs(kappa[1:]) * chords <= _STRAIGHT_BEND)
                & (np.einsum("ij,ij->i", units[:-1], along) > 1.0 - 1e-12)
                & (np.einsum("ij,ij->i", units[1:], along) > 1.0 - 1e-12))
    line = np.flatnonzero(straight)
    out[line, 0], out[line, 5] = centres[line], centres[line + 1]
    out[line, 1] = out[line, 4] = chords[line, None] * units[line]
    out[line, 2] = out[line, 3] = 0.0
    todo = np.flatnonzero(~straight)
    if only is not None:
        todo = np.intersect1d(todo, only)
    def fit(i: np.ndarray) -> None:  # the segments ``i``, into ``out`` and ``worst_all``
        length = _LAMBDAS[None, :, None] * chords[i, None, None]  # (m, 27, 1)
        tries = np.empty((len(i), len(_LAMBDAS), 6, 2))
        tries[:, :, 0] = centres[i, None]
        tries[:, :, 1] = length * units[i, None]
        tries[:, :, 2] = (kappa[i, None, None] * length**2) * normals[i, None]
        tries[:, :, 3] = (kappa[i + 1, None, None] * length**2) * normals[i + 1, None]
        tries[:, :, 4] = length * units[i + 1, None]
        tries[:, :, 5] = centres[i + 1, None]
        rows = np.arange(len(i))
        # the largest curvature of each length on the coarse grid, of those that may be
        # among the few smallest (with ``fine`` False: the smallest; the others +inf)
        wanted = _REFINE if fine else 1
        rough = _smallest(tries, coarse, tie, wanted, _COARSE_BOUND, wanted + 2) + tie
        if not fine:
            best = np.argmin(rough, axis=1)
            out[i] = tries[rows, best]
            worst_all[i] = rough[rows, best]
            return
        few = np.argsort(rough, axis=1, kind="stable")[:, :_REFINE]  # the likeliest lengths
        worst = _smallest(tries[rows[:, None], few], basis, tie[few], 1, _FINE_BOUND, 1)
        pick = np.argmin(worst + tie[few], axis=1)
        best = few[rows, pick]
        out[i] = tries[rows, best]
        worst_all[i] = worst[rows, pick]

    blocks = [todo[a:a + _FIT_CHUNK] for a in range(0, len(todo), _FIT_CHUNK)]
    if len(blocks) < _THREADED or _WORKERS < 2:
        for n, i in enumerate(blocks):
            report("fitting the path's curves", n * _FIT_CHUNK, len(todo))
            fit(i)
    else:  # numpy lets go of the interpreter in these sums: the blocks share the cores
        with ThreadPoolExecutor(_WORKERS) as pool:
            for n, _ in enumerate(pool.map(fit, blocks)):
                report("fitting the path's curves", min((n + 1) * _FIT_CHUNK, len(todo)),
                       len(todo))
    return out, worst_all


@dataclass(frozen=True, eq=False)
class GatePathField:
    """The field around a smooth curve through ``gates`` (see the module docstring).

    Build it with :meth:`through`, which also checks the curve against the boat's turn.
    """

    gates: tuple[Gate, ...]
    min_turn_radius: float  # [m]: the tightest the curve may turn
    gain: float = DEFAULT_GAIN  # g [1/m]
    controls: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 6, 2)))
    # (first, last) segment the foot point is searched in (ints, or arrays of a batch); None:
    # the whole curve. The lead-in ray belongs to segment 0, the lead-out to the last one.
    window: tuple[Any, Any] | None = field(default=None, repr=False)
    # derived in __post_init__ (see there), not given
    _power: np.ndarray = field(init=False, repr=False)
    _power_rows: dict[int, Any] = field(init=False, repr=False)
    _search: dict[str, np.ndarray] = field(init=False, repr=False)
    _lead_in: tuple[tuple[float, float], tuple[float, float]] = field(init=False, repr=False)
    _lead_out: tuple[tuple[float, float], tuple[float, float]] = field(init=False, repr=False)
    _hint: tuple[Any, Any] | None = field(init=False, repr=False)
    _hold: Any = field(init=False, repr=False)
    _last: tuple[Any, Any, tuple[Any, ...]] | None = field(init=False, repr=False)
    _last_batch: tuple[Any, Any, tuple[Any, ...]] | None = field(init=False, repr=False)

    @classmethod
    def through(cls, gates: Sequence[Gate], min_turn_radius: float,
                gain: float = DEFAULT_GAIN,
                curvatures: Sequence[float | None] | None = None) -> GatePathField:
        """The curve through ``gates`` (each crossed along its ``direction``). ``curvatures``
        [1/m, positive turning left], one per gate or None: the curve's curvature there where
        it is prescribed (a point on the arc around a mark), else the mean of the two circles
        through the neighbours (0 at the ends, where the rays join).

        Raises :class:`CoincidentGates` for two successive gates at one place and
        :class:`TurnTooTight` for a segment that turns tighter than ``min_turn_radius``.
        """
        gates = tuple(gates)
        if len(gates) < 2:
            raise ValueError("a path through gates needs at least 2 gates")
        if not min_turn_radius > 0.0 or not gain > 0.0:
            raise ValueError("min_turn_radius and gain must be positive")
        check_places(gates)
        controls, worst = fit_segments(gates, curvatures)
        tight = np.flatnonzero(worst * min_turn_radius > 1.0 + 1e-9)
        if len(tight):
            order = tight[np.argsort(-worst[tight], kind="stable")]  # the tightest first
            raise TurnTooTight.of([(int(i), int(i) + 1, 1.0 / float(worst[i])) for i in order],
                                  min_turn_radius)
        return cls(gates, float(min_turn_radius), float(gain), controls)

    def __post_init__(self) -> None:
        c = self.controls
        if len(c) != len(self.gates) - 1:
            raise ValueError("build a GatePathField with GatePathField.through(gates, radius)")
        power = np.einsum("kp,skc->scp", _POWER, c)  # (segments, 2 coords, 6 powers)
        derived: dict[str, Any] = {
            # arrays for a batch; floats for one boat, a segment's when it is first wanted (a
            # course of 200,000 segments would hold 100 MB of them)
            "_power": power, "_power_rows": {},
            # the search polyline (:meth:`_polyline`), made when first wanted, shared by the
            # views of :meth:`within` (``slalom check`` of a long course never wants it)
            "_search": {},
            "_lead_in": (self.gates[0].center, self.gates[0].unit),
            "_lead_out": (self.gates[-1].center, self.gates[-1].unit),
            "_hint": None,  # (segment, u) to start the search from (see within)
            "_hold": None,  # where the foot point is not searched behind the hint (see within)
            "_last": None,  # one boat: the last foot point (value and jacobian share it)
            "_last_batch": None,  # a batch: the same
        }
        for name, v in derived.items():
            object.__setattr__(self, name, v)

    def within(self, first: ArrayLike, last: ArrayLike,
               hint: tuple[ArrayLike, ArrayLike] | None = None,
               hold: ArrayLike | None = None) -> GatePathField:
        """The same curve with its foot point searched only on segments ``first`` to ``last``
        (segment i joins gate i to gate i + 1; ints, or arrays of a batch's boats): the field
        of one part of a course that comes back near itself, so that a boat follows its own
        leg and not another one that passes nearby. The rays count only where the window
        reaches the curve's ends. Shares the curve's arrays: cheap to make.

        ``hint``, the (segment, u) of the boat's foot point one cycle before
        (:meth:`progress`), makes the foot point a continuation of that one: Newton starts
        there instead of at the nearest sample, so where two parts of the window pass near
        each other (the two legs of a U-turn) the foot stays on the part the boat follows
        and moves along it as the boat does.

        ``hold`` (a bool, or one per boat of a batch; only with a hint): the foot point is
        not searched behind the hint, only at it or further along. For a boat sailing its own
        tacks off the path (beating, in irons): it makes no progress backwards along the
        course. Across the inside of a loop the nearest point would slide back to the loop's
        way out, and the field, once followed, would send the boat round it again.

        >>> f = GatePathField.through([Gate((0.0, 0.0), 3.0, 0.0), Gate((10.0, 0.0), 3.0, 0.0),
        ...                            Gate((10.0, 10.0), 3.0, math.pi)], 2.0)  # a U-turn
        >>> p = (5.0, 8.0)  # 2 m from the way back, 8 m from the way out
        >>> round(float(f.cross_track(*p)), 3), float(f.within(0, 0).cross_track(*p)) > 7.5
        (2.0, True)
        """
        view = object.__new__(type(self))
        view.__dict__.update(self.__dict__)
        for name, value in (("window", (first, last)), ("_hint", hint),
                            ("_hold", None if hint is None else hold), ("_last", None),
                            ("_last_batch", None)):
            object.__setattr__(view, name, value)
        return view

    def progress(self) -> tuple[Any, Any] | None:
        """(segment, u) of the foot point found last (ints and floats for one boat, arrays for
        a batch), None before any: what the next cycle's :meth:`within` takes as its hint."""
        last = self._last if self._last is not None else self._last_batch
        return None if last is None else (last[2][6], last[2][7])

    # -- the curve -----------------------------------------------------------------------

    def length(self, first: int = 0) -> float:
        """The curve's length [m] from the first gate (``first``: from segment ``first``'s
        start) to the last, rays excluded: 200 chords a curved segment, a straight one's own
        chord (its 200 would add up to it), a block of segments at a time (a long course's
        points would not fit in memory at once)."""
        n, total = len(self.controls), 0.0
        for a in range(first, n, _LENGTH_CHUNK):
            c = self.controls[a:min(a + _LENGTH_CHUNK, n)]
            line = straight_segments(c)
            chord = c[line, 5] - c[line, 0]
            total += float(segment_lengths(c[~line], 200).sum()
                           + np.hypot(chord[:, 0], chord[:, 1]).sum())
        return total

    def points(self, per_segment: int = 100, lead_m: float = 0.0) -> np.ndarray:
        """(n, 2) points along the curve from gate 0 to the last gate, with ``lead_m`` of the
        lead-in and lead-out rays added at the ends (for plots)."""
        u = np.linspace(0.0, 1.0, per_segment, endpoint=False)
        pts = np.einsum("kn,skc->snc", _hermite(u)[0], self.controls).reshape(-1, 2)
        (a, ta), (b, tb) = self._lead_in, self._lead_out
        head = [(a[0] - lead_m * ta[0], a[1] - lead_m * ta[1])] if lead_m > 0 else []
        tail = [(b[0] + lead_m * tb[0], b[1] + lead_m * tb[1])] if lead_m > 0 else []
        return np.concatenate([np.array(head, dtype=float).reshape(-1, 2), pts,
                               np.array([b, *tail], dtype=float)])

    def headings(self, per_segment: int = 100,
                 segments: tuple[int, int] | np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
        """(points (n, 2), tangent heading [rad] there) along the curve, gate 0 to the last;
        of segments ``first`` to ``last - 1`` only with ``segments=(first, last)`` (a long
        course block by block: the same values as the whole one's), or of the segments of
        an index array, in its order."""
        basis = _even_basis(per_segment)
        controls = (self.controls if segments is None else self.controls[segments]
                    if isinstance(segments, np.ndarray) else self.controls[slice(*segments)])
        pts = np.einsum("kn,skc->snc", basis[0], controls).reshape(-1, 2)
        d = np.einsum("kn,skc->snc", basis[1], controls).reshape(-1, 2)
        return pts, np.arctan2(d[:, 1], d[:, 0])

    def max_curvature(self) -> float:
        """The largest |curvature| [1/m] of the curve (0 on the rays)."""
        return float(np.abs(_curvatures(self.controls, _hermite(_CHECK_U))).max())

    # -- the field -----------------------------------------------------------------------

    def value(self, p1: ArrayLike, p2: ArrayLike) -> Vector:
        _, _, t1, t2, _, e = self.foot(p1, p2)
        g = self.gain
        return t1 + g * e * t2, t2 - g * e * t1  # T - g e N with N = (-t2, t1)

    def jacobian(self, p1: ArrayLike, p2: ArrayLike) -> Jacobian:
        _, _, t1, t2, k, e = self.foot(p1, p2)
        m, g = xp(p1, p2, t1), self.gain
        n1, n2 = -t2, t1
        alpha = k / m.maximum(1.0 - k * e, 1e-9)
        gamma = g * e * alpha
        return ((alpha * n1 * t1 - g * n1 * n1 + gamma * t1 * t1,
                 alpha * n1 * t2 - g * n1 * n2 + gamma * t1 * t2),
                (alpha * n2 * t1 - g * n2 * n1 + gamma * t2 * t1,
                 alpha * n2 * t2 - g * n2 * n2 + gamma * t2 * t2))

    def cross_track(self, p1: ArrayLike, p2: ArrayLike) -> np.ndarray:
        """True distance (m) to the curve (rays included)."""
        return abs(self.foot(p1, p2)[5])

    def foot(self, p1: ArrayLike, p2: ArrayLike) -> tuple:
        """(c1, c2, t1, t2, kappa, e): the nearest point of the curve to p, the unit tangent
        and the curvature there, and p's signed distance (positive left of the curve)."""
        if isinstance(p1, float | int) and isinstance(p2, float | int):
            last = self._last
            if last is not None and last[0] == p1 and last[1] == p2:
                return last[2][:6]
            out = self._foot(float(p1), float(p2), self._scalar_start(float(p1), float(p2)),
                             hold=None if self._hold is None or self._hint is None
                             else bool(self._hold))
            object.__setattr__(self, "_last", (p1, p2, out))
            return out[:6]
        last = self._last_batch  # a batch: value and jacobian of one control step share it
        if (last is not None and isinstance(p1, np.ndarray) and isinstance(p2, np.ndarray)
                and np.array_equal(last[0], p1) and np.array_equal(last[1], p2)):
            return last[2][:6]
        out = self._foot_batch(p1, p2)
        if isinstance(p1, np.ndarray) and isinstance(p2, np.ndarray):
            object.__setattr__(self, "_last_batch", (p1.copy(), p2.copy(), out))
        return out[:6]

    def _bounds(self) -> tuple[Any, Any]:
        """(first, last) segment of the search: the window, or the whole curve."""
        return self.window if self.window is not None else (0, len(self.controls) - 1)

    def _foot_batch(self, p1: ArrayLike, p2: ArrayLike) -> tuple:
        q1, q2 = np.broadcast_arrays(np.asarray(p1, dtype=float), np.asarray(p2, dtype=float))
        shape, q1, q2 = q1.shape, q1.ravel(), q2.ravel()
        lo, hi = (np.broadcast_to(np.asarray(b, dtype=int), shape).ravel() for b in self._bounds())
        hint: tuple[np.ndarray, ...] | None = None if self._hint is None else tuple(
            np.broadcast_to(np.asarray(h, dtype=dtype), shape).ravel()
            for h, dtype in zip(self._hint, (int, float), strict=True))
        hold = (None if self._hold is None or hint is None
                else np.broadcast_to(np.asarray(self._hold, dtype=bool), shape).ravel())
        parts = []
        for i in range(0, len(q1), _CHUNK):
            part = slice(i, i + _CHUNK)
            start = (self._batch_start(q1[part], q2[part], lo[part], hi[part]) if hint is None
                     else _clamped(hint[0][part], hint[1][part], lo[part], hi[part], np))
            parts.append(self._foot(q1[part], q2[part], start, (lo[part], hi[part]),
                                    None if hold is None else hold[part]))
        if not parts:
            return tuple(q1.reshape(shape) for _ in range(8))
        return tuple(np.concatenate([np.atleast_1d(p[k]) for p in parts]).reshape(shape)
                     for k in range(8))

    def _scalar_start(self, p1: float, p2: float) -> tuple[int, float]:
        lo, hi = self._bounds()
        if self._hint is not None:
            return _clamped(int(self._hint[0]), float(self._hint[1]), int(lo), int(hi), SCALAR)
        a, b = int(lo) * _SAMPLES, (int(hi) + 1) * _SAMPLES
        s1, s2 = self._polyline()
        j = a + int(np.argmin((s1[a:b] - p1) ** 2 + (s2[a:b] - p2) ** 2))
        return j // _SAMPLES, (j % _SAMPLES + 0.5) / _SAMPLES  # _SEARCH_SAMPLE_U's, in floats

    def _batch_start(self, p1: np.ndarray, p2: np.ndarray, lo: np.ndarray, hi: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
        s1, s2 = self._polyline()
        d2 = (p1[:, None] - s1) ** 2 + (p2[:, None] - s2) ** 2
        if self.window is not None:  # samples outside each boat's window are never nearest
            seg = (np.arange(len(s1)) // _SAMPLES)[None, :]
            d2 = np.where((seg < lo[:, None]) | (seg > hi[:, None]), np.inf, d2)
        j = np.argmin(d2, axis=1)
        return j // _SAMPLES, _SEARCH_SAMPLE_U[j % _SAMPLES]

    def _polyline(self) -> tuple[np.ndarray, np.ndarray]:
        """(x1, x2) of the foot-point search's polyline: sample j at u =
        ``_SEARCH_SAMPLE_U[j % _SAMPLES]`` of segment j // _SAMPLES (48 a segment: 115 MB at
        150,000 segments, so worked out when first wanted)."""
        line = self._search
        if not line:  # each coordinate on its own: no (samples, 2) array beside the two kept
            basis = _hermite(_SEARCH_SAMPLE_U)[0]
            line["x1"], line["x2"] = (np.einsum("kn,sk->sn", basis, self.controls[:, :, i])
                                      .reshape(-1) for i in (0, 1))
        return line["x1"], line["x2"]

    def _coefficients(self, seg: Any) -> tuple[list, list]:
        if isinstance(seg, np.ndarray):
            power = self._power[seg]  # (n, 2, 6)
            return [power[:, 0, k] for k in range(6)], [power[:, 1, k] for k in range(6)]
        row = self._power_rows.get(seg)
        if row is None:
            row = self._power_rows[seg] = self._power[seg].tolist()
        return row[0], row[1]

    def _foot(self, p1: Any, p2: Any, start: tuple[Any, Any],
              bounds: tuple[Any, Any] | None = None, hold: Any = None) -> tuple:
        """The foot point from a first guess (segment, u): Newton on the segment, once more on
        a neighbour inside the window when it ends at a joint, then the two rays where the
        window reaches them. ``hold`` (a mask, or None): there a foot behind the first guess
        is the first guess."""
        m = xp(p1, p2, start[1])
        seg, u = start
        last = len(self.controls) - 1
        lo, hi = self._bounds() if bounds is None else bounds
        for rnd in range(2):
            a, b = self._coefficients(seg)
            for _ in range(_NEWTON):
                x, dx, ddx = _horner(a, u)
                y, dy, ddy = _horner(b, u)
                g = (x - p1) * dx + (y - p2) * dy
                speed2 = dx * dx + dy * dy
                h = m.maximum(speed2 + (x - p1) * ddx + (y - p2) * ddy, 0.2 * speed2)
                new = m.minimum(m.maximum(u - g / h, 0.0), 1.0)
                moved = m.abs(new - u)
                u = new
                if _largest(moved) < 1e-13:
                    break  # converged (quadratically, from the polyline's guess)
            up = (u >= 1.0) & (seg < hi)  # a foot at a joint may belong to the neighbour
            down = (u <= 0.0) & (seg > lo)
            if rnd == 1 or not bool(up | down if m is SCALAR else (up | down).any()):
                break
            seg = m.where(up, seg + 1, m.where(down, seg - 1, seg))
            u = m.where(up, 0.0, m.where(down, 1.0, u))
        if hold is not None and bool(hold if m is SCALAR else np.any(hold)):
            behind = hold & ((seg < start[0]) | ((seg == start[0]) & (u < start[1])))
            if bool(behind if m is SCALAR else np.any(behind)):
                seg, u = m.where(behind, start[0], seg), m.where(behind, start[1], u)
                if m is SCALAR:
                    seg = int(seg)
                a, b = self._coefficients(seg)
        x, dx, ddx = _horner(a, u)
        y, dy, ddy = _horner(b, u)
        speed = m.hypot(dx, dy)
        t1, t2 = dx / speed, dy / speed
        k = (dx * ddy - dy * ddx) / (speed * speed * speed)
        d2 = (p1 - x) ** 2 + (p2 - y) ** 2
        hinted = self._hint is not None  # a continuation: a ray only from the curve's end
        ends = ((lo == 0) & (seg == 0), (hi == last) & (seg == last)) if hinted else (
            lo == 0, hi == last)
        for (c, t), sign, reached in ((self._lead_in, -1.0, ends[0]),
                                      (self._lead_out, 1.0, ends[1])):
            along = (p1 - c[0]) * t[0] + (p2 - c[1]) * t[1]
            along = m.minimum(along, 0.0) if sign < 0 else m.maximum(along, 0.0)
            rx, ry = c[0] + along * t[0], c[1] + along * t[1]
            rd2 = (p1 - rx) ** 2 + (p2 - ry) ** 2
            ray = (rd2 < d2) & reached
            x, y, d2 = m.where(ray, rx, x), m.where(ray, ry, y), m.where(ray, rd2, d2)
            t1, t2 = m.where(ray, t[0], t1), m.where(ray, t[1], t2)
            k = m.where(ray, 0.0, k)
        e = -(p1 - x) * t2 + (p2 - y) * t1
        return x, y, t1, t2, k, e, seg, u


def _largest(v: Any) -> float:
    """The largest of a batch's values, or one boat's value (kept a float: no numpy call)."""
    return v if isinstance(v, float) else float(np.max(v))


def _clamped(seg: Any, u: Any, lo: Any, hi: Any, m: Any) -> tuple[Any, Any]:
    """A (segment, u) moved into the window lo..hi: to its first point if before it, its last
    if after."""
    before, after = seg < lo, seg > hi
    return (m.where(before, lo, m.where(after, hi, seg)),
            m.where(before, 0.0, m.where(after, 1.0, u)))


def _horner(c: Sequence[Any], u: Any) -> tuple[Any, Any, Any]:
    """A quintic sum c_k u^k, its first and its second derivative."""
    v = ((((c[5] * u + c[4]) * u + c[3]) * u + c[2]) * u + c[1]) * u + c[0]
    dv = (((5.0 * c[5] * u + 4.0 * c[4]) * u + 3.0 * c[3]) * u + 2.0 * c[2]) * u + c[1]
    ddv = ((20.0 * c[5] * u + 12.0 * c[4]) * u + 6.0 * c[3]) * u + 2.0 * c[2]
    return v, dv, ddv
