"""The plant models: the paper's sailboat behaves as a sailboat, RK4 converges, one = batch."""

import math
from dataclasses import replace

import numpy as np
import pytest

from companion.core.frames import Current, Wind
from companion.mission import Origin, load_mission
from companion.mission.loader import MissionError, parse_mission, placed
from companion.sim.models import (
    DubinsCar,
    InCurrent,
    PaperSailboat,
    make_model,
    rk4_step,
    wind_over_water,
    with_current,
)
from companion.sim.simulate import simulate
from tests.sitl_process import ROOT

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


# --- water that moves: a current over every model (issue 22, item 6) ----------------------

CROSS = Current(0.5, 0.0)  # 0.5 m/s setting along +x1, across the paper's wind (toward -x2)
MODELS = ("paper", "realistic", "ardupilot", "dubins")


def _ground(model, x0, u, wind, current, seconds, dt=0.05):
    return _sail(InCurrent(model, current), x0, u, wind, seconds, dt)


@pytest.mark.parametrize("name", MODELS)
def test_a_boat_holding_its_heading_drifts_at_the_currents_velocity(name):
    """Galilean: in a uniform current the water and the boat in it move together. The boat
    in current c under the wind w over the ground sails through the water exactly as a boat
    in still water under the wind w - c; over the ground it is that track plus c t."""
    boat = make_model(name)
    x0, u, seconds = boat.initial_state(0.0, 0.0, 0.4, 1.0), (0.0, 0.7), 20.0
    c1, c2 = CROSS.components
    in_current = np.array(_ground(boat, x0, u, WIND, CROSS, seconds))
    still = np.array(_sail(boat, x0, u, wind_over_water(WIND, CROSS), seconds))
    assert in_current[2:] == pytest.approx(still[2:], abs=1e-9)  # heading, speed: the water's
    assert in_current[0] - still[0] == pytest.approx(c1 * seconds, abs=1e-9)
    assert in_current[1] - still[1] == pytest.approx(c2 * seconds, abs=1e-9)


def test_a_boat_at_rest_in_calm_air_goes_where_the_water_goes():
    boat = PaperSailboat()
    current = Current.from_compass(0.3, toward_compass_deg=45.0)  # setting north-east
    x = _ground(boat, boat.initial_state(0.0, 0.0, 1.0, 0.0), (0.0, 0.0), Wind(0.0, 0.0),
                current, 10.0)
    assert (x[0], x[1]) == pytest.approx((3.0 / math.sqrt(2), 3.0 / math.sqrt(2)), abs=1e-9)
    assert x[2] == 1.0


def test_the_sail_sees_the_wind_over_the_water():
    """A boat at rest in a current setting down the wind at the wind's speed feels no air at
    all: no thrust; against it, twice the wind."""
    boat = PaperSailboat()
    x, u = (0.0, 0.0, 0.0, 0.0), (0.0, 0.6)  # beam on to the paper's wind
    with_the_wind = InCurrent(boat, Current(2.0, -math.pi / 2)).derivative(x, u, WIND)
    assert with_the_wind[3] == pytest.approx(0.0, abs=1e-12)
    against = InCurrent(boat, Current(2.0, math.pi / 2)).derivative(x, u, WIND)[3]
    double = boat.derivative(x, u, Wind(4.0, -math.pi / 2))[3]
    assert against == pytest.approx(double)


def test_a_still_current_is_the_same_model_and_the_paper_slalom_bit_identical():
    boat = PaperSailboat()
    assert with_current(boat, None) is boat
    assert with_current(boat, Current(0.0, 1.0)) is boat
    mission = load_mission(ROOT / "missions" / "paper-slalom.yaml")
    plain = simulate(mission)
    still = simulate(replace(mission, current=Current(0.0, 1.0)))
    assert np.array_equal(plain.state, still.state)
    assert plain.summary().all_gates


def test_the_guidance_under_a_cross_current_keeps_every_gate_of_the_paper_slalom():
    """A 0.2 m/s current across the path: the field-following law still takes every gate (it
    steers on where the boat is, wherever the water put it), with a larger cross-track
    error than in still water."""
    mission = load_mission(ROOT / "missions" / "paper-slalom.yaml")
    still = simulate(mission).summary()
    across = simulate(replace(mission, current=Current(0.2, math.pi / 2))).summary()
    assert across.all_gates
    assert across.cross_track_rms > still.cross_track_rms


def test_the_mission_current_is_a_compass_set_re_expressed_with_the_frame():
    text = (ROOT / "missions" / "paper-slalom.yaml").read_text()
    mission = parse_mission(text + "current:\n  speed_mps: 0.4\n  toward_compass_deg: 90\n")
    assert mission.current is not None
    assert mission.current.components == pytest.approx((0.4, 0.0))  # east is +x1
    turned = placed(mission, Origin(48.0, -4.5, x1_bearing_deg=0.0))  # +x1 north now
    assert turned.current is not None
    assert turned.current.toward_compass_deg(0.0) == pytest.approx(90.0)
    assert turned.current.components == pytest.approx((0.0, -0.4), abs=1e-12)  # east = -x2
    assert parse_mission(text).current is None


@pytest.mark.parametrize(("section", "says"), [
    ("current:\n  speed_mps: -1\n  toward_compass_deg: 0\n", "current.speed_mps: must be between"),
    ("current:\n  speed_mps: 1\n", "current.toward_compass_deg: is required"),
    ("current:\n  speed_mps: 1\n  from_compass_deg: 0\n", "current.toward_compass_deg"),
])
def test_a_bad_current_is_one_line_naming_the_field(section, says):
    text = (ROOT / "missions" / "paper-slalom.yaml").read_text()
    with pytest.raises(MissionError, match=says) as err:
        parse_mission(text + section, "m.yaml")
    assert "\n" not in str(err.value) and str(err.value).startswith("m.yaml")
