"""Files written off the control loop: one background thread for every open record.

A producer's :meth:`QueuedFile.put` only appends to a queue (no lock, no formatting, no
system call), so the receive thread and the control loop pay next to nothing per message or
per row. The writer thread wakes every :data:`PERIOD` seconds while a file is open (never
while none is), turns each file's queued items into bytes with the file's ``render`` and
writes and flushes them in one go. :meth:`QueuedFile.close` writes whatever is still queued
before closing, so a run stopped by SIGTERM or Ctrl-C (the app closes its files on both)
keeps everything; a process killed outright loses at most the last :data:`PERIOD`. Files
left open when the interpreter exits are closed the same way (atexit).

A file opened while a :class:`RecordPolicy` is active (:func:`recording`) fails safely: a
write that fails (disk full, card removed, read-only) is handed to the policy once, the file
is cut back to its last whole batch and written no more, and nothing is raised, so the run
that writes it goes on. The policy's byte budget, shared by all its files, stops them all
once reached (said once). Without a policy a failed write is raised by :meth:`close`.
"""

from __future__ import annotations

import atexit
import contextlib
import errno
import io
import math
import os
import threading
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

__all__ = ["PERIOD", "QueuedFile", "RecordPolicy", "recording"]

# [s] between the writer's batches: a failed write (a full card) is found, and said, this
# late at most, and a process killed outright loses at most this. A second would save a
# wake-up of this thread a second, but a fast SITL's batches would then be twice as big, and
# a full card would lose a whole batch of them (tests/test_records_fail_safely.py)
PERIOD = 0.5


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


class RecordPolicy:
    """What the files opened under it (:func:`recording`) do when they cannot be written, and
    how many bytes they may write between them.

    ``on_failure(path, error)`` is called once per file, from the thread that found the
    failure (the writer's, or the closer's); ``on_budget(max_bytes)`` once, when a batch would
    take the files past ``max_bytes``: from then on none of them writes anything.
    """

    def __init__(self, on_failure: Callable[[Path, OSError], None],
                 max_bytes: float = math.inf,
                 on_budget: Callable[[float], None] | None = None):
        self.on_failure, self.max_bytes, self.on_budget = on_failure, max_bytes, on_budget
        self.written = 0  # [bytes] by all the files, whole batches only
        self.exhausted = False
        self._lock = threading.Lock()

    def charge(self, size: int) -> bool:
        """Whether a batch of ``size`` bytes may be written (and count it if so)."""
        with self._lock:
            if self.exhausted:
                return False
            if self.written + size <= self.max_bytes:
                self.written += size
                return True
            self.exhausted = True
        if self.on_budget is not None:
            self.on_budget(self.max_bytes)
        return False


_POLICIES: list[RecordPolicy] = []  # the active ones, innermost last


@contextlib.contextmanager
def recording(policy: RecordPolicy) -> Iterator[RecordPolicy]:
    """Every :class:`QueuedFile` opened inside follows ``policy`` (the links open their .tlog
    themselves: this is how the run's policy reaches it)."""
    _POLICIES.append(policy)
    try:
        yield policy
    finally:
        _POLICIES.remove(policy)


class QueuedFile:
    """A file the background writer fills with ``render(items)``, batch by batch.

    ``header`` is written at once, before the first item. Items must not change after
    :meth:`put`. A failed write (disk full), or any exception from ``render``, is kept in
    :attr:`error` and stops further writes to this file (never the other files'). Under a
    :class:`RecordPolicy` (given, else the active one) it is reported to the policy and the
    file ends at its last whole batch; without one :meth:`close` raises it.
    """

    def __init__(self, path: str | Path, render: Callable[[Sequence[Any]], bytes | str],
                 text: bool = False, header: bytes | str = b"",
                 policy: RecordPolicy | None = None):
        self.path = Path(path)
        self._policy = policy if policy is not None else (_POLICIES[-1] if _POLICIES else None)
        self._render = render
        self._text = text  # render and header give str, written as UTF-8
        self._queue: deque = deque()
        self._lock = threading.Lock()  # the writer's batch against close()'s last one
        self._whole = 0  # [bytes] in the file, up to the end of the last whole batch
        self.closed = False
        self.stopped = False  # no more writes: failed, or the policy's budget reached
        self.error: OSError | None = None
        # unbuffered: a batch is in the file, or cut out of it, when _write returns
        self._file: io.FileIO | None = self._open()
        if header and self._file is not None:
            try:
                self._write(header)
            except BaseException:  # a str header into a binary file: the caller's bug
                self._close_file()
                raise
            if self.error is not None and self._policy is None:  # as open() would have
                self._close_file()
                raise self.error
        _WRITER.add(self)

    def _open(self) -> io.FileIO | None:
        try:
            return open(self.path, "wb", buffering=0)  # closed by close()
        except OSError as exc:
            if self._policy is None:
                raise
            self._fail(exc)
            return None

    def put(self, item: Any) -> None:
        """Queue one item (thread-safe: deque.append is atomic); ignored once closed."""
        if not self.closed:
            self._queue.append(item)

    def flush(self) -> None:
        """Write everything queued now (the writer thread does this every PERIOD)."""
        with self._lock:
            queue = self._queue
            if self._file is None or not queue:
                queue.clear()
                return
            batch = [queue.popleft() for _ in range(len(queue))]
            if self.stopped:
                return
            try:
                self._write(self._render(batch))
            except Exception as exc:  # a render's bug must not kill the thread
                # that serves every other open file: kept, like a failed write
                self._fail(OSError(f"{type(exc).__name__}: {exc}"))

    def _write(self, data: bytes | str) -> None:
        """Write one batch whole, or cut the file back to before it and stop; a failed
        write is kept (:meth:`_fail`), a str for a binary file raised (TypeError)."""
        if isinstance(data, str) and not self._text:
            raise TypeError("write() argument must be bytes-like, not str (a binary file)")
        raw = data.encode("utf-8") if isinstance(data, str) else data
        if self._policy is not None and not self._policy.charge(len(raw)):
            self.stopped = True  # the budget: the policy says it, once for all its files
            return
        assert self._file is not None
        fd = self._file.fileno()
        view = memoryview(raw)
        try:
            while view:
                n = os.write(fd, view)
                if n <= 0:
                    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
                view = view[n:]
        except OSError as exc:
            with contextlib.suppress(OSError):  # a half batch would be a broken last line
                os.ftruncate(fd, self._whole)
            self._fail(exc)
            return
        self._whole += len(raw)

    def _fail(self, exc: OSError) -> None:
        self.stopped = True
        if self.error is None:
            self.error = exc
            if self._policy is not None:
                self._policy.on_failure(self.path, exc)

    def _close_file(self) -> None:
        if self._file is not None:
            file, self._file = self._file, None
            try:
                file.close()
            except OSError as exc:
                self._fail(exc)

    def close(self, raise_error: bool = True) -> None:
        """Write what is queued, close the file; without a policy, raise a write that failed
        on the way."""
        self.closed = True
        _WRITER.remove(self)
        self.flush()
        with self._lock:
            self._close_file()
        if raise_error and self.error is not None and self._policy is None:
            raise self.error
