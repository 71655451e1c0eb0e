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

from companion.core.fence_guard import QUIET, away_command, rule_step, tack_off
from companion.core.fields import VectorField
from companion.core.frames import Wind
from companion.core.gate_path import GatePathField
from companion.core.gates import GateTracker
from companion.core.law import (
    SAFE_RUDDER,
    SAFE_SAIL,
    BoatState,
    Command,
    ControlGains,
    control_step,
)
from companion.core.metrics import RunSummary, summarize
from companion.core.race import RaceCourse
from companion.core.tacking import (  # the mission's guidance: the loop's too
    TackingParams,
    corridor_for,
    guided_step,
    holds_progress,
    initial_tack_state,
    tacking_for,
)
from companion.mission import Mission
from companion.mission.fence_file import laid_fence
from companion.sim.models import BoatModel, make_model, rk4_step, with_current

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
    fence_notes: tuple[str, ...] = ()  # what the fence rule did (one boat), as the loop says it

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
    wind per boat, for a sweep of winds in one batch. The mission's current, if any, carries
    every boat (:class:`companion.sim.models.InCurrent`)."""
    gains = gains or mission.gains
    if anticipation is not None:
        gains = replace(gains, anticipation=anticipation)
    starts = start_states(mission) if starts is None else np.atleast_2d(starts)
    if wind is not None and starts.shape[0] == 1:  # one boat: stay on the fast scalar path
        wind = Wind(float(np.ravel(wind.speed)[0]), float(np.ravel(wind.toward)[0]))
    boat = model or make_model(mission.boat.model, dict(mission.boat.params))
    run = _Run(mission, with_current(boat, mission.current), gains, starts,
               wind or mission.wind or _CALM,
               tacking_for(mission) if tacking is True else (tacking or None))
    cycles = int(np.ceil(mission.end.duration / run.period - 1e-9))
    for cycle in range(cycles):
        if cycle * run.period >= run.stop_at:
            break
        run.cycle(cycle)
        if progress is not None and cycle % 500 == 0:
            progress(cycle / cycles)
    if progress is not None:
        progress(1.0)
    return run.trajectory()


class _Run:
    """One simulated flight of one boat or a batch, cycle by cycle: the plant's state, the
    tracker, the guidance's state and the samples so far."""

    def __init__(self, mission: Mission, model: BoatModel, gains: ControlGains,
                 starts: np.ndarray, wind: Wind, params: TackingParams | None):
        self.mission, self.model, self.gains, self.wind, self.params = (mission, model, gains,
                                                                        wind, params)
        self.boats = starts.shape[0]
        rows0 = [model.initial_state(*row) for row in starts]
        # one boat: a tuple of floats (the fast scalar path); a batch: a tuple of arrays
        self.x: tuple = (rows0[0] if self.boats == 1
                         else tuple(np.array(col) for col in zip(*rows0, strict=False)))
        self.period = 1.0 / mission.rate_hz
        self.substeps = max(1, round(self.period / mission.step))
        self.dt = self.period / self.substeps
        race = mission.race
        if race is not None:  # the boat sails from where it starts: the approach begins there
            race = race.approach_from(float(starts[0, 0]), float(starts[0, 1]))
        self.race = race
        self.tracker = (GateTracker(mission.gates, self.boats) if race is None
                        else GateTracker(race.judges, self.boats, lookahead=1,
                                    no_lookahead=race.through_next))
        self.stop_at = math.inf
        self.hint: Any = None  # a course's foot point of the cycle before (its progress)
        self.states: list[tuple] = [self.x]
        self.cmds: list[tuple] = []
        self.next_gate = [self.tracker.next_gate.copy()]
        if params is not None:
            self.corridor = corridor_for(mission, race)
            x = self.x
            self.tack_state = initial_tack_state(BoatState(x[0], x[1], x[2], x[3]), wind.toward)
            self.modes, self.tacks = [self.tack_state.mode], [self.tack_state.tack]
        # the live loop's fence rule (companion.core.fence_guard), for one boat
        self.fence = laid_fence(mission) if self.boats == 1 else None
        self.guard, self.handed_back = QUIET, False
        self.notes: list[str] = []

    def cycle(self, cycle: int) -> None:
        """One control cycle: the law on the sampled state, the plant over the period, the
        gates on the move between the two samples (as the live loop samples them)."""
        x, tracker, race, substeps = self.x, self.tracker, self.race, self.substeps
        boat_state = BoatState(x[0], x[1], x[2], x[3])
        expected = tracker.next_of() if self.boats == 1 else tracker.next_gate
        hold = None if self.params is None else holds_progress(self.tack_state)
        field: VectorField = (self.mission.field if race is None
                              else race.field_for(expected, self.hint, hold))
        if self.params is None:
            cmd = control_step(field, self.gains, boat_state, self.wind.toward)
        else:
            if self.fence:  # the corridor clipped to the fence: tack off its lines
                self.tack_state = tack_off(self.fence, boat_state, self.wind, self.tack_state,
                                           self.params.close_hauled, self.params.run_angle)
            cmd, self.tack_state = guided_step(field, self.gains, self.params, boat_state,
                                               self.wind, self.tack_state, self.corridor,
                                               expected, self.period)
            self.modes.extend([self.tack_state.mode] * substeps)
            self.tacks.extend([self.tack_state.tack] * substeps)
        if self.fence:
            cmd = self._fenced(cmd, boat_state, cycle * self.period)
        u = self.model.inputs(cmd)
        start = x
        for _ in range(substeps):
            x = rk4_step(self.model, x, u, self.wind, self.dt)
            self.states.append(x)
        self.x = x
        tracker.update(start[0], start[1], x[0], x[1], (cycle + 1) * self.period)
        if race is not None and isinstance(field, GatePathField):
            self.hint = field.progress()  # the foot point the next cycle's continues
            _skip_missed(race, tracker, x[0], x[1], self.hint)
        self.cmds.extend([(cmd.omega_hat, cmd.rudder, cmd.sail)] * substeps)
        self.next_gate.extend([tracker.next_gate.copy()] * substeps)
        end = self.mission.end
        if end.after_last_gate and self.stop_at == math.inf and tracker.done.all():
            self.stop_at = (cycle + 1) * self.period + end.linger

    def _fenced(self, cmd: Command, state: BoatState, now: float) -> Command:
        """The fence rule on the course's command: steer away, or once it hands back the
        safe command to the end (the autopilot in charge holds the boat), said in ``notes``."""
        assert self.fence is not None
        if self.handed_back:
            return Command(0.0, SAFE_RUDDER, SAFE_SAIL)
        verdict, change = rule_step(self.fence, self.params, state, self.wind, self.guard, now)
        self.guard = verdict.guard
        if change:
            said = {"turned": "turning away", "back": "back to the course",
                    "hand_back": "handed back"}[change]
            self.notes.append(f"fence: {said} at t = {now:.1f} s, {verdict.clearance:.1f} m "
                              "from the fence")
        if change == "hand_back":
            self.handed_back, self.stop_at = True, now
            return Command(0.0, SAFE_RUDDER, SAFE_SAIL)
        if verdict.action == "course":
            return cmd
        if self.params is not None:  # the guidance starts afresh once back on course
            self.tack_state = initial_tack_state(state, self.wind.toward)
        return away_command(self.gains, self.params, state, self.wind, verdict.target)

    def trajectory(self) -> Trajectory:
        """The samples so far as arrays."""
        cmds = [self.cmds[0] if self.cmds else (0.0, 0.0, 0.0), *self.cmds]  # no history yet
        steps, boats = len(self.states), self.boats
        state_arr = np.array(self.states, dtype=float).reshape(steps, len(self.x), boats)
        cmd_arr = np.array(cmds, dtype=float).reshape(steps, 3, boats)
        mode_arr = tack_arr = None
        if self.params is not None:
            mode_arr = np.array(self.modes, dtype=float).reshape(steps, boats)
            tack_arr = np.array(self.tacks, dtype=float).reshape(steps, boats)
        return Trajectory(mission=self.mission, t=np.arange(steps) * self.dt, state=state_arr,
                          omega_hat=cmd_arr[:, 0], rudder=cmd_arr[:, 1], sail=cmd_arr[:, 2],
                          next_gate=np.array(self.next_gate),
                          pass_time=self.tracker.pass_time.copy(), mode=mode_arr,
                          tack=tack_arr, race=self.race, fence_notes=tuple(self.notes))


def _skip_missed(race: RaceCourse, tracker: GateTracker, x1: Any, x2: Any, hint: Any) -> None:
    """Boats past the far end of their window without the item they expect: it is missed."""
    if tracker.n == 1 and not isinstance(x1, np.ndarray):
        if race.missed(tracker.next_of(), x1, x2, hint):
            tracker.skip()
        return
    for boat in np.flatnonzero(race.missed(tracker.next_gate, x1, x2, hint)):
        tracker.skip(int(boat))
