"""One source of math for one boat and for a batch: ``xp(*values)`` gives the namespace.

The law and the models are written once against a tiny array-API-like namespace. For plain
floats it is :data:`SCALAR`, backed by :mod:`math` (a control step then costs microseconds,
which numpy's per-call overhead on 0-d values would multiply several times); as soon as any
argument is an array it is :mod:`numpy` itself, vectorised over the batch. Tests check the two
agree.

>>> xp(1.0).sin(0.0), xp(np.zeros(2)).__name__
(0.0, 'numpy')
"""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import numpy as np

__all__ = ["ARRAY", "SCALAR", "xp"]


def _where(cond: Any, a: Any, b: Any) -> Any:
    return a if cond else b


def _sign(v: float) -> float:
    return 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)


def _like(x: Any, value: float) -> float:
    return value


def _full_like(x: Any, value: float) -> Any:
    return np.multiply(x, 0.0) + value


# Both namespaces carry the same names, numpy's, so the code written against them reads as
# numpy; ``like(x, c)`` is c in the shape of x.
SCALAR = SimpleNamespace(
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
)
ARRAY = SimpleNamespace(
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
)


def xp(*values: Any) -> SimpleNamespace:
    """:data:`SCALAR` when every value is a plain number, else :data:`ARRAY` (numpy)."""
    for v in values:
        if isinstance(v, np.ndarray):
            return ARRAY
    return SCALAR
