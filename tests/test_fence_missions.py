"""Fences where users keep them (companion.mission.fence_file, the loader's ``fence``) and what
``slalom check`` says of them: the zones listed, how close the course comes, and the refusals,
one line each, exit 2."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import pytest

from companion.core.geo import LocalFrame, Origin
from companion.mission import MissionError, load_mission
from companion.mission.fence_file import (
    CIRCLE_EXCLUSION,
    POLYGON_INCLUSION,
    FenceItem,
    mission_fence,
    read_plan_fence,
    zones_from_items,
)
from tests.test_cli import _one_line_refusal, slalom

DATA = Path(__file__).parent / "data"
PLAN = DATA / "px4_multicopter_mission_geofence_avoid.plan"  # PX4's own test: a real geoFence
HOME = (47.3977444, 8.5455918)  # its plannedHomePosition

COURSE = """\
name: fenced
path: {kind: through_gates}
origin: {latitude_deg: %(lat)s, longitude_deg: %(lon)s}
gates:
  - {center: [0, 0], width_m: 6}
  - {center: [0, 60], round: port, clearance_m: 6}
  - {center: [-25, 20], width_m: 6}
wind: {speed_mps: 3, from_compass_deg: 0}
boat: {model: realistic}
end: {after_last_gate: true, duration_s: 900}
fence:
%(fence)s
"""

CHANNEL = """\
  margin_m: 3
  hand_back_after_s: 4
  polygons:
    - inclusion: true
      vertices_m: [[-60, -30], [30, -30], [30, 100], [-60, 100]]
  circles:
    - {inclusion: false, center: [20, 40], radius_m: 5}
