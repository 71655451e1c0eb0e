"""The link faults the SITL injects (``--loss``, ``--latency-ms``, ``--silence-after``): every
frame it sends or relays goes through :meth:`Faults.deliver`, every message it receives through
:meth:`Faults.lost`. One seeded draw serves both ways, so a run is the same for a seed."""

from __future__ import annotations

import heapq
import random
from collections.abc import Callable
from dataclasses import dataclass, field

from sitl.net.links import Peer

__all__ = ["Faults"]


@dataclass(order=True)
class _Delayed:
    due: float  # [s wall]
    seq: int  # the order sent, among those due at the same time
    peer: Peer = field(compare=False)
    data: bytes = field(compare=False)


class Faults:
    """Loss (each way, seeded), latency (wall clock) and silence (sim time) of every link."""

    def __init__(self, loss_pct: float, latency_ms: float, silence_after: float | None,
                 seed: int, clock: Callable[[], float]) -> None:
        self.loss_pct = loss_pct
        self.latency_ms = latency_ms
        self.silence_after = silence_after  # [s sim]: nothing at all is sent after this
        self.rng = random.Random(seed)
        self.clock = clock
        self._delayed: list[_Delayed] = []
        self._seq = 0

    def silenced(self, t: float) -> bool:
        return self.silence_after is not None and t >= self.silence_after

    def lost(self) -> bool:
        """One draw of the injected loss."""
        return self.loss_pct > 0 and self.rng.random() * 100.0 < self.loss_pct

    def deliver(self, peer: Peer, data: bytes) -> None:
        """The injected loss and latency, then the wire: what the board says and what it
        relays cross the same faulty link."""
        if self.lost():
            return
        if self.latency_ms > 0:
            self._seq += 1
            due = self.clock() + self.latency_ms / 1000.0
            heapq.heappush(self._delayed, _Delayed(due, self._seq, peer, data))
            return
        peer.write(data)

    def flush(self, now: float) -> None:
        """Write the delayed frames now due."""
        while self._delayed and self._delayed[0].due <= now:
            item = heapq.heappop(self._delayed)
            item.peer.write(item.data)

    def next_due(self) -> float | None:
        """[s wall] when the next delayed frame is due, if any waits."""
        return self._delayed[0].due if self._delayed else None
