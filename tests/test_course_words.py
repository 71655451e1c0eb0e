"""How the course and the run are said (issue 21, items 4 and 6): gates and marks counted
apart, items numbered on the course from 1 with their kind, "missed" only for an item the boat
left behind and "not reached" for one the run ended before, and ``slalom check`` warning when
``end.duration_s`` ends the run before the time it expects to the last gate."""

from __future__ import annotations

from dataclasses import replace

from companion.app.cli import main
from companion.mission import load_mission
from companion.sim.sailing import feasibility_lines
from companion.sim.simulate import simulate
from tests.conftest import MISSIONS

WINDWARD = MISSIONS / "windward-leeward.yaml"  # 3 items a lap (2 gates, 1 mark), 2 laps


def _short(seconds: float):
    mission = load_mission(WINDWARD)
    return replace(mission, end=replace(mission.end, duration=seconds))


def test_items_after_the_run_ended_are_not_reached_and_marks_are_counted_apart():
    """The run stopped by its duration: the items it never got to are "not reached" (they
    were all "missed"), gates and marks counted apart (it said "gates passed 2/6")."""
    summary = simulate(_short(200.0)).summary()
    assert not summary.all_gates and summary.missed == ()
    first = summary.lines()[0]
    passed = set(summary.gates_passed)
    marks = {1, 4}  # each lap's mark
    assert first.startswith(f"passed            gates {len(passed - marks)}/4, "
                            f"marks {len(passed & marks)}/2 (not reached: ")
    assert "missed" not in first
    assert summary.name(4) == "mark 2 (lap 2)" and summary.name(5) in first


def test_missed_is_for_an_item_left_behind():
    """The paper's slalom without anticipation misses its first gate and passes the rest:
    that one is missed, none is "not reached"."""
    summary = simulate(load_mission(MISSIONS / "paper-slalom.yaml"), anticipation=False).summary()
    assert summary.missed == (0,) and summary.not_reached == ()
    assert summary.lines()[0] == "gates passed      7/8 (missed: 1)"


def test_check_warns_when_the_duration_ends_the_run_before_the_last_gate():
    expected = feasibility_lines(load_mission(WINDWARD))
    assert not any("warning" in line for line in expected)  # ~687 s within its 1,500 s
    said = next(line for line in expected if line.endswith(" s to the last gate"))
    total = float(said.rsplit("~", 1)[1].split(" s")[0])
    lines = feasibility_lines(_short(total / 2))
    head, _, suggested = lines[-1].rpartition(" more than ")
    assert head == (f"warning: the run ends at end.duration_s = {total / 2:g} s, before the "
                    f"~{total:.0f} s this course is expected to take: its last items would not "
                    f"be reached; give end.duration_s of")
    assert 1.2 * total - 1 < int(suggested.removesuffix(" s")) < 1.2 * total + 2


def test_the_legs_and_the_check_name_marks_as_marks(capsys):
    lines = feasibility_lines(load_mission(WINDWARD))
    assert any("(gate 1 -> mark 2," in line for line in lines)  # it said "gate 1 -> gate 2"
    assert any("(gate 3 -> gate 1 (lap 2)," in line for line in lines)
    assert main(["check", str(WINDWARD)]) == 0
    head = capsys.readouterr().out.splitlines()[0]
    assert "through_gates path, 4 gates and 2 marks to pass" in head  # "6 items to pass"
