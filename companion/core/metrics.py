"""What a run achieved: gates, cross-track error, speed. Shared by the offline simulator and
the companion's live runs, so both report the same figures the same way."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.core.fields import VectorField
from companion.core.race import RaceCourse

__all__ = ["RunSummary", "summarize"]


@dataclass(frozen=True)
class RunSummary:
    gates_total: int
    gates_passed: tuple[int, ...]  # indices, in order
    gates_missed: tuple[int, ...]
    cross_track_rms: float  # [m], true distance to the path, after the first gate
    cross_track_max: float  # [m]
    mean_speed: float  # [m/s]
    time_to_last_gate: float | None  # [s], None if the last gate was not passed
    duration: float  # [s]

    @property
    def all_gates(self) -> bool:
        return len(self.gates_passed) == self.gates_total

    def lines(self) -> list[str]:
        """The summary as a person reads it."""
        missed = (f" (missed: {', '.join(str(g) for g in self.gates_missed)})"
                  if self.gates_missed else "")
        last = (f"{self.time_to_last_gate:.1f} s" if self.time_to_last_gate is not None
                else "not reached")
        window = "after the first gate" if self.gates_total else "over the run"
        return [
            f"gates passed      {len(self.gates_passed)}/{self.gates_total}{missed}",
            f"cross-track RMS   {self.cross_track_rms:.3f} m ({window})",
            f"cross-track max   {self.cross_track_max:.3f} m",
            f"mean speed        {self.mean_speed:.2f} m/s",
            f"time to last gate {last}",
            f"duration          {self.duration:.1f} s",
        ]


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
    if next_gate is None:
        xte = field.cross_track(x1[window], x2[window])
    else:
        xte = field.cross_track(x1[window], x2[window], next_gate[window])
    return RunSummary(
        gates_total=n,
        gates_passed=tuple(int(i) for i in np.flatnonzero(passed)),
        gates_missed=tuple(int(i) for i in np.flatnonzero(~passed)),
        cross_track_rms=float(np.sqrt(np.mean(xte**2))),
        cross_track_max=float(np.max(xte)),
        mean_speed=float(np.mean(speed)),
        time_to_last_gate=float(pass_time[-1]) if last_done else None,
        duration=float(t[-1] - t[0]) if len(t) else math.nan,
    )
