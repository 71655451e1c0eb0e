"""Feasibility before sailing (issue 7): leg by leg, where the course needs tacks in the
mission's wind and the expected extra time, for the sine path and a path through gates, from
the field's own headings; the estimate against the simulator. Offline, no process."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from companion.app.cli import main
from companion.core.feasibility import course_samples, legs
from companion.core.frames import Wind
from companion.core.tacking import BEAT
from companion.mission import load_mission
from companion.mission.model import BoatSpec
from companion.sim.sailing import feasibility_lines, mission_legs
from companion.sim.simulate import simulate


def _in_wind(name: str, from_deg: float, model: str | None = None):
    m = load_mission(name)
    assert m.wind is not None
    m = replace(m, wind=Wind.from_compass(float(m.wind.speed), float(from_deg)))
    return m if model is None else replace(m, boat=BoatSpec(model, {}))


@pytest.mark.parametrize("model", ["realistic", "ardupilot"])
@pytest.mark.parametrize("from_deg", [0, 30, 90, 120, 210])
def test_the_expected_time_is_the_simulators_within_twelve_percent(model, from_deg):
    mission = _in_wind("realistic-slalom", from_deg, model)
    found, params = mission_legs(mission)
    assert params is not None and len(found) == len(mission.gates)
    expected = sum(leg.time for leg in found)
    traj = simulate(mission)
    # 12 %, was 10 % before issue 20: the estimate counts a tack per funnel width, and the
    # boat now tacks on the laylines at its best-VMG angle (the realistic boat from 90 deg:
    # 342 s estimated, 311 s flown)
    assert expected == pytest.approx(traj.summary().time_to_last_gate, rel=0.12)
    # it says tacks where the simulated boat beats, and nowhere else
    beats = bool(np.any(traj.mode == BEAT))
    assert any(leg.beat > 0 for leg in found) == beats
    assert (sum(leg.extra for leg in found) > 5.0) == beats


def test_a_path_through_gates_uses_its_own_curve_and_the_lead_in():
    mission = _in_wind("buoys", 90)
    course = course_samples(mission.field, (mission.start.x1, mission.start.x2), mission.gates)
    assert course is not None
    assert np.array_equal(np.unique(course.leg), np.arange(len(mission.gates)))
    # the lead-in: from the start's foot on the ray to gate 1, along gate 1's direction
    (c1, c2), (u1, u2) = mission.gates[0].center, mission.gates[0].unit
    lead = -((mission.start.x1 - c1) * u1 + (mission.start.x2 - c2) * u2)
    assert course.ds[course.leg == 0].sum() == pytest.approx(lead, abs=0.5)
    # the curve's length, leg by leg, is the field's own polyline's
    pts = mission.field.points(per_segment=2000)
    total = np.hypot(*np.diff(pts, axis=0).T).sum()
    assert course.ds[course.leg > 0].sum() == pytest.approx(total, rel=0.01)
    found, _ = mission_legs(mission)
    expected = sum(leg.time for leg in found)
    # the estimate counts a tack per corridor width of the funnel (~20 here); since issue 20
    # the boat beats to the corridor's edges and tacks on the gates' laylines at its best-VMG
    # angle, trimmed to the apparent wind (142 s, was 175 s), so the estimate errs long, by
    # up to a quarter on these short beats
    flown = simulate(mission).summary().time_to_last_gate
    assert flown is not None and flown <= expected <= 1.25 * flown
    assert sum(leg.beat for leg in found) > 0.5 * sum(leg.length for leg in found)


def test_legs_without_speeds_say_where_only():
    mission = _in_wind("realistic-slalom", 90)
    course = course_samples(mission.field, (mission.start.x1, mission.start.x2), mission.gates)
    found = legs(course, mission.wind, math.radians(45), math.radians(55))
    assert all(leg.beat > 0 and math.isnan(leg.time) and leg.tacks == 0 for leg in found)
    assert found[0].line().startswith("leg 1 (start -> gate 1, ")
    assert found[1].line().endswith(": beat 33 m") and "gate 1 -> gate 2" in found[1].line()


def test_a_westward_sine_is_sampled_the_way_it_is_sailed():
    mission = load_mission("slalom-westward")
    course = course_samples(mission.field, (mission.start.x1, mission.start.x2), mission.gates)
    assert course is not None and np.all(np.diff(course.points[:, 0]) < 0)
    assert np.array_equal(np.unique(course.leg), np.arange(len(mission.gates)))


def test_the_report_reads_leg_by_leg():
    lines = feasibility_lines(_in_wind("realistic-slalom", 90))
    assert lines[0] == ("feasibility in the mission's wind (3 m/s from 90 deg), no-go 45 deg, "
                        "close-hauled 58 deg:")  # the realistic boat's best VMG angle
    assert len(lines) == 1 + 6 + 1 + 1  # the legs, the total, the pace bound
    assert all(": beat " in line and " tacks, ~" in line and "(+" in line for line in lines[1:7])
    assert lines[-2].startswith("  tacks needed on 6 of 6 legs, ~")
    reach = feasibility_lines(_in_wind("realistic-slalom", 0))
    assert all("no tack" in line for line in reach[1:7])
    assert reach[-2].startswith("  no leg needs a tack: ~")
    assert feasibility_lines(load_mission("dubins-line")) == []  # not a sailboat


def test_check_and_sim_print_it_first(tmp_path, capsys):
    path = tmp_path / "upwind.yaml"
    text = Path(load_mission("realistic-slalom").source).read_text()
    path.write_text(text.replace("from_compass_deg: 0", "from_compass_deg: 90"))
    assert main(["check", str(path)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[1].startswith("feasibility in the mission's wind") and len(out) == 10
    assert out[9].startswith("  pace bound ") and " s from the first gate to the last" in out[9]
    assert main(["sim", str(path)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[1].startswith("  feasibility")
    assert out[10] == "  realistic-slalom: all 6 gates passed"
    assert out[11].startswith("  gates passed      6/6")
    assert out[-1].startswith("  pace ") and "s from the first gate to the last, the bound" \
        in out[-1]


# -- any size (issue 21, item 5) ---------------------------------------------------------------

def test_the_corridor_widths_at_once_are_the_corridors_own():
    """The half-widths for all samples at once are those ``Corridor.ahead`` gives each: a
    path through gates and a race course round marks, the samples past a gate's line
    skipping it as ``ahead`` does."""
    from companion.core.feasibility import half_widths
    from companion.core.tacking import corridor_for

    for name, widest in (("buoys", None), ("windward-leeward", None), ("figure-eight", None),
                         ("windward-leeward", 100.0)):  # and a long-beat corridor's funnel
        mission = _in_wind(name, 30)
        if widest is not None:
            mission = replace(mission, sailing=replace(mission.sailing, corridor_max=widest))
        race = mission.race
        course = course_samples(mission.field, (mission.start.x1, mission.start.x2),
                                mission.gates, keys=None if race is None else race.keys)
        corridor = corridor_for(mission, race)
        one_by_one = [float(corridor.ahead(int(k), float(x), float(y)).half_width)
                      for k, (x, y) in zip(course.leg, course.points, strict=True)]
        at_once = half_widths(corridor, course.leg, course.points)
        assert np.array_equal(at_once, one_by_one)
        assert len(np.unique(at_once)) > 10  # the corridor narrows and opens along the course


@pytest.mark.parametrize("name", ["windward-leeward", "figure-eight", "buoys"])
def test_a_course_read_block_by_block_is_the_whole_course(name, monkeypatch):
    """A long course is sampled and summed a block of segments at a time (memory): a block of
    one segment gives the same samples and legs, to the last bit, as one block for all."""
    import companion.core.feasibility as feasibility

    mission = _in_wind(name, 30)
    race = mission.race
    whole = course_samples(mission.field, (mission.start.x1, mission.start.x2), mission.gates,
                           keys=None if race is None else race.keys)
    found, _ = mission_legs(mission)
    monkeypatch.setattr(feasibility, "_BLOCK_SEGMENTS", 1)
    split = course_samples(mission.field, (mission.start.x1, mission.start.x2), mission.gates,
                           keys=None if race is None else race.keys)
    assert len(list(split.blocks())) > 3
    for field in ("points", "heading", "ds", "leg"):
        assert np.array_equal(getattr(whole, field), getattr(split, field))
    assert mission_legs(mission)[0] == found


@pytest.mark.parametrize("name", ["buoys", "windward-leeward"])
@pytest.mark.parametrize("from_deg", [0, 90, 180])
def test_a_straight_segment_sailed_off_the_beat_is_costed_from_its_two_ends(name, from_deg,
                                                                           monkeypatch):
    """The legs sample such a segment at its ends only (its samples would all have its
    heading, and it is sailed at the polar's speed): the same legs as sampling it whole, but
    for rounding; a straight segment that is beaten is still sampled whole."""
    import companion.core.feasibility as feasibility

    mission = _in_wind(name, from_deg)
    counts: list[int] = []
    real = feasibility._segment_run

    def counting(field, first, last, lump):
        run = real(field, first, last, lump)
        counts.append(len(run[0]))
        return run

    monkeypatch.setattr(feasibility, "_segment_run", counting)
    coarse, _ = mission_legs(mission)
    lumped = sum(counts)
    counts.clear()
    monkeypatch.setattr(feasibility, "straight_segments",
                        lambda c: np.zeros(len(c), dtype=bool))  # every segment sampled whole
    fine, _ = mission_legs(mission)
    assert lumped <= sum(counts)
    if from_deg == 0:  # legs across the wind or down it: some straight segments not beaten
        assert lumped < sum(counts)
    assert len(coarse) == len(fine) > 3
    for a, b in zip(coarse, fine, strict=True):
        assert a.index == b.index and a.beat == pytest.approx(b.beat, abs=1e-9)
        for x, y in ((a.length, b.length), (a.time, b.time), (a.extra, b.extra),
                     (a.tacks, b.tacks), (a.closest, b.closest)):
            assert x == pytest.approx(y, rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("name", ["windward-leeward", "figure-eight", "realistic-slalom",
                                  "buoys"])
@pytest.mark.parametrize("from_deg", [0, 135])
def test_a_hundred_samples_a_segment_cost_the_legs_as_four_hundred_did(name, from_deg,
                                                                       monkeypatch):
    """A curved segment is sampled 100 times (25 cm apart on a 25 m turn), not 400 (issue
    21, item 5: a 60,000-waypoint survey's check spent 2 s of its 3 s of legs on samples
    millimetres apart): each leg's length, beaten metres, tacks and time within 0.5 % (or
    half a metre, half a second: where a turn crosses the no-go angle the beaten part moves
    by up to a sample's spacing) of four times as many, and its closest angle to the wind
    within 1 deg."""
    import companion.core.feasibility as feasibility

    mission = _in_wind(name, from_deg)
    coarse, _ = mission_legs(mission)
    monkeypatch.setattr(feasibility, "_PER_SEGMENT", 4 * feasibility._PER_SEGMENT)
    fine, _ = mission_legs(mission)
    assert len(coarse) == len(fine) > 3
    for a, b in zip(coarse, fine, strict=True):
        assert a.index == b.index
        for x, y in ((a.length, b.length), (a.beat, b.beat), (a.time, b.time),
                     (a.tacks, b.tacks)):
            assert x == pytest.approx(y, rel=5e-3, abs=0.5)
        assert abs(a.closest - b.closest) <= math.radians(1.0)
