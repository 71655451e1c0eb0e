"""Who took the boat when the board left the companion's steering mode: the pilot, or the
autopilot by itself (a fence breach, a failsafe), said as what it is.

The board says why it changes mode on its own before (or as) its HEARTBEAT shows the new mode:
ArduPilot sends FENCE_STATUS at once on a new breach (``AC_Fence::record_breach``) and, on
Copter and Plane, AC_Fence's "Circle fence breached" (``print_fence_message``); its failsafes
say "Failsafe" in their STATUSTEXT (Rover: "Failsafe: GCS", "Failsafe: Radio"; PX4:
"Failsafe activated"). What the link holds of them when the mode is seen
(:class:`~companion.link.telemetry.Telemetry`) decides:

* the board's newest FENCE_STATUS says breached, or its newest text says a fence is breached,
  within :data:`RECENT` of the heartbeat: the fence took it;
* its newest text says failsafe within :data:`RECENT`: a failsafe took it;
* else the pilot switched (a mode switch, a ground station): "pilot took over".

>>> from companion.link.telemetry import Telemetry
>>> taken = takeover_of(Telemetry(mode="RTL", heartbeat_at=10.0, fence_breached=True,
...                                board_text="Circle fence breached", board_text_at=9.4))
>>> taken.reason
'the autopilot took the boat in RTL: fence breached (Circle fence breached)'
>>> takeover_of(Telemetry(mode="ACRO", heartbeat_at=10.0)).reason
'pilot took over (mode ACRO)'
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from companion.link.telemetry import Telemetry

__all__ = ["RECENT", "Takeover", "takeover_of"]

RECENT = 5.0  # [s of the link's clock] a text this much older than the heartbeat is another story

Who = Literal["pilot", "fence", "failsafe"]


@dataclass(frozen=True)
class Takeover:
    """Who took the boat, in which mode, and the board's own words (``said``, "" for none)."""

    who: Who
    mode: str
    said: str = ""

    @property
    def reason(self) -> str:
        """The flight's reason: the summary's first line and the exit status's."""
        if self.who == "pilot":
            return f"pilot took over (mode {self.mode})"
        what = "fence breached" if self.who == "fence" else "failsafe"
        return (f"the autopilot took the boat in {self.mode}: {what}"
                + (f" ({self.said})" if self.said else ""))

    @property
    def line(self) -> str:
        """The summary's line of its own."""
        if self.who == "pilot":
            return f"taken by          the pilot (mode {self.mode})"
        what = "a fence breach" if self.who == "fence" else "a failsafe"
        said = f": {self.said}" if self.said else ""
        return f"taken by          the autopilot, on {what} (mode {self.mode}){said}"


def _text_says(tel: Telemetry, *words: str) -> bool:
    text = tel.board_text.lower()
    return (bool(text) and tel.heartbeat_at - tel.board_text_at <= RECENT
            and all(w in text for w in words))


def takeover_of(tel: Telemetry) -> Takeover:
    """Who took the boat, from what the board last said (the module docstring)."""
    fence_said = _text_says(tel, "fence", "breach")
    if tel.fence_breached or fence_said:
        return Takeover("fence", tel.mode, tel.board_text if fence_said else "")
    if _text_says(tel, "failsafe"):
        return Takeover("failsafe", tel.mode, tel.board_text)
    return Takeover("pilot", tel.mode)
