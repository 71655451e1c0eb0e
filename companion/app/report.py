"""What the ground station sees of a run: the course watched in QGroundControl, Mission
Planner or MAVProxy, through the autopilot (README, "Watching the course").

* **STATUSTEXT** at the severity each event of the loop carries (:class:`Event`): each gate
  passed (INFO, as ArduPilot's own "Reached waypoint"), the hand-back at the end or on a stop
  (NOTICE; WARNING when telemetry, the heartbeat or the link was lost), telemetry trusted
  again and the autopilot's position good again (NOTICE), the pilot taking over, stale,
  refused or doubted telemetry and the autopilot's word that its position is bad (WARNING),
  and each refusal to fly (ERROR), prefixed ``slalom:``; a text longer than 50 characters
  goes as MAVLink 2 chunks. The tacking and wind lines stay in the terminal and the log
  only.
* **NAMED_VALUE_FLOAT** ``xtrack`` (the cross-track error, metres from the path) and
  ``nextgate`` (the next gate's number, 1 for the first; 0 once the last is behind) every
  ``period`` seconds of mission time (1 s: 1 Hz on the water), from the loop's record rows.

The loop hands them over through ``on_event`` and ``on_row`` and never waits: a thread of
this module's own sends them through the link from a small queue, and what does not fit
(a link that blocks) is dropped and counted, never queued without bound.
"""

from __future__ import annotations

import contextlib
import math
import numbers
import queue
import threading
from collections.abc import Callable, Mapping
from typing import Any, Literal

from companion.app.events import INFO, NOTICE, WARNING, Event
from companion.app.records import CrossTrack
from companion.link.base import Link

__all__ = ["NEXT_GATE", "PREFIX", "REPORT_PERIOD_S", "XTRACK", "GroundReport",
           "severity_of"]

REPORT_PERIOD_S = 1.0  # [s] of mission time between two NAMED_VALUE_FLOAT pairs
XTRACK, NEXT_GATE = "xtrack", "nextgate"  # NAMED_VALUE_FLOAT names (10 characters at most)
PREFIX = "slalom: "
ERROR = 3  # MAV_SEVERITY; INFO, NOTICE and WARNING: the loop's (its events carry theirs)
QUEUE_SIZE = 64
# where a live row's cross-track distance is to be measured from: (x1, x2, next gate), or None
_Place = tuple[float, float, int] | None
# what the sending thread is given: a STATUSTEXT (text, severity), a period's NAMED_VALUE_FLOATs
# together, one wake-up of the thread (``nextgate``'s value, ``xtrack``'s or NaN, and where to
# measure it from when the row came without it: Newton on the foot point, off the loop), or
# None: stop
_Message = (tuple[Literal["status"], str, int]
            | tuple[Literal["values"], float, float, _Place] | None)


def severity_of(text: str, released: str) -> int | None:
    """The MAV_SEVERITY an event of the loop goes to the ground station with; None: not sent.
    The loop's events carry their own (:class:`companion.app.events.Event`): this guess from the
    text is for plain text only.

    >>> released = "overrides released"
    >>> severity_of("gate 2/6 passed at t = 31.2 s", released)
    6
    >>> severity_of("mission complete: overrides released", released)
    5
    >>> severity_of("pilot took over (mode HOLD): overrides released; the companion stops "
    ...             "commanding", released)
    4
    >>> severity_of("tack at t = 40.1 s: onto port tack", released) is None
    True
    """
    if text.startswith("gate ") and " passed" in text:
        return INFO
    if text.startswith(("pilot took over", "the autopilot took", "telemetry ",
                        "hand-back incomplete")):
        return WARNING
    if text.endswith(released) or text.startswith("switched to "):
        return NOTICE
    return None


