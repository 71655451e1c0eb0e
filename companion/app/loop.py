"""The companion's control loop: newest telemetry -> state -> law -> rudder and sail -> link.

Runs on a :class:`Clock` it is given: :class:`WallClock` (monotonic, optionally scaled for a
faster-than-real-time SITL) or :class:`LockstepClock` (the autopilot's own time, for a
lockstep SITL whose time advances only as it is served). On the wall clock a cycle runs as
soon as a new position and a new attitude have both arrived, so the command leaves right
after the telemetry that caused it; at most one cycle per period of the mission's rate (each
period of a grid holds one; the grid moves into phase with telemetry that comes at the
loop's rate: :meth:`WallClock.align`), and at the period's end without new telemetry, so the
rules below still run every period when it is late. Each cycle hands its record row
(:class:`Row`) to ``on_row``; the flight keeps none of them: its summary and timing figures
are running ones (:class:`companion.core.metrics.RunMetrics`, :class:`Running`), so a run of
any length flies in the same memory. Safety rules, in order, every cycle:

1. the board left the steering mode (the pilot switched, or the autopilot took the boat by
   itself: a fence breach, a failsafe, said as such) -> stop commanding at once, send nothing
   more (the autopilot is in charge);
2. telemetry older than ``stale_after`` -> rudder centred, sail eased;
   older than ``stale_after + release_after`` -> release every override and hand back; so
   too an autopilot HEARTBEAT older than that (wall seconds, at least :data:`HEARTBEAT_LOST`)
   while positions still come: the mode seen is stale, a takeover would go unseen.
   Telemetry that is recent but not to be trusted counts as stale too (a :class:`Doubt`): at
   once when the link refused its newest position or heading (implausible: see
   :mod:`companion.link.plausibility`), after ``health_grace`` when the autopilot says its
   own position is not good (EKF status, GPS fix); released ``release_after`` later. A stale
   cycle computes nothing from the telemetry: its record row has no state, only the safe
   command and why (``stale``), and the gates and metrics never see it;
3. a stop request (Ctrl-C, SIGTERM) or the mission's end -> release every override and switch
   to the end mode.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal, NotRequired, Protocol, TypedDict, cast

from numpy.typing import ArrayLike

from companion.app.takeover import Takeover, takeover_of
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
    Corridor,
    TackingParams,
    TackState,
    corridor_for,
    guided_step,
    initial_tack_state,
    tacking_for,
)
from companion.link.base import Actuation, Link, LinkError
from companion.link.telemetry import Telemetry, estimate, telemetry_wind
from companion.mission import CompanionSpec, Mission

__all__ = ["INFO", "NOTICE", "STALE_HEALTH", "STALE_OLD", "STALE_REFUSED", "WARNING", "Clock",
           "Doubt", "Event", "FlightResult", "LockstepClock", "LoopSettings", "Row",
           "Staleness", "WallClock", "doubt_of", "fly", "hand_back"]

# How a ground station is to get an event (MAV_SEVERITY), None: the terminal and log only
INFO, NOTICE, WARNING = 6, 5, 4


class Event(str):
    """An event of the loop: its text (it prints and compares as the text, so ``print`` or a
    list's ``append`` take it as one), and ``severity``, the MAV_SEVERITY a ground station
    gets it with (None: not sent).

    >>> e = Event("gate 1/6 passed at t = 3.0 s", INFO)
    >>> e == "gate 1/6 passed at t = 3.0 s", e.severity
    (True, 6)
    """

    severity: int | None

    def __new__(cls, text: str, severity: int | None = None) -> Event:
        event = super().__new__(cls, text)
        event.severity = severity
        return event


# [s] wall: how often a wait on the telemetry looks at the stop request (a signal does not
# end it); longer than a 10 Hz period, so that a wait for the next state is one wait, one wake-up
STOP_POLL = 0.25
# [s] wall: the autopilot's HEARTBEAT (1 Hz from ArduPilot and PX4, on the wall clock even in
# a sped-up SITL) older than this, or than stale_after + release_after if longer, is lost:
# the mode the loop sees is then stale and a takeover would go unseen
HEARTBEAT_LOST = 3.0
# of a period: how much sooner than expected telemetry at the loop's rate may arrive once the
# wall clock's grid has moved into phase with it (WallClock.align); telemetry up to this much
# faster than the loop is then followed at its own rate
PHASE_SLACK = 0.1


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


# The record's ``stale`` column: why a cycle did not steer (0: it steered)
STALE_OLD, STALE_REFUSED, STALE_HEALTH = 1, 2, 3


@dataclass(frozen=True)
class Doubt:
    """Why recent telemetry still counts as stale, and for how long it has [s, as ages]."""

    why: str
    stale_for: float
    code: int  # STALE_REFUSED or STALE_HEALTH


def doubt_of(tel: Telemetry, since: Callable[[float], float], health_grace: float
             ) -> Doubt | None:
    """The :class:`Doubt` on ``tel``, or None: a refused sample counts at once (``since``
    gives the clock's seconds since a time of the link's clock), the autopilot's word that its
    position is not good once it has held ``health_grace`` seconds of the autopilot's time.

    >>> doubt_of(Telemetry(distrust="position sample refused: x", distrust_at=1.0),
    ...          lambda at: 2.5 - at, 0.5)
    Doubt(why='position sample refused: x', stale_for=1.5, code=2)
    >>> bad = Telemetry(unhealthy="GPS 2D fix", unhealthy_since=10.0, boot_time=10.5)
    >>> doubt_of(bad, lambda at: 0.0, 0.5) is None, doubt_of(bad, lambda at: 0.0, 0.25)
    (True, Doubt(why='autopilot: GPS 2D fix', stale_for=0.25, code=3))
    """
    if tel.distrust:
        return Doubt(tel.distrust, max(0.0, since(tel.distrust_at)), STALE_REFUSED)
    bad_for = tel.unhealthy_for
    if tel.unhealthy and bad_for > health_grace:
        return Doubt(f"autopilot: {tel.unhealthy}", bad_for - health_grace, STALE_HEALTH)
    return None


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
    >>> rule = Staleness(1.0, 2.0, on_event=print)  # recent, but not to be trusted
    >>> rule.check(0.1, Board(), Doubt("position sample refused: null island", 0.0, 2))
    position sample refused: null island: rudder centred, sail eased
    safe
    'safe'
    >>> rule.check(0.2, Board(), Doubt("position sample refused: null island", 2.1, 2))
    'lost'
    """

    def __init__(self, stale_after: float, release_after: float,
                 on_event: Callable[[str], None] = print):
        self.stale_after, self.release_after, self._on_event = stale_after, release_after, on_event
        self.stale = False  # inside a stale episode: said once, the safe command sent
        self.doubted = False  # the episode began with a Doubt, not with old telemetry
        self.episodes = 0  # stale episodes so far
        self.sent: Actuation | None = None  # the last safe command

    def check(self, age: float, link: Link, doubt: Doubt | None = None
              ) -> Literal["fresh", "safe", "lost"]:
        """Apply the rule to telemetry ``age`` seconds old (and ``doubt``ed, if given: stale
        however recent, lost once it has been for ``release_after``). "safe": the safe command
        went out (its failure raises LinkError); "lost": the caller must release and hand
        back."""
        if age > self.stale_after + self.release_after or (
                doubt is not None and doubt.stale_for > self.release_after):
            if not self.stale:  # a stalled cycle jumped the safe stage: the board still gets it
                with contextlib.suppress(LinkError, OSError):
                    link.send_safe()
            return "lost"
        if age > self.stale_after or doubt is not None:
            if not self.stale:
                self.episodes += 1
                self.doubted = doubt is not None and age <= self.stale_after
                self._on_event(Event(f"{doubt.why}: rudder centred, sail eased"
                                     if doubt is not None and self.doubted
                                     else f"telemetry {age:.1f} s old: rudder centred, sail "
                                     "eased", WARNING))
            self.stale = True
            self.sent = link.send_safe()
            return "safe"
        if self.stale:
            self._on_event(Event("telemetry trusted again: steering again" if self.doubted
                                 else f"telemetry back ({age:.2f} s old): steering again",
                                 NOTICE))
        self.stale = False
        return "fresh"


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


class Clock(Protocol):
    """What the loop runs on: mission time, the ages of the link's samples, and the wait for
    the next cycle (:class:`WallClock`, :class:`LockstepClock`)."""

    @property
    def scale(self) -> float:
        """Mission seconds per wall second."""
        ...

    def now(self) -> float:
        """Mission time [s]."""
        ...

    def sample_time(self, tel: Telemetry) -> float:
        """The mission time of ``tel``'s position."""
        ...

    def age(self, tel: Telemetry) -> float:
        """How old ``tel`` is [s, scaled like mission time]."""
        ...

    def since(self, at: float) -> float:
        """Seconds (scaled like mission time) since ``at`` on the link's clock."""
        ...

    def wait_until(self, t: float, link: Link, stop: threading.Event,
                   fresh_after: Telemetry | None = None, opens: float = -math.inf) -> None:
        """Until mission time ``t``, or sooner with fresh telemetry (see the classes)."""
        ...

    def align(self, t: float, tel: Telemetry, period: float) -> float:
        """The next tick after a cycle on ``tel`` whose tick was ``t``."""
        ...


def _one(x: ArrayLike) -> float:
    """One boat's value of a field that may hold a batch (the law's types serve both)."""
    return cast(float, x)


def _code(x: ArrayLike) -> int:
    """One boat's guidance mode or tack, as the int it is (see :func:`_one`)."""
    return int(cast(float, x))


class _LinkAges:
    """Ages on the link's monotonic clock, scaled like mission time: a peer that stops
    answering ages in wall seconds whatever clock runs the mission."""

    scale: float
    _monotonic: Callable[[], float]

    def age(self, tel: Telemetry) -> float:
        return self.since(tel.sampled_at)

    def since(self, at: float) -> float:
        """Seconds (scaled like mission time) since ``at`` on the link's clock."""
        return (self._monotonic() - at) * self.scale


class WallClock(_LinkAges):
    """Mission time from the monotonic clock, ``scale`` times faster (a SITL's speed-up)."""

    def __init__(self, scale: float = 1.0, monotonic: Callable[[], float] = time.monotonic):
        self.scale, self._monotonic = scale, monotonic
        self._t0 = monotonic()
        self._behind = False  # the last wait found the grid out of phase (see align)

    def now(self) -> float:
        return (self._monotonic() - self._t0) * self.scale

    def sample_time(self, tel: Telemetry) -> float:
        return (tel.position_at - self._t0) * self.scale

    def wait_until(self, t: float, link: Link, stop: threading.Event,
                   fresh_after: Telemetry | None = None, opens: float = -math.inf) -> None:
        """Until mission time ``t``; with ``fresh_after`` (what the last cycle used), sooner:
        once a position and an attitude newer than its have both arrived, but never before
        mission time ``opens``. The wait on the telemetry begins at once, not at ``opens``:
        telemetry slower than the loop then costs one wake-up per cycle, not two."""
        if fresh_after is None:
            self._sleep_until(t, stop)
            return
        while not stop.is_set():
            delay = (t - self.now()) / self.scale
            if delay <= 0:
                return
            # in slices: the stop request (a signal) does not wake a wait on the telemetry
            if link.wait_fresh(fresh_after.position_at, fresh_after.attitude_at,
                               min(delay, STOP_POLL)):
                if self.now() < opens:  # early: one cycle per period
                    woke = link.telemetry()
                    self._sleep_until(min(opens, t), stop)
                    newest = link.telemetry()  # the same state still: out of phase (align)
                    self._behind = (newest.position_at == woke.position_at
                                    and newest.attitude_at == woke.attitude_at)
                return

    def _sleep_until(self, t: float, stop: threading.Event) -> None:
        delay = (t - self.now()) / self.scale
        if delay > 0:
            stop.wait(delay)

    def align(self, t: float, tel: Telemetry, period: float) -> float:
        """The next tick after a cycle on ``tel`` whose tick was ``t``: ``t``, unless that
        cycle found its telemetry come before its period opened and nothing newer come by
        then (telemetry at the loop's rate, out of phase with the grid): then the grid moves
        so that its periods open :data:`PHASE_SLACK` of a period before each arrival. Left
        where it is, every cycle would wait for its period to open with the newest state
        already in: two wake-ups a cycle and up to a period late, for the whole run."""
        if not self._behind:
            return t
        self._behind = False
        arrived = (max(tel.position_at, tel.attitude_at) - self._t0) * self.scale
        return arrived + (2.0 - PHASE_SLACK) * period if math.isfinite(arrived) else t


RESEND_S = 0.15  # [s wall] lockstep, the SITL silent: the shortest wait between two cycles


class LockstepClock(_LinkAges):
    """Mission time is the autopilot's time of its newest position (a lockstep SITL); ages
    stay in wall seconds, so a lockstep peer that stops answering is stale.

    A lockstep SITL steps once per command it serves, so the loop sends one command per
    state: it waits for the SITL's answer until the newest telemetry is ``patience`` wall
    seconds old (the loop's ``stale_after``, when its staleness rules act), not a fixed
    re-send time. A re-send after a fixed 0.15 s found a loaded machine's late answer still
    on its way: the SITL then stepped twice on one state, the commands slid against the
    physics, and one run in three of the realistic boat missed a gate by a metre."""

    def __init__(self, link: Link, monotonic: Callable[[], float] = time.monotonic,
                 scale: float = 1.0, patience: float = 1.0):
        self._link, self._monotonic, self.scale = link, monotonic, scale
        self.patience = patience
        self._t0: float | None = None

    def _boot(self, tel: Telemetry) -> float:
        if self._t0 is None and math.isfinite(tel.boot_time):
            self._t0 = tel.boot_time
        return tel.boot_time - (self._t0 or 0.0)

    def now(self) -> float:
        return self._boot(self._link.telemetry())

    def sample_time(self, tel: Telemetry) -> float:
        return self._boot(tel)

    def align(self, t: float, tel: Telemetry, period: float) -> float:
        """The grid is the autopilot's time: it stays as it is."""
        return t

    def wait_until(self, t: float, link: Link, stop: threading.Event,
                   fresh_after: Telemetry | None = None, opens: float = -math.inf) -> None:
        # the SITL's time reaches t only once served: its telemetry for t is the fresh one;
        # a refused sample is the SITL's answer too (its time never reaches the box), and a
        # mode the pilot chose is for the loop to see at once
        start = self._monotonic()
        # the mode the last cycle acted on: one the pilot chose since ends the wait at once
        mode = (fresh_after if fresh_after is not None else link.telemetry()).mode
        refused_at = fresh_after.refused_at if fresh_after is not None else math.inf
        poll = 0.005 if fresh_after is not None and fresh_after.distrust else 0.05
        while not stop.is_set() and self.now() < t - 1e-6:
            tel = link.telemetry()
            if tel.refused_at > refused_at or tel.mode != mode:
                return
            # no answer: the loop's staleness rules take over once the telemetry is old (at
            # most one cycle per RESEND_S then, the safe command among them)
            if self._monotonic() - start >= RESEND_S and self.age(tel) >= self.patience:
                return
            link.wait_telemetry(t - 1e-6 + (self._t0 or 0.0), poll)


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
        self.tracker = GateTracker(self.race.judges, lookahead=1)
        self.metrics = RunMetrics(self.race, self.race.count)
        if self.tacking is not None:
            self.corridor = corridor_for(self.mission, self.race)

    def course_field(self) -> VectorField:
        """The field to follow now: the part of the course ahead, or the mission's field."""
        if self.race is None:
            return self.mission.field
        return self.race.field_for(self.tracker.next_of(), self.hint)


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
        _yield_to_pilot(link, tel, flight.result, on_event)
        return "pilot", now
    _say_health(tel, flight, now, on_event)
    doubt = doubt_of(tel, lambda at: clock.since(at), settings.health_grace)
    age = clock.age(tel)
    freshness = _staleness_stage(link, age, flight, doubt)
    # positions still coming, heartbeats not (all silent: the rule above, "telemetry lost")
    if (freshness != "over" and age <= settings.stale_after
            and _heartbeat_lost(link, tel, clock, settings, flight)):
        freshness = "over"
    flight.result.refused = tel.refused
    flight.result.stale_episodes = flight.staleness.episodes
    if freshness != "fresh":
        if freshness == "safe" and on_row is not None:
            on_row(_stale_row(flight, now, STALE_OLD if doubt is None else doubt.code))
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
        flight.result.ended = True
        summary = flight.metrics.summary()
        flight.result.reason = (summary.ending(flight.mission.noun) if summary is not None
                                else "duration reached")
        return "over", now
    return "steered", now


def _yield_to_pilot(link: Link, tel: Telemetry, result: FlightResult,
                    on_event: Callable[[str], None]) -> None:
    """The board left the steering mode (the pilot switched, or the autopilot took the boat
    by itself: :mod:`companion.app.takeover`): one release, nothing after it."""
    # one release gives the pilot the sticks now, not RC_OVERRIDE_TIME later; no command
    # follows it, and no mode change: the pilot, or the board, chose one
    result.taken = takeover_of(tel)
    result.reason = result.taken.reason
    with contextlib.suppress(LinkError, OSError):
        link.release()
    on_event(Event(f"{result.reason}: {link.released}; the companion stops commanding",
                   WARNING))


def _staleness_stage(link: Link, age: float, flight: _Flight, doubt: Doubt | None = None
                     ) -> Literal["fresh", "safe", "over"]:
    """"fresh": steer; "safe": the safe command went out; "over": hand back (reason set)."""
    try:
        verdict = flight.staleness.check(age, link, doubt)
    except LinkError as exc:
        flight.result.reason = f"link failed: {exc}"
        return "over"
    if verdict == "lost":
        rule = flight.staleness
        if doubt is not None and age <= rule.stale_after + rule.release_after:
            flight.result.reason = (f"telemetry not trusted for {doubt.stale_for:.1f} s "
                                    f"({doubt.why})")
        else:
            flight.result.reason = f"telemetry lost ({age:.1f} s old)"
        return "over"
    return verdict


def _heartbeat_lost(link: Link, tel: Telemetry, clock: Clock,
                    settings: LoopSettings, flight: _Flight) -> bool:
    """No HEARTBEAT for longer than the release limit (wall seconds, at least
    :data:`HEARTBEAT_LOST`): the safe command, then the caller hands back (reason set)."""
    silent = clock.since(tel.heartbeat_at) / clock.scale
    if silent <= max(settings.stale_after + settings.release_after, HEARTBEAT_LOST):
        return False
    if not flight.staleness.stale:  # as for lost telemetry: the board gets the safe command
        with contextlib.suppress(LinkError, OSError):
            link.send_safe()
    flight.result.reason = (f"autopilot heartbeat lost ({silent:.1f} s since the last): its "
                            "mode is unknown")
    return True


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
           on_event: Callable[[str], None]) -> tuple[Command, Actuation]:
    """The law's rudder and sail, sent; raises LinkError. A boat that tacks goes through the
    no-go-aware guidance (:func:`companion.core.tacking.guided_step`, as in the simulator)
    with its tack state carried from cycle to cycle, in the wind of this cycle."""
    mission = flight.mission
    flight.start_race(_one(state.x1), _one(state.x2))
    field = flight.course_field()
    if flight.tacking is None or flight.corridor is None:
        cmd = control_step(field, mission.gains, state, wind.toward)
        flight.hint = _progress(field)
        return cmd, link.send(float(cmd.rudder), float(cmd.sail))
    before = flight.tack
    if before is None:
        before = initial_tack_state(state, wind.toward)
    period = 1.0 / mission.rate_hz
    dt = period if flight.steered_at is None else min(max(now - flight.steered_at, 0.0),
                                                       10.0 * period)
    cmd, after = guided_step(field, mission.gains, flight.tacking, state, wind, before,
                             flight.corridor, flight.tracker.next_of(), dt)
    flight.tack, flight.steered_at, flight.hint = after, now, _progress(field)
    _say_tacking(before, after, now, on_event)
    return cmd, link.send(float(cmd.rudder), float(cmd.sail))


