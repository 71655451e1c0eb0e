"""Straight legs, turns at the items, and turns that go wide (issue 20 items 4 and 5; issue 21
item 3's errors that say the fix)."""

from __future__ import annotations

import itertools
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from companion.core.gate_path import GatePathField, _curvatures, _hermite
from companion.core.gates import Gate
from companion.core.geo import LocalFrame
from companion.core.legs import BULB_RADIUS, bulb
from companion.core.marks import PORT, Mark, rounding
from companion.core.race import CourseItemError, GateSpec, lay_race
from companion.mission import MissionError, load_mission
from companion.mission.course import origin_from_buoys, wide_lines
from companion.mission.plan_files import read_plan
from companion.sim.simulate import simulate

DATA = Path(__file__).parent / "data"
LONG = [(0.0, 0.0), (1500.0, 0.0), (1500.0, 1200.0), (0.0, 1500.0)]  # the 4.5 km


def _long_mission(tmp_path: Path) -> Path:
    path = tmp_path / "long.yaml"
    path.write_text(yaml.safe_dump({
        "name": "long-course", "path": {"kind": "through_gates"},
        "origin": {"latitude_deg": 48.3904, "longitude_deg": -4.48583},
        "gates": [{"center": list(c), "width_m": 10} for c in LONG],
        "wind": {"speed_mps": 4, "from_compass_deg": 0}, "boat": {"model": "ardupilot"},
        "end": {"after_last_gate": True, "duration_s": 5000}}))
    return path


