"""Courses from real buoys (issue 8): gates by latitude/longitude, from a ground station's plan
file, the path through them; missions/buoys.yaml sails; bad courses are one line, exit 2."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from companion.core.feasibility import closest_to_wind
from companion.core.gate_path import GatePathField
from companion.core.geo import LocalFrame, Origin
from companion.mission import MissionError, load_mission, parse_mission
from companion.mission.course import CourseError, read_plan, with_buoys
from companion.sim.simulate import simulate, start_states
from tests.conftest import MISSIONS

BUOYS = MISSIONS / "buoys.yaml"


def _doc() -> dict:
    return yaml.safe_load(BUOYS.read_text())


def _write(tmp_path: Path, doc: dict, name: str = "course.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def _plan(items: list[dict]) -> dict:
    return {"fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
            "geoFence": {"circles": [], "polygons": [], "version": 2},
            "rallyPoints": {"points": [], "version": 2},
            "mission": {"version": 2, "firmwareType": 10, "vehicleType": 10,
                        "cruiseSpeed": 2, "hoverSpeed": 0,
                        "plannedHomePosition": [48.3904, -4.4861, 0], "items": items}}


def _waypoint(seq: int, lat: float, lon: float) -> dict:
    return {"type": "SimpleItem", "autoContinue": True, "command": 16, "doJumpId": seq,
            "frame": 3, "params": [0, 0, 0, None, lat, lon, 0]}


def _buoys() -> list[tuple[float, float]]:
    return [(g["latitude_deg"], g["longitude_deg"]) for g in _doc()["gates"]]


# -- the shipped course ---------------------------------------------------------------------

def test_buoys_mission_is_six_gps_buoys_not_a_sine():
    m = load_mission(BUOYS)
    assert m.path_kind == "through_gates" and isinstance(m.field, GatePathField)
    assert len(m.gates) == 6
    centres = np.array([g.center for g in m.gates])
    legs = np.hypot(*np.diff(centres, axis=0).T)
    assert legs.max() - legs.min() > 2.0  # irregular spacing
    sides = centres[:, 1]
    assert len(set(np.round(np.abs(sides[1:]), 1))) >= 3  # irregular side offsets
    # the origin is the first buoy, +x1 east; the start is on the lead-in behind it
    assert m.origin == Origin(48.3904, -4.48583, 90.0)
    assert m.gates[0].center == pytest.approx((0.0, 0.0), abs=1e-6)
    assert m.course.origin_from_gates and m.course.start_from_gates
    assert math.hypot(m.start.x1, m.start.x2) == pytest.approx(15.0)
    assert m.start.heading == pytest.approx(m.gates[0].direction)
    # laid across the wind: no heading of the path within 50 deg of where the wind comes from
    assert math.degrees(closest_to_wind(m.field, m.wind)[0]) > 50.0
    assert m.field.max_curvature() <= 1.0 / m.course.min_turn_radius


def test_buoys_mission_sails_every_gate_square():
    m = load_mission(BUOYS)
    traj = simulate(m)
    s = traj.summary()
    assert s.all_gates, s.gates_missed
    assert s.cross_track_rms < 0.2
    # the boat's heading as it passes each gate: within 15 deg of square (10 deg before issue
    # 20: trimmed to the apparent wind the boat passes these buoys at 2.6 m/s, not 2.0, and
    # its heading lags the 2 m turns more, 12 deg at the fourth buoy)
    for g, gate in enumerate(m.gates):
        k = int(np.searchsorted(traj.t, traj.pass_time[0, g]))
        off = math.remainder(traj.state[k, 2, 0] - gate.direction, 2 * math.pi)
        assert abs(math.degrees(off)) < 15.0, g


def test_buoys_mission_in_a_batch():
    m = load_mission(BUOYS)
    traj = simulate(m, start_states(m, 16, spread=2.0))
    assert all(traj.summary(i).all_gates for i in range(traj.boats))


def test_a_geographic_gate_keeps_its_place_under_a_given_origin(tmp_path):
    doc = _doc()
    doc["origin"] = {"latitude_deg": 48.3903, "longitude_deg": -4.4860, "x1_bearing_deg": 45}
    doc["gates"][2]["bearing_deg"] = 100  # crossed toward the compass bearing 100
    m = load_mission(_write(tmp_path, doc))
    frame = LocalFrame(m.origin)
    for gate, (lat, lon) in zip(m.gates, _buoys(), strict=True):
        assert gate.center == pytest.approx(frame.to_local(lat, lon), abs=1e-6)
    assert m.gates[2].direction == pytest.approx(math.radians(45 - 100))  # CCW from +x1
    assert not m.course.origin_from_gates
    assert m.wind.from_compass_deg(45) == pytest.approx(0.0)  # still a northerly


def test_local_gates_make_a_path_too(tmp_path):
    doc = _doc()
    doc["gates"] = [{"center": [0, 0], "width_m": 3}, {"center": [12, -2], "width_m": 3},
                    {"center": [24, 2], "width_m": 3, "direction_deg": 10}]
    doc["start"] = {"x1_m": -10, "x2_m": 0, "heading_deg": 0}
    m = load_mission(_write(tmp_path, doc))
    assert m.origin is None and not m.course.origin_from_gates
    assert not m.course.start_from_gates and m.start.x1 == -10.0
    assert m.gates[2].direction == pytest.approx(math.radians(10))


# -- plan files -----------------------------------------------------------------------------

def test_gates_from_a_qgc_plan_file(tmp_path):
    buoys = _buoys()
    items = [{"type": "SimpleItem", "command": 22, "frame": 3, "doJumpId": 1,  # a takeoff
              "params": [0, 0, 0, None, 48.39, -4.486, 5], "autoContinue": True}]
    items += [_waypoint(i + 2, lat, lon) for i, (lat, lon) in enumerate(buoys[:5])]
    items.append({"type": "SimpleItem", "command": 16, "doJumpId": 7,  # the older form
                  "coordinate": [buoys[5][0], buoys[5][1], 0]})
    (tmp_path / "course.plan").write_text(json.dumps(_plan(items)))
    doc = _doc()
    doc["gates"] = {"source": "plan", "file": "course.plan", "width_m": 4}
    m = load_mission(_write(tmp_path, doc))
    ref = load_mission(BUOYS)
    assert np.array([g.center for g in m.gates]) == pytest.approx(
        np.array([g.center for g in ref.gates]))
    assert {g.width for g in m.gates} == {4.0} and m.course.width == 4.0
    assert [w.item for w in read_plan(tmp_path / "course.plan")] == [2, 3, 4, 5, 6, 7]


def test_gates_from_a_mission_planner_waypoints_file(tmp_path):
    lines = ["QGC WPL 110", "0\t1\t0\t16\t0\t0\t0\t0\t48.3904\t-4.4861\t0\t1"]  # home
    lines += [f"{i + 1}\t0\t3\t16\t0\t0\t0\t0\t{lat}\t{lon}\t0\t1"
              for i, (lat, lon) in enumerate(_buoys())]
    (tmp_path / "course.waypoints").write_text("\n".join(lines) + "\n")
    assert [(w.latitude_deg, w.longitude_deg) for w in read_plan(tmp_path / "course.waypoints")
            ] == _buoys()


def test_with_buoys_lays_a_later_gate_list_into_a_mission(tmp_path):
    (tmp_path / "course.plan").write_text(json.dumps(_plan(
        [_waypoint(i + 1, lat, lon) for i, (lat, lon) in enumerate(_buoys())])))
    doc = _doc()
    doc["gates"] = {"source": "plan", "file": "course.plan", "width_m": 4}
    m = load_mission(_write(tmp_path, doc))
    shifted = [(lat + 0.0001, lon) for lat, lon in _buoys()]  # the same course, 11 m north
    moved = with_buoys(m, shifted)
    assert moved.origin.latitude_deg == pytest.approx(shifted[0][0])
    assert np.array([g.center for g in moved.gates]) == pytest.approx(
        np.array([g.center for g in m.gates]), abs=1e-3)
    with pytest.raises(CourseError, match="waypoint 3 is at the same place as waypoint 2"):
        with_buoys(m, [shifted[0], shifted[1], shifted[1], shifted[2]])


# -- bad input: one line, naming the file, the line and the field ----------------------------

def _too_close(doc):  # buoy 2 laid 2.5 m beside buoy 1
    lat, lon = doc["gates"][1]["latitude_deg"], doc["gates"][1]["longitude_deg"]
    doc["gates"][2].update(latitude_deg=lat + 2.5 / 111_200, longitude_deg=lon)


def _same_place(doc):
    doc["gates"][3].update(latitude_deg=doc["gates"][2]["latitude_deg"],
                           longitude_deg=doc["gates"][2]["longitude_deg"])


def _empty_plan(doc, tmp_path):
    (tmp_path / "empty.plan").write_text(json.dumps(_plan([
        {"type": "SimpleItem", "command": 22, "frame": 3, "doJumpId": 1,
         "params": [0, 0, 0, None, 48.39, -4.486, 5]}])))
    doc["gates"] = {"source": "plan", "file": "empty.plan", "width_m": 4}


def _mixed(doc):
    doc["gates"][4] = {"center": [46, 2], "width_m": 3}


BAD = {  # name: (edit, key, words)
    "same place": (_same_place, "gates[3]",
                   "gates[3] (gate 4) is at the same place as gates[2] (gate 3)"),
    "plan without waypoints": (_empty_plan, "gates.file", "empty.plan has no waypoints"),
    "local among geographic": (_mixed, "gates[4].center", "a local gate among geographic ones"),
}


def _bad_file(tmp_path, name):
    edit, _, _ = BAD[name]
    doc = _doc()
    edit(doc, tmp_path) if name == "plan without waypoints" else edit(doc)
    return _write(tmp_path, doc, "bad.yaml")


@pytest.mark.parametrize("name", BAD)
def test_a_bad_course_is_one_line_naming_file_line_and_field(tmp_path, name):
    path = _bad_file(tmp_path, name)
    with pytest.raises(MissionError) as info:
        load_mission(path)
    msg, (_, key, words) = str(info.value), BAD[name]
    assert "\n" not in msg and msg.startswith(f"{path}:{info.value.line}: {key}: "), msg
    assert words in msg
    assert info.value.line is not None


def test_a_buoy_laid_beside_the_last_goes_wide_and_is_sailed(tmp_path):
    """Buoy 3 laid 2.5 m beside buoy 2: a turn no boat of 2 m radius makes. It was refused
    ("needs a radius of 0.2 m"); the path now goes past buoy 2, round and back through buoy 3
    (issue 20), and the realistic boat passes all six."""
    mission = load_mission(_write(tmp_path, (lambda d: (_too_close(d), d)[1])(_doc())))
    race = mission.race
    assert [(w.after, w.before) for w in race.wide] == [(1, 2)]
    assert race.wide[0].needed_m < 2.0 and race.wide[0].extra_m > 10.0
    assert race.field.max_curvature() <= 1.0 / 2.0 + 1e-9
    summary = simulate(mission).summary()
    assert summary.all_gates and summary.gates_total == 6, summary.lines()


def test_the_default_turn_radius_comes_from_the_rudder_effectiveness(tmp_path):
    """A sluggish boat (6.7 m) lays the slalom with its own turn: wider turns, none tighter."""
    doc = _doc()
    del doc["path"]["min_turn_radius_m"]
    doc["controller"]["rudder_effectiveness"] = 0.3  # a sluggish boat: 6.7 m
    slow = load_mission(_write(tmp_path, doc))
    assert slow.course.min_turn_radius == pytest.approx(2.0 / 0.3)
    assert slow.race.wide and slow.field.max_curvature() <= 0.3 / 2.0 + 1e-9
    doc["controller"]["rudder_effectiveness"] = 1.0
    assert load_mission(_write(tmp_path, doc)).course.min_turn_radius == 2.0


MORE_BAD = [  # (edit, key, words)
    (lambda d: d["gates"][0].update(center=[0, 0]), "gates[0].center", "not both"),
    (lambda d: d["gates"].__setitem__(slice(1, None), []), "gates", "at least 2 gates"),
    (lambda d: d["gates"][1].pop("width_m"), "gates[1].width_m", "is required"),
    (lambda d: d["gates"][1].update(latitude_deg=91), "gates[1].latitude_deg", "between -90"),
    (lambda d: d["gates"][1].update(direction_deg=3), "gates[1].direction_deg", "unknown key"),
    (lambda d: d.update(gates={"place": "extrema", "width_m": 3, "count": 4}), "gates.place",
     "needs a sine path"),
    (lambda d: d.update(gates={"source": "radio", "width_m": 3}), "gates.source",
     "must be one of plan, autopilot"),
    (lambda d: d.update(gates={"source": "autopilot"}), "gates.width_m", "is required"),
    (lambda d: d.update(gates={"source": "autopilot", "width_m": 3, "file": "x.plan"}),
     "gates.file", "unknown key"),
    (lambda d: d.update(gates={"source": "plan", "file": "nope.plan", "width_m": 3}),
     "gates.file", "no such file"),
    (lambda d: d.update(path={"kind": "sine", "amplitude_m": 5, "wavelength_m": 10,
                              "gain": 0.1}, start={"x1_m": 0, "x2_m": 0, "heading_deg": 0}),
     "gates", "need path.kind: through_gates"),
    (lambda d: d.pop("gates"), "gates", "is required"),
]


@pytest.mark.parametrize(("edit", "key", "words"), MORE_BAD, ids=[b[1] + ": " + b[2]
                                                                  for b in MORE_BAD])
def test_more_bad_courses(tmp_path, edit, key, words):
    doc = _doc()
    edit(doc)
    with pytest.raises(MissionError) as info:
        load_mission(_write(tmp_path, doc))
    msg = str(info.value)
    assert "\n" not in msg and f" {key}: " in msg and words in msg, msg


def test_a_broken_plan_file_is_one_line(tmp_path):
    (tmp_path / "broken.plan").write_text('{"mission": {"items": [\n')
    doc = _doc()
    doc["gates"] = {"source": "plan", "file": "broken.plan", "width_m": 4}
    with pytest.raises(MissionError, match=r"gates.file: broken.plan: not a .plan file: invalid "
                                           r"JSON at line 2"):
        load_mission(_write(tmp_path, doc))


@pytest.mark.e2e
@pytest.mark.parametrize("name", BAD)
def test_cli_exit_2_and_one_line(tmp_path, name):
    path = _bad_file(tmp_path, name)
    for cmd in ("check", "sim"):
        proc = subprocess.run([sys.executable, "-m", "companion.app.cli", cmd, str(path)],
                              capture_output=True, text=True, timeout=60)
        lines = proc.stderr.strip().splitlines()
        assert proc.returncode == 2, proc.stderr
        assert len(lines) == 1 and lines[0].startswith(f"{path}:") and BAD[name][1] in lines[0]


@pytest.mark.e2e
def test_cli_check_and_sim_accept_the_shipped_course():
    check = subprocess.run([sys.executable, "-m", "companion.app.cli", "check", "buoys"],
                           capture_output=True, text=True, timeout=60)
    assert check.returncode == 0 and "through_gates path, 6 gates" in check.stdout
    assert "warning" not in check.stdout
    sim = subprocess.run([sys.executable, "-m", "companion.app.cli", "sim", "buoys"],
                         capture_output=True, text=True, timeout=120)
    assert sim.returncode == 0 and "gates passed      6/6" in sim.stdout, sim.stdout


@pytest.mark.parametrize(("section", "key", "value", "says"), [
    ("path", "min_turn_radius_m", 1e300, "path.min_turn_radius_m: must be between 0.5 and 1000"),
    ("path", "min_turn_radius_m", 1e-300, "path.min_turn_radius_m: must be between 0.5 and"),
    ("controller", "rudder_effectiveness", 1e300,
     "controller.rudder_effectiveness: must be between 0.002 and 4"),
    ("boat", "turning_circle", 1e300,
     "controller.rudder_effectiveness: the ardupilot boat's own from its parameters is 2e-300"),
])
def test_a_turn_radius_no_boat_has_is_refused_in_one_line_naming_the_key(section, key, value,
                                                                        says):
    """A radius of 1e300 m overflowed in laying the loops (the hypothesis run above saw the
    warnings) and was laid as a path of NaN; one of 1e-300 m divided by zero (a traceback),
    and 0.001 m was refused as 'gates[0] is at the same place as gates[0]'. A course's turn
    radius is 0.5-1000 m, said by the key it comes from: the path's, the controller's rudder
    effectiveness (2 / it) or, when neither is given, the boat model's own."""
    doc = _doc()
    if section == "boat":
        doc["boat"] = {"model": "ardupilot", key: value}
        del doc["controller"]["rudder_effectiveness"]
    else:
        doc[section][key] = value
    if section != "path":
        del doc["path"]["min_turn_radius_m"]
    with pytest.raises(MissionError) as refused:
        parse_mission(yaml.safe_dump(doc), "fuzz.yaml")
    assert "\n" not in str(refused.value) and says in str(refused.value)


