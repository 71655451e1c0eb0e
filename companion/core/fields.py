"""Vector fields to follow: the value psi(p) and its Jacobian, in the mission frame.

Every field implements :class:`VectorField`: ``value(p1, p2)`` gives psi(p) = (a, b), the
direction the boat should move at p, and ``jacobian(p1, p2)`` gives J(p) as rows
((da/dp1, da/dp2), (db/dp1, db/dp2)), so that (adot, bdot) = J(p) . pdot for any field (paper
eq. 13 needs this). Coordinates are metres, floats or same-shape numpy arrays, so one call
serves one boat or a batch (see :mod:`companion.core.numeric`); components are passed separately
because that keeps one control step cheap. Each field also knows the path it is attracted to
and gives the true (shortest) distance to it, ``cross_track(p1, p2)``.

Source: Le Gallic, Tillet, Le Bars, Jaulin, "Tight Slalom Control for Sailboat Robots", IRSC
2018: §2.1 (line), §2.3 (Van der Pol cycle), §3 eq. 21-23 (sine slalom).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Protocol, TypeAlias, runtime_checkable

import numpy as np

from companion.core.numeric import Num, rk4, xp

__all__ = ["Jacobian", "LineField", "SineSlalomField", "VanDerPolField", "Vector", "VectorField"]

Vector: TypeAlias = tuple[Num, Num]  # (a, b): floats (one boat) or arrays (a batch)
Jacobian: TypeAlias = tuple[Vector, Vector]


@runtime_checkable
class VectorField(Protocol):
    """psi(p) and its Jacobian at p = (p1, p2), metres."""

    def value(self, p1: Num, p2: Num) -> Vector:
        """psi(p) = (a, b)."""
        ...

    def jacobian(self, p1: Num, p2: Num) -> Jacobian:
        """((da/dp1, da/dp2), (db/dp1, db/dp2))."""
        ...

    def cross_track(self, p1: Num, p2: Num) -> Num:
        """True distance (m) from p to the path the field is attracted to."""
        ...


@dataclass(frozen=True)
class SineSlalomField:
    """The slalom of paper §3: path e(p) = A sin(p1 / L) - p2 = 0 (eq. 21).

    The field is the pole placement edot = -k e (eq. 22) with p1dot = s (eq. 23):
    a = s, b = s (A/L) cos(p1/L) + k (A sin(p1/L) - p2); s = +1 sails toward +x1, -1 toward -x1.

    >>> f = SineSlalomField(amplitude=10.0, wavelength=10.0, gain=0.1)
    >>> [float(c) for c in f.value(0.0, 0.0)]   # on the path at the origin: along the slope
    [1.0, 1.0]
    """

    amplitude: float  # A [m]
    wavelength: float  # L [m]: the path is A sin(p1 / L), so one period is 2 pi L
    gain: float  # k [1/s]
    direction: int = 1  # +1: toward +x1, -1: toward -x1

    def error(self, p1: Num, p2: Num) -> Num:
        """e(p) = A sin(p1/L) - p2 (eq. 21), signed, metres; not the distance to the path."""
        return self.amplitude * xp(p1).sin(p1 / self.wavelength) - p2

    def path_x2(self, x1: Num | list[float] | tuple[float, ...]) -> Num:
        """The path's x2 at x1."""
        if isinstance(x1, list | tuple):
            x1 = np.asarray(x1, dtype=float)
        return self.amplitude * xp(x1).sin(x1 / self.wavelength)

    def value(self, p1: Num, p2: Num) -> Vector:
        s, big_a, big_l, k = float(self.direction), self.amplitude, self.wavelength, self.gain
        m = xp(p1, p2)
        phase = p1 / big_l
        b = s * (big_a / big_l) * m.cos(phase) + k * (big_a * m.sin(phase) - p2)  # eq. 23
        return m.like(b, s), b

    def jacobian(self, p1: Num, p2: Num) -> Jacobian:
        s, big_a, big_l, k = float(self.direction), self.amplitude, self.wavelength, self.gain
        m = xp(p1, p2)
        phase = p1 / big_l
        db_dp1 = -s * (big_a / big_l**2) * m.sin(phase) + k * (big_a / big_l) * m.cos(phase)
        zero = m.like(db_dp1, 0.0)
        return (zero, zero), (db_dp1, m.like(db_dp1, -k))

    def cross_track(self, p1: Num, p2: Num) -> Num:
        """Shortest distance to the curve x2 = A sin(x1/L), by Newton on the foot point.

        The squared distance to a sine has several local minima, so Newton starts from the
        vertical foot (x1 = p1) and from one amplitude either side, and the nearest is kept.
        """
        if not isinstance(p1, float | np.ndarray):
            p1, p2 = np.asarray(p1, dtype=float), np.asarray(p2, dtype=float)
        m = xp(p1, p2)
        big_a, big_l = self.amplitude, self.wavelength
        span = min(abs(big_a), math.pi * big_l)
        best = m.abs(self.error(p1, p2))
        scalar = isinstance(p1, float)
        for offset in (-span, 0.0, span):
            s = p1 + offset
            for _ in range(12):
                y, dy = big_a * m.sin(s / big_l), (big_a / big_l) * m.cos(s / big_l)
                ddy = -(big_a / big_l**2) * m.sin(s / big_l)
                g = (s - p1) + (y - p2) * dy  # d/ds of |(s, y(s)) - p|^2 / 2
                h = 1.0 + dy * dy + (y - p2) * ddy  # and its derivative
                step = g / m.where(m.abs(h) > 1e-9, h, 1e-9)
                s = s - step
                if scalar and m.abs(step) < 1e-12:  # converged: one boat need not run all 12
                    break
            best = m.minimum(best, m.hypot(s - p1, self.path_x2(s) - p2))
        return best


