"""``slalom calibrate``: the manoeuvre of :mod:`companion.app.calibrate` flown in a session
of its own against the board, and the mission lines it prints."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from companion.app.calibrate import Calibration, fit_rudder, manoeuvre, trim_runs
from companion.app.clock import LockstepClock, WallClock
from companion.app.connect import open_link, signing_key
from companion.app.console import say
from companion.app.exits import EXIT_OK
from companion.app.loop import LoopSettings
from companion.app.options import CalibrateOptions
from companion.app.preflight import preflight, start_fresh
from companion.app.run_files import Records
from companion.app.session import AFTER, Session, Stage, hand_back_quietly
from companion.core.frames import Wind
from companion.core.geo import DEFAULT_ORIGIN, LocalFrame
from companion.link.actuators import PwmMap
from companion.link.base import Link
from companion.mission import CompanionSpec

__all__ = ["cmd_calibrate"]


@dataclass(frozen=True)
class _CalibrationMission:
    """What open_link needs of a mission when there is none: the companion defaults."""

    companion: CompanionSpec = field(default_factory=CompanionSpec)


def cmd_calibrate(options: CalibrateOptions) -> int:
    """``slalom calibrate``: the manoeuvre sailed, the mission lines printed; the exit code."""
    key = signing_key(options.link.signing_key)
    mission = _CalibrationMission()
    settings = _settings(options, mission.companion)
    tlog = options.tlog
    with Session("calibrate", Records(None)) as session:  # a .tlog that fails: said
        link = session.open(lambda: open_link(options.link, mission, tlog, key))
        lo = options.link
        preflight(link, lo.arm, lo.timeout, lo.lockstep, lo.mode_policy, session.stop)
        session.stage = Stage.handing_back(settings.end_mode, "calibration")
        cal = _measure(options, link, settings, session)
        session.stage = AFTER
        hand_back_quietly(link, settings.end_mode)
    if session.exit is not None:
        return session.exit
    _print(cal, getattr(link, "pwm", None) if options.link.autopilot != "px4" else None)
    return EXIT_OK


def _settings(options: CalibrateOptions, spec: CompanionSpec) -> LoopSettings:
    """The limits and end mode a mission would give, by default."""
    return LoopSettings(stale_after=options.stale_after or spec.stale_after,
                        release_after=options.release_after or spec.release_after,
                        end_mode=options.link.end_mode or spec.end_mode,
                        health_grace=spec.health_grace)


def _measure(options: CalibrateOptions, link: Link, settings: LoopSettings,
             session: Session) -> Calibration:
    """The manoeuvre flown, and the fit of its samples."""
    origin = options.origin or DEFAULT_ORIGIN  # the fit needs no absolute position
    wind = Wind.from_compass(options.wind[0], options.wind[1], origin.x1_bearing_deg) \
        if options.wind else None
    lo = options.link
    link.request_rates(10.0)
    clock = (LockstepClock(link, patience=settings.stale_after) if lo.lockstep
             else WallClock(lo.speedup))
    start_fresh(link, clock, settings.stale_after / 2, lo.lockstep)
    frame = LocalFrame(origin)
    samples = manoeuvre(link, frame, wind, clock, session.stop, on_event=say,
                        staleness=settings.staleness(say), health_grace=settings.health_grace)
    cal = fit_rudder(samples)
    # the heading held on the trim runs with the rudder just measured, its sign included
    signed = -cal.effectiveness if cal.reversed else cal.effectiveness
    runs = trim_runs(link, frame, wind, clock, session.stop, signed, on_event=say,
                     staleness=settings.staleness(say), health_grace=settings.health_grace)
    return cal.with_trim(runs)


def _print(cal: Calibration, pwm: PwmMap | None) -> None:
    print(f"rudder effectiveness {cal.effectiveness:.3f} rad/m "
          f"({cal.samples} samples, fit residual {cal.residual:.3f} rad/s)"
          f"{'; the rudder is REVERSED' if cal.reversed else ''}")
    if cal.trim is not None:
        t = cal.trim
        print(f"sail ideal angle of attack {math.degrees(t.ideal):.0f} deg: the fastest trim "
              f"on this reach, {t.speed:.2f} m/s (apparent wind {math.degrees(t.apparent):.0f}"
              " deg off the bow)")
    print("paste into the mission:")
    for line in cal.mission_lines(pwm):
        print(f"  {line}")

