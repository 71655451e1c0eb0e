"""The companion's control loop: newest telemetry -> state -> law -> rudder and sail -> link.

Runs on a clock it is given: :class:`WallClock` (monotonic, optionally scaled for a
faster-than-real-time SITL) or :class:`LockstepClock` (the autopilot's own time, for a
lockstep SITL whose time advances only as it is served). On the wall clock a cycle runs as
soon as a new position and a new attitude have both arrived, so the command leaves right
after the telemetry that caused it; at most one cycle per period of the mission's rate (each
period of a fixed grid holds one), and at the period's end without new telemetry, so the
rules below still run every period when it is late. Safety rules, in order, every cycle:

1. the pilot switched away from the steering mode -> stop commanding at once, send nothing
   more (the autopilot is in charge);
2. telemetry older than ``stale_after`` -> rudder centred, sail eased;
   older than ``stale_after + release_after`` -> release every override and hand back;
3. a stop request (Ctrl-C, SIGTERM) or the mission's end -> release every override and switch
   to the end mode.
"""

from __future__ import annotations

import contextlib
import math
import statistics
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

from companion.core.frames import Wind
from companion.core.gates import GateTracker
from companion.core.geo import LocalFrame
from companion.core.law import BoatState, Command, control_step
from companion.core.metrics import RunSummary, summarize
from companion.core.tacking import (
    BEAT,
    MODES,
    RECOVER,
    Corridor,
    TackingParams,
    TackState,
    guided_step,
    initial_tack_state,
)
from companion.link.base import Actuation, Link, LinkError
from companion.link.telemetry import Telemetry, estimate, telemetry_wind
from companion.mission import CompanionSpec, Mission
from companion.sim.simulate import corridor_for, tacking_for

__all__ = ["FlightResult", "LockstepClock", "LoopSettings", "Staleness", "WallClock", "fly"]

STOP_POLL = 0.05  # [s] wall: how often a wait on the telemetry looks at the stop request


@dataclass(frozen=True)
class LoopSettings:
    stale_after: float = CompanionSpec.stale_after  # [s]: telemetry older -> safe commands
    release_after: float = CompanionSpec.release_after  # [s] more -> release and hand back
    end_mode: str = "HOLD"
    wind_source: str = "auto"  # auto: the autopilot's WIND when present, else the mission's

    def staleness(self, on_event: Callable[[str], None] = print) -> Staleness:
        return Staleness(self.stale_after, self.release_after, on_event)


class Staleness:
    """Rule 2, for the loop and for ``slalom calibrate`` alike: telemetry older than
    ``stale_after`` -> rudder centred, sail eased; older than ``stale_after + release_after``
    -> lost, and the caller releases and hands back. Ages are the clock's (wall seconds,
    scaled like mission time).

    >>> class Board:
    ...     def send_safe(self): print("safe")
    >>> rule = Staleness(1.0, 2.0, on_event=print)
    >>> rule.check(0.5, Board())
    'fresh'
    >>> rule.check(1.5, Board())
    telemetry 1.5 s old: rudder centred, sail eased
    safe
    'safe'
    >>> rule.check(3.5, Board())  # the safe command already went out this episode
    'lost'
    >>> Staleness(1.0, 2.0).check(3.5, Board())  # a stalled cycle jumped the safe stage
    safe
    'lost'
    """

    def __init__(self, stale_after: float, release_after: float,
                 on_event: Callable[[str], None] = print):
        self.stale_after, self.release_after, self._on_event = stale_after, release_after, on_event
        self.stale = False  # inside a stale episode: said once, the safe command sent

    def check(self, age: float, link: Link) -> Literal["fresh", "safe", "lost"]:
        """Apply the rule to telemetry ``age`` seconds old. "safe": the safe command went out
        (its failure raises LinkError); "lost": the caller must release and hand back."""
        if age > self.stale_after + self.release_after:
            if not self.stale:  # a stalled cycle jumped the safe stage: the board still gets it
                with contextlib.suppress(LinkError, OSError):
                    link.send_safe()
            return "lost"
        if age > self.stale_after:
            if not self.stale:
                self._on_event(f"telemetry {age:.1f} s old: rudder centred, sail eased")
            self.stale = True
            link.send_safe()
            return "safe"
        if self.stale:
            self._on_event(f"telemetry back ({age:.2f} s old): steering again")
        self.stale = False
        return "fresh"


