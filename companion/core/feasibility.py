"""Can the boat sail this course in this wind, and what does the wind cost? Leg by leg (the
start to gate 1, gate 1 to gate 2, ...), from the path's own headings: where it heads inside
the no-go zone the boat must beat (:mod:`companion.core.tacking`), and the report says how
much of each leg that is, how many tacks and how much longer it takes.

The estimate, per stretch ds of the path heading at ``a`` off the wind (a boat that tacks,
with its :class:`BoatSpeeds`):

* ``a >= zeta_b`` (the close-hauled angle): sailed along the path at the polar's speed there;
* ``a < zeta`` (the no-go angle): beaten, close-hauled on the two tacks at ``+-zeta_b``. To make
  good ds at ``a`` off the wind the boat sails ``ds cos a / cos zeta_b`` at the close-hauled
  speed, swinging ``ds (cos a / cos zeta_b + sin a / sin zeta_b) sin(zeta_b - a)`` across the
  path; the corridor (full width ``2 w`` there) turns that into that over ``2 w`` tacks, each
  costing ``tack_cost`` seconds. The **extra time** is the extra distance at the
  close-hauled speed plus the tacks: what beating costs over sailing the same metres
  straight at that speed;
* in between (the guidance's hysteresis band) the faster of the two.

The sine and line paths are sampled exactly; a path through gates from its curve
(:meth:`~companion.core.gate_path.GatePathField.headings`), with the lead-in ray from the start.

>>> from companion.core.fields import SineSlalomField
>>> from companion.core.frames import Wind
>>> paper = SineSlalomField(10.0, 10.0, 0.1)
>>> round(math.degrees(closest_to_wind(paper, Wind(2.0, -math.pi / 2))[0]))  # A/L = 1: 45 deg
45
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple, Protocol, cast

import numpy as np

from companion.core.fields import LineField, SineSlalomField, VectorField
from companion.core.frames import Wind, wrap_pi
from companion.core.gate_path import GatePathField, straight_segments
from companion.core.gates import Gate
from companion.core.progress import report
from companion.core.tacking import Corridor

__all__ = ["NO_GO_DEG", "BoatSpeeds", "Course", "Leg", "closest_to_wind", "course_samples",
           "legs", "path_headings"]

NO_GO_DEG = 45.0  # a fair figure for a small keelboat; the SITL's realistic boat is ~45
STEP_M = 0.25  # [m] between the samples of a course


class _ClosedPath(Protocol):
    """A field attracted to a closed path (:class:`companion.core.fields.VanDerPolField`)."""

    def limit_cycle(self) -> np.ndarray: ...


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
    cycle = cast(_ClosedPath, field).limit_cycle()  # a closed path turns through every heading
    tangent = np.roll(cycle, -1, axis=0) - cycle
    return cycle[:, 0], np.arctan2(tangent[:, 1], tangent[:, 0])


def closest_to_wind(field: VectorField, wind: Wind) -> tuple[float, float]:
    """(smallest angle [rad] between a path heading and the direction the wind comes from,
    the x1 where it happens)."""
    x1, heading = path_headings(field)
    off = np.abs(wrap_pi(heading - (wind.toward + math.pi)))
    i = int(np.argmin(off))
    return float(off[i]), float(x1[i])


class Block(NamedTuple):
    """A run of a course's samples, in course order: points (n, 2) [m], the tangent's heading
    (n,) [rad], the length each sample stands for (n,) [m] and its leg (n,): 0 from the start
    to gate 1, k from gate k to gate k + 1."""

    points: np.ndarray
    heading: np.ndarray
    ds: np.ndarray
    leg: np.ndarray


Lump = Callable[[np.ndarray], np.ndarray]  # headings [rad] -> which may be sampled coarsely


class Course:
    """The path from the start to the last gate, sampled, as :class:`Block` runs made on
    demand (:meth:`blocks`): a course of 60,000 gates is 24 million samples, which only
    block by block fit in memory. ``points``, ``heading``, ``ds`` and ``leg`` are the whole
    course's at once (for short courses and tests)."""

    def __init__(self, blocks: Callable[[Lump | None], Iterator[Block]]):
        self._make = blocks

    def blocks(self, lump: Lump | None = None) -> Iterator[Block]:
        """The samples, block after block, in course order. ``lump``: given the headings of
        a path through gates' straight segments, True for those that may be sampled at
        their two ends only (their samples would all be alike: :func:`legs` asks it of
        those it sails off the beat, whose figures are their length's)."""
        return self._make(lump)

    @cached_property
    def _whole(self) -> Block:
        parts = list(self.blocks())
        return Block(*(np.concatenate([getattr(b, f) for b in parts]) for f in Block._fields))

    @property
    def points(self) -> np.ndarray:
        return self._whole.points

    @property
    def heading(self) -> np.ndarray:
        return self._whole.heading

    @property
    def ds(self) -> np.ndarray:
        return self._whole.ds

    @property
    def leg(self) -> np.ndarray:
        return self._whole.leg


