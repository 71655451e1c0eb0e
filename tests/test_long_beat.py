"""Few tacks on a long beat, and no irons (issue 20, item 6): the corridor that grows between
the laylines (``sailing.corridor_max_m``), the beat that tacks at its edges and on the
laylines, tacks that end on the new tack on both boats, and a tack counted everywhere as the
bow crossing the wind's eye. Offline: no process is started."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from companion.core.corridor import XTRACK_MAX, Corridor
from companion.core.fields import LineField
from companion.core.frames import Wind
from companion.core.gates import Gate
from companion.core.guidance import BEAT, RECOVER, TackingParams, situation, tack_toward_path
from companion.core.law import BoatState
from companion.core.metrics import tacks
from companion.mission import MissionError, parse_mission
from companion.mission.model import BoatSpec
from companion.sim.simulate import corridor_for, simulate, tacking_for
from tests.conftest import MISSIONS

BEAT_M = 1200.0  # [m] the beat


def _beat_text(model: str, sailing: str = "") -> str:
    """A straight path dead upwind (wind from the north, the path toward +x2 = north with
    the default frame's +x1 east), a 10 m gate 1.2 km up it: the long beat alone."""
    return f"""
name: long-beat
path: {{kind: line, from: [0, 0], to: [0, {BEAT_M + 100:g}]}}
gates:
  - {{center: [0, {BEAT_M:g}], width_m: 10, direction_deg: 90}}
wind: {{speed_mps: 4, from_compass_deg: 0}}
boat: {{model: {model}}}
{sailing}
start: {{x1_m: 0, x2_m: 0, heading_deg: 35, speed_mps: 1}}
end: {{duration_s: 3000}}
"""


def _course_text(model: str, sailing: str = "") -> str:
    """The issue's 4.5 km course: four 10 m gates, wind 4 m/s from the north; its second leg
    is the 1.2 km beat."""
    return f"""
name: four-gates
path: {{kind: through_gates}}
gates:
  - {{center: [0, 0], width_m: 10}}
  - {{center: [1500, 0], width_m: 10}}
  - {{center: [1500, 1200], width_m: 10}}
  - {{center: [0, 1500], width_m: 10}}
wind: {{speed_mps: 4, from_compass_deg: 0}}
boat: {{model: {model}}}
{sailing}
end: {{duration_s: 4000}}
"""


def _flown(text: str):
    """(trajectory, tack done at each sample, recoveries from irons begun) of one boat."""
    mission = parse_mission(text)
    traj = simulate(mission)
    assert mission.wind is not None and traj.mode is not None
    done = tacks(traj.state[:, 2, 0], mission.wind.toward)
    mode = traj.mode[:, 0]
    irons = int(np.count_nonzero((mode[1:] == RECOVER) & (mode[:-1] != RECOVER)))
    return traj, done, irons


# --- the corridor ------------------------------------------------------------------------------

def test_the_default_corridor_is_todays_funnel_and_the_long_beat_one_grows_between_laylines():
    gate = (Gate((100.0, 0.0), 10.0, 0.0),)
    slope = math.tan(TackingParams().close_hauled)
    default = Corridor.from_gates(gate)
    wide = Corridor.from_gates(gate, long_beat=100.0, layline_slope=slope)
    x = np.array([99.0, 95.0, 90.0, 60.0, 0.0, -900.0])
    along = 100.0 - x
    w0, w = default.ahead(0, x, 0.0 * x), wide.ahead(0, x, 0.0 * x)
    assert np.allclose(w0.half_width, np.minimum(2.5 + 0.5 * along, XTRACK_MAX))
    assert np.allclose(w.half_width, np.maximum(w0.half_width,
                                                np.minimum(2.5 + slope * along, 100.0)))
    assert w.half_width[-1] == 100.0 and w0.half_width[0] == 3.0
    assert w.half_width[0] == pytest.approx(2.5 + slope)  # the laylines open faster
    # the funnel's rules near the gate are today's; the laylines are sailed to all the way up
    assert list(w.near) == list(w0.near) == [True, True, True, False, False, False]
    assert all(w.laid) and list(w0.laid) == list(w0.near)
    for xi in x:  # one boat, in floats, sees what the batch sees
        one = wide.ahead(0, float(xi), 0.0)
        assert type(one.half_width) is float
        assert one.half_width == pytest.approx(float(w.half_width[list(x).index(xi)]))
    # past the last gate: ArduPilot's 10 m, whatever the beat's widest
    assert wide.ahead(1, 0.0, 0.0).half_width == XTRACK_MAX


def test_corridor_max_m_is_read_and_checked():
    mission = parse_mission(_beat_text("ardupilot", "sailing: {corridor_max_m: 100}"))
    assert mission.sailing.corridor_max == 100.0
    corridor = corridor_for(mission)
    assert corridor.long_beat == 100.0
    # the funnel's edges are laylines at the mission's own beating angle (the polar's best VMG
    # angle since issue 20's beat: 42 deg for the ArduPilot-like boat)
    params = tacking_for(mission)
    assert params is not None
    assert corridor.layline_slope == pytest.approx(math.tan(params.close_hauled))
    assert parse_mission(_beat_text("ardupilot")).sailing.corridor_max == XTRACK_MAX
    for sailing, words in [
        ("sailing: {corridor_max_m: 5}", "bad.yaml:8: sailing.corridor_max_m: must be at least "
                                         "ArduPilot's SAIL_XTRACK_MAX, 10 m"),
        ("sailing: {corridor_max_m: x}", "sailing.corridor_max_m: must be a number"),
    ]:
        with pytest.raises(MissionError) as info:
            parse_mission(_beat_text("ardupilot", sailing), "bad.yaml")
        assert "\n" not in str(info.value) and words in str(info.value)
    with pytest.raises(MissionError, match=r"sailing\.corridor_max_m: needs no_go_deg"):
        parse_mission(_beat_text("paper", "sailing: {corridor_max_m: 50}"))


# --- the long beat -----------------------------------------------------------------------------

@pytest.mark.parametrize("model", ["ardupilot", "realistic"])
def test_a_wide_corridor_beats_1200_m_in_at_most_10_tacks_and_ends_every_tack_on_the_new_one(
        model):
    traj, done, irons = _flown(_beat_text(model, "sailing: {corridor_max_m: 100}"))
    assert traj.summary().all_gates
    x = traj.state[:, :, 0]
    assert 2 <= np.count_nonzero(done) <= 10
    assert np.max(np.abs(x[:, 0])) < 100.0 + 10.0  # inside the corridor, but a tack's overshoot
    assert irons == 0


@pytest.mark.parametrize("model", ["ardupilot", "realistic"])
def test_the_default_corridor_tacks_no_more_than_its_geometry_needs(model):
    """About L tan(beta) / (2 w) tacks over a beat of length L in a corridor of half-width w
    (the pace spec's section 4), beta the beating angle; not many fewer either: the boat
    uses the 10 m corridor, not a wider one (the field's pull had tacked it metres from the
    path, under the paper's law: a stall in irons a tack on the realistic boat)."""
    text = _beat_text(model)
    traj, done, irons = _flown(text)
    assert traj.summary().all_gates
    params = tacking_for(parse_mission(text))  # beta: the boat's own beating angle
    assert params is not None
    geometry = BEAT_M * math.tan(params.close_hauled) / (2.0 * XTRACK_MAX)
    n = np.count_nonzero(done)
    assert 0.7 * geometry <= n <= geometry
    assert np.max(np.abs(traj.state[:, 0, 0])) < XTRACK_MAX + 5.0
    assert 20 * irons <= n


@pytest.mark.parametrize(("model", "most"), [("ardupilot", 10), ("realistic", 12)])
def test_the_four_gate_course_with_a_wide_corridor(model, most):
    """The issue's 4.5 km course as a mission: every gate, at most 10 tacks on the beat (the
    leg to the third gate) on the ArduPilot-like boat (the issue's figure; the realistic boat,
    beating at 58 deg, 11), irons at most once per 20 tacks; the boat stays within the
    corridor of the path it beats along."""
    traj, done, irons = _flown(_course_text(model, "sailing: {corridor_max_m: 100}"))
    s = traj.summary()
    assert s.all_gates
    on_beat = traj.next_gate[:, 0] == 2
    assert np.count_nonzero(done & on_beat) <= most
    assert 20 * irons <= max(np.count_nonzero(done), 20)
    race = traj.race
    assert race is not None
    x = traj.state[:, :, 0]
    k = np.flatnonzero(on_beat)
    off = race.cross_track(x[k, 0], x[k, 1], traj.next_gate[k, 0])
    assert np.max(off) < 100.0 + 10.0


def test_the_four_gate_course_on_the_ardupilot_boat_within_2250_s():
    traj, _, _ = _flown(_course_text("ardupilot", "sailing: {corridor_max_m: 100}"))
    s = traj.summary()
    assert s.all_gates and s.time_to_last_gate is not None
    assert s.time_to_last_gate <= 2250.0


# --- a tack counted as the bow through the wind's eye ------------------------------------------

def test_a_tack_is_the_bow_through_the_eye_once_per_crossing_in_any_mode():
    eye_toward = math.pi  # the wind blows toward -x1: the eye at 0
    bow = np.radians([50.0, 20.0, 4.0, -4.0, 6.0, -3.0, 2.0, -40.0, -50.0])
    assert np.count_nonzero(tacks(bow, eye_toward)) == 1  # a bow wavering head to wind: once
    gybe = np.radians([120.0, 160.0, 178.0, -178.0, -160.0, -120.0])
    assert np.count_nonzero(tacks(gybe, eye_toward)) == 0  # through dead downwind: a gybe
    back = np.radians([50.0, 0.0, -30.0, 0.0, 50.0])  # across and back again: two tacks
    assert np.flatnonzero(tacks(back, eye_toward)).tolist() == [2, 4]
    # a batch, one wind per boat: the same crossings as each boat alone
    headings = np.stack([bow, bow + math.pi / 2], axis=1)
    winds = np.array([eye_toward, eye_toward + math.pi / 2])
    batch = tacks(headings, winds)
    assert batch.shape == headings.shape
    assert np.array_equal(batch[:, 1], tacks(headings[:, 1], float(winds[1])))
    assert np.array_equal(batch[:, 0], tacks(bow, eye_toward))


def test_stopped_near_the_path_it_bears_away_on_the_bows_side_not_through_the_wind():
    """In irons within half the corridor of the path either tack closes on it: the bow's side
    (the shorter turn; the other tacks a stopped boat through the wind). Further off, the
    tack toward the path."""
    line = LineField((0.0, 0.0), (100.0, 0.0))
    wind = Wind(3.0, math.pi)
    corridor = Corridor.from_gates((), widest=5.0)
    p = TackingParams()

    def seen(x2: float, heading_deg: float):
        return situation(line, p, BoatState(0.0, x2, math.radians(heading_deg), 0.1), wind,
                         corridor, 0, 0.0)

    assert tack_toward_path(p, seen(0.5, -47.0)) == -1.0  # left of the path, bow to port
    assert tack_toward_path(p, seen(-0.5, 47.0)) == 1.0
    assert tack_toward_path(p, seen(4.0, 20.0)) == -1.0  # 4 m off: toward the path


def test_the_sweep_counts_tacks_as_eye_crossings_and_few_irons_on_both_boats():
    """The realistic slalom dead upwind: the sweep's tacks are the bow's crossings of the
    eye, and at most one recovery from irons per 20 tacks on either boat (the issue counted
    a stall in almost every tack of the realistic boat)."""
    from companion.mission import load_mission
    from companion.sim.sweep import sweep

    for model in ("realistic", "ardupilot"):
        mission = load_mission(MISSIONS / "realistic-slalom.yaml")
        mission = replace(mission, boat=BoatSpec(model, {}))
        result = sweep(mission, directions=4)
        assert np.all(result.passed == 6), model
        assert result.tacks[1, 0] > 10  # from 90 deg: dead upwind
        assert 20 * result.recoveries.sum() <= result.tacks.sum(), model


_KNIFE_EDGE = """
name: knife-edge
path: {kind: through_gates}
gates:
  - {center: [0, 0], width_m: 10}
  - {center: [0, 400], width_m: 10}
wind: {speed_mps: 4, from_compass_deg: 45}
boat: {model: realistic}
start: {x1_m: 0, x2_m: -20, heading_deg: 0}
end: {after_last_gate: true, duration_s: 2000}
"""


def test_a_straight_leg_exactly_at_the_no_go_angle_is_beaten_not_followed_along_its_edge(
        monkeypatch):
    """400 m due north in 4 m/s from 45 deg, the realistic boat's no-go angle to the degree:
    the field points 1e-15 outside the zone, and the boat followed the leg along the zone's
    edge, slowly (on the 4.5 km course's second leg, 0.91 m/s for 520 s). A straight path
    heading within half the band outside the zone is beaten (at the polar's 58 deg): 12 %
    quicker here. The ArduPilot-like boat, which beats at 42 deg, has no such band."""
    mission = parse_mission(_KNIFE_EDGE, "knife-edge.yaml")
    params = tacking_for(mission)
    assert params is not None
    assert params.no_go < params.straight_beat < params.close_hauled
    beaten = simulate(mission)
    monkeypatch.setattr(TackingParams, "straight_beat", property(lambda p: p.no_go))
    followed = simulate(mission)
    (b0, b1), (f0, f1) = beaten.pass_time[0], followed.pass_time[0]
    assert np.isfinite([b0, b1, f0, f1]).all()
    assert b1 - b0 < 0.93 * (f1 - f0)
    on_leg = (beaten.t > b0) & (beaten.t < b1)
    assert beaten.mode is not None and np.mean(beaten.mode[on_leg, 0] == BEAT) > 0.5
    ardupilot = tacking_for(replace(mission, boat=BoatSpec("ardupilot", {})))
    assert ardupilot is not None and ardupilot.straight_beat == ardupilot.no_go