class WallClock:
    """Mission time from the monotonic clock, ``scale`` times faster (a SITL's speed-up)."""

    def __init__(self, scale: float = 1.0, monotonic: Callable[[], float] = time.monotonic):
        self.scale, self._monotonic = scale, monotonic
        self._t0 = monotonic()

    def now(self) -> float:
        return (self._monotonic() - self._t0) * self.scale

    def sample_time(self, tel: Telemetry) -> float:
        return (tel.position_at - self._t0) * self.scale

    def age(self, tel: Telemetry) -> float:
        return (self._monotonic() - tel.sampled_at) * self.scale

    def wait_until(self, t: float, link: Link, stop: threading.Event,
                   fresh_after: Telemetry | None = None, opens: float = -math.inf) -> None:
        """Until mission time ``t``; with ``fresh_after`` (what the last cycle used), sooner:
        once a position and an attitude newer than its have both arrived, but never before
        mission time ``opens``."""
        self._sleep_until(min(opens, t), stop)
        if fresh_after is None:
            self._sleep_until(t, stop)
            return
        while not stop.is_set():
            delay = (t - self.now()) / self.scale
            # in slices: the stop request (a signal) does not wake a wait on the telemetry
            if delay <= 0 or link.wait_fresh(fresh_after.position_at, fresh_after.attitude_at,
                                             min(delay, STOP_POLL)):
                return

    def _sleep_until(self, t: float, stop: threading.Event) -> None:
        delay = (t - self.now()) / self.scale
        if delay > 0:
            stop.wait(delay)


class LockstepClock:
    """Mission time is the autopilot's time of its newest position (a lockstep SITL)."""

    def __init__(self, link: Link, monotonic: Callable[[], float] = time.monotonic,
                 scale: float = 1.0):
        self._link, self._monotonic, self.scale = link, monotonic, scale
        self._t0: float | None = None

    def _boot(self, tel: Telemetry) -> float:
        if self._t0 is None and math.isfinite(tel.boot_time):
            self._t0 = tel.boot_time
        return tel.boot_time - (self._t0 or 0.0)

    def now(self) -> float:
        return self._boot(self._link.telemetry())

    def sample_time(self, tel: Telemetry) -> float:
        return self._boot(tel)

    def age(self, tel: Telemetry) -> float:
        # staleness in wall seconds: a lockstep peer that stops answering is stale
        return (self._monotonic() - tel.sampled_at) * self.scale

    def wait_until(self, t: float, link: Link, stop: threading.Event,
                   fresh_after: Telemetry | None = None, opens: float = -math.inf) -> None:
        # the SITL's time reaches t only once served: its telemetry for t is the fresh one
        deadline = self._monotonic() + 0.15  # then re-send: a lost packet
        while not stop.is_set() and self.now() < t - 1e-6 and self._monotonic() < deadline:
            link.wait_telemetry(t - 1e-6 + (self._t0 or 0.0), 0.05)


