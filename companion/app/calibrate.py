"""``slalom calibrate``: measure the boat's rudder effectiveness and sign, and its sail's
ideal angle of attack, on the water.

Boats differ: ArduPilot's own sailboat SITL turns about five times faster per metre sailed
than the paper's rho2 = 0.2 rad/m, and eq. 29 divides by that number, so a boat flown with the
wrong one oscillates (effectiveness over-estimated: too little rudder) or lags and cuts
corners (under-estimated: the rudder saturates). The manoeuvre, in the steering mode: sail
straight to build speed, a rudder step to starboard, straight, a step to port, straight. The
fit is least squares through the origin of the model of eq. 20,

    thetadot = -k v sin(2 u1)        k [rad/m], the rudder effectiveness,

on the samples taken once the yaw rate has settled after each step. A negative k means the
rudder channel is reversed.

Then the trim runs (:func:`trim_runs`): the heading held (eq. 29 with the k just measured),
the sheet trimmed to the apparent wind, ``|AWA| - alpha`` (:func:`companion.core.law.
apparent_trim`), at each angle of attack alpha of :data:`TRIMS` in turn; the fastest is the
boat's ``controller.sail_ideal_deg`` on that point of sail (one angle: the built-in boats'
tables over |AWA| come from their models, docs/control-law.md §5).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from companion.app.safety import Staleness, doubt_of
from companion.core.frames import Wind, wrap_pi, yaw_rate_to_heading_rate
from companion.core.geo import LocalFrame
from companion.core.law import (
    RUDDER_MAX,
    apparent_trim,
    apparent_wind_angle,
    rudder_angle,
    sail_opening,
)
from companion.link.actuators import PwmMap
from companion.link.base import Link, LinkError, Stopped, TakenOver
from companion.link.telemetry import estimate, telemetry_wind
from companion.mission import CompanionSpec

__all__ = ["Calibration", "Sample", "TrimRun", "best_trim", "fit_rudder", "manoeuvre",
           "trim_runs"]

STEP = 0.25 * RUDDER_MAX  # [rad]: a quarter rudder, so the turn stays short
PHASES = (  # (seconds of mission time, rudder angle)
    (6.0, 0.0), (2.5, STEP), (2.0, 0.0), (2.5, -STEP), (2.0, 0.0))
SETTLE = 0.8  # [s] after each step before samples count (yaw lag, rudder travel)
# The trim runs: the sheet on the apparent wind at each of these angles of attack in turn, the
# heading held; each run's mean speed after TRIM_SETTLE (the boat's speed settles within a few
# seconds: the built-in boats' time constants are about a second)
TRIMS = tuple(math.radians(a) for a in (10.0, 15.0, 20.0, 25.0, 30.0, 35.0))
TRIM_S = 10.0  # [s]
TRIM_SETTLE = 5.0  # [s]
HOLD_GAIN = 1.0  # [1/s]: omega_hat = -HOLD_GAIN sawtooth(theta - held heading)


@dataclass(frozen=True)
class Sample:
    """One sample of the manoeuvre: time, the rudder commanded, the speed."""
    t: float  # [s]
    rudder: float  # u1 [rad] commanded
    speed: float  # [m/s]
    turn_rate: float  # thetadot [rad/s], counter-clockwise


@dataclass(frozen=True)
class Calibration:
    """What the manoeuvre measured: the rudder effectiveness, its sign and the fit's residual."""
    effectiveness: float  # |k| [rad/m]
    reversed: bool  # the boat turned the other way than commanded
    residual: float  # RMS of the fit [rad/s]
    samples: int
    trim: TrimRun | None = None  # the fastest trim run, None: not measured

    def with_trim(self, runs: list[TrimRun]) -> Calibration:
        """This calibration with the fastest of ``runs`` (:func:`best_trim`)."""
        return replace(self, trim=best_trim(runs))

    def mission_lines(self, pwm: PwmMap | None) -> list[str]:
        """The lines to paste into the mission. ``pwm``: the board's map (ArduPilot), whose
        rudder channel a reversed rudder is given again whole, its range and dead zone as
        read from the board, since a mission's ``companion.rudder`` replaces what the board
        says; None (PX4, which steers through its own outputs and reads no
        ``companion.rudder``): the reversal is PX4's to make (:data:`PX4_REVERSE`)."""
        lines = ["controller:",
                 f"  rudder_effectiveness: {self.effectiveness:.3f}   # measured by slalom "
                 "calibrate [rad/m]"]
        if self.trim is not None:
            t = self.trim
            lines += [f"  sail_ideal_deg: {math.degrees(t.ideal):.0f}   # the fastest trim, "
                      f"{t.speed:.2f} m/s with the apparent wind {math.degrees(t.apparent):.0f}"
                      " deg off the bow"]
        if not self.reversed:
            return lines
        if pwm is None:
            return [*lines, *(f"# {line}" for line in PX4_REVERSE)]
        r = pwm.rudder
        return [*lines, "companion:", "  rudder:", f"    channel: {r.number}",
                f"    min_us: {r.min}", f"    trim_us: {r.trim}", f"    max_us: {r.max}",
                f"    reversed: {'false' if r.reversed else 'true'}   # the boat turned "
                "against the command",
                f"  deadzone_us: {pwm.rudder_deadzone}   # the board's RC{r.number}_DZ"]


