"""Telemetry on its way into a link's :class:`~companion.link.base.TelemetryBox`, for both links.

Each sample is judged by the link's :class:`~companion.link.plausibility.Vetting` first (a
refused one never reaches the box), the autopilot's word on its position (its health report)
is stamped with the autopilot's own newest time, and the changes gather in :attr:`Intake.pending`
until :meth:`Intake.publish` puts them into the box at once: one snapshot and one wake-up for
the loop, not one per message. Owned by the one thread that receives (the ArduPilot link's
receiving thread, MAVSDK's callback thread).
"""

from __future__ import annotations

from typing import Any

from companion.link.base import TelemetryBox
from companion.link.plausibility import Bounds, Vetting

__all__ = ["Intake"]


class Intake:
    """Vetted telemetry changes, gathered, then published into the box together."""

    def __init__(self, box: TelemetryBox, bounds: Bounds | None = None) -> None:
        self.box = box
        self.vet = Vetting(bounds or Bounds())
        self.pending: dict[str, Any] = {}  # handled, not yet in the box

    def current(self, field: str) -> Any:
        """The newest value of a :class:`~companion.link.telemetry.Telemetry` field: pending,
        else the box's."""
        if field in self.pending:
            return self.pending[field]
        return getattr(self.box.get(), field)

    def trust(self, ok: bool, changes: dict[str, Any]) -> bool:
        """Whether a sample the vetting judged may be used; its changes (a refusal, or the
        good sample that ends one) are kept for the box either way."""
        self.pending.update(changes)
        return ok

    def health(self, source: str, why: str | None) -> None:
        """The autopilot's word on its position from ``source`` (``why`` it is not good, or
        None), stamped with its own newest time."""
        self.pending.update(self.vet.health(source, why, self.current("boot_time")))

    def publish(self) -> None:
        """Into the box at once what has been handled since the last publish."""
        if self.pending:
            changes, self.pending = self.pending, {}
            self.box.update(**changes)
