"""``slalom calibrate``: measure the boat's rudder effectiveness and sign on the water.

Boats differ: ArduPilot's own sailboat SITL turns about five times faster per metre sailed
than the paper's rho2 = 0.2 rad/m, and eq. 29 divides by that number, so a boat flown with the
wrong one oscillates (effectiveness over-estimated: too little rudder) or lags and cuts
corners (under-estimated: the rudder saturates). The manoeuvre, in the steering mode: sail
straight to build speed, a rudder step to starboard, straight, a step to port, straight. The
fit is least squares through the origin of the model of eq. 20,

    thetadot = -k v sin(2 u1)        k [rad/m], the rudder effectiveness,

on the samples taken once the yaw rate has settled after each step. A negative k means the
rudder channel is reversed.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from companion.app.safety import Staleness, doubt_of
from companion.core.frames import Wind, yaw_rate_to_heading_rate
from companion.core.geo import LocalFrame
from companion.core.law import RUDDER_MAX, sail_opening
from companion.link.actuators import PwmMap
from companion.link.base import Link, LinkError, Stopped, TakenOver
from companion.link.telemetry import estimate, telemetry_wind
from companion.mission import CompanionSpec

__all__ = ["Calibration", "Sample", "fit_rudder", "manoeuvre"]

STEP = 0.25 * RUDDER_MAX  # [rad]: a quarter rudder, so the turn stays short
PHASES = (  # (seconds of mission time, rudder angle)
    (6.0, 0.0), (2.5, STEP), (2.0, 0.0), (2.5, -STEP), (2.0, 0.0))
SETTLE = 0.8  # [s] after each step before samples count (yaw lag, rudder travel)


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

    def mission_lines(self, pwm: PwmMap | None) -> list[str]:
        """The lines to paste into the mission. ``pwm``: the board's map (ArduPilot), whose
        rudder channel a reversed rudder is given again whole, its range and dead zone as
        read from the board, since a mission's ``companion.rudder`` replaces what the board
        says; None (PX4, which steers through its own outputs and reads no
        ``companion.rudder``): the reversal is PX4's to make (:data:`PX4_REVERSE`)."""
        lines = ["controller:",
                 f"  rudder_effectiveness: {self.effectiveness:.3f}   # measured by slalom "
                 "calibrate [rad/m]"]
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
    staleness = staleness or Staleness(CompanionSpec.stale_after, CompanionSpec.release_after,
                                       on_event)
    samples: list[Sample] = []
    period = 1.0 / rate_hz
    t0 = clock.now()
    t_next = t0
    for seconds, rudder in PHASES:
        on_event(f"calibrate: rudder {math.degrees(rudder):+.1f} deg for {seconds:g} s")
        start = t_next
        while t_next < start + seconds:
            clock.wait_until(t_next, link, stop)
            if stop.is_set():
                raise Stopped()
            tel = link.telemetry()
            if tel.mode != link.manual_mode:
                raise TakenOver(f"the pilot switched to {tel.mode}: calibration abandoned")
            age = clock.age(tel)
            doubt = doubt_of(tel, clock.since, health_grace)
            verdict = staleness.check(age, link, doubt)
            if verdict == "lost":
                if doubt is not None and age <= staleness.stale_after + staleness.release_after:
                    raise LinkError(f"telemetry not trusted during calibration for "
                                    f"{doubt.stale_for:.1f} s ({doubt.why})")
                raise LinkError(f"telemetry lost during calibration ({age:.1f} s old)")
            now = clock.now()
            t_next += period
            if verdict == "safe":  # no sample from a stale state
                continue
            state = estimate(tel, frame, now - clock.sample_time(tel))
            wind = telemetry_wind(tel, frame, tel.position_at, 5.0) or fallback_wind
            if wind is None:
                raise LinkError("no wind: the autopilot sends no WIND message; pass "
                                "--wind SPEED,FROM_DEG")
            link.send(rudder, float(sail_opening(state.heading, wind.toward)))
            if now - start >= SETTLE and age <= 0.5:
                samples.append(Sample(now - t0, rudder, _scalar(state.speed),
                                      _scalar(yaw_rate_to_heading_rate(tel.yaw_rate_ned))))
    return samples


def _scalar(value: ArrayLike) -> float:
    """One number of the core's array-or-scalar results, as a float."""
    return float(np.asarray(value))