@dataclass(frozen=True)
class LineField:
    """The line through two points, followed from ``start`` toward ``end`` (paper §2.1).

    With d the unit direction, n its left normal and e = n . (p - start) the signed offset,
    psi(p) = d - (e + alpha sign(e)) n, so the heading error is y = theta - (angle(d) - atan(e));
    for the line x2 = 0 that is the paper's y = x3 + atan(x2) (eq. 4) and, with alpha > 0, its
    sliding-mode variant. J = -n n^T (the sign term is piecewise constant).

    >>> [float(c) for c in LineField((0.0, 0.0), (10.0, 0.0)).value(0.0, 2.0)]
    [1.0, -2.0]
    """

    start: tuple[float, float]
    end: tuple[float, float]
    sliding: float = 0.0  # alpha [m] of the sliding-mode variant; 0 for the plain law

    @property
    def _direction(self) -> tuple[float, float]:
        dx, dy = self.end[0] - self.start[0], self.end[1] - self.start[1]
        norm = math.hypot(dx, dy)
        return dx / norm, dy / norm

    def offset(self, p1: Num, p2: Num) -> Num:
        """Signed distance (m) to the line, positive to the left of the direction of travel."""
        d1, d2 = self._direction
        return -d2 * (p1 - self.start[0]) + d1 * (p2 - self.start[1])

    def value(self, p1: Num, p2: Num) -> Vector:
        d1, d2 = self._direction
        e = self.offset(p1, p2)
        e = e + self.sliding * xp(e).sign(e)
        return d1 + d2 * e, d2 - d1 * e  # d - e n with n = (-d2, d1)

    def jacobian(self, p1: Num, p2: Num) -> Jacobian:
        d1, d2 = self._direction
        like = xp(p1, p2).like
        n1, n2 = -d2, d1
        return (like(p1, -n1 * n1), like(p1, -n1 * n2)), (like(p1, -n2 * n1), like(p1, -n2 * n2))

    def cross_track(self, p1: Num, p2: Num) -> Num:
        return np.abs(self.offset(p1, p2))


@dataclass(frozen=True)
class VanDerPolField:
    """The Van der Pol field of paper §2.3: psi(p) = (p2, -(mu p1^2 - 1) p2 - p1).

    The paper takes mu = 0.01 (1/m^2), whose limit cycle spans about +-20 m by +-27 m. The cycle
    has no closed form: :meth:`limit_cycle` integrates it once, and ``cross_track`` measures the
    distance to that polyline.
    """

    mu: float = 0.01  # [1/m^2]
    cycle_points: int = 4000

    def value(self, p1: Num, p2: Num) -> Vector:
        return p2 + 0.0 * p1, -(self.mu * p1 * p1 - 1.0) * p2 - p1

    def jacobian(self, p1: Num, p2: Num) -> Jacobian:
        like = xp(p1, p2).like
        row_a = (like(p1, 0.0), like(p1, 1.0))
        row_b = (-2.0 * self.mu * p1 * p2 - 1.0, -(self.mu * p1 * p1 - 1.0) + 0.0 * p2)
        return row_a, row_b

    def limit_cycle(self) -> np.ndarray:
        """One lap of the limit cycle of pdot = psi(p), shape (cycle_points, 2), evenly
        spaced in arc length."""
        return _van_der_pol_cycle(self.mu, self.cycle_points)

    def cross_track(self, p1: Num, p2: Num) -> Num:
        a = self.limit_cycle()
        ab = np.roll(a, -1, axis=0) - a
        p = np.stack(np.broadcast_arrays(np.asarray(p1, float), np.asarray(p2, float)), -1)
        flat = p.reshape(-1, 1, 2)
        t = np.clip(np.sum((flat - a) * ab, -1) / np.sum(ab * ab, -1), 0.0, 1.0)
        dist = np.linalg.norm(flat - (a + t[..., None] * ab), axis=-1).min(axis=1)
        return dist.reshape(p.shape[:-1])


@functools.lru_cache(maxsize=8)
def _van_der_pol_cycle(mu: float, points: int) -> np.ndarray:
    """Integrate pdot = psi(p) by RK4 from (1, 0) past its transients, then take one lap
    between two upward crossings of p2 = 0 at p1 < 0 and resample it evenly."""
    field = VanDerPolField(mu=mu, cycle_points=points)
    dt = 0.005

    def f(p: tuple[float, float]) -> Vector:
        return field.value(p[0], p[1])

    p = (1.0, 0.0)  # rows of floats: rk4's fast path
    for _ in range(int(200.0 / dt)):  # the cycle attracts with a time constant ~ 1/(mu ...)
        p = rk4(f, p, dt)
    lap: list[tuple[float, float]] = []
    while len(lap) < 2 or not (lap[-2][1] < 0.0 <= lap[-1][1] and lap[-1][0] < 0.0):
        q = rk4(f, p, dt)
        if lap or (p[1] < 0.0 <= q[1] and q[0] < 0.0):
            lap.append(q)
        p = q
    closed = np.array(lap)  # first and last points straddle the same crossing
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(closed, axis=0), axis=1))])
    grid = np.linspace(0.0, s[-1], points, endpoint=False)
    cycle = np.stack([np.interp(grid, s, closed[:, 0]), np.interp(grid, s, closed[:, 1])], -1)
    cycle.setflags(write=False)  # shared by the cache
    return cycle