@dataclass
class FlightResult:
    reason: str  # why the loop ended
    handed_back: bool  # overrides released and end mode requested
    summary: RunSummary | None
    cycles: int = 0
    periods: list[float] = field(default_factory=list)  # [s] wall, between cycles
    # [s] of this thread's CPU from reading the telemetry to link.send returning: the work of a
    # cycle, without the time the scheduler gave to other processes (which wall time counts)
    compute: list[float] = field(default_factory=list)
    wind_source: str = ""

    @property
    def completed(self) -> bool:
        return self.reason == "mission complete"

    def timing_lines(self) -> list[str]:
        """Wall-clock figures; jitter is the spread of the period about its mean, which holds
        for any clock (real time, a SITL's speed-up, lockstep)."""
        if len(self.periods) < 2:
            return []
        mean = statistics.mean(self.periods)
        return [
            f"loop period       {mean * 1e3:.2f} ms mean (wall clock)",
            f"loop jitter       {statistics.pstdev(self.periods) * 1e3:.2f} ms std, "
            f"{max(abs(p - mean) for p in self.periods) * 1e3:.2f} ms max",
            f"compute per cycle {statistics.mean(self.compute) * 1e6:.0f} us mean CPU, "
            f"{max(self.compute) * 1e6:.0f} us max",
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
    used: Telemetry | None = None  # what the last cycle acted on: the next waits for newer
    last_pos: tuple[float, float] | None = None
    wall_prev: float | None = None
    times: list[float] = field(default_factory=list)
    x1s: list[float] = field(default_factory=list)
    x2s: list[float] = field(default_factory=list)
    speeds: list[float] = field(default_factory=list)
    # the no-go-aware guidance (the simulator's), when the mission's boat tacks
    tacking: TackingParams | None = None
    corridor: Corridor | None = None
    tack: TackState | None = None  # carried from one steered cycle to the next
    steered_at: float | None = None  # [s] mission time of the last steered cycle

    def __post_init__(self) -> None:
        self.tacking = tacking_for(self.mission)
        if self.tacking is not None:
            self.corridor = corridor_for(self.mission)


def fly(
    mission: Mission,
    link: Link,
    frame: LocalFrame,
    clock: WallClock | LockstepClock,
    settings: LoopSettings,
    stop: threading.Event,
    on_event: Callable[[str], None] = print,
    on_row: Callable[[dict], None] | None = None,
) -> FlightResult:
    """Fly ``mission`` through ``link`` until it ends, the pilot takes over, the telemetry is
    lost or ``stop`` is set. The link must be open, in the steering mode."""
    period = 1.0 / mission.rate_hz
    flight = _Flight(mission, FlightResult(reason="", handed_back=False, summary=None),
                     GateTracker(mission.gates), end_at=mission.end.duration,
                     staleness=settings.staleness(on_event))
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
            if t_next < now:  # late: skip the missed cycles rather than burst
                t_next = now + period
    flight.result.wind_source = flight.wind_said
    _hand_back(link, settings, flight.result, on_event)
    return _finish(flight)


def _cycle(flight: _Flight, link: Link, frame: LocalFrame, clock: WallClock | LockstepClock,
           settings: LoopSettings, on_event: Callable[[str], None],
           on_row: Callable[[dict], None] | None) -> tuple[Outcome, float]:
    """One cycle through the rules in their order; the outcome and the cycle's mission time."""
    wall, cpu = time.perf_counter(), time.thread_time()
    tel = flight.used = link.telemetry()
    now = clock.now()
    if tel.mode != link.manual_mode:
        _yield_to_pilot(link, tel, flight.result, on_event)
        return "pilot", now
    freshness = _staleness_stage(link, clock.age(tel), flight)
    if freshness != "fresh":
        return freshness, now
    state = estimate(tel, frame, now - clock.sample_time(tel))
    wind = _choose_wind(tel, frame, clock, settings, flight, on_event)
    try:
        cmd, out = _steer(link, flight, state, wind, now, on_event)
    except LinkError as exc:
        flight.result.reason = f"link failed: {exc}"
        return "over", now
    _time_cycle(flight, wall, cpu)
    row = _gates_and_row(flight, now, state, wind, cmd, out, on_event)
    if on_row is not None:
        on_row(row)
    if _mission_over(flight, now):
        flight.result.reason = "mission complete"
        return "over", now
    return "steered", now


def _yield_to_pilot(link: Link, tel: Telemetry, result: FlightResult,
                    on_event: Callable[[str], None]) -> None:
    """The pilot switched away from the steering mode: one release, nothing after it."""
    # one release gives the pilot the sticks now, not RC_OVERRIDE_TIME later; no command
    # follows it, and no mode change: the pilot chose one
    result.reason = f"pilot took over (mode {tel.mode})"
    with contextlib.suppress(LinkError, OSError):
        link.release()
    on_event(f"{result.reason}: {link.released}; the companion stops commanding")


def _staleness_stage(link: Link, age: float, flight: _Flight) -> Literal["fresh", "safe", "over"]:
    """"fresh": steer; "safe": the safe command went out; "over": hand back (reason set)."""
    try:
        verdict = flight.staleness.check(age, link)
    except LinkError as exc:
        flight.result.reason = f"link failed: {exc}"
        return "over"
    if verdict == "lost":
        flight.result.reason = f"telemetry lost ({age:.1f} s old)"
        return "over"
    return verdict


def _choose_wind(tel: Telemetry, frame: LocalFrame, clock: WallClock | LockstepClock,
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
           on_event: Callable[[str], None]) -> tuple[Command, Actuation]:
    """The law's rudder and sail, sent; raises LinkError. A boat that tacks goes through the
    no-go-aware guidance (:func:`companion.core.tacking.guided_step`, as in the simulator)
    with its tack state carried from cycle to cycle, in the wind of this cycle."""
    mission = flight.mission
    if flight.tacking is None:
        cmd = control_step(mission.field, mission.gains, state, wind.toward)
        return cmd, link.send(float(cmd.rudder), float(cmd.sail))
    before = flight.tack
    if before is None:
        before = initial_tack_state(state, wind.toward)
    period = 1.0 / mission.rate_hz
    dt = period if flight.steered_at is None else min(max(now - flight.steered_at, 0.0),
                                                       10.0 * period)
    cmd, after = guided_step(mission.field, mission.gains, flight.tacking, state, wind, before,
                             flight.corridor, int(flight.tracker.next_gate[0]), dt)
    flight.tack, flight.steered_at = after, now
    _say_tacking(before, after, now, on_event)
    return cmd, link.send(float(cmd.rudder), float(cmd.sail))


def _say_tacking(before: TackState, after: TackState, now: float,
                 on_event: Callable[[str], None]) -> None:
    """Said once each: a beat begins, a tack, in irons; not every cycle."""
    mode, was = int(after.mode), int(before.mode)
    side = "starboard" if after.tack > 0 else "port"  # q = +1: the wind on the right bow
    if mode == RECOVER and was != RECOVER:
        on_event(f"in irons at t = {now:.1f} s: bearing away on {side} tack")
    elif mode == BEAT and was != BEAT:
        on_event(f"upwind at t = {now:.1f} s: beating on {side} tack")
    elif mode == BEAT and after.tack != before.tack:
        on_event(f"tack at t = {now:.1f} s: onto {side} tack")
    elif mode != was and was in (BEAT, RECOVER):
        on_event(f"{MODES[mode]} at t = {now:.1f} s")


def _time_cycle(flight: _Flight, wall: float, cpu: float) -> None:
    result = flight.result
    result.compute.append(time.thread_time() - cpu)
    if flight.wall_prev is not None:
        result.periods.append(wall - flight.wall_prev)
    flight.wall_prev = wall


def _gates_and_row(flight: _Flight, now: float, state: BoatState, wind: Wind, cmd: Command,
                   out: Actuation, on_event: Callable[[str], None]) -> dict:
    """Advance the gates along the move since the last cycle; the cycle's record row."""
    mission, tracker = flight.mission, flight.tracker
    if flight.last_pos is not None:
        x1, x2 = flight.last_pos
        for _, g in tracker.update(x1, x2, state.x1, state.x2, now):
            on_event(f"gate {g + 1}/{len(mission.gates)} passed at t = {now:.1f} s")
    flight.last_pos = (state.x1, state.x2)
    flight.times.append(now)
    flight.x1s.append(state.x1)
    flight.x2s.append(state.x2)
    flight.speeds.append(state.speed)
    flight.result.cycles += 1
    return {
        "t_s": now, "x1_m": state.x1, "x2_m": state.x2, "heading_rad": state.heading,
        "speed_mps": state.speed, "wind_speed_mps": wind.speed,
        "wind_toward_rad": wind.toward, "omega_hat_radps": float(cmd.omega_hat),
        "rudder_rad": float(cmd.rudder), "sail_rad": float(cmd.sail),
        "rudder_out": out.rudder, "sail_out": out.sail,
        "rudder_pwm": out.rudder_pwm, "sail_pwm": out.sail_pwm,
        "next_gate": int(tracker.next_gate[0]),
        "cross_track_m": float(mission.field.cross_track(state.x1, state.x2)),
        "mode": None if flight.tack is None else int(flight.tack.mode),
        "tack": None if flight.tack is None else int(flight.tack.tack),
    }


def _mission_over(flight: _Flight, now: float) -> bool:
    """The duration is up, or the last gate is ``linger`` seconds behind."""
    end = flight.mission.end
    if end.after_last_gate and flight.tracker.done[0] and flight.end_at > now + end.linger:
        flight.end_at = now + end.linger
    return now >= flight.end_at


def _hand_back(link: Link, settings: LoopSettings, result: FlightResult,
               on_event: Callable[[str], None]) -> None:
    """Release every override, then ask for the end mode; never raise: this is the exit."""
    try:
        link.release()
        result.handed_back = True
        on_event(f"{result.reason}: {link.released}")
        if link.telemetry().mode != settings.end_mode:
            link.set_mode(settings.end_mode, timeout=2.0)
            on_event(f"switched to {settings.end_mode}")
    except (LinkError, OSError) as exc:
        on_event(f"hand-back incomplete: {exc}")


def _finish(flight: _Flight) -> FlightResult:
    import numpy as np

    result = flight.result
    if flight.times:
        result.summary = summarize(flight.mission.field, np.array(flight.times),
                                   np.array(flight.x1s), np.array(flight.x2s),
                                   np.array(flight.speeds), flight.tracker.pass_time[0])
    return result