_PER_SEGMENT = 100  # samples per segment of a path through gates (25 cm on a 25 m turn)
_BLOCK_SEGMENTS = 1024  # segments per block: 100k samples, a few MB per array


def course_samples(field: VectorField, start: tuple[float, float], gates: Sequence[Gate],
                   step: float = STEP_M, keys: Sequence[int] | None = None) -> Course | None:
    """The course of ``field`` from ``start`` (its foot on the path) through ``gates``; None
    for a path that has no course to sample (a limit cycle). ``keys``, for a path through a
    race course's items (:class:`companion.core.race.RaceCourse`), the index of the path's
    point where each item is judged: a leg then ends there, whatever side of a gate's line
    the path is on (a course that comes back crosses its own gates' lines)."""
    if not gates:
        return None
    if isinstance(field, SineSlalomField):
        s = float(field.direction)
        a = float(start[0])
        b = float(gates[-1].center[0])
        n = max(2, int(abs(b - a) / step) + 1)
        x1 = np.linspace(a, b, n)
        slope = (field.amplitude / field.wavelength) * np.cos(x1 / field.wavelength)
        pts = np.column_stack([x1, field.path_x2(x1)])
        heading = np.arctan2(s * slope, s + 0.0 * slope)
    elif isinstance(field, LineField):
        (a1, a2), (b1, b2) = field.start, field.end
        d = np.array([b1 - a1, b2 - a2]) / math.hypot(b1 - a1, b2 - a2)
        begin = float(np.dot(np.subtract(start, (a1, a2)), d))
        end = float(np.dot(np.subtract(gates[-1].center, (a1, a2)), d))
        n = max(2, int(abs(end - begin) / step) + 1)
        along = np.linspace(begin, end, n)
        pts = np.array([a1, a2]) + along[:, None] * d
        heading = np.full(n, math.atan2(d[1], d[0]))
    elif isinstance(field, GatePathField):
        path = field
        return Course(lambda lump: _legged(_with_ds(_gate_path_runs(path, start, step, lump)),
                                           gates, keys))
    else:
        return None
    whole = iter([(pts, heading, np.full(len(pts), -1))])
    return Course(lambda _: _legged(_with_ds(whole), gates, None))


_Run = tuple[np.ndarray, np.ndarray, np.ndarray]  # points, headings, segment (-1: the ray)


def _gate_path_runs(field: GatePathField, start: tuple[float, float], step: float,
                    lump: Lump | None = None) -> Iterator[_Run]:
    """The lead-in ray from the start's foot to gate 0, then the curve, ``_PER_SEGMENT``
    samples a segment (a straight one that ``lump`` takes: its two ends),
    ``_BLOCK_SEGMENTS`` segments at a time."""
    (c1, c2), (u1, u2) = field.gates[0].center, field.gates[0].unit
    lead = max(0.0, -((start[0] - c1) * u1 + (start[1] - c2) * u2))
    k = int(lead / step)
    if k:
        back = np.linspace(lead, 0.0, k, endpoint=False)
        yield (np.column_stack([c1 - back * u1, c2 - back * u2]),
               np.full(k, math.atan2(u2, u1)), np.full(k, -1))
    for first in range(0, len(field.controls), _BLOCK_SEGMENTS):
        report("costing the legs in the wind", first, len(field.controls))
        last = min(first + _BLOCK_SEGMENTS, len(field.controls))
        yield _segment_run(field, first, last, lump)


