"""The offline simulator: a mission flown by the control law against a plant model, as fast
as the machine allows, for one boat or a batch of boats at once.

The law runs at the mission's rate with a zero-order hold on its commands; the plant is
integrated by fixed-step RK4 (``mission.step``) in between. No I/O, no clock: deterministic
for a given mission, start states and seed.

When the mission's boat has a no-go angle (``mission.sailing``), the law runs through the
no-go-aware guidance of :mod:`companion.core.tacking`: each boat carries its tack state from
cycle to cycle, and its corridor narrows to each next gate. Without one, the paper's law runs
alone, exactly as before.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from companion.core.frames import Wind
from companion.core.gates import GateTracker
from companion.core.law import BoatState, ControlGains, control_step
from companion.core.metrics import RunSummary, summarize
from companion.core.race import RaceCourse
from companion.core.tacking import (  # the mission's guidance: the loop's too
    Corridor,
    TackingParams,
    corridor_for,
    guided_step,
    initial_tack_state,
    tacking_for,
)
from companion.mission import Mission
from companion.sim.models import BoatModel, make_model, rk4_step

__all__ = ["Trajectory", "corridor_for", "simulate", "start_states", "tacking_for"]

_CALM = Wind(0.0, 0.0)  # for the Dubins car, which has no sail


@dataclass(frozen=True)
class Trajectory:
    """Samples at every physics step; arrays are (steps,) or (steps, boats)."""

    mission: Mission
    t: np.ndarray  # [s]
    state: np.ndarray  # (steps, n_states, boats): rows x1, x2, theta, v, ...
    omega_hat: np.ndarray  # [rad/s], command held over each step
    rudder: np.ndarray  # [rad]
    sail: np.ndarray  # [rad]
    next_gate: np.ndarray  # (steps, boats): index of the gate expected next
    pass_time: np.ndarray  # (boats, gates): time each gate was passed, NaN if not
    mode: np.ndarray | None = None  # (steps, boats): companion.core.tacking.MODES; None: no tacking
    tack: np.ndarray | None = None  # (steps, boats): +1 / -1
    race: RaceCourse | None = None  # the course flown (its approach from the start included)

    @property
    def boats(self) -> int:
        return self.state.shape[2]

    def summary(self, boat: int = 0) -> RunSummary:
        x = self.state[:, :, boat]
        if self.race is None:
            return summarize(self.mission.field, self.t, x[:, 0], x[:, 1], x[:, 3],
                             self.pass_time[boat])
        return summarize(self.race, self.t, x[:, 0], x[:, 1], x[:, 3], self.pass_time[boat],
                         self.next_gate[:, boat])


def start_states(mission: Mission, boats: int = 1, spread: float = 0.0) -> np.ndarray:
    """(boats, 4) start states: the mission's, the others jittered by ``spread`` metres and
    ``spread`` / 10 radians with the mission's seed (boat 0 is always the mission's own)."""
    s = mission.start
    base = np.tile([s.x1, s.x2, s.heading, s.speed], (boats, 1)).astype(float)
    if boats > 1 and spread > 0.0:
        rng = np.random.default_rng(mission.seed)
        jitter = rng.normal(size=(boats - 1, 3)) * [spread, spread, spread / 10.0]
        base[1:, :3] += jitter
    return base


def simulate(
    mission: Mission,
    starts: np.ndarray | None = None,
    *,
    anticipation: bool | None = None,
    model: BoatModel | None = None,
    gains: ControlGains | None = None,
    tacking: TackingParams | bool = True,
    wind: Wind | None = None,
    progress: Callable[[float], None] | None = None,
) -> Trajectory:
    """Fly ``mission`` from ``starts`` ((boats, 4): x1, x2, theta, v; default the mission's
    start). ``anticipation`` overrides the mission's switch of the curvature term; ``model``
    and ``gains`` override the mission's boat and controller; ``tacking``: True the mission's
    guidance (:func:`tacking_for`), False the paper's law alone, or settings to use;
    ``wind`` overrides the mission's, its speed and direction floats or arrays (boats,): one
    wind per boat, for a sweep of winds in one batch."""
    model = model or make_model(mission.boat.model, dict(mission.boat.params))
    gains = gains or mission.gains
    if anticipation is not None:
        gains = replace(gains, anticipation=anticipation)
    starts = start_states(mission) if starts is None else np.atleast_2d(starts)
    boats = starts.shape[0]
    rows0 = [model.initial_state(*row) for row in starts]
    # one boat: a tuple of floats (the fast scalar path); a batch: a tuple of arrays
    x: tuple = rows0[0] if boats == 1 else tuple(np.array(col) for col in zip(*rows0, strict=False))
    if wind is not None and boats == 1:  # one boat: stay on the fast scalar path
        wind = Wind(float(np.ravel(wind.speed)[0]), float(np.ravel(wind.toward)[0]))
    wind = wind or mission.wind or _CALM

    period = 1.0 / mission.rate_hz
    substeps = max(1, round(period / mission.step))
    dt = period / substeps
    cycles = int(np.ceil(mission.end.duration / period - 1e-9))
    race = mission.race
    if race is not None:  # the boat sails from where it starts: the approach begins there
        race = race.approach_from(float(starts[0, 0]), float(starts[0, 1]))
    tracker = (GateTracker(mission.gates, boats) if race is None
               else GateTracker(race.judges, boats, lookahead=1))
    stop_at = math.inf
    hint = None  # a course's foot point of the cycle before (GatePathField.progress)
    params = tacking_for(mission) if tacking is True else (tacking or None)
    if params is not None:
        corridor = (corridor_for(mission) if race is None
                    else Corridor.from_gates(race.corridor_gates, mission.sailing.corridor))
        tack_state = initial_tack_state(BoatState(x[0], x[1], x[2], x[3]), wind.toward)
        modes, tacks = [tack_state.mode], [tack_state.tack]

    states, cmds, next_gate = [x], [], [tracker.next_gate.copy()]
    for cycle in range(cycles):
        if cycle * period >= stop_at:
            break
        boat_state = BoatState(x[0], x[1], x[2], x[3])
        expected = tracker.next_of() if boats == 1 else tracker.next_gate
        field = mission.field if race is None else race.field_for(expected, hint)
        if params is None:
            cmd = control_step(field, gains, boat_state, wind.toward)
        else:
            cmd, tack_state = guided_step(field, gains, params, boat_state, wind,
                                          tack_state, corridor, expected, period)
            modes.extend([tack_state.mode] * substeps)
            tacks.extend([tack_state.tack] * substeps)
        u = model.inputs(cmd)
        start = x
        for _ in range(substeps):
            x = rk4_step(model, x, u, wind, dt)
            states.append(x)
        # gates are checked on the move between control cycles, as the live loop samples
        tracker.update(start[0], start[1], x[0], x[1], (cycle + 1) * period)
        if race is not None:
            hint = field.progress()  # the foot point the next cycle's continues
            _skip_missed(race, tracker, x[0], x[1], hint)
        cmds.extend([(cmd.omega_hat, cmd.rudder, cmd.sail)] * substeps)
        next_gate.extend([tracker.next_gate.copy()] * substeps)
        if mission.end.after_last_gate and stop_at == math.inf and tracker.done.all():
            stop_at = (cycle + 1) * period + mission.end.linger
        if progress is not None and cycle % 500 == 0:
            progress(cycle / cycles)
    if progress is not None:
        progress(1.0)
    cmds.insert(0, cmds[0] if cmds else (0.0, 0.0, 0.0))  # the first sample has no history
    steps = len(states)
    state_arr = np.array(states, dtype=float).reshape(steps, len(x), boats)
    cmd_arr = np.array(cmds, dtype=float).reshape(steps, 3, boats)
    mode_arr = tack_arr = None
    if params is not None:
        mode_arr = np.array(modes, dtype=float).reshape(steps, boats)
        tack_arr = np.array(tacks, dtype=float).reshape(steps, boats)
    return Trajectory(mission=mission, t=np.arange(steps) * dt, state=state_arr,
                      omega_hat=cmd_arr[:, 0], rudder=cmd_arr[:, 1], sail=cmd_arr[:, 2],
                      next_gate=np.array(next_gate), pass_time=tracker.pass_time.copy(),
                      mode=mode_arr, tack=tack_arr, race=race)


def _skip_missed(race: RaceCourse, tracker: GateTracker, x1: Any, x2: Any, hint: Any) -> None:
    """Boats past the far end of their window without the item they expect: it is missed."""
    if tracker.n == 1 and not isinstance(x1, np.ndarray):
        if race.missed(tracker.next_of(), x1, x2, hint):
            tracker.skip()
        return
    for boat in np.flatnonzero(race.missed(tracker.next_gate, x1, x2, hint)):
        tracker.skip(int(boat))