def test_a_rudder_effectiveness_on_the_command_line_no_boat_has_is_refused_in_one_line(capsys):
    """`slalom run --rudder-effectiveness` replaces the file's: the same range, said by argparse."""
    from companion.app.cli import build_parser

    with pytest.raises(SystemExit) as refused:
        build_parser().parse_args(["run", str(BUOYS), "--connect", "udpin:127.0.0.1:14550",
                                   "--rudder-effectiveness", "100"])
    assert refused.value.code == 2
    assert "--rudder-effectiveness: expected a number in 0.002..4, got '100'" in (
        capsys.readouterr().err)


# -- and nothing else escapes ---------------------------------------------------------------

scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8))
values = st.recursive(scalars, lambda kids: st.one_of(
    st.lists(kids, max_size=4), st.dictionaries(st.text(max_size=8), kids, max_size=4)),
    max_leaves=10)


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_mutated_buoys_mission_never_crashes(data):
    doc = _doc()
    target = data.draw(st.sampled_from(["gate", "gates", "path"]))
    if target == "gate":
        gate = doc["gates"][data.draw(st.integers(0, 5))]
        gate[data.draw(st.sampled_from([*sorted(gate), "bearing_deg", "center", "x"]))] = (
            data.draw(st.one_of(values, st.floats(-200, 200))))
    elif target == "gates":
        doc["gates"] = data.draw(st.one_of(values, st.fixed_dictionaries(
            {"source": st.sampled_from(["plan", "x"]), "file": values, "width_m": values})))
    else:
        doc["path"][data.draw(st.sampled_from(["gain", "min_turn_radius_m", "kind"]))] = (
            data.draw(values))
    try:
        parse_mission(yaml.safe_dump(doc), "fuzz.yaml")
    except MissionError as exc:
        assert "\n" not in str(exc) and str(exc).startswith("fuzz.yaml")


