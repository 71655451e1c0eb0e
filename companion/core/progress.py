"""How far long work has got, for a person waiting on it (issue 21: a course of 60,000 items
takes seconds to lay and to cost). The core says the stage and n of N (:func:`report`); the
command line decides whether and how to show it (:func:`reporting`), so the core does no I/O.
Nothing is reported unless a caller asked: a no-op in the live loop and the tests.

>>> seen = []
>>> with reporting(lambda stage, done, total: seen.append((stage, done, total))):
...     report("laying", 1, 4)
>>> report("laying", 2, 4)  # nobody listening
>>> seen
[('laying', 1, 4)]
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from contextvars import ContextVar

__all__ = ["Listener", "report", "reporting"]

Listener = Callable[[str, int, int], None]  # (stage, done, total)

_LISTENER: ContextVar[Listener | None] = ContextVar("progress", default=None)


def report(stage: str, done: int, total: int) -> None:
    """``done`` of ``total`` of ``stage`` are behind; to the listener, if any."""
    listener = _LISTENER.get()
    if listener is not None:
        listener(stage, done, total)


@contextmanager
def reporting(listener: Listener) -> Iterator[None]:
    """Send what :func:`report` is told to ``listener`` inside the ``with`` block."""
    token = _LISTENER.set(listener)
    try:
        yield
    finally:
        _LISTENER.reset(token)