def _off_leg(points: np.ndarray, a, b, margin: float) -> float:
    """The largest distance [m] of the path's points from the straight line a-b, over the
    part of the leg more than ``margin`` from either end (points of other legs left out)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    length = float(np.hypot(*(b - a)))
    u = (b - a) / length
    rel = points - a
    along, lat = rel @ u, rel @ np.array([-u[1], u[0]])
    own = (along > margin) & (along < length - margin) & (np.abs(lat) < 0.2 * length)
    return float(np.abs(lat[own]).max())


def test_the_long_courses_legs_are_straight_and_its_turns_g2(tmp_path):
    """The issue's 4.5 km course bowed 167 m off its first leg: now every leg is the straight
    line outside 5 turn radii of its ends, well within max(gate width, 2 R) and the 15 m
    asked, and the turns at the gates keep within the boat's radius with continuous
    curvature."""
    mission = load_mission(_long_mission(tmp_path))
    field = mission.field
    radius = field.min_turn_radius
    pts = field.points(per_segment=400)
    for a, b in itertools.pairwise(LONG):
        off = _off_leg(pts, a, b, 5.0 * radius)
        assert off <= min(15.0, max(10.0, 2.0 * radius)), (a, b, off)
    assert field.max_curvature() <= 1.0 / radius + 1e-9
    for c in LONG:  # each gate crossed at its centre (well within its 10 m)
        assert float(field.cross_track(*c)) < 1e-6
    # G2: the curvature at each joint is the same on both sides of it
    ends = _curvatures(field.controls, _hermite(np.array([0.0, 1.0])))
    assert np.allclose(ends[:-1, 1], ends[1:, 0], atol=1e-6)


def test_the_long_course_is_sailed_within_15_m_of_its_reaching_legs(tmp_path):
    """Sailed on the ArduPilot-like boat: all four gates, and on the two reaching legs (the
    first and the last) the boat keeps within 15 m of the straight line."""
    mission = load_mission(_long_mission(tmp_path))
    tr = simulate(mission)
    s = tr.summary()
    assert s.all_gates and s.gates_total == 4, s.lines()
    xy = tr.state[:, :2, 0]
    radius = mission.field.min_turn_radius
    for leg in (0, 2):  # the first and the last leg, as sailed between their gates
        a, b = LONG[leg], LONG[leg + 1]
        assert _off_leg(_sailed_between(xy, a, b, 5.0 * radius), a, b, 5.0 * radius) <= 15.0


def _sailed_between(xy, a, b, near):
    """The part of a track from its last time within ``near`` of ``a`` before it first comes
    within ``near`` of ``b`` (so that the beat beside a leg's end is not read as that leg)."""
    to_a = np.hypot(*(xy - np.asarray(a, float)).T)
    to_b = np.hypot(*(xy - np.asarray(b, float)).T)
    at_b = int(np.argmax(to_b < near))
    left_a = int(np.nonzero(to_a[:at_b] < near)[0].max())
    return xy[left_a:at_b]


def test_short_slalom_legs_keep_their_one_curve():
    """Gates closer than their two turns need keep one quintic between them (no knots added);
    legs long enough for a straight part get two knots each."""
    close = lay_race([GateSpec((5.0 * i, 1.0 * (-1) ** i), 3.0) for i in range(5)],
                     min_turn_radius=2.0)
    assert len(close.field.gates) == 5 and not close.wide
    far = lay_race([GateSpec((40.0 * i, 4.0 * (-1) ** i), 3.0) for i in range(5)],
                   min_turn_radius=2.0)
    assert len(far.field.gates) == 5 + 2 * 4 and not far.wide


def test_a_gate_course_with_buoys_3_m_apart_goes_wide():
    """Gates 3 m wide zig-zagging 3 m apart: every turn is a right angle in 4.2 m, tighter
    than the realistic boat's 2 m path radius. Refused before; now each goes wide (past the
    gate, round, back), none tighter than the boat's radius, listed the tightest first."""
    from companion.mission.loader import parse_mission

    text = yaml.safe_dump({
        "name": "tight-gates", "path": {"kind": "through_gates", "min_turn_radius_m": 2},
        "origin": {"latitude_deg": 48.3904, "longitude_deg": -4.48583},
        "gates": [{"center": [3.0 * i, 3.0 * (i % 2)], "width_m": 3} for i in range(5)],
        "wind": {"speed_mps": 3, "from_compass_deg": 0}, "boat": {"model": "realistic"},
        "controller": {"rudder_effectiveness": 1.0},
        "end": {"after_last_gate": True, "linger_s": 5, "duration_s": 900}})
    mission = parse_mission(text)
    race = mission.race
    assert len(race.wide) >= 3 and all(w.needed_m < 2.0 for w in race.wide)
    assert race.field.max_curvature() <= 0.5 + 1e-9
    lines = wide_lines(mission)
    assert lines[0].startswith(f"goes wide at {len(race.wide)} turns")
    needed = [float(line.split("needs ")[1].split(" m")[0]) for line in lines[1:]]
    assert needed == sorted(needed)  # the tightest first


def _hairpin_gates(wind_from: float) -> str:
    """Three gates 3 m wide out along a line and three back along one 3 m beside it: the
    buoys of the two lines 3 m apart, closer than the realistic boat's 4 m diameter."""
    centres = [[0, 0], [10, 0], [20, 0], [20, 3], [10, 3], [0, 3]]
    return yaml.safe_dump({
        "name": "hairpin-gates", "path": {"kind": "through_gates", "min_turn_radius_m": 2},
        "origin": {"latitude_deg": 48.3904, "longitude_deg": -4.48583},
        "gates": [{"center": c, "width_m": 3} for c in centres],
        "wind": {"speed_mps": 3, "from_compass_deg": wind_from},
        "boat": {"model": "realistic"}, "controller": {"rudder_effectiveness": 1.0},
        "end": {"after_last_gate": True, "linger_s": 5, "duration_s": 900}})


@pytest.mark.parametrize("wind_from", [0, 90, 180, 270])
def test_a_gate_course_with_buoys_3_m_apart_is_sailed_going_wide(wind_from):
    """The turn between the two lines needs a 1.46 m radius: it was refused; now it goes
    wide (past the third gate, a loop outside, back into the fourth) and the boat passes
    every gate, in order, in four winds."""
    from companion.mission.loader import parse_mission

    mission = parse_mission(_hairpin_gates(wind_from))
    assert [(w.after, w.before) for w in mission.race.wide] == [(2, 3)]
    assert mission.field.max_curvature() <= 0.5 + 1e-9
    s = simulate(mission).summary()
    assert s.all_gates and s.gates_total == 6, s.lines()


def test_a_beat_across_the_inside_of_the_hairpins_loop_does_not_go_round_it_again():
    """Wind from 240 deg: the hairpin's loop (past the third gate) comes back heading into
    the wind, and the boat beats across its inside toward the fourth gate. The foot point,
    the nearest point's continuation, slid back onto the loop's way out, the field there
    pointed out of the no-go zone, the boat followed it round the loop again, and again,
    for the 900 s of the run (gates 4-6 never reached). Beating or recovering, its progress
    along the course is held (guidance.holds_progress): every gate, well inside the time."""
    from companion.mission.loader import parse_mission

    s = simulate(parse_mission(_hairpin_gates(240))).summary()
    assert s.all_gates and s.gates_total == 6, s.lines()
    assert s.time_to_last_gate is not None and s.time_to_last_gate < 200.0


@pytest.mark.e2e  # 15 km of survey: a minute and a half
def test_a_real_survey_with_lines_closer_than_the_turning_diameter_is_sailed(tmp_path):
    """Mission Planner's terrain survey (tests/data, ORIGINS.md): parallel lines 100 m apart,
    flown by a boat whose path turns no tighter than 60 m (a 120 m diameter): each hairpin
    between two lines goes wide, and the ArduPilot-like boat passes all 14 waypoints."""
    shutil.copy(DATA / "mission_planner_top_of_the_world_short.waypoints", tmp_path)
    path = tmp_path / "survey.yaml"
    path.write_text(yaml.safe_dump({
        "name": "terrain-survey", "path": {"kind": "through_gates", "min_turn_radius_m": 60},
        "gates": {"source": "plan", "file": "mission_planner_top_of_the_world_short.waypoints",
                  "width_m": 10},
        "wind": {"speed_mps": 4, "from_compass_deg": 0}, "boat": {"model": "ardupilot"},
        "end": {"after_last_gate": True, "linger_s": 5, "duration_s": 9000}}))
    mission = load_mission(path)
    hairpins = [w for w in mission.race.wide if w.needed_m < 60.0]
    assert len(hairpins) == 6  # the six turns between lines 100 m apart
    assert mission.field.max_curvature() <= 1.0 / 60.0 + 1e-9
    s = simulate(mission).summary()
    assert s.all_gates and s.gates_total == 14, s.lines()


def _backward_legs(points: list[tuple[float, float]]) -> list[int]:
    """The waypoints whose next leg leaves backward across the line the course crosses them
    on. With no direction of its own a waypoint is crossed along the chord from its previous
    to its next neighbour (gate_path.default_directions); where the next lies behind that
    line, the course comes back the way it came right after the buoy: a turn back of more
    than 90 deg that no turn at the buoy can hold, so it goes wide."""
    out = []
    for i in range(1, len(points) - 1):
        (px, py), (x, y), (nx, ny) = points[i - 1], points[i], points[i + 1]
        if (nx - x) * (nx - px) + (ny - y) * (ny - py) < 0.0:
            out.append(i)
    return out


def _turn(points: list[tuple[float, float]], i: int) -> float:
    """[deg] the course's change of heading at waypoint ``i``, 0 to 180."""
    (px, py), (x, y), (nx, ny) = points[i - 1], points[i], points[i + 1]
    a, b = math.atan2(y - py, x - px), math.atan2(ny - y, nx - x)
    return abs(math.degrees((b - a + math.pi) % (2.0 * math.pi) - math.pi))


def test_a_sideways_step_whose_circles_do_not_join_is_laid_wider_not_an_internal_error():
    """Lines 3 m apart with their gates along them (0 deg out, 180 back) for a 4 m radius:
    a step sideways between two knots heading the same way, whose two circles were too
    close to join, fell back on one loop outside a corner it does not have, and divided by
    zero (an internal error, not a refusal). Now it is laid wider and sailable."""
    radius = 4.0
    centres = [(0.0, 0.0), (10.0, 0.0), (20.0, 0.0), (20.0, 3.0), (10.0, 3.0), (0.0, 3.0)]
    course = lay_race([GateSpec(c, 3.0, 0.0 if c[1] == 0.0 else math.pi) for c in centres],
                      min_turn_radius=radius)
    assert course.wide
    assert course.field.max_curvature() <= 1.0 / radius + 1e-9


def test_a_course_that_comes_back_the_way_it_came_goes_wide_past_the_gate():
    """Gate 3 lies back along the line from gate 2 (the course turns back 177 deg there):
    the hairpin's mark was laid between gates 2 and 3, round the path itself, no loop was
    found and the course was refused as needing 0.01 m. Now the loop lies past gate 2, on
    a circle the boat can turn, and comes back into gate 3."""
    radius = 2.0
    centres = [(0.0, 0.0), (40.0, 0.0), (20.0, 1.0)]
    assert _backward_legs(centres) == [1] and _turn(centres, 1) > 150.0
    course = lay_race([GateSpec(c, 4.0) for c in centres], min_turn_radius=radius)
    assert [(w.after, w.before) for w in course.wide] == [(1, 2)]
    assert course.field.max_curvature() <= 1.0 / radius + 1e-9
    # the keyhole itself: b in line 20 m behind a, the loop beyond a, then back
    points, curvatures = bulb(Gate((0.0, 0.0), 0.0, 0.0), Gate((-20.0, 0.0), 0.0, math.pi),
                              radius)
    assert points and min(p.center[0] for p in points) > 0.0
    assert max(abs(k) for k in curvatures if k is not None) <= 1.0 / (BULB_RADIUS * radius)


ULYSSE_SURVEY = "ulysse_survey2.waypoints"


def test_the_ulysse_survey_has_lines_closer_than_a_small_boats_turning_diameter():
    """The survey boat Ulysse's nine QINSy lines (tests/data, ORIGINS.md) read as pymavlink
    reads them: 41 waypoints after the home line, eight lines of 5 points and a cross line
    of 2. Four of the lines run 5 m apart, closer than the 6 m turning diameter of a boat
    of 3 m radius; and at two waypoints the course comes back the way it came, its legs
    there nearer each other than any boat's diameter."""
    plan = read_plan(DATA / ULYSSE_SURVEY)
    p = _survey_points(plan)
    # QINSy's lines (survey2.l84): items 1-4 (the home line is the first point), 5-9,
    # 10-14, 17-21, 22-26, 27-31, 32-36, 37-41; items 15-16 are the cross line
    lines = [p[0:4], p[4:9], p[9:14], p[16:21], p[21:26], p[26:31], p[31:36], p[36:41]]
    nearest = [min(max(_off_line(q, other) for q in line[1:-1])
                   for other in lines if other is not line) for line in lines]
    assert len(plan) == 41
    assert sum(gap < 6.0 for gap in nearest) == 4 and min(nearest) > 4.5
    assert [plan.waypoints[i].item for i in _backward_legs(p)] == [17, 37]
    assert all(_turn(p, i) > 165.0 for i in _backward_legs(p))


def _survey_points(plan) -> list[tuple[float, float]]:
    """The plan's waypoints [m] in the frame a mission gives them (origin at the first)."""
    frame = LocalFrame(origin_from_buoys([(w.latitude_deg, w.longitude_deg) for w in plan]))
    return [frame.to_local(w.latitude_deg, w.longitude_deg) for w in plan]


def _off_line(q: tuple[float, float], line: list[tuple[float, float]]) -> float:
    """[m] the distance from ``q`` to the polyline ``line``."""
    best = math.inf
    for (ax, ay), (bx, by) in itertools.pairwise(line):
        vx, vy = bx - ax, by - ay
        t = min(1.0, max(0.0, ((q[0] - ax) * vx + (q[1] - ay) * vy) / (vx * vx + vy * vy)))
        best = min(best, math.dist(q, (ax + t * vx, ay + t * vy)))
    return best


def _plan_mission(tmp_path: Path, name: str, model: str, wind: tuple[float, float]) -> Path:
    """A mission sailing tests/data's ``name`` through gates 4 m wide at the boat's own turn
    radius, in ``wind`` (speed [m/s], from [compass deg]), ending after the last gate."""
    shutil.copy(DATA / name, tmp_path)
    path = tmp_path / "survey.yaml"
    path.write_text(yaml.safe_dump({
        "name": Path(name).stem, "path": {"kind": "through_gates"},
        "gates": {"source": "plan", "file": name, "width_m": 4},
        "wind": {"speed_mps": wind[0], "from_compass_deg": wind[1]}, "boat": {"model": model},
        "end": {"after_last_gate": True, "linger_s": 5, "duration_s": 3000}}))
    return path


@pytest.mark.parametrize("model", ["ardupilot", "realistic"])  # 3.1 km, ~1,300 s: ~11 s each
def test_a_real_survey_that_comes_back_the_way_it_came_is_sailed_at_the_default_radius(
        tmp_path, model):
    """Ulysse's survey at each boat's own turn radius (1.8 m, 2 m): it was refused, the turns
    from item 17 to 18 and from 37 to 38 needing 0.56 m and 0.02 m; then exactly those two,
    back the way the course came (:func:`_backward_legs`), went wide. Now each waypoint is
    crossed on the bisector of its two legs (it is turned at), and no turn needs to: the path
    turns no tighter than the boat can, and the boat passes all 41 waypoints in order."""
    # the lines run 165-345 deg: a wind across them, a reach both ways, as a sailed survey
    # would be planned
    mission = load_mission(_plan_mission(tmp_path, ULYSSE_SURVEY, model, (4, 255)))
    points = _survey_points(read_plan(DATA / ULYSSE_SURVEY))
    assert len(_backward_legs(points)) == 2 and not mission.race.wide
    assert mission.field.max_curvature() <= 1.0 / mission.race.min_turn_radius + 1e-9
    s = simulate(mission).summary()
    assert s.all_gates and s.gates_total == 41, s.lines()


# QINSy's lines in sailing order, as (first, last) item: see the test above
ULYSSE_LINES = [(1, 4), (5, 9), (10, 14), (17, 21), (22, 26), (27, 31), (32, 36), (37, 41)]


@pytest.mark.e2e  # 3.1 km and four wide turns, ~1,800 s sailed: ~15 s
def test_a_real_survey_whose_successive_lines_are_closer_than_the_turning_diameter_is_sailed(
        tmp_path):
    """Ulysse's survey on an ArduPilot-like boat of a 6 m turning circle (its path radius
    6 m, SIM_Sailboat's turning_circle): two of its hairpins join lines sailed one after the
    other 10 m apart, closer than the 12 m across a turn of the path. The path turns no
    tighter than the boat and the boat passes all 41 waypoints. (A 6 m circle was refused
    before: the loop's circle, wider than its distance ahead, took the buoy in.)"""
    path = _plan_mission(tmp_path, ULYSSE_SURVEY, "ardupilot", (4, 255))
    doc = yaml.safe_load(path.read_text())
    doc["boat"]["turning_circle"] = 6.0
    doc["end"]["duration_s"] = 5000
    path.write_text(yaml.safe_dump(doc))
    mission = load_mission(path)
    radius = mission.race.min_turn_radius
    assert radius == pytest.approx(6.0)
    points = _survey_points(read_plan(DATA / ULYSSE_SURVEY))
    close = []  # (the last index of a line, the first of the next) closer than the diameter
    for (_, last), (first, end) in itertools.pairwise(ULYSSE_LINES):
        gap = max(_off_line(q, points[last - 4:last]) for q in points[first:end - 1])
        if gap < 2.0 * radius:
            close.append((last - 1, first - 1))
    assert len(close) == 2
    # a wide turn at one hairpin at least (the other, its waypoints crossed on the bisector
    # of their legs, swings out on the legs into and out of it): none tighter than the boat
    assert any(last - 1 <= w.after <= first for last, first in close
               for w in mission.race.wide)
    assert mission.field.max_curvature() <= 1.0 / radius + 1e-9
    s = simulate(mission).summary()
    assert s.all_gates and s.gates_total == 41, s.lines()


@pytest.mark.e2e  # 3.1 km, ~2,500 s sailed: ~10 s each
@pytest.mark.parametrize("circle", [10.0, 12.0])
def test_the_survey_on_a_boat_whose_turn_is_wider_than_its_lines_are_apart_is_sailed(
        tmp_path, circle):
    """The same survey on a boat of a 10 or 12 m turning circle, wider than the 5-10 m
    between its lines: refused in one line before ("3 turns tighter than the boat's 12 m"),
    whatever the bulbs' size, because the turn from each line's last waypoint was laid along
    the chord of its neighbours, far off the leg into it. Each waypoint now crossed on the
    bisector of its legs, the hairpins go wide, the path turns no tighter than the boat, and
    the boat passes all 41 waypoints."""
    path = _plan_mission(tmp_path, ULYSSE_SURVEY, "ardupilot", (4, 255))
    doc = yaml.safe_load(path.read_text())
    doc["boat"]["turning_circle"] = circle
    doc["end"]["duration_s"] = 6000
    path.write_text(yaml.safe_dump(doc))
    mission = load_mission(path)
    assert mission.race.min_turn_radius == pytest.approx(circle)
    assert len(mission.race.wide) >= 5
    assert mission.field.max_curvature() <= 1.0 / circle + 1e-9
    s = simulate(mission).summary()
    assert s.all_gates and s.gates_total == 41, s.lines()


def test_local_gates_too_tight_along_their_chords_are_turned_at_on_their_bisectors():
    """Ulysse's waypoints as local gates (no direction of their own: crossed along the chord
    of their neighbours) on a 12 m circle: refused so ("3 turns tighter than the boat's
    12 m"). Where the chords cannot be laid, the gates between two others are crossed on the
    bisector of their legs instead, listed in ``turned`` and by ``check``'s lines, and the
    course is laid, none of it tighter than the boat."""
    points = _survey_points(read_plan(DATA / ULYSSE_SURVEY))
    gates = [GateSpec(p, 4.0) for p in points]
    course = lay_race(gates, min_turn_radius=12.0)
    assert course.turned == tuple(range(1, len(gates) - 1)) and course.wide
    assert course.field.max_curvature() <= 1.0 / 12.0 + 1e-9
    assert all(it.direction is not None for it in course.items[1:-1])
    chords = lay_race(gates[:5], min_turn_radius=2.0)  # laid along the chords: none turned
    assert chords.turned == ()


def test_a_mission_whose_gates_are_turned_at_says_so_in_check_and_is_sailed():
    """Four gates 3-7 m apart turning back on themselves, for a 4 m radius: refused along
    the chords (the turn from gate 2 to gate 3 needs 2.28 m, however wide its loops); laid
    on the bisectors, ``check`` says which gates are turned at, and the realistic boat
    passes all four."""
    text = yaml.safe_dump({
        "name": "turned", "path": {"kind": "through_gates", "min_turn_radius_m": 4},
        "gates": [{"center": c, "width_m": 2} for c in
                  [[0.0, 0.0], [-2.2, -1.9], [0.6, -2.2], [-4.5, 2.6]]],
        "wind": {"speed_mps": 3, "from_compass_deg": 0}, "boat": {"model": "realistic"},
        "controller": {"rudder_effectiveness": 0.5},
        "end": {"after_last_gate": True, "duration_s": 900}})
    from companion.mission import parse_mission

    mission = parse_mission(text, "turned.yaml")
    assert mission.race.turned == (1, 2) and mission.race.wide
    assert wide_lines(mission)[0].startswith("turned at on the bisector of their legs")
    assert "gates[1], gates[2]" in wide_lines(mission)[0]
    assert mission.field.max_curvature() <= 1.0 / 4.0 + 1e-9
    s = simulate(mission).summary()
    assert s.all_gates, s.lines()


def test_a_course_refused_both_ways_before_is_laid_wide_on_its_bisectors():
    """Eight gates 3-15 m apart that turn back and forth, for a 3 m radius: refused along
    the chords and on the bisectors alike, because a long sideways step's two loops were
    taken for circles that do not join (two rounds of finding their tangent were not
    enough) and its wide turns stopped at BULB_GROWTH ** 7. Now it is laid on the
    bisectors, every turn the boat's or wider."""
    centres = [(0.0, 0.0), (7.2, 4.4), (1.4, -7.0), (13.0, -1.8), (-0.4, 4.0), (6.6, 15.4),
               (0.4, 12.8), (9.2, 11.4)]
    course = lay_race([GateSpec(c, 2.0) for c in centres], min_turn_radius=3.0)
    assert course.turned == tuple(range(1, 7)) and course.wide
    assert course.field.max_curvature() <= 1.0 / 3.0 + 1e-9


def test_a_long_sideways_steps_two_loops_are_joined_along_their_tangent():
    """Gate 2 lies 12.8 m off to the right of gate 1's way, crossed 3 deg from it: a step
    sideways, laid as two loops joined by their common tangent. Found in two rounds, the
    tangent was 11 deg or more off the first loop's way at every size, the step was taken
    for a corner and laid as one loop outside it, which reached gate 2 at 116 deg off its
    way. The loops now leave gate 1 and reach gate 2 along their ways, at every size."""
    a, b = Gate((7.2, 4.4), 2.0, -0.7464), Gate((1.4, -7.0), 2.0, -0.8100)
    for rung in range(8):
        points, _ = bulb(a, b, 3.0, 1.3**rung)
        first, last = points[0], points[-1]
        assert math.cos(first.direction - a.direction) > math.cos(math.radians(5.0)), rung
        assert math.cos(last.direction - b.direction) > math.cos(math.radians(5.0)), rung


def test_a_wide_turns_loop_laid_onto_a_point_of_its_own_is_laid_wider_not_refused():
    """Eight gates for a 1.5 m radius whose wide turn from gate 2 to gate 3, its loops
    joined along their tangent, put two of its points 0.44 m apart: refused as 'gate 3
    (lap 4) is at the same place as gate 2 (lap 4)', of a one-lap course whose gates are
    metres apart. Two points of a loop at one place are now a turn laid wider."""
    centres = [(0.0, 0.0), (3.964, 12.466), (1.15, 14.652), (0.728, 17.133),
               (-6.045, 10.305), (-17.165, 7.628), (-27.21, 10.044), (-19.367, 11.451)]
    course = lay_race([GateSpec(c, 2.0) for c in centres], min_turn_radius=1.5)
    assert course.wide and course.turned == ()
    points = np.array([g.center for g in course.field.gates])
    assert np.hypot(*np.diff(points, axis=0).T).min() >= 0.5
    assert course.field.max_curvature() <= 1.0 / 1.5 + 1e-9


def _rounds_and_climb(monkeypatch, lay):
    """(what ``lay()`` lays, its rounds of refits) as the wide turns are laid, and the same
    with every bulb grown a rung of BULB_GROWTH a round (``_rungs_short`` 1), as before."""
    from companion.core import race

    rounds: list[int] = []
    refit = race._refit

    def counted(*args):
        rounds.append(1)
        return refit(*args)

    with monkeypatch.context() as patch:
        patch.setattr(race, "_refit", counted)
        jumped, jumped_rounds = lay(), len(rounds)
        rounds.clear()
        patch.setattr(race, "_rungs_short", lambda excess: 1)
        climbed, climbed_rounds = lay(), len(rounds)
    return (jumped, jumped_rounds), (climbed, climbed_rounds)


def _lawnmower(gaps: tuple[float, ...]) -> list[GateSpec]:
    """Four survey lines 40 m long, a waypoint every 10 m, ``gaps`` [m] apart in turn."""
    centres, y = [], 0.0
    for line in range(4):
        y += gaps[(line - 1) % len(gaps)] if line else 0.0
        xs = range(0, 50, 10) if line % 2 == 0 else range(40, -10, -10)
        centres += [(float(x), y) for x in xs]
    return [GateSpec(c, 6.0) for c in centres]


def test_a_wide_turn_is_laid_at_the_rung_a_climb_of_one_a_round_reaches_in_fewer_rounds(
        tmp_path, monkeypatch):
    """A bulb that fails is tried next one rung below where its curvature would pass if it
    fell as 1 / scale, and below a rung that passed above a gap (issue 21, item 5: the
    survey benchmark's corners need five rungs, and a rung a round was six rounds of refits
    of every one at 60,000 waypoints). The rung kept is the one climbing a rung a round
    kept: the same path to the bit, on lines 25 m apart (whose corners go wide: 6 rounds
    then, 5 now), on 5 m lines for a 4 m radius, and on Ulysse's real survey."""
    path = _plan_mission(tmp_path, ULYSSE_SURVEY, "ardupilot", (4, 255))
    doc = yaml.safe_load(path.read_text())
    doc["boat"]["turning_circle"] = 6.0
    path.write_text(yaml.safe_dump(doc))
    counts = []
    for lay in (lambda: lay_race(_lawnmower((25.0,)), min_turn_radius=2.0),
                lambda: lay_race(_lawnmower((5.0,)), min_turn_radius=4.0),
                lambda: load_mission(path).race):
        (jumped, fewer), (climbed, rounds) = _rounds_and_climb(monkeypatch, lay)
        assert jumped.wide and [w.segments for w in jumped.wide] == [
            w.segments for w in climbed.wide]
        assert np.array_equal(jumped.field.controls, climbed.field.controls)
        counts.append((fewer, rounds))
    assert counts[0] == (5, 6) and counts[1][0] < counts[1][1]
    assert counts[2][0] <= counts[2][1]  # Ulysse's rounds are those of a corner that climbs


@pytest.mark.parametrize("model", ["ardupilot", "realistic"])
def test_a_qgc_survey_with_a_corner_10_m_past_a_gate_is_laid_and_sailed(tmp_path, model):
    """QGroundControl's survey sample (tests/data): gate 3 on a line 10 m before gate 4, where
    the survey turns through 90 deg to a line 25 m away. Crossed along the chord of its
    neighbours, that corner needed a 1.75 m radius, tighter than the boat's default 1.8 m,
    and the two loops of a wide turn do not fit in 10 m: it was refused, then went wide
    round one loop outside the corner. Crossed on the bisector of its legs, it is a plain
    turn the boat makes, and the boat passes all 8 gates with the default turn radius."""
    name = "mavsdk_qgroundcontrol_sample_with_survey.plan"
    mission = load_mission(_plan_mission(tmp_path, name, model, (3, 0)))
    radius = mission.race.min_turn_radius
    assert not mission.race.wide
    assert mission.field.max_curvature() <= 1.0 / radius + 1e-9
    s = simulate(mission).summary()
    assert s.all_gates and s.gates_total == 8, s.lines()


def test_a_mark_on_a_small_bend_is_never_compared_with_itself():
    """A mark at the default 5 m clearance on a 25 deg bend: its arc's points were 0.36 m
    apart and the course was refused as 'mark 2 is at the same place as mark 2'."""
    mark = Mark((0.0, 0.0), PORT, 5.0)
    r = rounding(mark, (-50.0, 0.0), (50.0, 12.0))
    gaps = [math.dist(a.center, b.center) for a, b in zip(r.points, r.points[1:], strict=False)]
    assert min(gaps) >= 1.0
    course = lay_race([GateSpec((-50.0, 0.0), 4.0), mark, GateSpec((50.0, 12.0), 4.0)],
                      min_turn_radius=2.0)
    assert course.count == 3


def test_a_clearance_problem_says_which_clearance_works():
    """A gate 4 m from a mark of 6 m clearance: the error names a clearance that lays."""
    items = [GateSpec((-40.0, 0.0), 4.0), Mark((0.0, 0.0), PORT, 6.0), GateSpec((4.0, 0.0), 4.0)]
    with pytest.raises(CourseItemError) as info:
        lay_race(items, min_turn_radius=2.0)
    works = float(str(info.value).split("clearance_m of ")[1].split(" m")[0])
    assert works < 4.0
    laid = lay_race([items[0], Mark((0.0, 0.0), PORT, works), items[2]], min_turn_radius=2.0)
    assert laid.count == 3


def test_overlapping_gates_are_still_refused():
    """What cannot be sailed at all, two gates at one place, is refused in one line."""
    with pytest.raises(CourseItemError, match="at the same place"):
        lay_race([GateSpec((0.0, 0.0), 4.0), GateSpec((0.2, 0.1), 4.0),
                  GateSpec((20.0, 0.0), 4.0)])


def test_a_mission_whose_turns_go_wide_lists_them_in_check(tmp_path):
    """`slalom check` lists where the course goes wide and what it costs."""
    import subprocess
    import sys

    doc = yaml.safe_load((Path(__file__).parent.parent / "missions" / "buoys.yaml").read_text())
    lat, lon = doc["gates"][1]["latitude_deg"], doc["gates"][1]["longitude_deg"]
    doc["gates"][2].update(latitude_deg=lat + 2.5 / 111_200, longitude_deg=lon)
    path = tmp_path / "beside.yaml"
    path.write_text(yaml.safe_dump(doc))
    proc = subprocess.run([sys.executable, "-m", "companion.app.cli", "check", str(path)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    wide = [line for line in proc.stdout.splitlines() if "goes wide" in line or "sailed wide"
            in line]
    assert wide[0].startswith("goes wide at 1 turn tighter than the boat's 2 m (")
    needed = float(wide[1].split("from gates[1] to gates[2]: needs ")[1].split(" m")[0])
    assert 0.0 < needed < 2.0 and " m, ~" in wide[1]


def test_gate_path_field_keeps_its_interface_on_straight_legs(tmp_path):
    """The law's field on a straight leg is the paper's line field: psi = T - g e N."""
    field = load_mission(_long_mission(tmp_path)).field
    assert isinstance(field, GatePathField)
    v1, v2 = field.value(750.0, 2.0)  # 2 m left of the first leg, mid-way
    g = field.gain
    assert (float(v1), float(v2)) == pytest.approx((1.0, -g * 2.0))
    (j11, j12), (j21, j22) = field.jacobian(750.0, 2.0)
    assert [float(j) for j in (j11, j12, j21, j22)] == pytest.approx([0.0, 0.0, 0.0, -g])
    with pytest.raises(MissionError):
        load_mission(tmp_path / "missing.yaml")


def test_the_picture_draws_marks_as_marks_the_legs_and_where_the_course_goes_wide(tmp_path):
    """Issue 20 item 8: a mark is a buoy with its clearance's circle in its side's colour,
    the legs are drawn straight from item to item, and a wide turn is drawn over the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from companion.app.plot import _draw_items, plot_run
    from companion.mission.loader import parse_mission

    fig, ax = plt.subplots()
    race = load_mission("windward-leeward").race
    _draw_items(ax, race)
    labels = [line.get_label() for line in ax.get_lines()]
    circles = [p for p in ax.patches if type(p).__name__ == "Circle"]
    assert "legs" in labels and "goes wide" not in labels
    assert len(circles) == 1 and circles[0].radius == 6.0  # the windward mark, 6 m clear
    assert any("2 port, 6 m clear" in t.get_text() for t in ax.texts)
    plt.close(fig)
    mission = parse_mission(_hairpin_gates(0))
    fig, ax = plt.subplots()
    _draw_items(ax, mission.race)
    assert "goes wide" in [line.get_label() for line in ax.get_lines()]
    assert any(t.get_text().startswith("wide +") for t in ax.texts)
    plt.close(fig)
    tr = simulate(mission)
    out = tmp_path / "wide.png"
    plot_run(mission, tr.t, tr.state[:, 0, 0], tr.state[:, 1, 0], out)
    assert out.stat().st_size > 10_000


def test_a_gate_its_own_loop_passes_next_to_is_not_counted_passed_before_it(tmp_path):
    """A race's tracker looks one gate ahead: a boat that passes the next gate has missed
    the one it expected. A wide turn's loop into gate k can pass right by gate k + 1 (a
    keyhole past a survey waypoint, round and back into it, beside the next one on the
    line): a boat beating up that loop crossed waypoint 34 and waypoint 33 was counted
    missed (Ulysse's survey on a 16 m turning circle). Where gate k's own loop passes within
    a turn radius of gate k + 1's edge, the tracker counts only gate k there."""
    from companion.core.gates import GateTracker

    gates = (Gate((0.0, 0.0), 2.0, 0.0), Gate((10.0, 0.0), 2.0, 0.0))
    for blind, passed in ((frozenset(), [False, True]), (frozenset({0}), [False, False])):
        for batch in (False, True):
            tracker = GateTracker(gates, 2 if batch else 1, lookahead=1, no_lookahead=blind)
            move = ((9.0, 0.2, 11.0, 0.2) if not batch
                    else tuple(np.array([v, v]) for v in (9.0, 0.2, 11.0, 0.2)))
            tracker.update(*move, 1.0)
            assert tracker.passed[0].tolist() == passed, (blind, batch)
    # and a course: Ulysse's waypoints as buoys on a 16 m circle, whose loop into waypoint
    # 33 passes 16 m from waypoint 34 (a gate 4 m wide)
    path = _plan_mission(tmp_path, ULYSSE_SURVEY, "ardupilot", (4, 255))
    doc = yaml.safe_load(path.read_text())
    doc["boat"]["turning_circle"] = 16.0
    path.write_text(yaml.safe_dump(doc))
    race = load_mission(path).race
    assert race is not None and 32 in race.through_next
    assert len(race.through_next) < len(race.wide)  # not every loop passes near the next
