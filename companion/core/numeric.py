"""One source of math for one boat and for a batch: ``xp(*values)`` gives the namespace.

The law and the models are written once against a tiny array-API-like namespace. For plain
floats it is :data:`SCALAR`, backed by :mod:`math` (a control step then costs microseconds,
which numpy's per-call overhead on 0-d values would multiply several times); as soon as any
argument is an array it is :mod:`numpy` itself, vectorised over the batch. Tests check the two
agree.

:func:`rk4` is the one Runge-Kutta step of the project (the simulator's plant, the Van der Pol
limit cycle), written the same way: row by row, so floats and arrays alike.

>>> xp(1.0).sin(0.0), xp(np.zeros(2)).__name__
(0.0, 'numpy')
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from types import SimpleNamespace
from typing import Any, Protocol, TypeAlias, cast, overload

import numpy as np
from numpy.typing import NDArray

__all__ = ["ARRAY", "SCALAR", "Mask", "Namespace", "Num", "Rows", "rk4", "xp"]

# One boat's values are plain floats, a batch's are float arrays; masks likewise.
Num: TypeAlias = float | NDArray[np.float64]
Mask: TypeAlias = bool | NDArray[np.bool_]
# a model's state or input rows: floats (one boat) or arrays (a batch), row-major by quantity
Rows: TypeAlias = Sequence[Any]


class Namespace(Protocol):
    """The functions :func:`xp` gives, numpy's names, for floats or arrays alike."""

    __name__: str

    def sin(self, x: Num, /) -> Num: ...
    def cos(self, x: Num, /) -> Num: ...
    def tanh(self, x: Num, /) -> Num: ...
    def arcsin(self, x: Num, /) -> Num: ...
    def arctan2(self, y: Num, x: Num, /) -> Num: ...
    def hypot(self, x: Num, y: Num, /) -> Num: ...
    def abs(self, x: Num, /) -> Num: ...
    def maximum(self, a: Num, b: Num, /) -> Num: ...
    def minimum(self, a: Num, b: Num, /) -> Num: ...
    def sign(self, x: Num, /) -> Num: ...
    @overload
    def where(self, cond: Mask, a: Mask, b: Mask, /) -> Mask: ...
    @overload
    def where(self, cond: Mask, a: Num, b: Num, /) -> Num: ...
    def like(self, x: Num, value: float, /) -> Num:
        """``value`` in the shape of ``x``."""
        ...
    def branch(self, cond: Mask, a: Callable[[], Num], b: Callable[[], Num], /) -> Num:
        """``where(cond, a(), b())``; one boat calls only the branch it takes."""
        ...


def _where(cond: Any, a: Any, b: Any) -> Any:
    return a if cond else b


def _branch(cond: Any, a: Callable[[], Any], b: Callable[[], Any]) -> Any:
    return a() if cond else b()


def _branch_array(cond: Any, a: Callable[[], Any], b: Callable[[], Any]) -> Any:
    return np.where(cond, a(), b())


def _sign(v: float) -> float:
    return 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)


def _like(x: Any, value: float) -> float:
    return value


def _full_like(x: Any, value: float) -> Any:
    return np.multiply(x, 0.0) + value


# Both namespaces carry the same names, numpy's, so the code written against them reads as
# numpy; ``like(x, c)`` is c in the shape of x; ``branch(cond, a, b)`` is ``where(cond, a(),
# b())`` with thunks, so that one boat computes only the branch it takes (a batch needs both).
# Typed as :class:`Namespace` (a cast: math's and numpy's own signatures are each narrower or
# wider than the shared one).
SCALAR = cast(Namespace, SimpleNamespace(
    __name__="scalar",
    sin=math.sin,
    cos=math.cos,
    tanh=math.tanh,
    arcsin=math.asin,
    arctan2=math.atan2,
    hypot=math.hypot,
    abs=abs,
    maximum=max,
    minimum=min,
    sign=_sign,
    where=_where,
    like=_like,
    branch=_branch,
))
ARRAY = cast(Namespace, SimpleNamespace(
    __name__="numpy",
    sin=np.sin,
    cos=np.cos,
    tanh=np.tanh,
    arcsin=np.arcsin,
    arctan2=np.arctan2,
    hypot=np.hypot,
    abs=np.abs,
    maximum=np.maximum,
    minimum=np.minimum,
    sign=np.sign,
    where=np.where,
    like=_full_like,
    branch=_branch_array,
))


def xp(*values: object) -> Namespace:
    """:data:`SCALAR` when every value is a plain number, else :data:`ARRAY` (numpy)."""
    for v in values:
        if isinstance(v, np.ndarray):
            return ARRAY
    return SCALAR


def rk4(f: Callable[..., Any], x: Any, dt: float, *args: Any) -> Any:
    """One classical Runge-Kutta step of ``dt`` for xdot = f(x, *args), ``args`` held constant.

    ``x`` is a number, or rows: any sequence, e.g. a tuple (of floats: one boat, the fast
    path; or of arrays: a batch) or an ndarray, taken row by row along its first axis, with
    ``f`` returning rows alike. Rows come back as a tuple, an ndarray state as an ndarray.

    >>> round(rk4(lambda x: -x, 1.0, 0.1), 9)  # exp(-0.1) = 0.904837418...
    0.9048375
    >>> [round(v, 9) for v in rk4(lambda p: (p[1], -p[0]), (1.0, 0.0), 0.1)]  # turn -0.1 rad
    [0.995004167, -0.099833333]
    >>> rk4(lambda p, w: (w * p[1], -w * p[0]), np.array([[1.0, 2.0], [0.0, 0.0]]), 0.1, 1.0)
    array([[ 0.99500417,  1.99000833],
           [-0.09983333, -0.19966667]])
    """
    if type(x) is tuple or not (
        isinstance(x, float | int | np.generic) or (isinstance(x, np.ndarray) and not x.ndim)
    ):
        # rows; list comprehensions, not generators: this is the simulator's inner loop
        half = 0.5 * dt
        k1 = f(x, *args)
        k2 = f(tuple([xi + half * ki for xi, ki in zip(x, k1, strict=True)]), *args)
        k3 = f(tuple([xi + half * ki for xi, ki in zip(x, k2, strict=True)]), *args)
        k4 = f(tuple([xi + dt * ki for xi, ki in zip(x, k3, strict=True)]), *args)
        h = dt / 6.0
        out = tuple([xi + h * (a + 2.0 * b + 2.0 * c + d)
                     for xi, a, b, c, d in zip(x, k1, k2, k3, k4, strict=True)])
        return np.array(out) if isinstance(x, np.ndarray) else out
    k1 = f(x, *args)
    k2 = f(x + 0.5 * dt * k1, *args)
    k3 = f(x + 0.5 * dt * k2, *args)
    k4 = f(x + dt * k3, *args)
    return x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
