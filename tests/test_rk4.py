"""The one RK4 step (companion.core.numeric.rk4): order, and the same step for every shape."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from companion.core.numeric import rk4

finite = st.floats(-10.0, 10.0, allow_nan=False)


def _decay(x, rate):
    return -rate * x


def _pendulum(p):
    return p[1], -np.sin(p[0]) if isinstance(p[0], np.ndarray) else -math.sin(p[0])


def test_fourth_order_on_exponential_decay():
    errors = []
    for n in (10, 20, 40):
        x, dt = 1.0, 1.0 / n
        for _ in range(n):
            x = rk4(_decay, x, dt, 2.0)
        errors.append(abs(x - math.exp(-2.0)))
    assert errors[0] / errors[1] == pytest.approx(16.0, rel=0.1)
    assert errors[1] / errors[2] == pytest.approx(16.0, rel=0.1)


@given(finite, finite, st.floats(0.001, 0.5))
def test_a_number_a_tuple_a_list_and_a_0d_array_take_the_same_step(x, rate, dt):
    one = rk4(_decay, x, dt, rate)
    assert rk4(lambda r, k: (-k * r[0],), (x,), dt, rate) == (one,)
    assert rk4(lambda r, k: [-k * r[0]], [x], dt, rate) == (one,)
    assert float(rk4(_decay, np.float64(x), dt, rate)) == one
    assert float(rk4(_decay, np.array(x), dt, rate)) == one


@given(st.lists(st.tuples(finite, finite), min_size=1, max_size=6), st.floats(0.001, 0.5))
def test_a_batch_steps_each_member_as_it_would_alone(states, dt):
    batch = np.array(states).T  # state-major: row 0 is every member's angle
    stepped = rk4(_pendulum, batch, dt)
    assert isinstance(stepped, np.ndarray) and stepped.shape == batch.shape
    for i, state in enumerate(states):
        alone = rk4(_pendulum, state, dt)
        assert isinstance(alone, tuple)
        np.testing.assert_allclose(stepped[:, i], alone, rtol=1e-12, atol=1e-12)
