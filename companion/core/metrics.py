"""What a run achieved: gates, cross-track error, speed, tacks. Shared by the offline simulator
and the companion's live runs, so both report the same figures the same way.

:func:`summarize` takes a whole run's samples at once (the simulator has them);
:class:`RunMetrics` takes them one at a time as a live run makes them and keeps only running
sums, so a run of any length costs the same memory; both give the same :class:`RunSummary`.
:class:`Running` is the running mean, spread and range of one figure (the loop's timing).
:func:`tacks` finds where the bow crossed the wind's eye: a tack, whatever the guidance's mode
(the sweep's count, the plots' markers, a record's, all the same way).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from companion.core.fields import VectorField
from companion.core.marks import Mark
from companion.core.race import RaceCourse

__all__ = ["TACK_BAND", "RunMetrics", "RunSummary", "Running", "number_runs", "summarize",
           "tacks"]

TACK_BAND = math.radians(10.0)  # [rad] a tack is done this far past the wind's eye


@dataclass(frozen=True)
class RunSummary:
    """What one boat's run achieved: gates (0-based indices), cross-track, speed, times."""
    gates_total: int
    gates_passed: tuple[int, ...]  # indices, in order
    gates_missed: tuple[int, ...]
    cross_track_rms: float  # [m], true distance to the path, after the first gate
    cross_track_max: float  # [m]
    mean_speed: float  # [m/s]
    time_to_last_gate: float | None  # [s], None if the last gate was not passed
    duration: float  # [s]
    # the item the boat was making for when the run ended: those not passed before it were
    # missed (left behind), those from it on not reached; None: after the last one passed
    reached: int | None = None
    marks: tuple[int, ...] = ()  # the items that are marks (a race course's), counted apart
    per_lap: int = 0  # a race course's items per lap (0: one lap), for the items' names

    @property
    def all_gates(self) -> bool:
        return len(self.gates_passed) == self.gates_total

    @property
    def missed(self) -> tuple[int, ...]:
        """The items not passed that the boat left behind (0-based)."""
        upto = self._reached()
        return tuple(g for g in self.gates_missed if g < upto)

    @property
    def not_reached(self) -> tuple[int, ...]:
        """The items not passed because the run ended first (0-based)."""
        upto = self._reached()
        return tuple(g for g in self.gates_missed if g >= upto)

    def _names(self, items: tuple[int, ...], most: int = 12) -> str:
        """Items' names; on a course of gates only, runs of numbers ('4-6')."""
        if not self.marks:
            return number_runs([g + 1 for g in items], most)
        more = f" and {len(items) - most} more" if len(items) > most else ""
        return ", ".join(self.name(g) for g in items[:most]) + more

    def _reached(self) -> int:
        if self.reached is not None:
            return self.reached
        return max(self.gates_passed) + 1 if self.gates_passed else 0

    def name(self, item: int) -> str:
        """How the summary names an item (0-based): '3' on a course of gates only, 'mark 2',
        'gate 1 (lap 2)' on one with marks."""
        if not self.marks:
            return str(item + 1)
        n = self.per_lap or self.gates_total
        kind = "mark" if item in self.marks else "gate"
        return f"{kind} {item % n + 1}" + (f" (lap {item // n + 1})" if item >= n else "")

    def ending(self, noun: str = "gates") -> str:
        """Why the run ended, as a person says it: every gate passed, the last gate passed
        with some missed, or the duration reached first (``noun``: "gates", or "items" for a
        course with marks).

        >>> s = RunSummary(6, (0, 1), (2, 3, 4, 5), 0.1, 0.2, 1.0, None, 400.0, reached=3)
        >>> s.ending()
        'duration reached with 2 of 6 gates'
        >>> s.lines()[0]
        'gates passed      2/6 (missed: 3; not reached: 4-6)'

        >>> m = RunSummary(4, (0, 1, 3), (2,), 0.1, 0.2, 1.0, 90.0, 99.0, marks=(1, 3))
        >>> m.ending()
        'the last item passed, with 1/2 gates and 2/2 marks'
        >>> m.lines()[0]
        'passed            gates 1/2, marks 2/2 (missed: gate 3)'
        """
        n, total = len(self.gates_passed), self.gates_total
        if self.marks:  # gates and marks counted apart
            marks, passed = len(self.marks), len(set(self.marks) & set(self.gates_passed))
            gates, through = total - marks, n - passed
            if n == total:
                return f"all {gates} gates and {marks} marks passed"
            counted = f"{through}/{gates} gates and {passed}/{marks} marks"
            if self.time_to_last_gate is not None:
                return f"the last item passed, with {counted}"
            return f"duration reached with {counted}"
        if total and n == total:
            return f"all {total} {noun} passed"
        if self.time_to_last_gate is not None:
            return f"the last {noun.removesuffix('s')} passed, with {n} of {total}"
        return f"duration reached with {n} of {total} {noun}"

    def lines(self) -> list[str]:
        """The summary as a person reads it (items numbered from 1; gates and marks counted
        apart where both occur; "missed" for an item left behind, "not reached" for one the
        run ended before)."""
        said = [f"{what}: {self._names(items)}" for what, items in
                (("missed", self.missed), ("not reached", self.not_reached)) if items]
        detail = f" ({'; '.join(said)})" if said else ""
        last = (f"{self.time_to_last_gate:.1f} s" if self.time_to_last_gate is not None
                else "not reached")
        window = "after the first gate" if self.gates_total else "over the run"
        if self.marks:
            marks, passed = set(self.marks), set(self.gates_passed)
            rounded = len(marks & passed)
            gates = self.gates_total - len(marks)
            counted = (f"passed            gates {len(passed) - rounded}/{gates}, "
                       f"marks {rounded}/{len(marks)}")
        else:
            counted = f"gates passed      {len(self.gates_passed)}/{self.gates_total}"
        return [
            f"{counted}{detail}",
            f"cross-track RMS   {self.cross_track_rms:.3f} m ({window})",
            f"cross-track max   {self.cross_track_max:.3f} m",
            f"mean speed        {self.mean_speed:.2f} m/s",
            f"time to last gate {last}",
            f"duration          {self.duration:.1f} s",
        ]


