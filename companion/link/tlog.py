"""A .tlog of both directions: each MAVLink frame behind its 8-byte big-endian microsecond
UNIX timestamp, the format MAVProxy writes and mavlogdump / MAVExplorer read.

:meth:`TlogWriter.write` stamps the frame and queues it; the background writer
(:mod:`companion.link.writer`) writes the frames in batches, and :meth:`TlogWriter.close`
writes the rest, so every frame up to the close is in the file.
"""

from __future__ import annotations

import struct
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from companion.link.writer import QueuedFile

__all__ = ["TlogWriter"]

_STAMP = struct.Struct(">Q")


def _render(batch: Sequence[tuple[float, bytes | bytearray]]) -> bytes:
    pack = _STAMP.pack
    return b"".join(pack(int(t * 1e6)) + frame for t, frame in batch)


class TlogWriter:
    """The link's .tlog: every frame both ways, timestamped, written off the loop's thread."""
    def __init__(self, path: str | Path, clock: Callable[[], float] = time.time) -> None:
        self._file = QueuedFile(path, _render)
        self._clock = clock

    def write(self, frame: bytes | bytearray) -> None:
        """Queue one frame, stamped now; the frame must not change afterwards."""
        self._file.put((self._clock(), frame))

    def close(self) -> None:
        self._file.close()
