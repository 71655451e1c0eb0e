"""The fence kept on the autopilot (``fence: {source: autopilot}``) and the board's own circle
fence (FENCE_ENABLE, FENCE_TYPE, FENCE_RADIUS, FENCE_MARGIN), as 'slalom run' reads them from
the built-in SITL: the fence uploaded as users do, with MAVProxy's ``fence load``, downloaded
over the MAVLink mission protocol (MAV_MISSION_TYPE_FENCE); a course the fence refuses is
refused before anything is commanded, one line, exit 2."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pymap3d
import pytest

from companion.core.geo import LocalFrame
from companion.mission import load_mission
from companion.mission.fence_file import mission_fence, zones_from_items
from tests.e2e import MISSIONS, companion_cmd, read_tlog, sitl_for
from tests.sitl_client import mavlink
from tests.sitl_process import (
    MAVPROXY,
    ROOT,
    SitlProcess,
    free_udp_port,
    start_mavproxy,
    stop_process,
)

pytestmark = [
    pytest.mark.e2e,
    pytest.mark.skipif(not Path(MAVPROXY).exists(), reason="MAVProxy is not installed"),
]

BUOYS = MISSIONS / "buoys.yaml"  # six buoys east of its first, in Brest harbour
HOME = (48.3904, -4.48583)  # the first buoy, the mission's origin and the SITL's home
m = mavlink


def _fence_file(path: Path, polygon: list[tuple[float, float]],
                circle: tuple[float, float, float]) -> Path:
    """A QGC WPL 110 fence file, as MAVProxy's ``fence save`` writes one and ``fence load``
    reads it: an inclusion polygon (each vertex an item, param1 the vertex count) and an
    exclusion circle (param1 its radius), metres east and north of HOME."""
    lines = ["QGC WPL 110"]
    for i, (east, north) in enumerate(polygon):
        lat, lon, _ = pymap3d.enu2geodetic(east, north, 0.0, *HOME, 0.0)
        lines.append(f"{i}\t0\t0\t{m.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION}\t"
                     f"{len(polygon)}\t0\t0\t0\t{lat:.8f}\t{lon:.8f}\t0\t1")
    lat, lon, _ = pymap3d.enu2geodetic(circle[0], circle[1], 0.0, *HOME, 0.0)
    lines.append(f"{len(polygon)}\t0\t0\t{m.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION}\t{circle[2]}\t"
                 f"0\t0\t0\t{lat:.8f}\t{lon:.8f}\t0\t1")
    path.write_text("\n".join(lines) + "\n")
    return path


def _mavproxy_fence_load(url: str, state: Path, fence: Path, items: int) -> None:
    """MAVProxy's ``fence load FILE``, headless, until it says the items are sent."""
    proc = start_mavproxy(url, state, "fence", f"fence load {fence}", "--target-system", "1",
                          "--target-component", "1")
    said: list[str] = []
    try:
        assert proc.stdout is not None
        for line in proc.stdout:
            said.append(line)
            if f"Sent all {items} fence items" in line:
                break
    finally:
        stop_process(proc)
    assert any(f"Sent all {items} fence items" in line for line in said), "".join(said)


SQUARE = [(-40.0, -40.0), (100.0, -40.0), (100.0, 40.0), (-40.0, 40.0)]  # east, north [m]


