"""What the companion says as it flies: an event's text and the MAV_SEVERITY it goes to the
ground station with.

Its own module because every part of the live run speaks: the cycle (:mod:`companion.app.loop`),
its safety rules (:mod:`companion.app.safety`), the records (:mod:`companion.app.run_files`)
and the ground report (:mod:`companion.app.report`), which sends each event at its severity.
"""

from __future__ import annotations

__all__ = ["INFO", "NOTICE", "WARNING", "Event"]

# How a ground station is to get an event (MAV_SEVERITY), None: the terminal and log only
INFO, NOTICE, WARNING = 6, 5, 4


class Event(str):
    """An event of the loop: its text (it prints and compares as the text, so ``print`` or a
    list's ``append`` take it as one), and ``severity``, the MAV_SEVERITY a ground station
    gets it with (None: not sent).

    >>> e = Event("gate 1/6 passed at t = 3.0 s", INFO)
    >>> e == "gate 1/6 passed at t = 3.0 s", e.severity
    (True, 6)
    """

    severity: int | None

    def __new__(cls, text: str, severity: int | None = None) -> Event:
        event = super().__new__(cls, text)
        event.severity = severity
        return event
