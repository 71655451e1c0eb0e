"""Files written off the control loop: one background thread for every open record.

A producer's :meth:`QueuedFile.put` only appends to a queue (no lock, no formatting, no
system call), so the receive thread and the control loop pay next to nothing per message or
per row. The writer thread wakes every :data:`PERIOD` seconds while a file is open (never
while none is), turns each file's queued items into bytes with the file's ``render`` and
writes and flushes them in one go. :meth:`QueuedFile.close` writes whatever is still queued
before closing, so a run stopped by SIGTERM or Ctrl-C (the app closes its files on both)
keeps everything; a process killed outright loses at most the last :data:`PERIOD`. Files
left open when the interpreter exits are closed the same way (atexit).
"""

from __future__ import annotations

import atexit
import threading
from collections import deque
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

__all__ = ["PERIOD", "QueuedFile"]

PERIOD = 0.5  # [s] between the writer's batches


class _Writer:
    """The one thread, and the files it serves."""

    def __init__(self) -> None:
        self._files: set[QueuedFile] = set()
        self._cond = threading.Condition()
        self._thread: threading.Thread | None = None

    def add(self, file: QueuedFile) -> None:
        with self._cond:
            self._files.add(file)
            if self._thread is None or not self._thread.is_alive():
                self._thread = threading.Thread(target=self._run, name="record-writer",
                                                daemon=True)
                self._thread.start()
            self._cond.notify_all()

    def remove(self, file: QueuedFile) -> None:
        with self._cond:
            self._files.discard(file)

    def open_files(self) -> list[QueuedFile]:
        with self._cond:
            return list(self._files)

    def _run(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._files)  # idle without waking
                self._cond.wait(PERIOD)
                files = list(self._files)
            for file in files:
                file.flush()


_WRITER = _Writer()


@atexit.register
def _close_all() -> None:
    for file in _WRITER.open_files():
        file.close(raise_error=False)


class QueuedFile:
    """A file the background writer fills with ``render(items)``, batch by batch.

    ``header`` is written at once, before the first item. Items must not change after
    :meth:`put`. A failed write (disk full), or any exception from ``render``, is kept in
    :attr:`error`, stops further writes to this file (never the other files') and is raised
    by :meth:`close`.
    """

    def __init__(self, path: str | Path, render: Callable[[Sequence[Any]], bytes | str],
                 text: bool = False, header: bytes | str = b""):
        if text:
            self._file = open(path, "w", newline="", encoding="utf-8")  # noqa: SIM115 - close()
        else:
            self._file = open(path, "wb")  # noqa: SIM115 - closed by close()
        if header:
            try:
                self._file.write(header)
                self._file.flush()
            except BaseException:
                self._file.close()  # not left open behind a failed header (disk full)
                raise
        self._render = render
        self._queue: deque = deque()
        self._lock = threading.Lock()  # the writer's batch against close()'s last one
        self.closed = False
        self.error: OSError | None = None
        _WRITER.add(self)

    def put(self, item: Any) -> None:
        """Queue one item (thread-safe: deque.append is atomic); ignored once closed."""
        if not self.closed:
            self._queue.append(item)

    def flush(self) -> None:
        """Write everything queued now (the writer thread does this every PERIOD)."""
        with self._lock:
            queue = self._queue
            if self._file.closed or not queue:
                return
            batch = [queue.popleft() for _ in range(len(queue))]
            if self.error is not None:
                return
            try:
                self._file.write(self._render(batch))
                self._file.flush()
            except Exception as exc:  # a render's bug must not kill the thread
                # that serves every other open file: kept, raised by close()
                self.error = exc if isinstance(exc, OSError) else OSError(
                    f"{type(exc).__name__}: {exc}")

    def close(self, raise_error: bool = True) -> None:
        """Write what is queued, close the file; raise a write that failed on the way."""
        self.closed = True
        _WRITER.remove(self)
        self.flush()
        with self._lock:
            if not self._file.closed:
                try:
                    self._file.close()
                except OSError as exc:
                    self.error = self.error or exc
        if raise_error and self.error is not None:
            raise self.error
