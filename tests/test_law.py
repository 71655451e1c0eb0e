"""The law: sawtooth, the paper's closed forms, the rudder map, scalar = batch."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from companion.core.fields import LineField, SineSlalomField
from companion.core.frames import wrap_pi
from companion.core.law import (
    BoatState,
    ControlGains,
    control_step,
    rudder_angle,
    sail_opening,
    turn_rate_request,
)

angle = st.floats(min_value=-20.0, max_value=20.0, allow_nan=False)


@given(angle)
def test_sawtooth_is_two_atan_tan_half(x):
    y = wrap_pi(x)
    assert -math.pi <= y < math.pi
    assert math.sin(y) == pytest.approx(math.sin(x), abs=1e-9)
    assert math.cos(y) == pytest.approx(math.cos(x), abs=1e-9)


@given(x2=st.floats(-50, 50), x3=angle)
def test_line_law_is_paper_eq_6(x2, x3):
    """For the line x2 = 0 the general law reduces to u = -x3 - atan(x2) - sin x3/(1+x2^2)."""
    state = BoatState(x1=3.0, x2=x2, heading=x3, speed=1.0)
    got = turn_rate_request(LineField((0.0, 0.0), (1.0, 0.0)), state)
    expected = -wrap_pi(x3 + math.atan(x2)) - math.sin(x3) / (1 + x2 * x2)
    assert got == pytest.approx(expected, abs=1e-9)


def test_sine_law_uses_the_real_velocity_not_eq_27():
    """The anticipation term scales with v (erratum): doubling v doubles it."""
    f = SineSlalomField(10.0, 10.0, 0.1)
    base = dict(x1=4.0, x2=3.0, heading=0.3)
    plain = turn_rate_request(f, BoatState(**base, speed=1.0), anticipation=False)
    one = turn_rate_request(f, BoatState(**base, speed=1.0)) - plain
    two = turn_rate_request(f, BoatState(**base, speed=2.0)) - plain
    assert one != pytest.approx(0.0)
    assert two == pytest.approx(2.0 * one)


@given(omega=st.floats(-100, 100), v=st.floats(0.0, 20.0))
def test_rudder_is_bounded_and_turns_the_right_way(omega, v):
    u1 = rudder_angle(omega, v, effectiveness=0.2, speed_floor=0.5)
    assert abs(u1) <= math.pi / 4 + 1e-12
    if abs(omega) > 1e-9:
        # thetadot = -rho2 v sin(2 u1) has the sign of the request
        assert -math.sin(2 * u1) * omega >= 0.0


def test_rudder_inverts_the_model_when_it_can():
    v, rho2 = 3.0, 0.2
    for omega in (-0.3, -0.05, 0.1, 0.4):
        u1 = rudder_angle(omega, v, rho2, 0.5)
        achieved = -rho2 * v * math.sin(2 * u1)
        assert achieved == pytest.approx(rho2 * v * math.tanh(omega / (rho2 * v)))


def test_sail_opens_with_the_wind_astern_and_closes_into_it():
    assert sail_opening(0.0, 0.0) == pytest.approx(math.pi / 2)  # wind toward the heading
    assert sail_opening(0.0, math.pi) == pytest.approx(0.0)  # head to wind
    assert sail_opening(0.0, math.pi / 2) == pytest.approx(math.pi / 4)  # beam reach
    assert sail_opening(0.0, math.pi / 2, exponent=2.0) == pytest.approx(math.pi / 8)


def test_batch_equals_one_boat_at_a_time():
    f = SineSlalomField(10.0, 10.0, 0.1)
    rng = np.random.default_rng(3)
    n = 40
    s = BoatState(rng.uniform(-30, 30, n), rng.uniform(-15, 15, n), rng.uniform(-4, 4, n),
                  rng.uniform(0, 5, n))
    toward = rng.uniform(-3, 3, n)
    batch = control_step(f, ControlGains(), s, toward)
    for i in range(n):
        one = control_step(f, ControlGains(), BoatState(float(s.x1[i]), float(s.x2[i]),
                           float(s.heading[i]), float(s.speed[i])), float(toward[i]))
        assert isinstance(one.rudder, float)
        assert (one.omega_hat, one.rudder, one.sail) == pytest.approx(
            (batch.omega_hat[i], batch.rudder[i], batch.sail[i]))