def _segment_run(field: GatePathField, first: int, last: int, lump: Lump | None) -> _Run:
    """Segments ``first`` to ``last - 1``, ``_PER_SEGMENT`` samples each, or the ends only
    of the straight ones that ``lump`` takes: the samples between would have the heading of
    the ends, and the ends' ds (half the way to each neighbour) add up to the segment's
    length as theirs do."""
    coarse = np.zeros(last - first, dtype=bool)
    if lump is not None:
        controls = field.controls[first:last]
        line = np.flatnonzero(straight_segments(controls))
        chord = controls[line, 5] - controls[line, 0]
        coarse[line] = lump(np.arctan2(chord[:, 1], chord[:, 0]))
    if not coarse.any():
        curve, tangent = field.headings(per_segment=_PER_SEGMENT, segments=(first, last))
        return curve, tangent, np.repeat(np.arange(first, last), _PER_SEGMENT)
    counts = np.where(coarse, 2, _PER_SEGMENT)
    begin = np.cumsum(counts) - counts
    points, heading = np.empty((int(counts.sum()), 2)), np.empty(int(counts.sum()))
    for which, per in ((~coarse, _PER_SEGMENT), (coarse, 2)):
        seg = np.flatnonzero(which)
        if len(seg):
            at = (begin[seg, None] + np.arange(per)).ravel()
            points[at], heading[at] = field.headings(per_segment=per, segments=first + seg)
    return points, heading, np.repeat(np.arange(first, last), counts)


_Sized = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # a run and its samples' ds


def _with_ds(runs: Iterator[_Run]) -> Iterator[_Sized]:
    """Each run with the length each of its samples stands for: half the way to each
    neighbour (the course's first and last: to their one), across the runs' ends too."""
    before: np.ndarray | None = None  # the last point of the run before
    run = next(runs, None)
    while run is not None:
        after = next(runs, None)
        pts = run[0]
        ext = [pts] if before is None else [before[None, :], pts]
        if after is not None:
            ext.append(after[0][:1])
        line = np.concatenate(ext) if len(ext) > 1 else pts
        seg = np.hypot(*np.diff(line, axis=0).T)
        ds = np.concatenate([[0.5 * seg[0]], 0.5 * (seg[:-1] + seg[1:]), [0.5 * seg[-1]]])
        lo = 0 if before is None else 1
        yield run[0], run[1], run[2], ds[lo:lo + len(pts)]
        before, run = pts[-1], after


def _legged(runs: Iterator[_Sized], gates: Sequence[Gate], keys: Sequence[int] | None
            ) -> Iterator[Block]:
    """The runs as blocks with their legs, up to the last gate: a race course's legs from the
    segments its items are judged at (``keys``); any other's from the gates' lines, passed
    in their order."""
    k = 0
    judged = None if keys is None else np.asarray(keys)  # once: a long course has 60,000
    for pts, heading, segment, ds in runs:
        if judged is not None:
            leg = np.searchsorted(judged, segment, side="right")
        else:
            leg = np.zeros(len(pts), dtype=int)
            for i, (x, y) in enumerate(pts):  # the gates are passed in their order
                while k < len(gates) and _past(gates[k], x, y):
                    k += 1
                leg[i] = k
        keep = leg < len(gates)  # up to the last gate
        if keep.any():
            yield Block(pts[keep], heading[keep], ds[keep], leg[keep])
        if not keep[-1]:
            return


def _past(gate: Gate, x: float, y: float) -> bool:
    (cx, cy), (ux, uy) = gate.center, gate.unit
    return (x - cx) * ux + (y - cy) * uy >= -1e-9


