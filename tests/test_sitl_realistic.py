"""The realistic boat: contract, no-go zone, turn rate, yaw lag, and sailable by the law."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.core.fields import SineSlalomField
from companion.core.frames import Wind
from companion.core.law import BoatState, ControlGains, control_step
from companion.sim.models import BoatModel, PaperSailboat, make_model, rk4_step
from companion.sim.realistic import RealisticSailboat
from tests.sitl_client import Client
from tests.sitl_process import SitlProcess

NORTHERLY = Wind(2.0, -math.pi / 2)  # 2 m/s from the north: blowing toward -x2
DT = 0.01


def _run(boat, x, u, seconds: float, wind: Wind = NORTHERLY):
    for _ in range(round(seconds / DT)):
        x = rk4_step(boat, x, u, wind, DT)
    return x


def _heading_for_twa(twa_deg: float) -> float:
    """Mission heading with the (northerly) true wind twa_deg off the bow, on port tack."""
    return math.radians(90.0 - twa_deg)


def test_meets_the_model_contract_and_batch_matches_scalar():
    boat = make_model("realistic", {"yaw_lag": 0.3})
    assert isinstance(boat, BoatModel) and boat.n_states == 5
    rng = np.random.default_rng(0)
    xs = np.array([rng.uniform(-5, 5, 6), rng.uniform(-5, 5, 6), rng.uniform(-3, 3, 6),
                   rng.uniform(0, 3, 6), rng.uniform(-1, 1, 6)])  # fmt: skip
    us = np.array([rng.uniform(-0.7, 0.7, 6), rng.uniform(0, 1.5, 6)])
    batch = boat.derivative(tuple(xs), tuple(us), NORTHERLY)
    for i in range(6):
        one = boat.derivative(tuple(float(r[i]) for r in xs), (us[0, i], us[1, i]), NORTHERLY)
        assert np.allclose([row[i] for row in batch], one)


@pytest.mark.parametrize("twa", [30.0, 35.0])
def test_no_go_zone_close_to_the_wind(twa):
    boat = RealisticSailboat()
    sheets = np.radians(np.arange(0, 91, 5))  # every sheet setting, one boat each, as a batch
    x0 = np.array(boat.initial_state(0, 0, _heading_for_twa(twa), 0.0), dtype=float)
    x = _run(boat, np.repeat(x0[:, None], len(sheets), axis=1),
             (np.zeros_like(sheets), sheets), 30.0)
    assert np.all(x[3] < 0.05), np.degrees(sheets[x[3] >= 0.05])


def test_sails_on_a_reach_and_the_paper_boat_has_no_no_go_zone():
    boat = RealisticSailboat()
    reach = _run(boat, boat.initial_state(0, 0, _heading_for_twa(90), 0.0), (0.0, 0.7), 40.0)
    assert reach[3] > 1.0
    paper = PaperSailboat()
    close = _run(paper, paper.initial_state(0, 0, _heading_for_twa(30), 0.0), (0.0, 0.3), 40.0)
    assert close[3] > 0.5  # what the realistic boat is for: the paper's boat points anywhere


def test_turn_rate_per_unit_speed_is_five_times_the_papers_with_a_lag():
    boat = RealisticSailboat()
    x = boat.initial_state(0, 0, 0.0, 1.5)
    u = (math.pi / 4, 0.7)  # full rudder to starboard
    d0 = boat.derivative(x, u, NORTHERLY)
    assert d0[2] == 0.0 and d0[4] < 0.0  # no turn yet, the yaw rate starts to build
    x = _run(boat, x, u, boat.yaw_lag)
    r_target = -boat.turn_rate_per_speed * x[3]
    assert x[4] / r_target == pytest.approx(1 - math.exp(-1), abs=0.1)
    x = _run(boat, x, u, 5 * boat.yaw_lag)
    assert -x[4] / x[3] == pytest.approx(1.0, rel=0.1)  # 1 rad/m (lagging v); paper: 0.2


@pytest.mark.parametrize("effectiveness", [0.2, 1.0])
def test_the_law_sails_a_slalom_that_stays_out_of_the_no_go_zone(effectiveness):
    """Paper eq. 29 with the paper's rho2 (0.2) or the boat's own (1.0), on a slalom whose
    slope stays within 27 deg of the beam reach."""
    boat = RealisticSailboat()
    field = SineSlalomField(amplitude=5.0, wavelength=10.0, gain=0.1)
    gains = ControlGains(rudder_effectiveness=effectiveness)
    x = boat.initial_state(0.0, 0.0, 0.0, 1.0)
    errors = []
    for k in range(round(200 / DT)):
        if k % 10 == 0:  # the law at 10 Hz
            cmd = control_step(field, gains, BoatState(*x[:4]), NORTHERLY.toward)
            u = (float(cmd.rudder), float(cmd.sail))
        x = rk4_step(boat, x, u, NORTHERLY, DT)
        if k * DT > 60:
            errors.append(float(field.cross_track(x[0], x[1])))
    assert x[0] > 180.0  # about 1.3 m/s along the course
    assert math.sqrt(np.mean(np.square(errors))) < 0.5


@pytest.mark.e2e
def test_sitl_runs_the_realistic_model():
    args = ["--speedup", "10", "--model", "realistic", "--model-param", "yaw_lag=0.5",
            "--start-speed", "1.5", "--home", "48,-4,0,90"]  # fmt: skip
    with SitlProcess(args) as sitl:
        c = Client(sitl.tcp)
        try:
            c.conn.wait_heartbeat(timeout=15)
            c.stream_all(10)
            att = c.wait(
                "ATTITUDE", lambda m: m.yawspeed > 0.3, each=lambda: c.override(ch1=2000, ch3=1800)
            )
            assert att.yawspeed < 1.6  # at most 1 rad/m at about 1.5 m/s
        finally:
            c.close()