def number_runs(numbers: Iterable[int], most: int = 12) -> str:
    """Increasing whole numbers as runs, the first ``most`` of them: what a summary or a list
    of a file's items says of many.

    >>> number_runs([2, 4, 6, 7, 8, 9]), number_runs(range(1, 40, 2), 3)
    ('2, 4, 6-9', '1, 3, 5 and 17 more')
    """
    runs: list[list[int]] = []
    for n in numbers:
        if runs and n == runs[-1][1] + 1:
            runs[-1][1] = n
        else:
            runs.append([n, n])
    text = ", ".join(f"{a}" if a == b else f"{a}-{b}" for a, b in runs[:most])
    return text + (f" and {len(runs) - most} more" if len(runs) > most else "")


def summarize(
    field: VectorField | RaceCourse,
    t: np.ndarray,
    x1: np.ndarray,
    x2: np.ndarray,
    speed: np.ndarray,
    pass_time: np.ndarray,
    next_gate: np.ndarray | None = None,
) -> RunSummary:
    """Summarise one boat's run: samples at times t, gate pass times (NaN = not passed).

    Cross-track error is measured from the first gate passed to the last one (or to the end
    of the run if the last gate was not passed); with no gates passed, over the whole run.
    ``next_gate``, the gate expected at each sample, is given for a course that comes back
    near itself (``field`` is then a :class:`~companion.core.race.RaceCourse`): each sample's
    distance is to the part of the path the boat was following.
    """
    passed = ~np.isnan(pass_time)
    n = len(pass_time)
    first = float(np.nanmin(pass_time)) if passed.any() else float(t[0])
    last_done = n > 0 and bool(passed[-1])
    stop = float(pass_time[-1]) if last_done else float(t[-1])
    window = (t >= first) & (t <= stop)
    if not window.any():
        window = np.ones_like(t, dtype=bool)
    if isinstance(field, RaceCourse):
        assert next_gate is not None, "a race course's distance is to the part followed"
        xte = field.cross_track(x1[window], x2[window], next_gate[window])
    else:
        xte = field.cross_track(x1[window], x2[window])
    return RunSummary(
        gates_total=n,
        gates_passed=tuple(int(i) for i in np.flatnonzero(passed)),
        gates_missed=tuple(int(i) for i in np.flatnonzero(~passed)),
        cross_track_rms=float(np.sqrt(np.mean(xte**2))),
        cross_track_max=float(np.max(xte)),
        mean_speed=float(np.mean(speed)),
        time_to_last_gate=float(pass_time[-1]) if last_done else None,
        duration=float(t[-1] - t[0]) if len(t) else math.nan,
        reached=int(next_gate[-1]) if next_gate is not None and len(next_gate) else None,
        **_kinds(field, n),
    )