def test_a_fence_loaded_by_mavproxy_is_downloaded_by_the_companion(tmp_path):
    from companion.link.ardupilot import ArduPilotLink

    fence = _fence_file(tmp_path / "fence.txt", SQUARE, (30.0, 20.0, 6.0))
    with SitlProcess(["--speedup", "5", "--ekf-settle", "1",
                      "--home", f"{HOME[0]},{HOME[1]},0,90"]) as sitl:
        _mavproxy_fence_load(sitl.tcp, tmp_path, fence, 5)
        link = ArduPilotLink(sitl.tcp)
        link.open(15)
        try:
            items = link.download_fence(10)
            home = link.download_home(10)
            waypoints = link.download_mission(10)  # the mission is another list: still empty
        finally:
            link.close()
    assert [i.command for i in items] == [m.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION] * 4 + [
        m.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION]
    assert waypoints == [] and home == pytest.approx(HOME, abs=1e-7)
    polygon, circle = zones_from_items(items)
    assert polygon.inclusion and not circle.inclusion and circle.radius == pytest.approx(6.0)
    frame = LocalFrame(load_mission(BUOYS).origin)  # +x1 east, +x2 north
    corners = [frame.to_local(*v) for v in polygon.vertices]
    assert corners == [pytest.approx(c, abs=0.02) for c in SQUARE]  # 1e-7 deg: 1 cm
    assert frame.to_local(*circle.center) == pytest.approx((30.0, 20.0), abs=0.02)


def _fenced_buoys(tmp_path: Path, fence: str) -> Path:
    path = tmp_path / "buoys-fenced.yaml"
    path.write_text(BUOYS.read_text() + fence)
    return path


def _run(mission: Path, tmp_path: Path, extra=(), fence: Path | None = None,
         items: int = 0) -> tuple[subprocess.CompletedProcess, Path]:
    loaded = load_mission(BUOYS)
    port = free_udp_port()
    out = tmp_path / "run"
    with sitl_for(loaded, port, lockstep=True, tcp=True, origin=loaded.origin,
                  extra=extra) as sitl:
        if fence is not None:
            _mavproxy_fence_load(sitl.tcp, tmp_path, fence, items)
        proc = subprocess.run(companion_cmd(mission, port, out, origin=loaded.origin),
                              capture_output=True, text=True, timeout=180, cwd=ROOT)
    return proc, out


def _refused(proc: subprocess.CompletedProcess, out: Path) -> str:
    """The one line of a run refused for its fence, exit 2, nothing commanded before it."""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert lines[0].startswith("slalom run: the course does not fit the fence: ")
    sent = {f.msg.get_type() for f in read_tlog(out / "run.tlog") if f.ours}
    assert not sent & {"RC_CHANNELS_OVERRIDE", "COMMAND_LONG", "SET_MODE"}, sent
    return lines[0]


def test_a_buoy_in_the_autopilot_s_exclusion_zone_is_refused_before_sailing(tmp_path):
    """The third buoy (about 22 m east of the first) inside an exclusion circle of the fence
    uploaded with MAVProxy: refused, exit 2, the board not armed nor overridden."""
    fence = _fence_file(tmp_path / "fence.txt", SQUARE, (22.0, 0.0, 6.0))
    proc, out = _run(_fenced_buoys(tmp_path, "fence: {source: autopilot}\n"), tmp_path,
                     fence=fence, items=5)
    line = _refused(proc, out)
    assert "fit the fence: gates[2] (gate 3, " in line
    assert "is inside the autopilot's fence item 4, an exclusion circle, by" in line
    assert "2 zones from the autopilot's fence (5 items)" in proc.stdout


def test_the_board_s_circle_fence_refuses_a_course_it_does_not_hold(tmp_path):
    """FENCE_ENABLE 1 with the circle bit of FENCE_TYPE and FENCE_RADIUS 30 m: the course runs
    some 60 m east of home, so the board would take the boat half way; refused, exit 2 (its
    third buoy already lies outside the circle)."""
    proc, out = _run(BUOYS, tmp_path, extra=["--param", "FENCE_ENABLE=1",
                                             "--param", "FENCE_RADIUS=30"])
    line = _refused(proc, out)
    assert "is outside the board's circle (FENCE_RADIUS 30 m round home), an inclusion " in line
    assert "the board's circle fence: FENCE_RADIUS 30 m round home" in proc.stdout


