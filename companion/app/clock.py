"""The clocks the live loop runs on: mission time, the ages of the link's samples, and the wait
for the next cycle.

Apart from the cycle (:mod:`companion.app.loop`) because the same clocks run ``slalom
calibrate`` and the preflight's first sample, and because the time a mission runs on is a
choice of the run, not of the rules: :class:`WallClock` (monotonic, optionally scaled for a
faster-than-real-time SITL) or :class:`LockstepClock` (the autopilot's own time, for a lockstep
SITL whose time advances only as it is served). Ages always stay on the link's monotonic clock,
so a peer that stops answering is stale whatever clock runs the mission.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Protocol

from companion.link.base import Link
from companion.link.telemetry import Telemetry

__all__ = ["PHASE_SLACK", "RESEND_S", "STOP_POLL", "Clock", "LockstepClock", "WallClock"]

# [s] wall: how often a wait on the telemetry looks at the stop request (a signal does not
# end it); longer than a 10 Hz period, so that a wait for the next state is one wait, one wake-up
STOP_POLL = 0.25
# of a period: how much sooner than expected telemetry at the loop's rate may arrive once the
# wall clock's grid has moved into phase with it (WallClock.align); telemetry up to this much
# faster than the loop is then followed at its own rate
PHASE_SLACK = 0.1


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
