"""The companion's own lines on the terminal (and the journal, under systemd)."""

from __future__ import annotations

__all__ = ["say"]


def say(text: str) -> None:
    """One line, flushed at once: a journal reader sees it when it happens."""
    print(f"[companion] {text}", flush=True)
