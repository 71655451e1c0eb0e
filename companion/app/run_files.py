"""A live run's records folder, and records that fail safely.

A record that cannot be written (disk full, card removed, read-only) or the record budget
reached never stops the flight: it is said at once and once (what, where, the mission time),
as a WARNING the ground station sees too, the file ends at its last whole batch, and the
summary, always printed on the terminal, says the records are incomplete. The run then exits
with its flight's own code. The streamed records (``run.csv``, the links' ``run.tlog``) reach
:class:`Records` through :class:`companion.link.writer.RecordPolicy`; ``summary.txt`` and
``run.png`` through :meth:`Records.write_summary` and :meth:`Records.plot`.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable
from pathlib import Path

from companion.app.console import say
from companion.app.events import WARNING, Event
from companion.app.loop import FlightResult
from companion.argtypes import InputError
from companion.link.writer import RecordPolicy
from companion.mission import Mission

__all__ = ["MB", "Records", "out_dir"]

MB = 1_000_000  # [bytes]: the budget's megabyte, as disk sizes are sold


def out_dir(out: str | None, mission_name: str) -> Path:
    """The records folder (``--out``, else ``runs/MISSION-TIME``), made and tried now: one
    that cannot be written is refused before anything is sent (exit 2)."""
    path = Path(out) if out else Path("runs") / (
        f"{mission_name}-{time.strftime('%Y%m%d-%H%M%S')}")
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / ".writable"
        probe.touch()
        probe.unlink()
    except OSError as exc:
        raise InputError(f"--out {path}: cannot write the records there ({exc.strerror})") \
            from None
    return path


class Records:
    """The records of one run (or one calibration): what failed, and when.

    :attr:`policy` is the one the run opens its streamed files under; :attr:`t` is the
    mission time of the last row (set by the run), which the warnings give; :attr:`tell`
    says a warning (the ground report's ``event`` once there is one).
    """

    def __init__(self, out: Path | None, max_mb: float = math.inf,
                 tell: Callable[[str], None] = say):
        self.out = out
        self.t: float | None = None  # [s] mission time of the last row; None: not flying yet
        self.tell = tell
        self.incomplete: dict[str, str] = {}  # file name -> why, for the summary
        self.policy = RecordPolicy(self.failed, max_mb * MB, self._budget_reached)

    def when(self) -> str:
        return "before the flight" if self.t is None else f"at t = {self.t:.1f} s"

    def failed(self, path: Path, exc: OSError) -> None:
        """A record that cannot be written: said now (from whichever thread found it)."""
        why = exc.strerror or str(exc)
        when = self.when()
        self.incomplete.setdefault(path.name, f"{why} {when}")
        self.tell(Event(f"records: cannot write {path.name} in {path.parent} {when} ({why}); "
                        "the flight goes on without it", WARNING))

    def _budget_reached(self, max_bytes: float) -> None:
        when = self.when()
        self.incomplete.setdefault("budget", f"the record budget of {max_bytes / MB:g} MB "
                                             f"reached {when}")
        self.tell(Event(f"records: the record budget of {max_bytes / MB:g} MB is reached "
                        f"{when}: recording stops, the flight goes on", WARNING))

    def lines(self) -> list[str]:
        """What the summary says of the records: nothing when they are whole."""
        if not self.incomplete:
            return []
        budget = self.incomplete.get("budget")
        files = [f"{name} ({why})" for name, why in self.incomplete.items() if name != "budget"]
        return [f"records incomplete: {'; '.join(([budget] if budget else []) + files)}"]

    def write_text(self, name: str, text: str) -> bool:
        """A small record written whole now (``summary.txt``); False, said, if it cannot be."""
        assert self.out is not None
        path = self.out / name
        try:
            path.write_text(text, encoding="utf-8")
        except OSError as exc:
            self.failed(path, exc)
            return False
        return True

    def plot(self, mission: Mission) -> bool:
        """``run.png`` drawn from ``run.csv`` (what of it was written); False, said, if it
        cannot be."""
        from companion.app.plot import plot_record

        assert self.out is not None
        png = self.out / "run.png"
        try:  # from the file, a row at a time: a long run's rows are never all in memory
            plot_record(mission, self.out / "run.csv", png,
                        title=f"{mission.name}: companion run")
        except (OSError, ValueError) as exc:  # a record cut short, a disk full
            with contextlib.suppress(OSError):  # no half-drawn picture left behind
                png.unlink(missing_ok=True)
            self.failed(png, exc if isinstance(exc, OSError) else OSError(str(exc)))
            return False
        return True

    def finish(self, mission: Mission, result: FlightResult, plot: bool) -> None:
        """The summary: into ``summary.txt``, then on the terminal whatever could be written,
        with the records' state and the files that hold the run."""
        lines = [f"{mission.name}: {result.reason}"]
        if result.summary is not None:
            lines += result.summary.lines()
        lines += result.trust_lines() + result.timing_lines()
        wrote_summary = self.write_text("summary.txt", "\n".join(lines + self.lines()) + "\n")
        drawn = plot and result.cycles > 0 and self.plot(mission)
        for line in lines + self.lines():
            print(f"  {line}")
        assert self.out is not None
        files = ["run.csv", "run.tlog", *(["summary.txt"] if wrote_summary else []),
                 *(["course.yaml"] if (self.out / "course.yaml").exists() else []),
                 *(["run.png"] if drawn else [])]
        print(f"  records in {self.out}/ ({', '.join(files)})")
