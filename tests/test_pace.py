"""Polars and the pace bound (issue 20): the steady best-trim polar of the built-in boats from
their models, the speed made good along a leg, and the bound of a course against the
simulator. Offline, no process."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from companion.core.frames import Wind
from companion.core.pace import pace, pace_bound, pace_legs
from companion.core.polar import Polar
from companion.core.tacking import TackingParams, beat_angle_for, tacking_for
from companion.mission import load_mission, parse_mission
from companion.mission.model import BoatSpec
from companion.sim.models import make_model, rk4_step
from companion.sim.sailing import best_polar, course_points, mission_pace_bound
from companion.sim.simulate import simulate


def _steady(model_name: str, twa: float, sheet: float, wind_speed: float = 3.0) -> float:
    """The speed after a minute holding ``twa`` off the wind at a fixed sheet, one boat."""
    model, wind = make_model(model_name), Wind(wind_speed, math.pi)
    x = model.initial_state(0.0, 0.0, twa, wind_speed)
    for _ in range(600):
        x = rk4_step(model, x, (0.0, sheet), wind, 0.1)
    return float(x[3])


@pytest.mark.parametrize("model", ["realistic", "ardupilot"])
@pytest.mark.parametrize("twa_deg", [60, 90, 135])
def test_the_polar_is_the_fastest_steady_speed_over_the_sheets(model, twa_deg):
    polar = best_polar(make_model(model), 3.0)
    i = polar.angles.index(min(polar.angles, key=lambda a: abs(a - math.radians(twa_deg))))
    twa, best, sheet = polar.angles[i], polar.speeds[i], polar.sheets[i]
    # one boat, simulated on its own at the polar's sheet, makes the polar's speed ...
    assert _steady(model, twa, sheet) == pytest.approx(best, abs=0.01)
    # ... and 10 deg either way of it (within the sheet's range) is slower
    for other in (sheet - math.radians(10.0), sheet + math.radians(10.0)):
        if 0.0 <= other <= math.pi / 2:
            assert _steady(model, twa, other) < best


@pytest.mark.parametrize("model", ["realistic", "ardupilot"])
@pytest.mark.parametrize("wind_speed", [1.0, 4.0])
def test_the_polars_two_passes_keep_the_best_of_every_sheet_outside_the_no_go_zone(
        model, wind_speed):
    """The sheets every 5 deg, then every degree around the fastest, keep the sheet and the
    speed that trying every degree keeps, to the bit, at every angle off the wind but inside
    the realistic boat's no-go zone (its keel's stiction chatter there is not one-peaked)."""
    from companion.sim import sailing

    boat = make_model(model)
    polar = best_polar(boat, wind_speed)
    twa = np.asarray(polar.angles)
    every = sailing._steady_speeds(boat, wind_speed, twa,
                                   np.broadcast_to(np.arange(91), (len(twa), 91)))
    best = np.argmax(every, axis=1)
    outside = twa > TackingParams().no_go
    assert outside.sum() > 130
    assert np.array_equal(np.asarray(polar.speeds)[outside],
                          every[np.arange(len(twa)), best][outside])
    assert np.array_equal(np.asarray(polar.sheets)[outside],
                          np.minimum(np.radians(best[outside]), sailing.SAIL_MAX))
    if model == "ardupilot":  # no chatter: the same everywhere
        assert np.array_equal(polar.speeds, every[np.arange(len(twa)), best])


def test_the_ardupilot_boat_beats_best_near_42_deg_not_at_no_go_plus_10():
    """The issue's figure: the best VMG upwind at about 42 deg (1.16 m/s in 3 m/s), against
    1.06 at the guidance's 55 deg."""
    polar = best_polar(make_model("ardupilot"), 3.0)
    angle, vmg = polar.best_beat()
    assert 38.0 <= math.degrees(angle) <= 46.0
    at_55 = polar.speed(math.radians(55.0)) * math.cos(math.radians(55.0))
    assert vmg > at_55 + 0.05
    # the polar's own apparent wind: forward of the true wind upwind, aft of it downwind
    assert all(a <= t + 1e-9 for a, t in zip(polar.apparent, polar.angles, strict=True))