@dataclass(frozen=True)
class BoatSpeeds:
    """What the boat makes, for the estimate (the simulator measures them on a model:
    :func:`companion.sim.sailing.boat_speeds`)."""

    angles: np.ndarray  # [rad] off the true wind, ascending, 0..pi
    speeds: np.ndarray  # [m/s] sailing straight at each angle with the law's sheet
    close_hauled: float  # [m/s] beating, at zeta_b off the wind, between the tacks
    tack_cost: float  # [s] a tack, over sailing on at close_hauled


@dataclass(frozen=True)
class Leg:
    """One leg's figures (from the start or a gate to the next gate)."""

    index: int  # 0: start -> gate 1; k: gate k -> gate k + 1 (gates counted from 1)
    length: float  # [m] along the path
    beat: float  # [m] of it heading inside the no-go zone: beaten
    closest: float  # [rad] the path's smallest angle off the wind on the leg
    tacks: float  # expected (0 without speeds)
    time: float  # [s] expected (NaN without speeds)
    extra: float  # [s] expected, over sailing the beaten metres straight (NaN without speeds)

    def line(self, name: Callable[[int], str] = lambda k: f"gate {k}") -> str:
        """The leg for a person; ``name(k)`` names the course's k-th item (from 1): a gate,
        or a mark on a course with marks ('gate 3 -> mark 4')."""
        where = (f"start -> {name(1)}" if self.index == 0 else
                 f"{name(self.index)} -> {name(self.index + 1)}")
        head = (f"leg {self.index + 1} ({where}, {self.length:.0f} m, closest "
                f"{math.degrees(self.closest):.0f} deg off the wind)")
        if self.beat <= 0.0:
            tail = "no tack"
            if math.isfinite(self.time):
                tail += f", ~{self.time:.0f} s"
        else:
            tail = f"beat {self.beat:.0f} m"
            if math.isfinite(self.time):
                tail += (f", ~{self.tacks:.0f} tack{'s' if round(self.tacks) != 1 else ''}, "
                         f"~{self.time:.0f} s (+{self.extra:.0f} s)")
        return f"{head}: {tail}"


def legs(course: Course, wind: Wind, no_go: float, close_hauled: float,
         speeds: BoatSpeeds | None = None, corridor: Corridor | None = None) -> list[Leg]:
    """Each leg of ``course`` in ``wind`` for a boat with the no-go angle ``no_go`` that beats
    at ``close_hauled`` off the wind (radians); times and tacks need ``speeds`` and the
    ``corridor`` (see the module docstring). Block by block: a leg's samples are summed
    together once the block after it has begun, so its figures are those of the whole."""
    out: list[Leg] = []
    held: _Samples | None = None  # the samples of the legs not yet known to be complete
    units = None if corridor is None else gate_units(corridor)
    eye, sailed_off = wind.toward + math.pi, max(no_go, close_hauled) + 1e-9

    def lump(heading: np.ndarray) -> np.ndarray:
        """A straight segment sailed straight (off the beat and the band, not beaten) costs
        its length at the polar's speed, whatever its samples: its ends will do."""
        return np.abs(wrap_pi(heading - eye)) >= sailed_off

    for block in course.blocks(lump):
        new = _sample_figures(block, wind, no_go, close_hauled, speeds, corridor, units)
        held = new if held is None else _Samples(*(np.concatenate([h, n]) for h, n
                                                   in zip(held, new, strict=True)))
        done = int(np.searchsorted(held.leg, held.leg[-1]))  # the last leg may go on
        out += _leg_figures(_Samples(*(f[:done] for f in held)))
        held = _Samples(*(f[done:] for f in held))
    return out if held is None else out + _leg_figures(held)


class _Samples(NamedTuple):
    """Per sample of a course: its leg, ds [m], the angle off the wind [rad], beaten or not,
    the expected tacks, time [s] and extra time [s] (NaN without speeds)."""

    leg: np.ndarray
    ds: np.ndarray
    off: np.ndarray
    beat: np.ndarray
    tacks: np.ndarray
    time: np.ndarray
    extra: np.ndarray


