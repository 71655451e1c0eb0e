"""Gates ("doors"): segments the boat must pass through, in order, in the direction of travel.

A gate is its centre, its width and the direction it is passed in (mission frame, radians CCW
from +x1); its segment stands across that direction. A gate is passed when the boat's motion
between two successive positions crosses the segment going forward, so a fast boat cannot skip
one between samples. Gates are taken in order: crossing gate j while gate i < j is still
expected passes j and counts i..j-1 as missed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from companion.core.fields import SineSlalomField
from companion.core.numeric import Mask, Num, xp

__all__ = ["GATE_PLACES", "Gate", "GateTracker", "crosses", "sine_gates"]


@dataclass(frozen=True)
class Gate:
    """A gate: its centre, width and the direction it is passed in (mission frame)."""
    center: tuple[float, float]  # [m], mission frame
    width: float  # [m]
    direction: float  # [rad], CCW from +x1: the way through

    @property
    def unit(self) -> tuple[float, float]:
        """Unit vector of the way through."""
        return math.cos(self.direction), math.sin(self.direction)

    @property
    def ends(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """(left end, right end), seen in the direction of travel."""
        half = 0.5 * self.width
        nx, ny = -math.sin(self.direction), math.cos(self.direction)  # left normal
        cx, cy = self.center
        return (cx + half * nx, cy + half * ny), (cx - half * nx, cy - half * ny)


def crosses(gate: Gate, a1: Num, a2: Num, b1: Num, b2: Num) -> Mask:
    """Whether the move from (a1, a2) to (b1, b2) passes through ``gate`` forward.

    The move must go from behind the gate's line to on or past it, and meet the line between
    the two ends. Floats or arrays of moves (see :mod:`companion.core.numeric`).
    """
    m = xp(a1, a2, b1, b2)
    dx, dy = gate.unit
    cx, cy = gate.center
    along_a = (a1 - cx) * dx + (a2 - cy) * dy  # signed distance past the gate line
    along_b = (b1 - cx) * dx + (b2 - cy) * dy
    forward = (along_a < 0.0) & (along_b >= 0.0)
    t = along_a / m.where(forward, along_a - along_b, 1.0)  # where the move meets the line
    across = -(a1 + t * (b1 - a1) - cx) * dy + (a2 + t * (b2 - a2) - cy) * dx
    return forward & (m.abs(across) <= 0.5 * gate.width)


_GATE_PHASES = {  # (phase of the first gate, phase between gates) of sin(x1 / L)
    "extrema": (0.5 * math.pi, math.pi),
    "crests": (0.5 * math.pi, 2.0 * math.pi),
    "crossings": (0.0, math.pi),
}
GATE_PLACES = tuple(_GATE_PHASES)


def sine_gates(
    field: SineSlalomField, place: str, width: float, count: int, first_x1: float
) -> tuple[Gate, ...]:
    """Gates on the sine path: at its ``extrema`` (every crest and trough, where a slalom turns),
    its ``crests`` only, or its ``crossings`` of x2 = 0; ``count`` of them, the first at or
    after ``first_x1`` in the sailing direction. Each stands across the path's tangent there.

    >>> f = SineSlalomField(10.0, 10.0, 0.1)
    >>> [round(g.center[1], 6) for g in sine_gates(f, "extrema", 4.0, 3, 0.0)]
    [10.0, -10.0, 10.0]
    """
    phase0, step = _GATE_PHASES[place]
    big_l, sign = field.wavelength, field.direction
    base = (first_x1 / big_l - phase0) / step  # gates stand at x1 = L (phase0 + n step)
    first = math.ceil(base - 1e-9) if sign > 0 else math.floor(base + 1e-9)
    gates = []
    for i in range(count):
        x1 = big_l * (phase0 + (first + sign * i) * step)
        slope = (field.amplitude / big_l) * math.cos(x1 / big_l)
        direction = math.atan2(sign * slope, sign)
        gates.append(Gate((x1, float(field.path_x2(x1))), width, direction))
    return tuple(gates)


@dataclass
class GateTracker:
    """Progress through an ordered list of gates for one boat or a batch of ``n`` boats.

    Feed it each move between successive sampled positions (floats for one boat, arrays of
    ``n`` for a batch).
    """

    gates: tuple[Gate, ...]
    n: int = 1
    # how many gates past the expected one a move may pass (the ones between are missed);
    # None: any. A course that comes back near itself looks one ahead: its later passages of
    # the same place are not this one
    lookahead: int | None = None
    # the gates expected whose own way to them passes by the next one (a wide turn's loop
    # past the gate, round and back into it): a move counts only the one expected there
    no_lookahead: frozenset[int] = frozenset()

    def __post_init__(self) -> None:
        self._blind = np.zeros(len(self.gates) + 1, dtype=bool)
        self._blind[sorted(g for g in self.no_lookahead if 0 <= g < len(self.gates))] = True
        self.next_gate = np.zeros(self.n, dtype=int)
        self.pass_time = np.full((self.n, len(self.gates)), np.nan)
        # next_gate as Python ints too: a live cycle reads it for its one boat, and a numpy
        # scalar costs it several times the whole law once the caches have gone cold
        self._next = [0] * self.n

    def next_of(self, boat: int = 0) -> int:
        """The gate ``boat`` expects next: its index, ``len(gates)`` once all are behind."""
        return self._next[boat]

    def done_of(self, boat: int = 0) -> bool:
        """Whether the last gate is behind ``boat`` (passed or skipped past)."""
        return self._next[boat] >= len(self.gates)

    def update(self, a1: Any, a2: Any, b1: Any, b2: Any, t: float) -> list[tuple[int, int]]:
        """Record the move a -> b ending at time t; return the (boat, gate) pairs it passed."""
        if self.n == 1 and not isinstance(b1, np.ndarray):
            return self._update_one(a1, a2, b1, b2, t)
        events = []
        for g, gate in enumerate(self.gates):
            hit = crosses(gate, a1, a2, b1, b2) & (self.next_gate <= g)
            if self.lookahead is not None:
                hit &= g <= self.next_gate + np.where(self._blind[self.next_gate], 0,
                                                      self.lookahead)
            for boat in np.flatnonzero(hit):
                self._passed(int(boat), g, t)
                events.append((int(boat), g))
        return events

    def _update_one(self, a1: float, a2: float, b1: float, b2: float, t: float):
        step = math.hypot(b1 - a1, b2 - a2)
        events = []
        g = self._next[0]
        last = self._last_looked(g)
        while g < last:
            gate = self.gates[g]
            near = math.hypot(b1 - gate.center[0], b2 - gate.center[1]) <= 0.5 * gate.width + step
            if near and crosses(gate, a1, a2, b1, b2):
                self._passed(0, g, t)
                events.append((0, g))
                last = self._last_looked(g + 1)  # the window moves on with the boat
            g += 1
        return events

    def _last_looked(self, expected: int) -> int:
        """One past the last gate a move may pass while ``expected`` is expected."""
        if self.lookahead is None:
            return len(self.gates)
        ahead = 0 if self._blind[min(expected, len(self.gates))] else self.lookahead
        return min(len(self.gates), expected + ahead + 1)

    def skip(self, boat: int = 0) -> None:
        """The gate ``boat`` expects is behind it, not passed: expect the next one."""
        if self._next[boat] < len(self.gates):
            self.next_gate[boat] = self._next[boat] = self._next[boat] + 1

    def _passed(self, boat: int, gate: int, t: float) -> None:
        self.pass_time[boat, gate] = t
        self.next_gate[boat] = self._next[boat] = gate + 1

    @property
    def passed(self) -> np.ndarray:
        """(n, gates) bool: which gates each boat passed."""
        return ~np.isnan(self.pass_time)

    @property
    def done(self) -> np.ndarray:
        """(n,) bool: the last gate is behind the boat (passed or skipped past)."""
        return self.next_gate >= len(self.gates)
