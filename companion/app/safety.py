"""The live loop's safety rules: when it stops commanding, steers safe (rudder centred, sail
eased) or releases the boat and hands it back to the autopilot.

Its own module, apart from the cycle that applies them (:mod:`companion.app.loop`), so that each
rule can be read, tested and added to on its own, and ``slalom calibrate`` applies the same
staleness rule as the loop. The rules, in the order the cycle applies them:

1. the board left the steering mode (the pilot switched, or the autopilot took the boat by
   itself: a fence breach, a failsafe, said as such: :mod:`companion.app.takeover`) -> one
   release, nothing more sent (:func:`yield_to_pilot`);
2. telemetry older than ``stale_after`` -> rudder centred, sail eased; older than
   ``stale_after + release_after`` -> release every override and hand back
   (:class:`Staleness`, :func:`stale_stage`); so too an autopilot HEARTBEAT older than that
   (wall seconds, at least :data:`HEARTBEAT_LOST`) while positions still come: the mode seen is
   stale, a takeover would go unseen (:func:`heartbeat_lost`). Telemetry that is recent but
   not to be trusted counts as stale too (a :class:`Doubt`, :func:`doubt_of`): at once when the
   link refused its newest position or heading (implausible: see
   :mod:`companion.link.plausibility`), after ``health_grace`` when the autopilot says its own
   position is not good (EKF status, GPS fix); released ``release_after`` later.

Handing back (:func:`hand_back`) is the end of every run that did not end in rule 1: release
every override, then the end mode, unless the pilot has switched meanwhile.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

from companion.app.events import NOTICE, WARNING, Event
from companion.app.takeover import Takeover, takeover_of
from companion.link.base import Actuation, Link, LinkError
from companion.link.telemetry import Telemetry

__all__ = ["HEARTBEAT_LOST", "STALE_HEALTH", "STALE_OLD", "STALE_REFUSED", "Doubt", "Staleness",
           "doubt_of", "hand_back", "heartbeat_lost", "stale_stage", "yield_to_pilot"]

# [s] wall: the autopilot's HEARTBEAT (1 Hz from ArduPilot and PX4, on the wall clock even in
# a sped-up SITL) older than this, or than stale_after + release_after if longer, is lost:
# the mode the loop sees is then stale and a takeover would go unseen
HEARTBEAT_LOST = 3.0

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



def yield_to_pilot(link: Link, tel: Telemetry, on_event: Callable[[str], None]) -> Takeover:
    """Rule 1: the board left the steering mode (the pilot switched, or the autopilot took the
    boat by itself: :mod:`companion.app.takeover`): one release, nothing after it. Who took it
    is returned for the run's summary."""
    # one release gives the pilot the sticks now, not RC_OVERRIDE_TIME later; no command
    # follows it, and no mode change: the pilot, or the board, chose one
    taken = takeover_of(tel)
    with contextlib.suppress(LinkError, OSError):
        link.release()
    on_event(Event(f"{taken.reason}: {link.released}; the companion stops commanding",
                   WARNING))
    return taken


def stale_stage(rule: Staleness, link: Link, age: float, doubt: Doubt | None = None
                ) -> tuple[Literal["fresh", "safe", "over"], str]:
    """Rule 2 for one cycle, and why it hands back: "fresh": steer; "safe": the safe command
    went out; "over": hand back, for the reason given ("" unless over). A link that fails to
    take the safe command is over too: the board then holds a command nobody renews."""
    try:
        verdict = rule.check(age, link, doubt)
    except LinkError as exc:
        return "over", f"link failed: {exc}"
    if verdict == "lost":
        if doubt is not None and age <= rule.stale_after + rule.release_after:
            return "over", f"telemetry not trusted for {doubt.stale_for:.1f} s ({doubt.why})"
        return "over", f"telemetry lost ({age:.1f} s old)"
    return verdict, ""


def heartbeat_lost(rule: Staleness, link: Link, silent: float) -> str | None:
    """Rule 2 for the HEARTBEAT: ``silent`` wall seconds without one, longer than the release
    limit (at least :data:`HEARTBEAT_LOST`): the safe command, and the reason to hand back;
    None while the heartbeat still comes. Positions alone do not show a mode change."""
    if silent <= max(rule.stale_after + rule.release_after, HEARTBEAT_LOST):
        return None
    if not rule.stale:  # as for lost telemetry: the board gets the safe command
        with contextlib.suppress(LinkError, OSError):
            link.send_safe()
    return f"autopilot heartbeat lost ({silent:.1f} s since the last): its mode is unknown"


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