"""


def _mission(tmp_path: Path, fence: str, lat: float = 48.3904, lon: float = -4.48583) -> Path:
    path = tmp_path / "fenced.yaml"
    path.write_text(COURSE % {"fence": fence, "lat": lat, "lon": lon})
    return path


def test_a_fence_listed_in_the_mission_frame_is_read_with_its_margin(tmp_path):
    mission = load_mission(_mission(tmp_path, CHANNEL))
    fence = mission_fence(mission)
    assert [(z.kind, z.role) for z in fence.zones] == [("polygon", "inclusion"),
                                                        ("circle", "exclusion")]
    assert fence.margin == 3.0 and fence.hand_back_after == 4.0
    assert fence.allows(0.0, 0.0) and not fence.allows(20.0, 42.0) and not fence.allows(40, 0)


def test_defaults_are_ardupilots_margin_and_5_s(tmp_path):
    fence = mission_fence(load_mission(_mission(
        tmp_path, "  circles: [{inclusion: true, center: [0, 30], radius_m: 200}]")))
    assert fence.margin == 2.0 and fence.hand_back_after == 5.0  # FENCE_MARGIN's default


def test_zones_by_position_are_laid_at_the_mission_s_origin(tmp_path):
    origin = Origin(48.3904, -4.48583)
    frame = LocalFrame(origin)
    corners = [frame.to_geodetic(*p) for p in [(-60, -30), (30, -30), (30, 100), (-60, 100)]]
    rock = frame.to_geodetic(20.0, 40.0)
    listed = ("  polygons:\n    - inclusion: true\n      vertices_deg: "
              f"{[list(c) for c in corners]}\n"
              f"  circles:\n    - {{inclusion: false, latitude_deg: {rock[0]}, "
              f"longitude_deg: {rock[1]}, radius_m: 5}}\n")
    by_position = mission_fence(load_mission(_mission(tmp_path, listed)))
    in_frame = mission_fence(load_mission(_mission(tmp_path, CHANNEL)))
    for a, b in zip(by_position.zones, in_frame.zones, strict=True):
        assert a.area == pytest.approx(b.area, rel=1e-6)
        for x1, x2 in [(0.0, 0.0), (19.0, 41.0), (29.0, 99.0), (-70.0, 0.0)]:
            assert a.clearance(x1, x2) == pytest.approx(b.clearance(x1, x2), abs=1e-3)


def test_a_real_plan_s_geofence_is_read(tmp_path):
    """PX4's test plan multicopter_mission_geofence_avoid.plan, as QGroundControl wrote it:
    an exclusion circle, an exclusion polygon and an inclusion polygon."""
    zones = read_plan_fence(PLAN)
    assert [(z.inclusion, len(z.vertices), z.radius) for z in zones] == [
        (False, 4, 0.0), (True, 4, 0.0), (False, 0, pytest.approx(111.05361447891983))]
    assert zones[2].center == (47.395306422855064, 8.54286777893347)
    assert zones[1].vertices[0] == (47.39999163985872, 8.535047740378417)
    shutil.copy(PLAN, tmp_path / "site.plan")
    mission = load_mission(_mission(tmp_path, "  source: plan\n  file: site.plan", *HOME))
    fence = mission_fence(mission)
    assert [z.label for z in fence.zones] == ["site.plan polygon 1", "site.plan polygon 2",
                                              "site.plan circle 1"]
    assert fence.allows(0.0, 0.0)  # home: inside the inclusion polygon, clear of the others
    # its area, by the shoelace formula on an equirectangular projection at its latitude
    lat0 = math.radians(zones[1].vertices[0][0])
    xy = [(math.radians(lon) * 6371008.8 * math.cos(lat0), math.radians(lat) * 6371008.8)
          for lat, lon in zones[1].vertices]
    shoelace = 0.5 * abs(sum(a[0] * b[1] - b[0] * a[1]
                             for a, b in zip(xy, xy[1:] + xy[:1], strict=True)))
    assert fence.zones[1].area == pytest.approx(shoelace, rel=3e-3)


def test_check_lists_the_fence_and_how_close_the_course_comes(tmp_path):
    proc = slalom("check", str(_mission(tmp_path, CHANNEL)))
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert "fence: 2 zones, margin 3 m, hand back after 4 s" in out
    assert "fence.polygons[0]: inclusion polygon, 4 vertices, 1.17 ha; the course comes" in out
    assert "fence.circles[0]: exclusion circle, radius 5 m, 79 m^2; the course comes" in out


def test_check_of_a_real_plan_s_fence(tmp_path):
    shutil.copy(PLAN, tmp_path / "site.plan")
    proc = slalom("check", str(_mission(tmp_path, "  source: plan\n  file: site.plan", *HOME)))
    assert proc.returncode == 0, proc.stderr
    assert "site.plan polygon 2: inclusion polygon, 4 vertices" in proc.stdout
    assert "site.plan circle 1: exclusion circle, radius 111.054 m, 3.87 ha" in proc.stdout


@pytest.mark.parametrize(("fence", "words"), [
    ("  circles: [{inclusion: false, center: [2, 60], radius_m: 4}]",
     "fence: gates[1] (mark 2) at (0.0, 60.0) m is inside fence.circles[0], an exclusion circle,"
     " by 2.0 m"),
    ("  polygons:\n    - inclusion: true\n      vertices_m: [[-60, -30], [30, -30], [30, 50], "
     "[-60, 50]]",
     "fence: gates[1] (mark 2) at (0.0, 60.0) m is outside fence.polygons[0], an inclusion "
     "polygon, by 10.0 m"),
    ("  polygons:\n    - inclusion: true\n      vertices_m: [[-60, -30], [30, -30]]",
     "fence.polygons[0].vertices_m: a polygon needs at least 3 vertices, got 2"),
    ("  polygons:\n    - inclusion: false\n      vertices_m: [[0, 0], [10, 10], [10, 0], [0, 10]]",
     "fence.polygons[0].vertices_m: the polygon crosses itself"),
])
def test_check_refuses_what_no_route_keeps_inside_in_one_line(tmp_path, fence, words):
    proc = slalom("check", str(_mission(tmp_path, fence)))
    _one_line_refusal(proc, words)
    assert proc.stderr.startswith(str(tmp_path / "fenced.yaml"))


def test_a_plan_s_bad_polygon_is_refused_naming_the_file_and_the_key(tmp_path):
    data = json.loads(PLAN.read_text())
    data["geoFence"]["polygons"][0]["polygon"] = data["geoFence"]["polygons"][0]["polygon"][:2]
    (tmp_path / "cut.plan").write_text(json.dumps(data))
    proc = slalom("check", str(_mission(tmp_path, "  source: plan\n  file: cut.plan", *HOME)))
    _one_line_refusal(proc, "fence.file: cut.plan polygon 1: a polygon needs at least 3 "
                            "vertices, got 2")
    with pytest.raises(MissionError, match="no such file"):
        load_mission(_mission(tmp_path, "  source: plan\n  file: none.plan", *HOME))


def test_zones_by_position_without_an_origin_are_refused(tmp_path):
    text = (COURSE % {"fence": "  circles: [{inclusion: false, latitude_deg: 48.39, "
                               "longitude_deg: -4.48, radius_m: 5}]", "lat": 0, "lon": 0}
            ).replace("origin: {latitude_deg: 0, longitude_deg: 0}\n", "")
    path = tmp_path / "no-origin.yaml"
    path.write_text(text)
    with pytest.raises(MissionError, match="needs the mission's origin"):
        load_mission(path)


def test_the_autopilot_s_fence_items_make_zones_as_ardupilot_reads_them():
    items = [FenceItem(i, POLYGON_INCLUSION, 4, 48.39 + d1, -4.49 + d2)
             for i, (d1, d2) in enumerate([(0, 0), (0.001, 0), (0.001, 0.001), (0, 0.001)])]
    items.append(FenceItem(4, CIRCLE_EXCLUSION, 10.0, 48.3905, -4.4895))
    zones = zones_from_items(items)
    assert [(z.inclusion, len(z.vertices), z.radius) for z in zones] == [(True, 4, 0.0),
                                                                         (False, 0, 10.0)]
    assert zones[0].label == "the autopilot's fence items 0-3"
    with pytest.raises(ValueError, match="at least 3 vertices"):
        zones_from_items([FenceItem(0, POLYGON_INCLUSION, 2, 48.39, -4.49),
                          FenceItem(1, POLYGON_INCLUSION, 2, 48.391, -4.49)])
    with pytest.raises(ValueError, match="shorter"):
        zones_from_items(items[:3])


def test_source_autopilot_is_pending_until_run_downloads_it(tmp_path):
    mission = load_mission(_mission(tmp_path, "  source: autopilot\n  margin_m: 4"))
    assert mission.fence is not None and mission.fence.pending
    proc = slalom("check", str(_mission(tmp_path, "  source: autopilot")))
    assert proc.returncode == 0 and "'slalom run' downloads it" in proc.stdout


class _Board:
    """What fence_for_run asks of an ArduPilot link: FENCE_* parameters, its home, its fence."""

    autopilot = "ardupilot"

    def __init__(self, params: dict[str, float], home: tuple[float, float], fence=()):
        self.params, self.home, self.fence, self.asked = params, home, list(fence), []

    def read_param(self, name: str, timeout: float = 0.3, tries: int = 10) -> float | None:
        self.asked.append(name)
        return self.params.get(name)

    def download_home(self, timeout: float = 10.0):
        return self.home

    def download_fence(self, timeout: float = 10.0):
        return self.fence

    def telemetry(self):
        from companion.link.telemetry import Telemetry

        return Telemetry(fence_status_at=self.fence_status_at)

    fence_status_at = -math.inf  # no FENCE_STATUS seen: no fence enabled by command


def _buoys_mission():
    return load_mission(Path(__file__).parents[1] / "missions" / "buoys.yaml")


def test_run_takes_the_board_s_circle_and_margin_and_refuses_a_path_within_it():
    from companion.app.run_fence import fence_for_run
    from companion.argtypes import InputError
    from companion.mission.fence_file import course_points

    mission = _buoys_mission()
    home = (mission.origin.latitude_deg, mission.origin.longitude_deg)  # the first buoy
    furthest = max(math.hypot(*p) for p in course_points(mission))
    board = {"FENCE_ENABLE": 1, "FENCE_TYPE": 6, "FENCE_RADIUS": furthest + 20.0,
             "FENCE_MARGIN": 5.0}
    flown, fence = fence_for_run(_Board(board, home), mission, 1.0)
    assert fence.margin == 5.0 and len(fence.zones) == 1 and fence.zones[0].inclusion
    assert fence.zones[0].radius == furthest + 20.0
    assert flown.fence is not None and flown.fence.margin == 5.0
    # every buoy inside the circle, the path's furthest point 3 m inside it: within the margin
    board["FENCE_RADIUS"] = furthest + 3.0
    with pytest.raises(InputError, match=r"its path comes within 3\.0 m of it, within the 5 m "
                                         r"margin of the board's circle \(FENCE_RADIUS"):
        fence_for_run(_Board(board, home), mission, 1.0)
    # FENCE_ENABLE 0, or no circle bit: no zone, and nothing more is asked
    off = _Board({**board, "FENCE_ENABLE": 0, "FENCE_RADIUS": furthest + 20.0}, home)
    assert not fence_for_run(off, mission, 1.0, patience=0.0)[1].zones
    assert off.asked == ["FENCE_ENABLE"]
    # ... unless the board streams FENCE_STATUS: enabled by MAV_CMD_DO_FENCE_ENABLE
    off.fence_status_at = 12.0
    assert len(fence_for_run(off, mission, 1.0, patience=0.0)[1].zones) == 1
    assert not fence_for_run(_Board({**board, "FENCE_TYPE": 4}, home), mission, 1.0)[1].zones
