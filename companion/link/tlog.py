"""A .tlog of both directions: each MAVLink frame behind its 8-byte big-endian microsecond
UNIX timestamp, the format MAVProxy writes and mavlogdump / MAVExplorer read."""

from __future__ import annotations

import struct
import threading
import time
from pathlib import Path

__all__ = ["TlogWriter"]


class TlogWriter:
    def __init__(self, path: str | Path, clock=time.time):
        self._file = open(path, "wb")  # noqa: SIM115 - closed by close()
        self._lock = threading.Lock()
        self._clock = clock
        self.frames = 0

    def write(self, frame: bytes) -> None:
        stamp = struct.pack(">Q", int(self._clock() * 1e6))
        with self._lock:
            if self._file.closed:
                return
            self._file.write(stamp + bytes(frame))
            self.frames += 1

    def close(self) -> None:
        with self._lock:
            if not self._file.closed:
                self._file.flush()
                self._file.close()