# What a reversed rudder takes on PX4: the output reversed there, not in the mission
PX4_REVERSE = (
    "the rudder is reversed: reverse its output in PX4, not in the mission:",
    "PX4 v1.14 and later: Actuators tab, Rev Range on the rudder's output (parameter "
    "PWM_MAIN_REV or PWM_AUX_REV, a bitmask of the outputs);",
    "PX4 v1.13 and earlier: PWM_MAIN_REVn or PWM_AUX_REVn = 1 for the rudder's output n")


def fit_rudder(samples: list[Sample]) -> Calibration:
    """Least squares of thetadot = -k v sin(2 u1) over the turning samples."""
    xs = [-s.speed * math.sin(2.0 * s.rudder) for s in samples if s.rudder != 0.0]
    ys = [s.turn_rate for s in samples if s.rudder != 0.0]
    sxx = sum(x * x for x in xs)
    if len(xs) < 4 or sxx < 1e-6:
        raise LinkError("the boat did not move enough to calibrate: sail it on a reach with "
                        "some wind and try again")
    k = sum(x * y for x, y in zip(xs, ys, strict=True)) / sxx
    residual = math.sqrt(sum((y - k * x) ** 2 for x, y in zip(xs, ys, strict=True)) / len(xs))
    return Calibration(abs(k), k < 0.0, residual, len(xs))


def manoeuvre(link: Link, frame: LocalFrame, fallback_wind: Wind | None,
              clock, stop: threading.Event, rate_hz: float = 10.0,
              on_event: Callable[[str], None] = print,
              staleness: Staleness | None = None,
              health_grace: float = CompanionSpec.health_grace) -> list[Sample]:
    """Fly :data:`PHASES`, the sail trimmed by the sail law, and return the settled samples.

    ``staleness``: the loop's rule, with the limits the command was given (default: the
    mission defaults), with the loop's doubt (a refused sample, the autopilot's word on its
    position after ``health_grace``); lost telemetry raises :class:`LinkError` after the safe
    command.
    """
    cycles = _Cycles(link, frame, fallback_wind, clock, stop, rate_hz, on_event, staleness,
                     health_grace)
    samples: list[Sample] = []
    for seconds, rudder in PHASES:
        on_event(f"calibrate: rudder {math.degrees(rudder):+.1f} deg for {seconds:g} s")
        for since, age, state, wind, tel in cycles.phase(seconds):
            link.send(rudder, float(sail_opening(state.heading, wind.toward)))
            if since >= SETTLE and age <= 0.5:
                samples.append(Sample(cycles.elapsed, rudder, _scalar(state.speed),
                                      _scalar(yaw_rate_to_heading_rate(tel.yaw_rate_ned))))
    return samples


@dataclass(frozen=True)
class TrimRun:
    """One reach at one ideal angle of attack: the mean speed and apparent wind it made."""
    ideal: float  # [rad] the angle of attack the sheet was trimmed on
    speed: float  # [m/s] mean over the settled part
    apparent: float  # |AWA| [rad] mean there


