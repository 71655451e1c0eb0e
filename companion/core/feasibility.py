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
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol, cast

import numpy as np

from companion.core.fields import LineField, SineSlalomField, VectorField
from companion.core.frames import Wind, wrap_pi
from companion.core.gate_path import GatePathField
from companion.core.gates import Gate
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


@dataclass(frozen=True)
class Course:
    """The path from the start to the last gate, sampled: points (n, 2) [m], the tangent's
    heading (n,) [rad], the length each sample stands for (n,) [m] and its leg (n,): 0 from
    the start to gate 1, k from gate k to gate k + 1."""

    points: np.ndarray
    heading: np.ndarray
    ds: np.ndarray
    leg: np.ndarray


_PER_SEGMENT = 400  # samples per segment of a path through gates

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
        curve, tangent = field.headings(per_segment=_PER_SEGMENT)
        (c1, c2), (u1, u2) = field.gates[0].center, field.gates[0].unit
        lead = max(0.0, -((start[0] - c1) * u1 + (start[1] - c2) * u2))
        k = int(lead / step)
        back = np.linspace(lead, 0.0, k, endpoint=False) if k else np.zeros(0)
        ray = np.column_stack([c1 - back * u1, c2 - back * u2])
        pts = np.vstack([ray, curve])
        heading = np.concatenate([np.full(len(back), math.atan2(u2, u1)), tangent])
    else:
        return None
    seg = np.hypot(*np.diff(pts, axis=0).T)
    ds = np.concatenate([[0.5 * seg[0]], 0.5 * (seg[:-1] + seg[1:]), [0.5 * seg[-1]]])
    if keys is not None and isinstance(field, GatePathField):
        on_curve = np.arange(len(pts)) - (len(pts) - len(curve))  # the ray's samples: < 0
        segment = np.where(on_curve < 0, -1, on_curve // _PER_SEGMENT)
        leg = np.searchsorted(np.asarray(keys), segment, side="right")
    else:
        leg = np.zeros(len(pts), dtype=int)
        k = 0
        for i, (x, y) in enumerate(pts):  # the gates are passed in their order
            while k < len(gates) and _past(gates[k], x, y):
                k += 1
            leg[i] = k
    keep = leg < len(gates)  # up to the last gate
    return Course(pts[keep], heading[keep], ds[keep], leg[keep])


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
    ``corridor`` (see the module docstring)."""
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
        w = np.array([float(corridor.ahead(int(k), float(x), float(y)).half_width)
                      for k, (x, y) in zip(course.leg, course.points, strict=True)])
        n = swing / (2.0 * w)
        beat_t = sailed / speeds.close_hauled + n * speeds.tack_cost
        beaten = beat | ((a < zb) & (beat_t < follow_t))
        time = np.where(beaten, beat_t, follow_t)
        tacks = np.where(beaten, n, 0.0)
        extra = np.where(beaten, (sailed - course.ds) / speeds.close_hauled
                         + n * speeds.tack_cost, 0.0)
        beat = beaten
    out = []
    for k in range(int(course.leg.max()) + 1 if len(course.leg) else 0):
        on = course.leg == k
        if not on.any():
            continue
        out.append(Leg(k, float(course.ds[on].sum()), float(course.ds[on & beat].sum()),
                       float(a[on].min()), float(tacks[on].sum()), float(time[on].sum()),
                       float(extra[on].sum())))
    return out