def test_made_good_is_the_legs_own_speed_on_a_reach_and_the_beat_upwind():
    polar = best_polar(make_model("ardupilot"), 3.0)
    fastest = polar.angles[int(np.argmax(polar.speeds))]  # a reach: straight is best
    good, heading = polar.made_good(fastest)
    assert good == pytest.approx(max(polar.speeds)) and heading == pytest.approx(fastest)
    beam = math.radians(90.0)  # near it, within a percent of its own speed (never below)
    good, heading = polar.made_good(beam)
    assert polar.speed(beam) <= good <= 1.01 * polar.speed(beam)
    good, heading = polar.made_good(0.0)  # dead upwind: on the beating angle
    assert (good, abs(heading)) == pytest.approx(polar.best_beat()[::-1])
    good_s, heading_s = polar.made_good(-math.radians(20.0))  # either side alike
    good_p, heading_p = polar.made_good(math.radians(20.0))
    assert good_s == pytest.approx(good_p) and heading_s == pytest.approx(-heading_p)


@pytest.mark.parametrize("model", ["realistic", "ardupilot"])
def test_a_leg_off_the_wind_axis_is_made_good_on_both_tacks_not_on_the_favoured_one(model):
    """The best speed made good along a beat 10-25 deg off the wind's axis is the two best
    beats sailed in turn, the upwind VMG over cos(leg): the favoured tack's own VMG, the
    largest V(h) cos(h - leg) of one heading, is more, and no course makes it to the mark.
    A beam reach is made good at about its own speed, never at a heading off the line."""
    polar = best_polar(make_model(model), 3.0)
    _, up = polar.best_beat()
    for deg in (10.0, 25.0):
        leg = math.radians(deg)
        good, _ = polar.made_good(leg)
        assert good == pytest.approx(up / math.cos(leg), rel=0.01)
        one_heading = max(v * math.cos(a - leg)
                          for a, v in zip(polar.angles, polar.speeds, strict=True))
        assert good < 0.95 * one_heading
    beam = math.radians(90.0)
    assert polar.speed(beam) <= polar.made_good(beam)[0] <= 1.005 * polar.speed(beam)


