"""A mission flown in many winds at once: N directions x the given speeds, one boat per wind,
in one batch of the simulator (:func:`companion.sim.simulate.simulate` with a wind per boat),
so a sweep of 72 winds costs about what one boat does times the batch's overhead, not 72
runs. The course, the start and the boat are the mission's; only the wind changes.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from companion.core.frames import DEFAULT_X1_BEARING_DEG, Wind
from companion.core.metrics import tacks as eye_crossings
from companion.core.tacking import RECOVER
from companion.mission import Mission
from companion.sim.simulate import simulate, start_states

__all__ = ["Sweep", "sweep"]


@dataclass(frozen=True)
class Sweep:
    """Per wind (directions x speeds): gates passed, time to the last gate (NaN if not all
    passed), tacks (the bow through the wind's eye, in any mode) and recoveries from irons."""

    mission: Mission
    directions: np.ndarray  # (d,) compass degrees the wind comes FROM
    speeds: np.ndarray  # (s,) [m/s]
    gates: int  # of the course
    passed: np.ndarray  # (d, s) gates passed
    time: np.ndarray  # (d, s) [s] to the last gate, NaN if one was missed
    tacks: np.ndarray  # (d, s)
    recoveries: np.ndarray  # (d, s)
    # (d, s): not every gate, those passed the first ones in order: the mission's duration
    # ended first (or a slalom's boat went past a gate and never reached another)
    out_of_time: np.ndarray

    @property
    def noun(self) -> str:
        """What the course's items are called: "gates", or "items" when some are marks."""
        return self.mission.noun

    def table(self) -> list[str]:
        """The sweep as text: a row per direction, a column per speed (gates passed, time to
        the last gate, tacks; "-" for a time: a gate missed within the mission's duration)."""
        cell = 22  # "   " gates(5) " " time(7) " " tacks(5)
        lines = ["from [deg]" + "".join(f"{f'{s:g} m/s':>{cell}}" for s in self.speeds),
                 " " * 10 + f"   {self.noun} {'time':>7} {'tacks':>5}" * len(self.speeds)]
        for i, d in enumerate(self.directions):
            row = f"{d:>10g}"
            for j in range(len(self.speeds)):
                t = self.time[i, j]
                when = f"{t:.0f} s" if math.isfinite(t) else "-"
                n, tacks = self.passed[i, j], self.tacks[i, j]
                row += f"   {n:>2d}/{self.gates:<2d} {when:>7} {tacks:5d}"
            lines.append(row)
        ok = int((self.passed == self.gates).sum())
        lines.append(f"all {self.noun} in {ok} of {self.passed.size} winds")
        late = int(self.out_of_time.sum())
        if late:
            duration = self.mission.end.duration
            lines.append(f"in {late} of the other {self.passed.size - ok} the {duration:g} s "
                         f"ran out before the last {self.noun[:-1]}, those so far passed in "
                         "order: --duration S flies longer")
        return lines


def sweep(mission: Mission, directions: int = 12, speeds: Sequence[float] | None = None,
          duration: float | None = None,
          progress: Callable[[float], None] | None = None) -> Sweep:
    """Fly ``mission`` with the wind from each of ``directions`` compass directions (every
    360 / N degrees from north) at each of ``speeds`` (default the mission's), for at most
    ``duration`` seconds (default the mission's)."""
    if mission.wind is None:
        raise ValueError("the mission has no wind to sweep (a Dubins car)")
    wind_speed = mission.wind.speed
    if duration is not None:
        mission = replace(mission, end=replace(mission.end, duration=float(duration)))
    bearing = mission.origin.x1_bearing_deg if mission.origin else DEFAULT_X1_BEARING_DEG
    dirs = np.arange(directions) * 360.0 / directions
    spd = np.array(list(speeds) if speeds else [wind_speed], dtype=float)
    d_grid, s_grid = np.meshgrid(dirs, spd, indexing="ij")
    winds = [Wind.from_compass(float(s), float(d), bearing)
             for d, s in zip(d_grid.ravel(), s_grid.ravel(), strict=True)]
    boats = len(winds)
    wind = Wind(np.array([w.speed for w in winds]), np.array([w.toward for w in winds]))
    starts = np.repeat(start_states(mission), boats, axis=0)
    traj = simulate(mission, starts, wind=wind, progress=progress)
    passed = np.isfinite(traj.pass_time).sum(axis=1)
    # the gates passed are the first ones, up to the count, in order
    in_order = np.isfinite(traj.pass_time).cumprod(axis=1).sum(axis=1) == passed
    out_of_time = in_order & (passed < len(mission.gates))
    time = np.where(passed == len(mission.gates), np.nanmax(traj.pass_time, axis=1)
                    if len(mission.gates) else 0.0, np.nan)
    # each boat's own run: the batch flies on until the last boat is done, and a boat alone
    # stops linger_s after its last gate (when the mission ends there)
    end = mission.end
    own = (traj.t[:, None] <= np.where(np.isfinite(time) & end.after_last_gate,
                                       time + end.linger, np.inf)[None, :])
    # a tack: the bow through the wind's eye, in any mode (companion.core.metrics.tacks)
    tacks = (eye_crossings(traj.state[:, 2, :], wind.toward) & own).sum(axis=0)
    if traj.mode is not None:
        mode = traj.mode
        recoveries = ((mode[1:] == RECOVER) & (mode[:-1] != RECOVER) & own[1:]).sum(axis=0)
    else:
        recoveries = np.zeros(boats, dtype=int)
    shape = d_grid.shape
    return Sweep(mission, dirs, spd, len(mission.gates), passed.reshape(shape),
                 time.reshape(shape), tacks.reshape(shape).astype(int),
                 recoveries.reshape(shape).astype(int), out_of_time.reshape(shape))
