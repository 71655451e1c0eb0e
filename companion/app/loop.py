"""The companion's control loop: newest telemetry -> state -> law -> rudder and sail -> link.

The cycle that puts the parts together: it runs on a clock it is given
(:mod:`companion.app.clock`), applies the safety rules (:mod:`companion.app.safety`) in their
order every cycle, and, when they let it steer, estimates the state, steers by the law (or the
no-go-aware guidance of a boat that tacks), advances the gates and hands back at the end. On
the wall clock a cycle runs as soon as a new position and a new attitude have both arrived, so
the command leaves right after the telemetry that caused it; at most one cycle per period of
the mission's rate (each period of a grid holds one; the grid moves into phase with telemetry
that comes at the loop's rate: :meth:`companion.app.clock.WallClock.align`), and at the
period's end without new telemetry, so the rules still run every period when it is late. Each
cycle hands its record row (:class:`Row`) to ``on_row``; the flight keeps none of them: its
summary and timing figures are running ones (:class:`companion.core.metrics.RunMetrics`,
:class:`Running`), so a run of any length flies in the same memory. Every cycle, in order:

1. the board left the steering mode (the pilot switched, or the autopilot took the boat by
   itself: a fence breach, a failsafe, said as such) -> stop commanding at once, send nothing
   more (the autopilot is in charge);
2. telemetry stale, doubted, or the autopilot's heartbeat lost -> rudder centred, sail eased,
   then release and hand back (the limits: :mod:`companion.app.safety`). A stale cycle
   computes nothing from the telemetry: its record row has no state, only the safe command and
   why (``stale``), and the gates and metrics never see it;
3. within the margin of a fence line it knows, or closing on one -> turn away from it, back to
   the course once clear; within it ``fence.hand_back_after_s`` -> rudder centred, sail eased,
   release and hand back (:mod:`companion.app.fence_rule`); a beat tacks off a fence line
   before the margin (the corridor clipped to the fence);
4. a stop request (Ctrl-C, SIGTERM) or the mission's end -> release every override and switch
   to the end mode.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal, NotRequired, TypedDict, cast

from numpy.typing import ArrayLike

from companion.app.clock import Clock
from companion.app.events import INFO, NOTICE, WARNING, Event
from companion.app.fence_rule import FenceRule
from companion.app.safety import (
    STALE_OLD,
    Staleness,
    doubt_of,
    hand_back,
    heartbeat_lost,
    stale_stage,
    yield_to_pilot,
)
from companion.app.takeover import Takeover
from companion.core.fields import VectorField
from companion.core.frames import Wind
from companion.core.gate_path import GatePathField
from companion.core.gates import GateTracker
from companion.core.geo import LocalFrame
from companion.core.law import SAFE_RUDDER, SAFE_SAIL, BoatState, Command, control_step
from companion.core.metrics import RunMetrics, Running, RunSummary
from companion.core.race import RaceCourse
from companion.core.tacking import (
    BEAT,
    MODES,
    RECOVER,
    RUN,
    Corridor,
    TackingParams,
    TackState,
    corridor_for,
    guided_step,
    holds_progress,
    initial_tack_state,
    tacking_for,
)
from companion.link.base import Actuation, Link, LinkError
from companion.link.telemetry import Telemetry, estimate, telemetry_wind
from companion.mission import CompanionSpec, Mission
from companion.mission.fence_file import laid_fence

__all__ = ["FlightResult", "LoopSettings", "Row", "fly"]


@dataclass(frozen=True)
class LoopSettings:
    """How the loop judges telemetry and hands back (the mission's companion settings)."""
    stale_after: float = CompanionSpec.stale_after  # [s]: telemetry older -> safe commands
    release_after: float = CompanionSpec.release_after  # [s] more -> release and hand back
    end_mode: str = "HOLD"
    wind_source: str = "auto"  # auto: the autopilot's WIND when present, else the mission's
    health_grace: float = CompanionSpec.health_grace  # [s] autopilot position bad -> stale

    def staleness(self, on_event: Callable[[str], None] = print) -> Staleness:
        return Staleness(self.stale_after, self.release_after, on_event)


class Row(TypedDict):
    """The record row of one cycle, as the loop hands it to ``on_row`` (the record's columns:
    :data:`companion.app.records.COLUMNS`; SI units, mission-frame radians). A stale cycle's
    has no state (NaN) and the safe command; a steered cycle's leaves ``cross_track_m`` to
    whoever needs it (the record's writer, the ground report: Newton on the foot point costs
    more than the law)."""

    t_s: float  # [s] mission time
    x1_m: float
    x2_m: float
    heading_rad: float
    speed_mps: float
    wind_speed_mps: float
    wind_toward_rad: float
    omega_hat_radps: float
    rudder_rad: float
    sail_rad: float
    rudder_out: float | None  # what was sent: -1..1 (None: nothing went out yet)
    sail_out: float | None
    rudder_pwm: int | None  # [us] the RC override's; None where the autopilot takes none
    sail_pwm: int | None
    next_gate: int  # 0-based; len(gates) once the last is behind
    mode: int | None  # the guidance's (companion.core.tacking.MODES); None: no tacking
    tack: int | None  # +1 starboard, -1 port
    stale: int  # 0 steered, else STALE_OLD, STALE_REFUSED or STALE_HEALTH
    cross_track_m: NotRequired[float]  # [m]


def _one(x: ArrayLike) -> float:
    """One boat's value of a field that may hold a batch (the law's types serve both)."""
    return cast(float, x)


def _code(x: ArrayLike) -> int:
    """One boat's guidance mode or tack, as the int it is (see :func:`_one`)."""
    return int(cast(float, x))


@dataclass
class FlightResult:
    """How a flight ended: why, whether handed back, its summary and timing figures."""
    reason: str  # why the loop ended
    handed_back: bool  # overrides released and end mode requested
    summary: RunSummary | None
    ended: bool = False  # the mission's end came: every gate behind, or the duration
    cycles: int = 0
    periods: Running = field(default_factory=Running)  # [s] wall, between cycles
    # [s] of this thread's CPU from reading the telemetry to link.send returning: the work of a
    # cycle, without the time the scheduler gave to other processes (which wall time counts)
    compute: Running = field(default_factory=Running)
    refused: int = 0  # telemetry samples the link refused (implausible)
    stale_episodes: int = 0  # stale stages entered (old, refused or the autopilot's word)
    taken: Takeover | None = None  # who took the boat out of the steering mode, if anyone

    @property
    def completed(self) -> bool:
        """The mission's end came (every gate behind, or its duration reached)."""
        return self.ended

    def trust_lines(self) -> list[str]:
        taken = [] if self.taken is None else [self.taken.line]  # the pilot, or the board
        return [*taken, f"samples refused   {self.refused}",
                f"stale episodes    {self.stale_episodes}"]

    def timing_lines(self) -> list[str]:
        """Wall-clock figures; jitter is the spread of the period about its mean, which holds
        for any clock (real time, a SITL's speed-up, lockstep). Running figures: a run of
        any length keeps none of its cycles."""
        periods, compute = self.periods, self.compute
        if periods.n < 2:
            return []
        return [
            f"loop period       {periods.mean * 1e3:.2f} ms mean (wall clock)",
            f"loop jitter       {periods.pstdev * 1e3:.2f} ms std, "
            f"{periods.max_deviation * 1e3:.2f} ms max",
            f"compute per cycle {compute.mean * 1e6:.0f} us mean CPU, "
            f"{compute.hi * 1e6:.0f} us max",
        ]


Outcome = Literal["steered", "safe", "over", "pilot"]  # of one cycle; "over": hand back


@dataclass
class _Flight:
    """What one flight carries from cycle to cycle."""

    mission: Mission
    result: FlightResult
    tracker: GateTracker
    end_at: float  # [s] mission time: the duration, brought forward after the last gate
    staleness: Staleness
    wind_said: str = ""
    health_said: str = ""  # the autopilot's word on its position last said ("" good)
    used: Telemetry | None = None  # what the last cycle acted on: the next waits for newer
    last_pos: tuple[ArrayLike, ArrayLike] | None = None  # the boat's, one boat
    wall_prev: float | None = None
    metrics: RunMetrics = field(init=False)  # the summary's figures, sample by sample
    # the no-go-aware guidance (the simulator's), when the mission's boat tacks
    tacking: TackingParams | None = None
    corridor: Corridor | None = None
    tack: TackState | None = None  # carried from one steered cycle to the next
    steered_at: float | None = None  # [s] mission time of the last steered cycle
    # a course of gates and marks: laid from where the boat is at its first steered cycle
    # (None until then, and for the paper's fields), and the foot point the next continues
    race: RaceCourse | None = None
    hint: tuple | None = None
    on_course: Callable[[RaceCourse], None] | None = None  # told the course once laid
    fence_rule: FenceRule | None = None  # the fence rule, given the frame (fly)

    def __post_init__(self) -> None:
        self.metrics = RunMetrics(self.mission.field, len(self.mission.gates))
        self.tacking = tacking_for(self.mission)
        if self.tacking is not None:
            self.corridor = corridor_for(self.mission)

    def start_race(self, x1: float, x2: float) -> None:
        """The boat is where it is: the course is laid from there (its approach), the gates
        counted on the course laid."""
        race = self.mission.race
        if race is None or self.race is not None:
            return
        self.race = race.approach_from(x1, x2)
        if self.on_course is not None:
            self.on_course(self.race)
        self.tracker = GateTracker(self.race.judges, lookahead=1,
                                   no_lookahead=self.race.through_next)
        self.metrics = RunMetrics(self.race, self.race.count)
        if self.tacking is not None:
            self.corridor = corridor_for(self.mission, self.race)

    def course_field(self) -> VectorField:
        """The field to follow now: the part of the course ahead, or the mission's field."""
        if self.race is None:
            return self.mission.field
        return self.race.field_for(self.tracker.next_of(), self.hint,
                                   holds_progress(self.tack))


def fly(
    mission: Mission,
    link: Link,
    frame: LocalFrame,
    clock: Clock,
    settings: LoopSettings,
    stop: threading.Event,
    on_event: Callable[[str], None] = print,
    on_row: Callable[[Row], None] | None = None,
    on_course: Callable[[RaceCourse], None] | None = None,
) -> FlightResult:
    """Fly ``mission`` through ``link`` until it ends, the pilot takes over, the telemetry is
    lost or ``stop`` is set. The link must be open, in the steering mode. ``on_course``: a
    race course as laid from where the boat is, once (the distances of ``on_row``'s rows
    are to it)."""
    period = 1.0 / mission.rate_hz
    flight = _Flight(mission, FlightResult(reason="", handed_back=False, summary=None),
                     GateTracker(mission.gates), end_at=mission.end.duration,
                     staleness=settings.staleness(on_event), on_course=on_course)
    flight.fence_rule = FenceRule(laid_fence(mission), mission.gains, flight.tacking,
                                  frame.x1_bearing_deg, on_event)
    t_next = clock.now()
    while True:
        clock.wait_until(t_next, link, stop, fresh_after=flight.used, opens=t_next - period)
        if stop.is_set():
            flight.result.reason = "stopped"
            break
        outcome, now = _cycle(flight, link, frame, clock, settings, on_event, on_row)
        if outcome == "pilot":
            return _finish(flight)
        if outcome == "over":
            break
        if outcome == "safe":  # nothing to catch up on while stale: the beat restarts
            t_next = now + period
        else:
            t_next += period
            if flight.used is not None:  # in phase with the telemetry (WallClock.align)
                t_next = clock.align(t_next, flight.used, period)
            if t_next < now:  # late: skip the missed cycles rather than burst
                t_next = now + period
    _hand_back(link, settings, flight.result, on_event)
    return _finish(flight)


def _cycle(flight: _Flight, link: Link, frame: LocalFrame, clock: Clock,
           settings: LoopSettings, on_event: Callable[[str], None],
           on_row: Callable[[Row], None] | None) -> tuple[Outcome, float]:
    """One cycle through the rules in their order; the outcome and the cycle's mission time."""
    wall, cpu = time.perf_counter(), time.thread_time()
    tel = flight.used = link.telemetry()
    now = clock.now()
    if tel.mode != link.manual_mode:
        flight.result.taken = yield_to_pilot(link, tel, on_event)
        flight.result.reason = flight.result.taken.reason
        return "pilot", now
    _say_health(tel, flight, now, on_event)
    doubt = doubt_of(tel, lambda at: clock.since(at), settings.health_grace)
    age = clock.age(tel)
    freshness, why = stale_stage(flight.staleness, link, age, doubt)
    # positions still coming, heartbeats not (all silent: the rule above, "telemetry lost")
    if freshness != "over" and age <= settings.stale_after:
        lost = heartbeat_lost(flight.staleness, link, clock.since(tel.heartbeat_at) / clock.scale)
        if lost is not None:
            freshness, why = "over", lost
    if freshness == "over":
        flight.result.reason = why
    flight.result.refused = tel.refused
    flight.result.stale_episodes = flight.staleness.episodes
    if freshness != "fresh":
        if freshness == "safe" and on_row is not None:
            on_row(_stale_row(flight, now, STALE_OLD if doubt is None else doubt.code))
        return freshness, now
    state = estimate(tel, frame, now - clock.sample_time(tel))
    wind = _choose_wind(tel, frame, clock, settings, flight, on_event)
    away, why = (None, "") if flight.fence_rule is None else flight.fence_rule.check(
        state, wind, now)
    if why:  # within a fence's margin too long, or about to cross: rudder centred, sail eased
        flight.result.reason = why
        with contextlib.suppress(LinkError, OSError):
            link.send_safe()
        return "over", now
    try:
        cmd, out = _steer(link, flight, state, wind, now, on_event, away)
    except LinkError as exc:
        flight.result.reason = f"link failed: {exc}"
        return "over", now
    _time_cycle(flight, wall, cpu)
    row = _gates_and_row(flight, now, state, wind, cmd, out, on_event)
    if on_row is not None:
        on_row(row)
    if _mission_over(flight, now):
        flight.result.ended = True
        summary = flight.metrics.summary()
        flight.result.reason = (summary.ending(flight.mission.noun) if summary is not None
                                else "duration reached")
        return "over", now
    return "steered", now


def _say_health(tel: Telemetry, flight: _Flight, now: float,
                on_event: Callable[[str], None]) -> None:
    """The autopilot's word on its position, said as it changes (not every cycle)."""
    if tel.unhealthy == flight.health_said:
        return
    if tel.unhealthy:
        on_event(Event(f"autopilot at t = {now:.1f} s: {tel.unhealthy}", WARNING))
    else:
        on_event(Event(f"autopilot at t = {now:.1f} s: its position is good again", NOTICE))
    flight.health_said = tel.unhealthy


def _stale_row(flight: _Flight, now: float, code: int) -> Row:
    """The record row of a stale cycle: no state (NaN: nothing was computed from the
    telemetry), the safe command that went out, and why (``stale``)."""
    out, nan = flight.staleness.sent, math.nan
    return {"t_s": now, "x1_m": nan, "x2_m": nan, "heading_rad": nan, "speed_mps": nan,
            "wind_speed_mps": nan, "wind_toward_rad": nan, "omega_hat_radps": nan,
            "cross_track_m": nan, "mode": None, "tack": None,
            "rudder_rad": SAFE_RUDDER, "sail_rad": SAFE_SAIL,
            "rudder_out": None if out is None else out.rudder,
            "sail_out": None if out is None else out.sail,
            "rudder_pwm": None if out is None else out.rudder_pwm,
            "sail_pwm": None if out is None else out.sail_pwm,
            "next_gate": flight.tracker.next_of(), "stale": code}


def _choose_wind(tel: Telemetry, frame: LocalFrame, clock: Clock,
                 settings: LoopSettings, flight: _Flight,
                 on_event: Callable[[str], None]) -> Wind:
    """The autopilot's wind while it reports one (unless told to use the mission's), else the
    mission's; each change of source is said once."""
    # five seconds of mission time: a WIND stream at a fifth of the rate may drop a message
    wind = (telemetry_wind(tel, frame, tel.position_at, 5.0 / clock.scale)
            if settings.wind_source != "mission" else None)
    source = "autopilot WIND" if wind is not None else "mission"
    if source != flight.wind_said:
        on_event(f"wind: from the {source} message" if wind else "wind: the mission's")
        flight.wind_said = source
    return wind or flight.mission.wind or Wind(0.0, 0.0)


def _steer(link: Link, flight: _Flight, state: BoatState, wind: Wind, now: float,
           on_event: Callable[[str], None], away: Command | None = None
           ) -> tuple[Command, Actuation]:
    """The law's rudder and sail, sent; raises LinkError. A boat that tacks goes through the
    no-go-aware guidance (:func:`companion.core.tacking.guided_step`, as in the simulator)
    with its tack state carried from cycle to cycle, in the wind of this cycle. ``away``: the
    fence rule's command, sent instead (the guidance starts afresh once back on course)."""
    mission = flight.mission
    flight.start_race(_one(state.x1), _one(state.x2))
    field = flight.course_field()
    if away is not None:
        flight.tack, flight.steered_at = None, None
        return away, link.send(float(away.rudder), float(away.sail))
    if flight.tacking is None or flight.corridor is None:
        cmd = control_step(field, mission.gains, state, wind.toward)
        flight.hint = _progress(field)
        return cmd, link.send(float(cmd.rudder), float(cmd.sail))
    before = flight.tack
    if before is None:
        before = initial_tack_state(state, wind.toward)
    was = before  # a tack the fence asks for is said as a tack
    if flight.fence_rule is not None:  # the corridor clipped to the fence
        before = flight.fence_rule.tack(state, wind, before)
    period = 1.0 / mission.rate_hz
    dt = period if flight.steered_at is None else min(max(now - flight.steered_at, 0.0),
                                                       10.0 * period)
    cmd, after = guided_step(field, mission.gains, flight.tacking, state, wind, before,
                             flight.corridor, flight.tracker.next_of(), dt)
    flight.tack, flight.steered_at, flight.hint = after, now, _progress(field)
    _say_tacking(was, after, now, on_event)
    return cmd, link.send(float(cmd.rudder), float(cmd.sail))


def _progress(field: VectorField) -> tuple | None:
    """The foot point a course's field found this cycle (the next continues it)."""
    return field.progress() if isinstance(field, GatePathField) else None


def _say_tacking(before: TackState, after: TackState, now: float,
                 on_event: Callable[[str], None]) -> None:
    """Said once each: a beat begins, a tack, in irons, a run at the best downwind angle
    begins, a gybe; not every cycle."""
    mode, was = _code(after.mode), _code(before.mode)
    side = "starboard" if _code(after.tack) > 0 else "port"  # q = +1: the wind on the right bow
    if mode == RECOVER and was != RECOVER:
        on_event(f"in irons at t = {now:.1f} s: bearing away on {side} tack")
    elif mode == BEAT and was != BEAT:
        on_event(f"upwind at t = {now:.1f} s: beating on {side} tack")
    elif mode == BEAT and after.tack != before.tack:
        on_event(f"tack at t = {now:.1f} s: onto {side} tack")
    elif mode == RUN and was != RUN:
        on_event(f"downwind at t = {now:.1f} s: running on {side} gybe")
    elif mode == RUN and after.tack != before.tack:
        on_event(f"gybe at t = {now:.1f} s: onto {side} gybe")
    elif mode != was and was in (BEAT, RECOVER, RUN):
        on_event(f"{MODES[mode]} at t = {now:.1f} s")


def _time_cycle(flight: _Flight, wall: float, cpu: float) -> None:
    result = flight.result
    result.compute.add(time.thread_time() - cpu)
    if flight.wall_prev is not None:
        result.periods.add(wall - flight.wall_prev)
    flight.wall_prev = wall


def _item(flight: _Flight, gate: int) -> str:
    """How the run names a gate (or item), 0-based ``gate``: 'gate 2/6', 'lap 2/2, mark 2/3
    (port)'."""
    return (f"gate {gate + 1}/{len(flight.mission.gates)}" if flight.race is None
            else flight.race.describe(gate))


def _missed(flight: _Flight, gate: int, now: float) -> Event:
    """What the run says of a gate (or item) left behind without passing it."""
    return Event(f"{_item(flight, gate)} missed at t = {now:.1f} s: sailing on to the next",
                 WARNING)


def _gates_and_row(flight: _Flight, now: float, state: BoatState, wind: Wind, cmd: Command,
                   out: Actuation, on_event: Callable[[str], None]) -> Row:
    """Advance the gates along the move since the last cycle; the cycle's record row, without
    the cross-track distance (Newton on the foot point, dearer than the law): the record's
    writer and the ground report work it out from the position, off the cycle."""
    tracker, race = flight.tracker, flight.race
    passes: list[int] = []
    if flight.last_pos is not None:
        x1, x2 = flight.last_pos
        expected = tracker.next_of()
        passes = [g for _, g in tracker.update(x1, x2, state.x1, state.x2, now)]
        for g in passes:
            for jumped in range(expected, g):  # a later gate passed first: these were missed
                on_event(_missed(flight, jumped, now))
            expected = max(expected, g + 1)
            verb = "passed" if race is None else race.verb(g)
            on_event(Event(f"{_item(flight, g)} {verb} at t = {now:.1f} s", INFO))
        if race is not None and race.missed(tracker.next_of(), state.x1, state.x2, flight.hint):
            on_event(_missed(flight, tracker.next_of(), now))
            flight.metrics.skip(tracker.next_of())
            tracker.skip()
    flight.last_pos = (state.x1, state.x2)
    flight.metrics.add(now, _one(state.x1), _one(state.x2), _one(state.speed),
                       tracker.next_of(), passes)
    flight.result.cycles += 1
    return {
        "t_s": now, "x1_m": _one(state.x1), "x2_m": _one(state.x2),
        "heading_rad": _one(state.heading), "speed_mps": _one(state.speed),
        "wind_speed_mps": wind.speed,
        "wind_toward_rad": wind.toward, "omega_hat_radps": float(cmd.omega_hat),
        "rudder_rad": float(cmd.rudder), "sail_rad": float(cmd.sail),
        "rudder_out": out.rudder, "sail_out": out.sail,
        "rudder_pwm": out.rudder_pwm, "sail_pwm": out.sail_pwm,
        "next_gate": tracker.next_of(),
        "mode": None if flight.tack is None else _code(flight.tack.mode),
        "tack": None if flight.tack is None else _code(flight.tack.tack),
        "stale": 0,
    }


def _mission_over(flight: _Flight, now: float) -> bool:
    """The duration is up, or the last gate is ``linger`` seconds behind."""
    end = flight.mission.end
    if end.after_last_gate and flight.tracker.done_of() and flight.end_at > now + end.linger:
        flight.end_at = now + end.linger
    return now >= flight.end_at


def _hand_back(link: Link, settings: LoopSettings, result: FlightResult,
               on_event: Callable[[str], None]) -> None:
    calm = result.completed or result.reason == "stopped"  # else: something went wrong
    result.handed_back = hand_back(link, settings.end_mode, result.reason, on_event,
                                   NOTICE if calm else WARNING)


def _finish(flight: _Flight) -> FlightResult:
    result = flight.result
    result.summary = flight.metrics.summary()
    return result