def trim_runs(link: Link, frame: LocalFrame, fallback_wind: Wind | None, clock,
              stop: threading.Event, effectiveness: float, rate_hz: float = 10.0,
              on_event: Callable[[str], None] = print, staleness: Staleness | None = None,
              health_grace: float = CompanionSpec.health_grace) -> list[TrimRun]:
    """Sail on, holding the heading the boat has (the rudder by eq. 29 with the measured
    ``effectiveness``), trimmed to the apparent wind at each of :data:`TRIMS` in turn for
    :data:`TRIM_S`; the mean speed after :data:`TRIM_SETTLE` of each. As :func:`manoeuvre`
    for stale telemetry."""
    cycles = _Cycles(link, frame, fallback_wind, clock, stop, rate_hz, on_event, staleness,
                     health_grace)
    runs: list[TrimRun] = []
    hold: float | None = None
    for ideal in TRIMS:
        on_event(f"calibrate: sheet at |AWA| - {math.degrees(ideal):.0f} deg for {TRIM_S:g} s")
        speeds: list[float] = []
        angles: list[float] = []
        for since, age, state, wind, _ in cycles.phase(TRIM_S):
            heading = _scalar(state.heading)
            hold = heading if hold is None else hold
            rudder = rudder_angle(-HOLD_GAIN * float(wrap_pi(heading - hold)),
                                  _scalar(state.speed), effectiveness, 0.5)
            awa = float(apparent_wind_angle(heading, _scalar(state.speed), float(wind.speed),
                                            float(wind.toward)))
            link.send(float(rudder), float(apparent_trim(awa, (ideal,))))
            if since >= TRIM_SETTLE and age <= 0.5:
                speeds.append(_scalar(state.speed))
                angles.append(awa)
        if speeds:
            runs.append(TrimRun(ideal, sum(speeds) / len(speeds), sum(angles) / len(angles)))
    return runs


def best_trim(runs: list[TrimRun]) -> TrimRun:
    """The fastest of the trims tried; raises :class:`LinkError` when none made way."""
    moving = [r for r in runs if r.speed > 0.1]
    if not moving:
        raise LinkError("the boat made no way on the trim runs: sail it on a reach with some "
                        "wind and try again")
    return max(moving, key=lambda r: r.speed)


class _Cycles:
    """The manoeuvres' control cycles against the board: the clock, the pilot's hand, the
    loop's staleness rule; each fresh cycle's state and wind."""

    def __init__(self, link: Link, frame: LocalFrame, fallback_wind: Wind | None, clock,
                 stop: threading.Event, rate_hz: float, on_event: Callable[[str], None],
                 staleness: Staleness | None, health_grace: float):
        self.link, self.frame, self.fallback_wind, self.clock, self.stop = (
            link, frame, fallback_wind, clock, stop)
        self.staleness = staleness or Staleness(CompanionSpec.stale_after,
                                                CompanionSpec.release_after, on_event)
        self.health_grace = health_grace
        self.period = 1.0 / rate_hz
        self.t0 = self.t_next = clock.now()
        self.elapsed = 0.0  # [s] since the first cycle, at the last one yielded

    def phase(self, seconds: float) -> Iterator[tuple[float, float, Any, Wind, Any]]:
        """Each fresh cycle of the next ``seconds``: (seconds into the phase, the telemetry's
        age, the boat's state, the wind, the telemetry); a stale one gets the safe command
        (the staleness rule's) and is not yielded."""
        link, clock, staleness = self.link, self.clock, self.staleness
        start = self.t_next
        while self.t_next < start + seconds:
            clock.wait_until(self.t_next, link, self.stop)
            if self.stop.is_set():
                raise Stopped()
            tel = link.telemetry()
            if tel.mode != link.manual_mode:
                raise TakenOver(f"the pilot switched to {tel.mode}: calibration abandoned")
            age = clock.age(tel)
            doubt = doubt_of(tel, clock.since, self.health_grace)
            verdict = staleness.check(age, link, doubt)
            if verdict == "lost":
                if doubt is not None and age <= staleness.stale_after + staleness.release_after:
                    raise LinkError(f"telemetry not trusted during calibration for "
                                    f"{doubt.stale_for:.1f} s ({doubt.why})")
                raise LinkError(f"telemetry lost during calibration ({age:.1f} s old)")
            now = clock.now()
            self.t_next += self.period
            if verdict == "safe":  # no sample from a stale state
                continue
            state = estimate(tel, self.frame, now - clock.sample_time(tel))
            wind = telemetry_wind(tel, self.frame, tel.position_at, 5.0) or self.fallback_wind
            if wind is None:
                raise LinkError("no wind: the autopilot sends no WIND message; pass "
                                "--wind SPEED,FROM_DEG")
            self.elapsed = now - self.t0
            yield now - start, age, state, wind, tel


def _scalar(value: ArrayLike) -> float:
    """One number of the core's array-or-scalar results, as a float."""
    return float(np.asarray(value))
