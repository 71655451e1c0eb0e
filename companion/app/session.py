"""One live command against the board, from its first message to its exit code.

:class:`Session` is the context both ``slalom run`` and ``slalom calibrate`` fly in: SIGINT
and SIGTERM set its ``stop`` (never kill mid-command), the records it opens fail safely
(:class:`companion.app.run_files.Records`), the link it opens is closed on every way out,
and the exceptions of the command become its exit code, one ladder for both:

=====================  =====================================================  ==========
raised                 what happens                                           exit
=====================  =====================================================  ==========
Stopped (a signal)     the stage's stop action; the signal said               0
LinkError              the stage's failure action; one line on stderr          3
InputError, Mission..  one line on stderr (the ground station: a refusal)     2
anything else          the stage's unexpected action; raised on (cli: 4)      -
=====================  =====================================================  ==========

What a failure does to the boat depends on the stage the command is in (:class:`Stage`):
nothing before it commanded anything, the overrides released while it steers, the loop's
hand-back for calibrate's manoeuvre.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass
from types import FrameType, TracebackType
from typing import Any

from companion.app.console import say
from companion.app.exits import EXIT_INPUT, EXIT_LINK, EXIT_OK, Exit
from companion.app.report import GroundReport
from companion.app.run_files import Records
from companion.app.safety import hand_back
from companion.argtypes import InputError
from companion.link.base import Link, LinkError, Stopped, TakenOver
from companion.link.writer import recording
from companion.mission import MissionError

__all__ = ["AFTER", "COMMANDING", "UNTOUCHED", "Session", "Signals", "Stage",
           "hand_back_quietly", "release_quietly"]

Boat = Callable[[Link, BaseException], None]  # what a failure leaves the boat in


def release_quietly(link: Link) -> None:
    """Release every override, whatever the link says: an exit path must not raise."""
    with contextlib.suppress(Exception):
        link.release()


def hand_back_quietly(link: Link, end_mode: str, reason: str = "calibration over") -> None:
    """The loop's hand-back (no mode change if the pilot switched away meanwhile), whatever
    the link raises."""
    with contextlib.suppress(Exception):
        hand_back(link, end_mode, reason, say)


def _leave(link: Link, exc: BaseException) -> None:
    """Nothing sent yet, or handed back already: the board is left as it is."""


def _release(link: Link, exc: BaseException) -> None:
    release_quietly(link)


@dataclass(frozen=True)
class Stage:
    """What a failure in one part of a command does to the boat, and what a stop says."""

    stopped: Boat = _leave  # Stopped: a signal
    failed: Boat = _leave  # LinkError
    unexpected: Boat = _leave  # anything else, and TakenOver: never a mode change
    stopped_says: str | None = None

    @staticmethod
    def handing_back(end_mode: str, what: str) -> Stage:
        """The loop's hand-back on a stop or a link failure (calibrate's manoeuvre)."""
        def stopped(link: Link, exc: BaseException) -> None:
            hand_back_quietly(link, end_mode, f"{what} stopped")

        def failed(link: Link, exc: BaseException) -> None:
            hand_back_quietly(link, end_mode, f"{what} failed: {exc}")

        return Stage(stopped=stopped, failed=failed, unexpected=_release,
                     stopped_says=f"{what} interrupted: handed back")


UNTOUCHED = Stage()  # nothing commanded: a refusal leaves the board exactly as it was
AFTER = Stage()  # handed back (or the pilot has it): nothing more is sent
COMMANDING = Stage(failed=_release, unexpected=_release,
                   stopped_says="stopped before the flight began")


class Signals:
    """SIGINT/SIGTERM set ``stop`` instead of killing the process mid-command."""

    def __init__(self, stop: threading.Event):
        self.stop = stop
        self._old: dict[int, Any] = {}
        self.received: int | None = None
        self._announced = False

    def __enter__(self) -> Signals:
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._old[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        # nothing else: a print here, landing during one of the main flow's, raises
        # "reentrant call"; the main flow says it (announce)
        self.received = self.received or signum
        self.stop.set()

    def announce(self) -> None:
        """Say which signal stopped the run, once, from the main flow."""
        if self.received and not self._announced:
            self._announced = True
            say(f"{signal.Signals(self.received).name}: stopping as asked")

    def __exit__(self, *exc: object) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)


class Session:
    """The signals, the records, the link and the exit ladder of one live command.

    ``with Session("run", records) as session:`` ... then ``session.exit`` is the exit code
    the ladder chose (None: the command ran to its end). :attr:`stage` says what a failure
    does to the boat; the command moves it on as it goes.
    """

    def __init__(self, command: str, records: Records):
        self.command, self.records = command, records
        self.stop = threading.Event()
        self.signals = Signals(self.stop)
        self.stage = UNTOUCHED
        self.exit: Exit | None = None
        self.report: GroundReport | None = None
        self._link: Link | None = None
        self._closing = contextlib.ExitStack()

    def __enter__(self) -> Session:
        self._closing.enter_context(self.signals)  # restored last
        self._closing.enter_context(recording(self.records.policy))
        return self

    def open(self, opener: Callable[[], Link]) -> Link:
        """The link ``opener`` opens, closed on every way out of the session, last."""
        link = opener()
        self._closing.callback(link.close)
        self._link = link
        return link

    def ground_report(self, **kwargs: Any) -> GroundReport:
        """The run's messages to the ground station (the records' warnings among them)."""
        assert self._link is not None
        report = GroundReport(self._link, say, **kwargs)
        self._closing.callback(report.close)  # before the link closes
        self.report, self.records.tell = report, report.event
        return report

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> bool:
        try:
            if exc is None:
                self.signals.announce()
                return False
            return self._ladder(exc)
        finally:
            self.records.tell = say  # the report is closing
            self._closing.close()

    def _ladder(self, exc: BaseException) -> bool:
        """The exit code for ``exc``, the boat left as the stage says; False: raise it on."""
        link = self._link
        if isinstance(exc, Stopped):
            if link is not None:
                self.stage.stopped(link, exc)
            self.signals.announce()
            if self.stage.stopped_says:
                say(self.stage.stopped_says)
            self.exit = EXIT_OK
            return True
        boat = (self.stage.failed if isinstance(exc, LinkError)
                and not isinstance(exc, TakenOver) else self.stage.unexpected)
        if link is not None:
            boat(link, exc)
        if isinstance(exc, LinkError | InputError | MissionError):
            self._refuse(exc)
            self.exit = EXIT_LINK if isinstance(exc, LinkError) else EXIT_INPUT
            return True
        return False

    def _refuse(self, exc: Exception) -> None:
        print(f"slalom {self.command}: {exc}", file=sys.stderr)
        if self.report is not None:
            self.report.refusal(str(exc))