def test_the_course_flown_is_kept_beside_the_record_or_said_when_it_cannot_be(tmp_path,
                                                                             monkeypatch):
    """What a run from the autopilot's stored mission writes as ``course.yaml``: the mission
    file with the downloaded buoys listed, which loads with a gate at each buoy; a mission file
    that can no longer be read is one line said, and the record names the mission file."""
    from companion.app import run as run_module
    from companion.mission import load_mission
    from tests.conftest import MISSIONS

    said: list[str] = []
    monkeypatch.setattr(run_module, "say", said.append)
    buoys = [(g["latitude_deg"], g["longitude_deg"])
             for g in yaml.safe_load((MISSIONS / "buoys.yaml").read_text())["gates"]]
    named = run_module._save_course(tmp_path, str(MISSIONS / "buoys-autopilot.yaml"), buoys, 4.0)
    assert named == str(tmp_path / "course.yaml") and not said
    flown = load_mission(named)
    assert [g.width for g in flown.gates] == [4.0] * 6
    assert flown.origin.latitude_deg == pytest.approx(buoys[0][0])
    assert (tmp_path / "course.yaml").read_text().startswith("# The course 'slalom run' flew")

    gone = str(tmp_path / "moved-away.yaml")
    assert run_module._save_course(tmp_path / "x", gone, buoys, 4.0) == gone
    assert len(said) == 1 and said[0].startswith("the course flown is not saved")