def test_a_course_inside_the_board_s_circle_is_flown_with_the_circle_among_its_zones(tmp_path):
    """FENCE_RADIUS 150 m and FENCE_MARGIN 5 m: the circle is added to the mission's fence,
    its margin the board's, said before sailing; the course is flown, every gate."""
    proc, _ = _run(BUOYS, tmp_path, extra=["--param", "FENCE_ENABLE=1",
                                           "--param", "FENCE_RADIUS=150",
                                           "--param", "FENCE_MARGIN=5"])
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "fence: 1 zone, margin 5 m" in proc.stdout
    assert ("the board's circle (FENCE_RADIUS 150 m round home): inclusion circle, radius "
            "150 m, 7.07 ha; the course comes") in proc.stdout
    assert "all 6 gates passed" in proc.stdout
    fence = mission_fence(load_mission(BUOYS))
    assert not fence.zones  # the file itself has none: the board's circle came from the board


def test_px4_s_stored_fence_is_downloaded_through_mavsdk(tmp_path):
    """The PX4 profile: the same fence loaded with MAVProxy, downloaded through MAVSDK's
    MissionRaw.download_geofence (MAVSDK 4); PX4 keeps no FENCE_* circle, so no home is read."""
    from companion.link.px4 import Px4Link

    fence = _fence_file(tmp_path / "fence.txt", SQUARE, (30.0, 20.0, 6.0))
    with SitlProcess(["--speedup", "5", "--ekf-settle", "1", "--profile", "px4",
                      "--home", f"{HOME[0]},{HOME[1]},0,90"]) as sitl:
        _mavproxy_fence_load(sitl.tcp, tmp_path, fence, 5)
        link = Px4Link(f"tcpout://127.0.0.1:{sitl.ports['tcpin']}")
        link.open(15)
        try:
            items = link.download_fence(10)
            home = link.download_home(10)
        finally:
            link.close()
    polygon, circle = zones_from_items(items)
    assert polygon.inclusion and len(polygon.vertices) == 4 and home is None
    assert not circle.inclusion and circle.radius == pytest.approx(6.0)
    frame = LocalFrame(load_mission(BUOYS).origin)
    assert frame.to_local(*circle.center) == pytest.approx((30.0, 20.0), abs=0.02)


def test_a_circle_enabled_by_mavproxys_fence_enable_is_seen_though_fence_enable_is_0(tmp_path):
    """MAVProxy's ``fence enable`` sends MAV_CMD_DO_FENCE_ENABLE, which enables the board's
    fence without setting FENCE_ENABLE (ArduPilot does not keep it); the board then streams
    FENCE_STATUS, and 'slalom run' takes its 30 m circle from that: refused, exit 2."""
    loaded = load_mission(BUOYS)
    port = free_udp_port()
    out = tmp_path / "run"
    with sitl_for(loaded, port, lockstep=False, speedup=4.0, tcp=True, origin=loaded.origin,
                  extra=["--param", "FENCE_RADIUS=30"]) as sitl:
        proc = start_mavproxy(sitl.tcp, tmp_path, "fence,cmdlong", "fence enable",
                              "--target-system", "1", "--target-component", "1")
        said: list[str] = []
        try:
            assert proc.stdout is not None
            for line in proc.stdout:
                said.append(line)
                if "DO_FENCE_ENABLE: ACCEPTED" in line:
                    break
        finally:
            stop_process(proc)
        assert any("DO_FENCE_ENABLE: ACCEPTED" in line for line in said), "".join(said)
        run = subprocess.run(companion_cmd(BUOYS, port, out, lockstep=False, speedup=4.0,
                                           origin=loaded.origin),
                             capture_output=True, text=True, timeout=180, cwd=ROOT)
    line = _refused(run, out)
    assert "is outside the board's circle (FENCE_RADIUS 30 m round home)" in line
    assert "the board's fence is enabled (it sends FENCE_STATUS), though FENCE_ENABLE is 0" in (
        run.stdout)