def _sample_figures(course: Block, wind: Wind, no_go: float, close_hauled: float,
                    speeds: BoatSpeeds | None, corridor: Corridor | None,
                    units: tuple[np.ndarray, np.ndarray] | None = None) -> _Samples:
    """:func:`legs`' figures at each sample of a block (each sample's on its own)."""
    eye = wind.toward + math.pi
    a = np.abs(wrap_pi(course.heading - eye))
    beat = a < no_go
    tacks = np.zeros_like(a)
    time = np.full_like(a, np.nan)
    extra = np.full_like(a, np.nan)
    if speeds is not None and corridor is not None:
        zb = close_hauled
        follow_t = course.ds / np.maximum(np.interp(a, speeds.angles, speeds.speeds), 1e-3)
        ab = np.minimum(a, zb)
        sailed = course.ds * np.cos(ab) / math.cos(zb)
        swing = sailed * (1.0 + np.tan(ab) * math.cos(zb) / math.sin(zb)) * np.sin(zb - ab)
        w = half_widths(corridor, course.leg, course.points, units)
        n = swing / (2.0 * w)
        beat_t = sailed / speeds.close_hauled + n * speeds.tack_cost
        beaten = beat | ((a < zb) & (beat_t < follow_t))
        time = np.where(beaten, beat_t, follow_t)
        tacks = np.where(beaten, n, 0.0)
        extra = np.where(beaten, (sailed - course.ds) / speeds.close_hauled
                         + n * speeds.tack_cost, 0.0)
        beat = beaten
    return _Samples(course.leg, course.ds, a, beat, tacks, time, extra)


def _leg_figures(s: _Samples) -> list[Leg]:
    """The legs of samples in course order (the legs ascending), each summed on its own."""
    if not len(s.leg):
        return []
    lo = np.flatnonzero(np.diff(s.leg, prepend=s.leg[0] - 1))  # where each leg's samples begin
    beat = np.where(s.beat, s.ds, 0.0)
    length, beaten, tacks, time, extra = (np.add.reduceat(v, lo).tolist()
                                          for v in (s.ds, beat, s.tacks, s.time, s.extra))
    closest = np.minimum.reduceat(s.off, lo).tolist()
    return [Leg(*figures) for figures in zip(s.leg[lo].tolist(), length, beaten, closest, tacks,
                                             time, extra, strict=True)]


def gate_units(corridor: Corridor) -> tuple[np.ndarray, np.ndarray]:
    """(cos, sin) of each gate's direction, as ``Corridor.ahead`` works them out (math's,
    which numpy's may differ from in the last bit)."""
    directions = corridor.directions.tolist()
    return (np.array([math.cos(g) for g in directions]),
            np.array([math.sin(g) for g in directions]))


def half_widths(corridor: Corridor, leg: np.ndarray, points: np.ndarray,
                units: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """The corridor's half-width [m] at each of ``points`` (n, 2) whose next gate is ``leg``
    (n,): :meth:`Corridor.ahead`'s, for many points at once, each skipping only the gates
    whose line it is past (``ahead``'s batch form tries every gate for every point).
    ``units``: :func:`gate_units` of the corridor, when already worked out."""
    cx, cy = corridor.centers[:, 0], corridor.centers[:, 1]
    ux, uy = gate_units(corridor) if units is None else units
    n = len(corridor.inner)
    w = np.full(len(leg), float(corridor.widest))
    k = np.array(leg, dtype=int)
    todo = np.flatnonzero(k < n)
    while todo.size:
        j = k[todo]
        along = (cx[j] - points[todo, 0]) * ux[j] + (cy[j] - points[todo, 1]) * uy[j]
        ahead = along >= 0.0
        w[todo[ahead]] = corridor.funnel(corridor.inner[j[ahead]], along[ahead])
        todo = todo[~ahead]
        k[todo] += 1
        todo = todo[k[todo] < n]
    return w