def _progress(field: VectorField) -> tuple | None:
    """The foot point a course's field found this cycle (the next continues it)."""
    return field.progress() if isinstance(field, GatePathField) else None


def _say_tacking(before: TackState, after: TackState, now: float,
                 on_event: Callable[[str], None]) -> None:
    """Said once each: a beat begins, a tack, in irons; not every cycle."""
    mode, was = _code(after.mode), _code(before.mode)
    side = "starboard" if _code(after.tack) > 0 else "port"  # q = +1: the wind on the right bow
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


def hand_back(link: Link, end_mode: str, reason: str, on_event: Callable[[str], None] = print,
              severity: int = NOTICE) -> bool:
    """Release every override, then ask for ``end_mode``, unless the pilot has switched
    away from the steering mode meanwhile (a takeover the last cycle did not see): then the
    release alone, and the pilot's mode stands. True once released in the steering mode (the
    end mode asked for, even if that request fails: said); never raises: this is the exit."""
    released = False
    try:
        link.release()
        mode = link.telemetry().mode  # read again: the pilot may have switched since
        if mode != link.manual_mode:
            on_event(Event(f"{reason}: {link.released}; the pilot switched to {mode}: the "
                           "mode is left as it is", WARNING))
            return False
        released = True
        on_event(Event(f"{reason}: {link.released}", severity))
        if mode != end_mode:
            link.set_mode(end_mode, timeout=2.0)
            on_event(Event(f"switched to {end_mode}", NOTICE))
    except (LinkError, OSError) as exc:
        on_event(Event(f"hand-back incomplete: {exc}", WARNING))
    return released


def _finish(flight: _Flight) -> FlightResult:
    result = flight.result
    result.summary = flight.metrics.summary()
    return result