def _two_headings_brute_force(polar, bearing: float) -> float:
    """The best made good along ``bearing`` straight (the polar interpolated there) or by any
    two of the table's headings sailed in turn (either tack), every pair tried: what
    ``made_good`` finds on the polar's hull."""
    a = np.concatenate((-np.asarray(polar.angles[::-1]), np.asarray(polar.angles)))
    v = np.asarray(polar.speeds[::-1] + polar.speeds)
    p = v * np.exp(1j * (a - bearing))  # the bearing along +real
    pi, pj = p[:, None], p[None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = -pi.imag / (pj.imag - pi.imag)  # where the chord crosses the bearing's line
        x = pi.real + s * (pj.real - pi.real)
    ok = (s >= 0.0) & (s <= 1.0) & np.isfinite(x)
    return max(polar.speed(bearing), float(np.max(np.where(ok, x, 0.0))))


@pytest.mark.parametrize("model", ["realistic", "ardupilot"])
def test_made_good_is_the_best_of_every_two_headings(model):
    """The hull (built once per polar, so that a 60,000-leg course's bound is quick) gives
    what trying every pair of headings gives, at every bearing: no less than the leg sailed
    straight, no more than one heading's best VMG, its heading on the bearing's side."""
    polar = best_polar(make_model(model), 3.0)
    for deg in np.arange(-180.0, 180.0, 2.5):
        b = math.radians(deg)
        good, heading = polar.made_good(b)
        assert good == pytest.approx(_two_headings_brute_force(polar, b), rel=1e-9, abs=1e-12)
        one = max(v * math.cos(a - abs(b)) for a, v in zip(polar.angles, polar.speeds,
                                                           strict=True))
        assert polar.speed(b) - 1e-12 <= good <= max(one, polar.speed(b)) + 1e-12
        assert abs(deg) in (0.0, 180.0) or heading * deg > 0


def test_a_becalmed_polar_makes_nothing_good_and_its_legs_never_end():
    calm = Polar(0.0, tuple(math.radians(a) for a in (0, 90, 180)), (0.0,) * 3, (0.0,) * 3,
                 (0.0,) * 3)
    assert [calm.made_good(math.radians(d))[0] for d in (0, 60, 180)] == [0.0, 0.0, 0.0]
    assert pace_bound([(0.0, 0.0), (10.0, 0.0)], 0.0, calm) == math.inf


def test_the_bound_adds_each_legs_length_over_its_speed_made_good():
    polar = best_polar(make_model("realistic"), 3.0)
    toward = -math.pi / 2  # the wind from +x2
    points = [(0.0, 0.0), (200.0, 0.0), (200.0, 150.0), (0.0, 0.0)]
    found = pace_legs(points, toward, polar)
    assert [leg.direct for leg in found][1] is False  # dead upwind: on two tacks
    assert found[0].time == pytest.approx(200.0 / polar.made_good(math.pi / 2)[0])
    assert found[0].time <= 200.0 / polar.speed(math.pi / 2)
    assert found[1].time == pytest.approx(150.0 / polar.best_beat()[1])
    assert pace_bound(points, toward, polar) == pytest.approx(sum(leg.time for leg in found))
    assert math.isnan(pace(math.nan, 10.0)) and pace(20.0, 10.0) == 2.0


@pytest.mark.parametrize("model", ["realistic", "ardupilot"])
@pytest.mark.parametrize("name", ["windward-leeward", "loop", "realistic-slalom"])
def test_no_run_beats_the_bound(name, model):
    """A lower bound: the simulated boat, in several winds, never sails faster than it."""
    mission = replace(load_mission(name), boat=BoatSpec(model, {}))
    assert mission.wind is not None
    points = course_points(mission)
    assert len(points) == (mission.race.count if mission.race else len(mission.gates))
    for from_deg in (0.0, 90.0, 200.0):
        wind = Wind.from_compass(float(mission.wind.speed), from_deg)
        bound = mission_pace_bound(mission, wind)
        assert bound is not None and bound > 0.0
        traj = simulate(mission, wind=wind)
        passed = traj.pass_time[0]
        if np.isfinite(passed).all():
            assert passed[-1] - passed[0] > bound


@pytest.mark.parametrize("model", ["realistic", "ardupilot"])
def test_the_guidance_beats_at_the_polars_best_vmg_angle(model):
    """The beating angle is the polar's best VMG angle for the boat and the wind speed (issue
    20, item 2), not no-go + 10 deg."""
    for wind_speed in (1.0, 2.0, 3.0, 4.0, 6.0):
        polar = best_polar(make_model(model), wind_speed)
        best, vmg = polar.best_beat()
        angle = beat_angle_for(model, wind_speed)
        assert angle == pytest.approx(best, abs=math.radians(2.5))
        assert polar.speed(angle) * math.cos(angle) >= 0.985 * vmg
    text = load_mission("realistic-slalom").source
    with open(text, encoding="utf-8") as f:  # the boat's own defaults (no-go included)
        mission = parse_mission(f.read().replace("model: realistic", f"model: {model}"))
    params = tacking_for(mission)
    assert params is not None and mission.wind is not None
    best, _ = best_polar(make_model(model), float(mission.wind.speed)).best_beat()
    assert params.close_hauled == pytest.approx(best, abs=math.radians(2.5))
    assert params.close_hauled >= params.no_go + params.band
    assert beat_angle_for("paper", 3.0) is None


def test_beating_dead_upwind_makes_good_what_the_polar_says():
    """The ArduPilot-like boat beating up a long line dead into a 3 m/s wind makes good at
    least 90 % of its polar's best VMG (1.17 m/s), more than the 1.06 m/s of no-go + 10 deg."""
    text = """
name: beat
path: {kind: through_gates}
gates:
  - {center: [0, 0], width_m: 10}
  - {center: [0, 300], width_m: 10}
wind: {speed_mps: 3, from_compass_deg: 0}
boat: {model: ardupilot}
end: {after_last_gate: true, duration_s: 900}
"""
    mission = parse_mission(text, "beat.yaml")
    traj = simulate(mission)
    passed = traj.pass_time[0]
    assert np.isfinite(passed).all()
    made_good = 300.0 / (passed[1] - passed[0])
    _, vmg = best_polar(make_model("ardupilot"), 3.0).best_beat()
    assert made_good >= 0.9 * vmg
    old = TackingParams(no_go=math.radians(45.0))
    slow = simulate(mission, tacking=old).pass_time[0]
    assert passed[1] - passed[0] < slow[1] - slow[0]
