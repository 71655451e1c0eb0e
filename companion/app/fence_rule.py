"""The live loop's fence rule (issue 22, item 5): between the staleness rule and steering.

The judgement is pure (:func:`companion.core.fence_guard.guard_step`, the simulator's too);
this module carries its :class:`~companion.core.fence_guard.Guard` from cycle to cycle and
says what it does, once each time it changes, as STATUSTEXT WARNING: turning away from a fence
line, back to the course, handing back. The cycle (:mod:`companion.app.loop`) steers on the
command it gives, or hands back (:func:`companion.app.safety.hand_back`: rudder centred,
sail eased, the autopilot in charge) for the reason it gives.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from companion.app.events import NOTICE, WARNING, Event
from companion.core.fence import Fence
from companion.core.fence_guard import QUIET, away_command, rule_step, tack_off
from companion.core.frames import Wind, heading_to_compass
from companion.core.guidance import TackingParams, TackState
from companion.core.law import BoatState, Command, ControlGains

__all__ = ["FenceRule"]


class FenceRule:
    """The rule for one flight: :meth:`check` each steered cycle."""

    def __init__(self, fence: Fence, gains: ControlGains, params: TackingParams | None,
                 x1_bearing_deg: float, on_event: Callable[[str], None] = print):
        self.fence, self.gains, self.params = fence, gains, params
        self.bearing, self._on_event = x1_bearing_deg, on_event
        self.guard = QUIET
        self.turns = 0  # times it turned the boat away from a fence line

    def check(self, state: BoatState, wind: Wind, now: float
              ) -> tuple[Command | None, str]:
        """The command that steers away (None: steer the course) and, when the boat must be
        handed back, why ("" otherwise)."""
        if not self.fence:
            return None, ""
        verdict, change = rule_step(self.fence, self.params, state, wind, self.guard, now)
        self.guard = verdict.guard
        zone = verdict.zone.label if verdict.zone is not None else "the fence"
        if change == "hand_back":
            return None, (f"fence: {verdict.clearance:.1f} m from {zone}, within its "
                          f"{self.fence.margin:g} m margin for {now - verdict.guard.since:.1f} "
                          "s")
        if change == "back":
            self._on_event(Event(f"clear of the fence at t = {now:.1f} s "
                                 f"({verdict.clearance:.1f} m from {zone}): back to the "
                                 "course", NOTICE))
        if verdict.action == "course":
            return None, ""
        if change == "turned":
            self.turns += 1
            compass = float(heading_to_compass(verdict.target, self.bearing))
            self._on_event(Event(f"fence at t = {now:.1f} s: {verdict.clearance:.1f} m from "
                                 f"{zone} (margin {self.fence.margin:g} m): turning away, "
                                 f"heading {math.degrees(compass):.0f} deg", WARNING))
        return away_command(self.gains, self.params, state, wind, verdict.target), ""

    def tack(self, state: BoatState, wind: Wind, ts: TackState) -> TackState:
        """The beating (and running) corridor clipped to the fence
        (:func:`companion.core.fence_guard.tack_off`): the tack state the guidance goes on
        from."""
        if not self.fence or self.params is None:
            return ts
        return tack_off(self.fence, state, wind, ts, self.params.close_hauled,
                        self.params.run_angle)