class GroundReport:
    """The run's messages for the ground station, sent by a thread of their own.

    ``say`` prints an event where the companion's own lines go (the terminal, the journal);
    :meth:`event` does that and sends what a ground station shows; :meth:`row` takes the
    loop's record rows and sends ``xtrack`` and ``nextgate`` every ``period`` s.
    """

    def __init__(self, link: Link, say: Callable[[str], None] = print,
                 period: float = REPORT_PERIOD_S, gates: int | None = None,
                 cross_track: CrossTrack | None = None):
        self.link, self.say, self.period = link, say, period
        self.gates = gates  # how many: ``nextgate`` is 0 once the last is behind
        self.cross_track = cross_track  # the mission field's, for a row without the distance
        self.dropped = 0  # messages that did not fit in the queue
        self.failed = 0  # messages the link could not send
        self._next_at: float | None = None
        self._queue: queue.Queue[_Message] = queue.Queue(maxsize=QUEUE_SIZE)
        self._thread = threading.Thread(target=self._send_all, name="ground-report",
                                        daemon=True)
        self._thread.start()

    # --- what the loop and the run call (never blocking) ---------------------------------
    def event(self, text: str) -> None:
        """An event of the loop: said, and sent as STATUSTEXT if a ground station shows it."""
        self.say(text)
        severity = (text.severity if isinstance(text, Event)  # the loop's word on it
                    else severity_of(text, self.link.released))
        if severity is not None:
            self._put(("status", PREFIX + text, severity))

    def refusal(self, text: str) -> None:
        """The run refused to fly (or stopped on a link problem): STATUSTEXT ERROR."""
        self._put(("status", f"{PREFIX}refused: {text}", ERROR))

    def row(self, row: Mapping[str, object]) -> None:
        """A record row of the loop (:class:`companion.app.loop.Row`, or a record's row):
        ``xtrack`` and ``nextgate`` once per ``period``."""
        t = _number(row["t_s"])
        if self._next_at is not None and t < self._next_at:
            return
        self._next_at = t + self.period
        next_gate = int(_number(row["next_gate"]))  # 0-based; the count once all are passed
        done = self.gates is not None and next_gate >= self.gates
        xtrack, place = _number(row.get("cross_track_m")), None
        if row.get("cross_track_m") is None:  # the live loop's: worked out by the thread
            x1, x2 = _number(row.get("x1_m")), _number(row.get("x2_m"))
            if self.cross_track is not None and math.isfinite(x1) and math.isfinite(x2):
                place = (x1, x2, next_gate)
        self._put(("values", 0.0 if done else float(next_gate + 1), xtrack, place))

    def close(self, timeout: float = 2.0) -> None:
        """Send what is queued (for at most ``timeout`` seconds), then stop."""
        with contextlib.suppress(queue.Full):
            self._queue.put(None, timeout=timeout)
        self._thread.join(timeout)
        if self.dropped or self.failed:
            self.say(f"ground station messages: {self.dropped} dropped (the link was busy), "
                     f"{self.failed} not sent")

    # --- the sending thread -------------------------------------------------------------
    def _put(self, item: _Message) -> None:
        try:
            self._queue.put_nowait(item)
        except queue.Full:  # counted as messages: a period's values are one item
            if item is not None and item[0] == "values":
                self.dropped += 2 if math.isfinite(item[2]) or item[3] is not None else 1
            else:
                self.dropped += 1

    def _send_all(self) -> None:
        while (item := self._queue.get()) is not None:
            if item[0] == "status":
                self._send(self.link.status, item[1], item[2])
                continue
            _, gate, xtrack, place = item
            if place is not None and self.cross_track is not None:
                try:
                    xtrack = float(self.cross_track(*place))
                except Exception:  # this thread sends the run's warnings too: never lose it
                    self.failed += 1
            if math.isfinite(xtrack):  # a stale cycle's row has no state: no distance to show
                self._send(self.link.named_value, XTRACK, xtrack)
            self._send(self.link.named_value, NEXT_GATE, gate)

    def _send(self, send: Callable[[str, Any], None], *args: Any) -> None:
        try:
            send(*args)
        except Exception:  # a link gone: the run itself notices and says so
            self.failed += 1


def _number(value: object) -> float:
    """A row's value as a float; NaN where it has none (blank, None or missing)."""
    if type(value) is float:  # the usual case, once a cycle: no ABC check
        return value
    return float(value) if isinstance(value, numbers.Real) else math.nan
