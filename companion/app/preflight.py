"""Before the companion steers: the link alive, the position estimate ready, the board in the
steering mode (checked, set, or waited for from the pilot) and armed; then telemetry fresh at
the new rates. Each refusal is a LinkError that says what to do."""

from __future__ import annotations

import threading
import time
from typing import Protocol

from companion.app.console import say
from companion.app.options import ModePolicy
from companion.link.base import Link, LinkError, Stopped
from companion.link.telemetry import Telemetry

__all__ = ["preflight", "start_fresh"]


class Ages(Protocol):
    """What :func:`start_fresh` needs of a clock: the age of a sample (the loop's clocks)."""

    def age(self, tel: Telemetry) -> float: ...


def preflight(link: Link, arm: bool, timeout: float, lockstep: bool = False,
              mode: ModePolicy = "check", stop: threading.Event | None = None) -> None:
    """Link alive, position estimate ready, steering mode, armed; raises LinkError.

    ``mode``: "check" refuses unless the board is already in the steering mode; "set" switches
    to it; "wait" waits, without limit, for the pilot to switch into it from another mode (a
    companion restarted mid-run never grabs a boat already in MANUAL). A lockstep SITL's clock
    moves only when it is served, so there the waits send sticks-neutral commands (rudder
    centred, sheet tight) to let its estimate settle.
    """
    stop = stop or threading.Event()
    tel = _position_ready(link, timeout, lockstep, stop)
    say(f"position ready: {tel.latitude_deg:.7f}, {tel.longitude_deg:.7f}; mode {tel.mode}, "
        f"{'armed' if tel.armed else 'disarmed'}")
    if mode == "wait":
        _wait_for_pilot(link, stop)
        tel = link.telemetry()
    elif tel.mode != link.manual_mode:
        if mode != "set":
            raise LinkError(f"the vehicle is in {tel.mode}, not {link.manual_mode}: the "
                            f"companion steers only in {link.manual_mode}. Switch to it, or pass "
                            "--set-mode (the companion switches) or --wait-manual (it waits for "
                            "the pilot)")
        link.set_mode(link.manual_mode)
        say(f"mode {link.manual_mode}")
    if not tel.armed:
        if not arm:
            raise LinkError("the vehicle is disarmed: arm it from the radio or ground station, "
                            "or pass --arm")
        link.arm()
        say("armed (sticks neutral first)")


def _position_ready(link: Link, timeout: float, lockstep: bool,
                    stop: threading.Event) -> Telemetry:
    deadline = time.monotonic() + timeout
    while True:
        tel = link.telemetry()
        if tel.position_ready and tel.has_position and not tel.unhealthy:
            return tel
        if stop.is_set():
            raise Stopped()
        if time.monotonic() > deadline:
            why = f": {tel.unhealthy}" if tel.unhealthy else ""
            raise LinkError("the autopilot's position estimate is not ready (no fix or EKF "
                            f"still settling after {timeout:g} s{why}); wait and try again")
        if lockstep:
            link.send(0.0, 0.0)
        time.sleep(0.02)


def _wait_for_pilot(link: Link, stop: threading.Event) -> None:
    manual = link.manual_mode
    say(f"waiting for the pilot to switch into {manual} (now {link.telemetry().mode})")
    seen_other = link.telemetry().mode != manual
    while not stop.is_set():
        current = link.telemetry().mode
        if current != manual:
            seen_other = True
        elif seen_other:
            say(f"the pilot switched to {manual}: the companion takes the boat")
            return
        time.sleep(0.05)
    raise Stopped()


def start_fresh(link: Link, clock: Ages, max_age: float, lockstep: bool,
                timeout: float = 3.0) -> None:
    """Start on telemetry at the new rates, not on a 1 Hz sample from before the request.

    A lockstep SITL's clock stood still through pre-flight and moves only when served, so
    there the wait sends sticks-neutral commands (rudder centred, sheet tight) meanwhile.
    """
    deadline = time.monotonic() + timeout
    while clock.age(link.telemetry()) > max_age and time.monotonic() < deadline:
        if lockstep:
            link.send(0.0, 0.0)
            link.wait_telemetry(link.telemetry().boot_time, 0.05)
        else:
            time.sleep(0.01)