def _kinds(field: VectorField | RaceCourse, count: int) -> dict[str, Any]:
    """A race course's marks and items per lap, as RunSummary keeps them."""
    if not isinstance(field, RaceCourse):
        return {}
    n = len(field.items)
    lap_marks = {i for i, it in enumerate(field.items) if isinstance(it, Mark)}
    marks = tuple(j for j in range(count) if j % n in lap_marks) if lap_marks else ()
    return {"marks": marks, "per_lap": n if count > n else 0}


@dataclass
class Running:
    """The running count, mean, population spread, minimum and maximum of a series, in
    constant memory (Welford's update), as ``statistics.mean``, ``pstdev``, ``min`` and
    ``max`` give them over the whole series.

    >>> r = Running()
    >>> for x in (2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0):
    ...     r.add(x)
    >>> r.n, r.mean, r.pstdev, r.lo, r.hi, r.max_deviation
    (8, 5.0, 2.0, 2.0, 9.0, 4.0)
    """

    n: int = 0
    mean: float = 0.0
    _m2: float = 0.0  # sum of squared deviations from the running mean
    lo: float = math.inf
    hi: float = -math.inf

    def add(self, x: float) -> None:
        self.n += 1
        delta = x - self.mean
        self.mean += delta / self.n
        self._m2 += delta * (x - self.mean)
        self.lo, self.hi = min(self.lo, x), max(self.hi, x)

    @property
    def pstdev(self) -> float:
        return math.sqrt(max(self._m2, 0.0) / self.n) if self.n else math.nan

    @property
    def max_deviation(self) -> float:
        """The largest distance of a value from the mean: max |x - mean|."""
        return max(self.hi - self.mean, self.mean - self.lo) if self.n else math.nan


@dataclass
class _Squares:
    """Count, sum of squares and maximum of a run of cross-track distances."""

    n: int = 0
    sum_sq: float = 0.0
    top: float = -math.inf

    def add(self, xte: np.ndarray) -> None:
        if len(xte):
            self.n += len(xte)
            self.sum_sq += float(np.sum(xte**2))
            self.top = max(self.top, float(np.max(xte)))


# samples held before their cross-track distances are worked out together: numpy's per-call
# cost shared by a batch, a few kB held
BATCH = 256


