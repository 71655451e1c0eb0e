"""Plan files as ground stations write them and autopilots sail them (issue 21, items 1, 2):
QGroundControl's complex items expanded as it uploads them, numbered as it shows them (MAVSDK's
``import_qgroundcontrol_mission`` the reference); loiters and splines are buoys, a
NAV_LOITER_UNLIM ends the course, a buoy repeated after DO_ commands is one passage, a DO_JUMP
back to the first buoy is laps; refusals name the item and say what the file held. On real
files (tests/data, origins in tests/data/ORIGINS.md).
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from companion.app.cli import main
from companion.mission import MissionError, load_mission
from companion.mission.course import CourseError, course_lines
from companion.mission.plan_files import read_plan
from companion.mission.plan_items import BUOY_COMMANDS, Group
from companion.sim.simulate import simulate

DATA = Path(__file__).resolve().parent / "data"
SURVEY = "mavsdk_qgroundcontrol_sample_with_survey.plan"
SPRAYER = "ardupilot_rover_sprayer_mission.txt"
JUMPS = "ardupilot_plane_jumpcount.txt"
LOITERS = "ardupilot_copter_loiterturns_mission.txt"
STRUCTURE = "mavsdk_qgroundcontrol_sample_with_structured_scan.plan"
MP_SAMPLE = "mavsdk_mission_planner_sample.txt"


def _mission(tmp_path: Path, plan: str, gates: dict | None = None, **top) -> Path:
    """A mission file beside a copy of ``plan`` (from tests/data unless it is in tmp_path),
    its gates from the plan (``gates`` adds keys), for the realistic boat."""
    if not (tmp_path / plan).exists():
        shutil.copy(DATA / plan, tmp_path / plan)
    doc = {"name": "plan", "path": {"kind": "through_gates"},
           "gates": {"source": "plan", "file": plan, "width_m": 6, **(gates or {})},
           "wind": {"speed_mps": 4, "from_compass_deg": 0}, "boat": {"model": "realistic"},
           "controller": {"rate_hz": 10, "rudder_effectiveness": 1.0},
           "end": {"after_last_gate": True, "duration_s": 3600}, **top}
    path = tmp_path / "mission.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def _survey_json() -> dict:
    return json.loads((DATA / SURVEY).read_text())


# -- QGroundControl's complex items ------------------------------------------------------------

def test_a_survey_is_its_items_numbered_as_qgroundcontrol_shows_them():
    """The survey's buoys are in its TransectStyleComplexItem.Items (it was "no waypoints"):
    its 12 items follow item 1, so they are items 2-13, its waypoints among them."""
    raw = _survey_json()["mission"]["items"]
    inner = raw[1]["TransectStyleComplexItem"]["Items"]
    plan = read_plan(DATA / SURVEY)
    assert plan.groups == (Group("survey", 2, 2, 1 + len(inner)),)
    expected = [2 + k for k, it in enumerate(inner) if it["command"] == 16]
    assert [w.item for w in plan] == expected and len(expected) == 8
    assert [(w.latitude_deg, w.longitude_deg) for w in plan] == [
        (it["params"][4], it["params"][5]) for it in inner if it["command"] == 16]
    assert all(w.group == 0 for w in plan)
    assert len(plan) + len(plan.skipped) == 1 + len(inner)  # nothing dropped


@pytest.mark.e2e
def test_the_buoys_are_those_mavsdk_uploads():
    """MAVSDK's MissionRaw imports (against the SITL: they need a system) give the items it
    uploads: the buoys are its items with a buoy's command, at the same places, each numbered
    its seq + 1 (PX4: no home item; QGroundControl and Mission Planner show item 1). The
    survey's 12 items, the Mission Planner file's takeoff first; the structure scan MAVSDK
    refuses too, and the DO_DIGICAM_CONTROL file is one item and no buoy."""
    mavsdk = pytest.importorskip("mavsdk")
    from mavsdk.plugins.mission_raw import MissionRaw, MissionRawError

    from tests.sitl_process import SitlProcess

    conf = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
    with (SitlProcess(["--speedup", "5", "--ekf-settle", "1", "--profile", "px4"]) as sitl,
          mavsdk.Mavsdk(conf) as sdk):
        url = f"tcpout://127.0.0.1:{sitl.ports['tcpin']}"
        assert sdk.add_any_connection(url) == mavsdk.ConnectionResult.SUCCESS
        system = sdk.first_autopilot(15.0)
        assert system is not None
        raw = MissionRaw(system)
        imported = {name: raw.import_qgroundcontrol_mission(str(DATA / name)).mission_items
                    for name in (SURVEY, "mavsdk_qgroundcontrol_sample_with_digicam_control.plan")}
        imported[MP_SAMPLE] = raw.import_mission_planner_mission(str(DATA / MP_SAMPLE)
                                                                 ).mission_items
        with pytest.raises(MissionRawError, match="FAILED_TO_PARSE_QGC_PLAN"):
            raw.import_qgroundcontrol_mission(str(DATA / STRUCTURE))
    with pytest.raises(CourseError, match="structure scan"):
        read_plan(DATA / STRUCTURE)
    digicam = imported.pop("mavsdk_qgroundcontrol_sample_with_digicam_control.plan")
    assert [i.command for i in digicam] == [203]
    with pytest.raises(CourseError, match="holds 1 item: no buoys, and item 1: "
                                          "DO_DIGICAM_CONTROL"):
        read_plan(DATA / "mavsdk_qgroundcontrol_sample_with_digicam_control.plan")
    assert len(imported[SURVEY]) == 13
    for name, items in imported.items():
        plan = read_plan(DATA / name)
        assert len(items) == len(plan) + len(plan.skipped), name
        buoys = [i for i in items if i.command in BUOY_COMMANDS]
        assert [i.seq + 1 for i in buoys] == [w.item for w in plan], name
        assert np.array([(i.x * 1e-7, i.y * 1e-7) for i in buoys]) == pytest.approx(
            np.array([(w.latitude_deg, w.longitude_deg) for w in plan]), abs=1e-7)


def test_a_corridor_scan_is_its_items_too(tmp_path):
    """A corridor scan keeps its items as a survey does (TransectStyleComplexItem.Items)."""
    data = _survey_json()
    data["mission"]["items"][1]["complexItemType"] = "CorridorScan"
    data["mission"]["items"].append(data["mission"]["items"][0])  # an item after it: item 14
    (tmp_path / "corridor.plan").write_text(json.dumps(data))
    plan = read_plan(tmp_path / "corridor.plan")
    assert plan.groups == (Group("CorridorScan", 2, 2, 13),) and len(plan) == 8
    assert plan.skipped[-1].item == 14


def test_a_structure_scan_is_refused_in_one_line_naming_it():
    with pytest.raises(CourseError) as info:
        read_plan(DATA / "mavsdk_qgroundcontrol_sample_with_structured_scan.plan")
    msg = str(info.value)
    assert msg.startswith("mavsdk_qgroundcontrol_sample_with_structured_scan.plan: mission "
                          "item 2 (item 2 as QGroundControl numbers it) is a structure scan "
                          "(StructureScan)") and "\n" not in msg


def test_a_survey_without_its_items_is_refused(tmp_path):
    data = _survey_json()
    del data["mission"]["items"][1]["TransectStyleComplexItem"]["Items"]
    (tmp_path / "bare.plan").write_text(json.dumps(data))
    with pytest.raises(CourseError, match=r"^bare.plan: mission item 2 .* is a survey without "
                                          r"its items \(TransectStyleComplexItem.Items"):
        read_plan(tmp_path / "bare.plan")


def test_a_mark_named_by_its_qgroundcontrol_number_inside_a_survey_is_rounded(tmp_path):
    """``marks: {7: port, 8: port}``: the survey's corner waypoints, items 7 and 8 as
    QGroundControl shows them (the .plan's top-level list has 2 entries, so 7 was refused);
    ``slalom sim`` rounds both, and ``check`` lists them under the survey."""
    mission = load_mission(_mission(tmp_path, SURVEY, {"marks": {7: "port", 8: "port"}}))
    race = mission.race
    assert race is not None
    kinds = [type(it).__name__ for it in race.items]
    assert kinds == ["GateSpec"] * 3 + ["Mark"] * 2 + ["GateSpec"] * 3
    lines = course_lines(mission)
    heading = next(i for i, line in enumerate(lines) if "items 2-13 are its mission item 2, a "
                                                           "survey" in line)
    assert lines[heading].startswith(f"  {SURVEY}: ")
    assert f"    {SURVEY} item 7: mark 4, left to port, 5 m clear" in lines[heading + 1:]
    assert f"  {SURVEY}: item 1 is command 530 (SET_CAMERA_MODE), not a buoy" in lines
    summary = simulate(mission).summary()
    assert summary.all_gates, summary.gates_missed
    assert {3, 4} <= set(summary.gates_passed)


def test_slalom_sim_rounds_the_survey_marks(tmp_path, capsys):
    path = _mission(tmp_path, SURVEY, {"marks": {7: "port", 8: "port"}})
    assert main(["sim", str(path)]) == 0
    out = capsys.readouterr().out
    assert "plan: all 6 gates and 2 marks passed" in out
    assert "  passed            gates 6/6, marks 2/2\n" in out


def test_a_mark_naming_no_buoy_lists_the_buoys(tmp_path):
    with pytest.raises(MissionError, match=r"names item 3, which is not a buoy of "
                                           rf"{SURVEY} \(its buoys are items 2, 4, 6-9, 11-12\)"):
        load_mission(_mission(tmp_path, SURVEY, {"marks": {3: "port"}}))


# -- positions the autopilot sails to --------------------------------------------------------

def test_loiter_turns_are_buoys_listed_with_their_command():
    """LOITER_TURNS at a position are buoys (they were dropped as "not a buoy"); the one at
    latitude and longitude 0 (where the copter is) is none, and says so."""
    plan = read_plan(DATA / LOITERS)
    assert [(w.item, w.command) for w in plan] == [(3, 18), (4, 18)]
    assert plan.label(0) == f"{LOITERS} item 3 (NAV_LOITER_TURNS)"
    assert any("item 2 is command 18 (NAV_LOITER_TURNS) at no position of its own" in n
               for n in plan.notes())


def test_a_loiter_unlim_ends_the_course(tmp_path):
    """The rover's RTL mission with its second waypoint made a NAV_LOITER_UNLIM: the course
    ends there; the RTL after it is listed as not sailed."""
    lines = (DATA / "ardupilot_rover_rtl.txt").read_bytes().split(b"\r\n")
    cols = lines[3].split(b"\t")
    cols[3] = b"17"
    lines[3] = b"\t".join(cols)
    (tmp_path / "unlim.txt").write_bytes(b"\r\n".join(lines))
    plan = read_plan(tmp_path / "unlim.txt")
    assert [(w.item, w.command) for w in plan] == [(1, 16), (2, 17)]
    assert plan.notes()[-1] == ("unlim.txt:5: item 3 is command 20 (NAV_RETURN_TO_LAUNCH) after "
                                "the NAV_LOITER_UNLIM of item 2, where the course ends: not "
                                "sailed, not a buoy")


def test_a_buoy_repeated_after_do_commands_is_one_passage(tmp_path):
    """ArduPilot's sprayer mission: waypoint, DO_SPRAYER, waypoint, DO_SPRAYER, the same
    waypoint (it was refused: "item 5 is at the same place as item 3")."""
    plan = read_plan(DATA / SPRAYER)
    assert [w.item for w in plan] == [1, 3]
    merged = plan.skipped[-1]
    assert (merged.item, merged.buoy) == (5, 3)
    assert "at the same place as item 3 (0.00 m apart), with only other items between: one " \
           "passage with it" in plan.note(merged)
    mission = load_mission(_mission(tmp_path, SPRAYER, {"marks": {5: "starboard"}},
                                    path={"kind": "through_gates", "min_turn_radius_m": 2}))
    assert mission.race is not None and len(mission.race.items) == 2
    assert type(mission.race.items[1]).__name__ == "Mark"  # item 5 names the passage of 3


def test_a_do_jump_back_to_the_first_buoy_is_laps(tmp_path):
    """The plane's jumpcount mission: 4 waypoints, DO_JUMP to item 2 with 2 repeats (3 laps),
    and the lap's last waypoint again after it (one passage with it)."""
    plan = read_plan(DATA / JUMPS)
    assert [w.item for w in plan] == [2, 3, 4, 5] and plan.laps == 3
    assert plan.skipped[-1].buoy == 5
    mission = load_mission(_mission(tmp_path, JUMPS))
    assert mission.race is not None and (mission.race.laps, mission.race.count) == (3, 12)
    assert f"  {JUMPS}:8: item 6 is a DO_JUMP to item 2 repeated 2 times: the course is " \
           "sailed 3 laps" in course_lines(mission)
    with pytest.raises(MissionError, match=r"makes 3 laps with a DO_JUMP, and path\.laps gives 2"):
        load_mission(_mission(tmp_path, JUMPS, path={"kind": "through_gates", "laps": 2}))


@pytest.mark.parametrize(("edit", "words"), [
    (lambda c: c.__setitem__(4, b"3.000000"), "is a DO_JUMP to item 3, not back to the first "
                                              "buoy (item 2)"),
    (lambda c: c.__setitem__(5, b"-1.000000"), "is a DO_JUMP to item 2, repeat count -1.0: "
                                               "for ever or not a count"),
    (lambda c: c.__setitem__(3, b"601"), "is a DO_JUMP_TAG"),
])
def test_any_other_do_jump_is_refused_in_one_line_naming_it(tmp_path, edit, words):
    lines = (DATA / JUMPS).read_bytes().split(b"\n")
    cols = lines[7].split(b"\t")
    edit(cols)
    lines[7] = b"\t".join(cols)
    (tmp_path / "jump.txt").write_bytes(b"\n".join(lines))
    with pytest.raises(CourseError) as info:
        read_plan(tmp_path / "jump.txt")
    assert str(info.value).startswith(f"jump.txt:8: item 6 {words}"), str(info.value)


def test_a_do_jump_repeated_0_times_is_no_jump(tmp_path):
    lines = (DATA / JUMPS).read_bytes().split(b"\n")
    cols = lines[7].split(b"\t")
    cols[5] = b"0.000000"
    lines[7] = b"\t".join(cols)
    (tmp_path / "jump.txt").write_bytes(b"\n".join(lines))
    plan = read_plan(tmp_path / "jump.txt")
    assert plan.laps == 1 and "a jump never made" in plan.notes()[2]


# -- a refusal says what the file held ---------------------------------------------------------

def test_a_course_that_cannot_be_laid_says_what_the_file_held(tmp_path):
    """One buoy left: the refusal names the plan file and lists its items (it said only "a
    path through gates needs at least 2 gates, got 1")."""
    lines = (DATA / "ardupilot_rover_rtl.txt").read_bytes().split(b"\r\n")
    del lines[3]
    (tmp_path / "one.txt").write_bytes(b"\r\n".join(lines))
    with pytest.raises(MissionError) as info:
        load_mission(_mission(tmp_path, "one.txt"))
    msg = str(info.value)
    assert "needs at least 2 gates, got 1 (one.txt holds 2 items: 1 buoy (item 1), and item 0: " \
           "the home; item 2: NAV_RETURN_TO_LAUNCH)" in msg and "\n" not in msg


def test_a_plan_with_no_buoys_says_what_it_held():
    with pytest.raises(CourseError) as info:
        read_plan(DATA / "mavsdk_qgroundcontrol_sample_with_digicam_control.plan")
    assert str(info.value).endswith("(mavsdk_qgroundcontrol_sample_with_digicam_control.plan "
                                    "holds 1 item: no buoys, and item 1: DO_DIGICAM_CONTROL)")


def test_reading_is_linear_in_the_items(tmp_path):
    """60,000 waypoints (a 5 MB file): read, numbered, every item listed; the runs of numbers
    in a message stay short."""
    lat0, lon0 = 48.39, -4.486
    rows = ["QGC WPL 110"] + [
        f"{i}\t0\t3\t16\t0\t0\t0\t0\t{lat0 + 1e-4 * (i // 100):.7f}\t"
        f"{lon0 + 1e-4 * (i % 100 if (i // 100) % 2 == 0 else 99 - i % 100):.7f}\t5\t1"
        for i in range(60_000)]
    (tmp_path / "big.txt").write_text("\n".join(rows) + "\n")
    plan = read_plan(tmp_path / "big.txt", first_is_home=False)
    assert len(plan) == 60_000 and plan[-1].item == 60_000
    assert plan.held() == "big.txt holds 60000 items: 60000 buoys (items 1-60000)"
    assert len(plan.listing()) == 60_000
    assert math.isclose(plan[1].longitude_deg - plan[0].longitude_deg, 1e-4, rel_tol=1e-6)


def test_a_waypoint_given_twice_in_a_row_is_one_passage(tmp_path):
    lines = (DATA / "ardupilot_rover_rtl.txt").read_bytes().split(b"\r\n")
    lines.insert(3, lines[2])  # item 1 twice: items 1 and 2 at one place
    (tmp_path / "twice.txt").write_bytes(b"\r\n".join(lines))
    plan = read_plan(tmp_path / "twice.txt")
    assert [w.item for w in plan] == [1, 3]
    assert plan.note(plan.skipped[1]).endswith("item 2 is command 16 (NAV_WAYPOINT) at the same "
                                               "place as item 1 (0.00 m apart), right after "
                                               "it: one passage with it")


def test_long_work_says_its_stage_on_stderr_every_few_seconds():
    """Issue 21 item 5: a long check prints its stage and n of N on stderr, a line every 2 s
    after the first 2 s, and nothing on short work; the core's reports reach the command
    line's listener only inside ``reporting``."""
    import io

    from companion.app.cli import StageLines
    from companion.core.gate_path import fit_segments
    from companion.core.gates import Gate
    from companion.core.progress import reporting

    now = [0.0]
    out = io.StringIO()
    lines = StageLines("slalom check", stream=out, clock=lambda: now[0])
    gates = [Gate((10.0 * i, 3.0 * (i % 2)), 4.0, 0.0) for i in range(2000)]  # all curved
    with reporting(lines):
        fit_segments(gates)  # reports each block of segments, all before 2 s: nothing said
    assert out.getvalue() == ""
    with reporting(lines):
        for t in (2.5, 3.0, 4.6):
            now[0] = t
            fit_segments(gates[:600])
    said = out.getvalue().splitlines()
    assert said == ["slalom check: fitting the path's curves: 0 of 599"] * 2
    fit_segments(gates[:600])  # outside ``reporting``: no listener
    assert len(out.getvalue().splitlines()) == 2
