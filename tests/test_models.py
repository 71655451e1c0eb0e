"""The plant models: the paper's sailboat behaves as a sailboat, RK4 converges, one = batch."""

import math

import numpy as np
import pytest

from companion.core.frames import Wind
from companion.sim.models import DubinsCar, PaperSailboat, rk4_step

WIND = Wind(2.0, -math.pi / 2)  # 2 m/s toward -x2, the paper's case


def _sail(model, state, u, wind, seconds, dt=0.05):
    for _ in range(round(seconds / dt)):
        state = rk4_step(model, state, u, wind, dt)
    return state


def test_printed_apparent_wind_form_of_eq_20():
    """With psi_w = -pi/2 the general form gives the paper's w_ap = (-a sin t - v, -a cos t)."""
    m = PaperSailboat()
    for theta in (0.0, 0.7, 2.0, -1.2):
        x = (0.0, 0.0, theta, 1.5)
        free = m.derivative(x, (0.0, math.pi / 2), WIND)[3]  # sail eased: flaps or pulls
        wx, wy = -2.0 * math.sin(theta) - 1.5, -2.0 * math.cos(theta)
        psi = math.atan2(wy, wx)
        slack = math.cos(psi) + math.cos(math.pi / 2) <= 0
        ds = math.pi + psi if slack else -math.copysign(math.pi / 2, math.sin(psi))
        expected = 3.0 * math.hypot(wx, wy) * math.sin(ds - psi) * math.sin(ds) - 0.003 * 1.5**2
        assert free == pytest.approx(expected)


def test_beam_reach_settles_near_three_metres_per_second():
    m = PaperSailboat()
    x = _sail(m, m.initial_state(0, 0, 0.0, 0.0), (0.0, 0.6), WIND, 120)
    assert 2.5 < x[3] < 3.6
    assert x[1] == pytest.approx(0.0, abs=1e-9)  # straight rudder: straight course


def test_head_to_wind_the_sail_gives_no_thrust_and_the_boat_coasts_down():
    """Into the wind the sheeted sail flaps (sigma <= 0): only the drag -rho1 v^2 is left,
    so v(t) = v0 / (1 + rho1 v0 t)."""
    m = PaperSailboat()
    x = _sail(m, m.initial_state(0, 0, math.pi / 2, 2.0), (0.0, 0.0), WIND, 60)
    assert x[3] == pytest.approx(2.0 / (1 + 0.003 * 2.0 * 60), rel=1e-6)


def test_positive_rudder_turns_clockwise():
    m = PaperSailboat()
    x = _sail(m, m.initial_state(0, 0, 0.0, 2.0), (0.3, math.pi / 4), WIND, 1.0)
    assert x[2] < 0.0


def test_rk4_is_fourth_order():
    m = PaperSailboat()
    x0, u = m.initial_state(0, 0, 0.3, 1.0), (0.2, 0.6)
    ref = np.array(_sail(m, x0, u, WIND, 4.0, dt=0.001))
    err = [np.abs(np.array(_sail(m, x0, u, WIND, 4.0, dt=dt)) - ref).max() for dt in (0.2, 0.1)]
    assert err[0] / err[1] > 10.0  # halving dt: ~16x smaller error


def test_batch_equals_one_boat_at_a_time():
    m = PaperSailboat()
    rng = np.random.default_rng(4)
    x = rng.uniform(-1, 1, (4, 30)) + np.array([[0], [0], [0], [2]])
    u = (rng.uniform(-0.7, 0.7, 30), rng.uniform(0, 1.5, 30))
    batch = rk4_step(m, x, u, WIND, 0.1)
    assert isinstance(batch, np.ndarray)
    for i in range(30):
        one = rk4_step(m, tuple(float(v) for v in x[:, i]), (float(u[0][i]), float(u[1][i])),
                       WIND, 0.1)
        assert one == pytest.approx(batch[:, i])


def test_dubins_car_turns_at_the_commanded_rate():
    car = DubinsCar()
    x = _sail(car, car.initial_state(0, 0, 0, 0), (0.1, 0.0), WIND, 10.0, dt=0.01)
    assert x[2] == pytest.approx(1.0)
    assert x[3] == 1.0  # constant speed
    radius = 1.0 / 0.1
    assert math.hypot(x[0], x[1] - radius) == pytest.approx(radius, rel=1e-6)