@dataclass
class RunMetrics:
    """:func:`summarize`, fed one sample at a time (``add``), in constant memory: the
    summary of the samples so far (``summary``) equals :func:`summarize`'s on the same
    samples, the gates' pass times being those at which ``next_gate`` moves on.

    Samples come in time order, each with the gate expected next after that sample's move
    (``next_gate``: a :class:`companion.core.gates.GateTracker`'s ``next_of``, 0-based,
    ``gates`` once the last is behind), so a gate is passed at the sample where the count
    moves past it; a jump over a gate misses it. The cross-track distances (Newton on the
    foot point, dearer than the law) are worked out :data:`BATCH` samples at a time.
    """

    field: VectorField | RaceCourse
    gates: int
    passed: list[int] = dataclasses.field(default_factory=list)  # in order, ``gates`` at most
    first_at: float | None = None  # [s] the first pass
    last_at: float | None = None  # [s] the last gate's pass
    _next: int = 0
    _t0: float = math.nan
    _t: float = math.nan
    _speed: Running = dataclasses.field(default_factory=Running)
    _all: _Squares = dataclasses.field(default_factory=_Squares)  # every sample (fallback)
    _window: _Squares = dataclasses.field(default_factory=_Squares)  # first .. last pass
    _held: list[tuple[float, float, float, int]] = dataclasses.field(default_factory=list)
    _skipped: set[int] = dataclasses.field(default_factory=set)

    def skip(self, gate: int) -> None:
        """``gate`` is behind the boat, not passed (a race course's missed item): the count
        moving past it next is no pass."""
        self._skipped.add(gate)

    def add(self, t: float, x1: float, x2: float, speed: float, next_gate: int,
            passes: Sequence[int] | None = None) -> None:
        """One sample: time [s], position [m], speed [m/s], the gate expected next, and the
        gates passed in the move to it if the caller knows them (a tracker's events). Without
        them the count moving on is the pass of the gate before ``next_gate``, and the ones
        jumped over are missed; with them, two gates passed in one move both count."""
        if next_gate > self._next:
            self._next = next_gate
            if passes is None:
                passes = () if next_gate - 1 in self._skipped else (next_gate - 1,)
            for gate in sorted(passes):
                self._pass(gate, t)
        self._sample(t, x1, x2, speed, next_gate)

    def _pass(self, gate: int, t: float) -> None:
        self.passed.append(gate)
        if self.first_at is None:
            self.first_at = t
        if gate >= self.gates - 1:
            self.last_at = t

    def _sample(self, t: float, x1: float, x2: float, speed: float, next_gate: int) -> None:
        if not self._speed.n:
            self._t0 = t
        self._t = t
        self._speed.add(speed)
        self._held.append((t, x1, x2, next_gate))
        if len(self._held) >= BATCH:
            self._flush()

    def summary(self) -> RunSummary | None:
        """The summary of the samples so far (None before the first), as :func:`summarize`
        gives it."""
        if not self._speed.n:
            return None
        self._flush()
        xte = self._window if self.first_at is not None and self._window.n else self._all
        passed = set(self.passed)
        return RunSummary(
            gates_total=self.gates,
            gates_passed=tuple(self.passed),
            gates_missed=tuple(g for g in range(self.gates) if g not in passed),
            cross_track_rms=math.sqrt(xte.sum_sq / xte.n),
            cross_track_max=xte.top,
            mean_speed=self._speed.mean,
            time_to_last_gate=self.last_at,
            duration=self._t - self._t0,
            reached=self._next if isinstance(self.field, RaceCourse) else None,
            **_kinds(self.field, self.gates),
        )

    def _flush(self) -> None:
        if not self._held:
            return
        t, x1, x2, next_gate = (np.array(c) for c in zip(*self._held, strict=True))
        self._held.clear()
        xte = self._cross_track(x1, x2, next_gate)
        self._all.add(xte)
        if self.first_at is not None:  # summarize's window: first pass <= t <= last pass
            inside = (t >= self.first_at) & (t <= (math.inf if self.last_at is None
                                                     else self.last_at))
            self._window.add(xte[inside])

    def _cross_track(self, x1: np.ndarray, x2: np.ndarray, next_gate: np.ndarray
                     ) -> np.ndarray:
        """The distances to the path of a batch (``next_gate``: the leg each is on; on a
        race course, the part of the path the boat followed)."""
        if isinstance(self.field, RaceCourse):
            return np.asarray(self.field.cross_track(x1, x2, next_gate), dtype=float)
        return np.asarray(self.field.cross_track(x1, x2), dtype=float)


def tacks(heading: np.ndarray, wind_toward: float | np.ndarray,
          band: float = TACK_BAND) -> np.ndarray:
    """Where the bow crossed the wind's eye: True at each sample (axis 0) where a tack is done.

    A tack is the bow going through the direction the wind comes from, in any mode (a beat's
    tack, a turn of the field law, one finished in sternway). The bow's side of the wind's
    axis is latched once it is ``band`` clear of the axis (a Schmitt trigger: a bow that
    wavers head to wind counts once per crossing, not once per sample), and a change of side
    is a tack when it happens with the bow forward of abeam (through the eye), a gybe when
    aft of it (through dead downwind). ``heading`` (samples,) or (samples, boats) [rad];
    ``wind_toward`` [rad], a float or one per boat (boats,).

    >>> deg = np.radians([60, 30, 5, -5, -30, -60, -120, -175, 175, 120])  # wind toward pi
    >>> np.flatnonzero(tacks(deg, math.pi)).tolist()  # through the eye once; the gybe is not
    [4]
    """
    theta = np.asarray(heading, dtype=float)
    bow = np.angle(np.exp(1j * (theta - (np.asarray(wind_toward, dtype=float) + math.pi))))
    sin_b = np.sin(bow)
    side = np.where(np.abs(sin_b) > math.sin(band), np.sign(sin_b), 0.0)
    index = np.arange(len(side)).reshape((-1,) + (1,) * (side.ndim - 1))
    last = np.maximum.accumulate(np.where(side != 0.0, index, 0), axis=0)
    held = np.take_along_axis(side, last, axis=0)  # the last side the bow was clear on
    change = np.zeros(side.shape, dtype=bool)
    change[1:] = (held[1:] != held[:-1]) & (held[:-1] != 0.0)
    return change & (np.cos(bow) > 0.0)
