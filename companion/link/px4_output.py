"""How the rudder and sail reach PX4: the contract of the PX4 link's two outputs.

:class:`~companion.link.px4_offboard.OffboardOutput` (``--px4-output offboard``, PX4 v1.13:
Offboard setpoints that PX4 times out) and :class:`~companion.link.px4_actuator.ActuatorOutput`
(``--px4-output actuator``, PX4 v1.14 and later: DO_SET_ACTUATOR in MANUAL, never timed out)
both are a :class:`Px4Output`, made by a :class:`Px4OutputKind` from MAVSDK's MavlinkDirect.
Values are normalised, -1..1 each: the rudder (positive turns clockwise), the sail (-1 tight
.. +1 eased).
"""

from __future__ import annotations

from collections.abc import Callable
from contextlib import AbstractContextManager
from typing import Any, Protocol

from companion.core.law import SAFE_RUDDER, SAFE_SAIL
from companion.link.actuators import normalized_rudder, normalized_sail

__all__ = ["SAFE", "Px4Output", "Px4OutputKind"]

# the law's safe command (rudder centred, sail fully eased) as the outputs' values
SAFE = (normalized_rudder(SAFE_RUDDER), 2.0 * normalized_sail(SAFE_SAIL) - 1.0)


class Px4Output(Protocol):
    """One way of putting the rudder and sail on PX4's outputs, and the mode it steers in."""

    @property
    def name(self) -> str:
        """--px4-output's value."""

    @property
    def steering_mode(self) -> str:
        """The one mode the companion steers in."""

    @property
    def main_mode(self) -> int:
        """That mode's PX4 main mode (:mod:`companion.link.px4_modes`)."""

    @property
    def released(self) -> str:
        """What the hand-back leaves, as the run says it."""

    @property
    def note(self) -> str | None:
        """A warning said when the link opens, or None."""

    def send(self, rudder: float, sail: float) -> None:
        """The values, now; LinkError if the output cannot deliver them."""

    def release(self, steering: Callable[[], bool]) -> None:
        """Leave the outputs safe, as the hand-back does; ``steering()``: whether the board is
        still in :attr:`steering_mode` (then the end-mode switch follows)."""

    def lead(self) -> None:
        """What PX4 needs before the switch to :attr:`steering_mode` or arming in it."""

    def stop(self) -> None:
        """Out of the steering mode (or refused it): nothing left running."""

    def refused(self, text: str) -> str:
        """A refusal to switch or arm, with this output's advice."""

    def alive(self) -> None:
        """The companion called the link."""

    def busy(self) -> AbstractContextManager[Any]:
        """Around a call into the link that may block: the companion is alive throughout."""

    def close(self) -> bool:
        """Nothing more is sent; whether nothing is left in flight in MAVSDK (it may then
        be destroyed)."""


class Px4OutputKind(Protocol):
    """An output's class: its constants, and how it is made."""

    @property
    def steering_mode(self) -> str: ...

    @property
    def released(self) -> str: ...

    def __call__(self, direct: Any, target_system: int, clock: Callable[[], float],
                 log: Callable[[str], None]) -> Px4Output: ...
