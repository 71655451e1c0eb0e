"""The built-in SITL's geofence and current (issue 22, items 6 and 7): the fence's geometry and
rules as ArduPilot's AC_Fence has them, then the SITL over a real socket with pymavlink as the
ground station: the FENCE_* parameters, MAV_CMD_DO_FENCE_ENABLE, a fence uploaded with the
mission protocol, a breach taking the board's action with its STATUSTEXT and FENCE_STATUS,
and water that sets the boat."""

from __future__ import annotations

import math

import pymap3d
import pytest

from sitl.vehicle.fence import (
    CIRCLE,
    POLYGON,
    Fence,
    FenceSettings,
    Zone,
    action_modes,
    breach_text,
    zones_from_items,
)
from tests.sitl_client import Client, mavlink
from tests.sitl_process import SitlProcess

m = mavlink
HOME = (48.39, -4.49)
# a beam reach east from home: wind 3 m/s from the north, the boat heading east
FAST = ["--speedup", "10", "--ekf-settle", "1", "--home", f"{HOME[0]},{HOME[1]},0,90",
        "--wind", "3,0"]
SQUARE = ((-20.0, -20.0), (-20.0, 20.0), (20.0, 20.0), (20.0, -20.0))  # (north, east) [m]


# --- the fence itself ------------------------------------------------------------------------

def test_a_polygon_zone_measures_how_far_past_its_line_the_boat_is():
    inside = Zone(True, vertices=SQUARE)
    assert inside.breach_distance(0.0, 0.0) == pytest.approx(-20.0)  # 20 m short of the line
    assert inside.breach_distance(0.0, 25.0) == pytest.approx(5.0)
    keep_out = Zone(False, vertices=SQUARE)
    assert keep_out.breach_distance(0.0, 15.0) == pytest.approx(5.0)
    assert keep_out.breach_distance(30.0, 0.0) == pytest.approx(-10.0)
    moored = Zone(False, center=(0.0, 50.0), radius=10.0)
    assert moored.breach_distance(0.0, 45.0) == pytest.approx(5.0)


def test_the_uploaded_items_become_polygons_and_circles_as_the_loader_reads_them():
    inc, exc = (m.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                m.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION)
    items = [(inc, 4, n, e) for n, e in SQUARE] + [
        (m.MAV_CMD_NAV_FENCE_RETURN_POINT, 0, 0.0, 0.0),
        (exc, 3, 1.0, 1.0), (exc, 3, 2.0, 1.0), (exc, 3, 1.0, 2.0),
        (m.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, 7.5, 5.0, 5.0),
        (inc, 4, 0.0, 0.0), (inc, 4, 1.0, 0.0)]  # a polygon cut short: left out
    zones = zones_from_items(items)
    assert [(z.inclusion, len(z.vertices), z.radius) for z in zones] == [
        (True, 4, 0.0), (False, 3, 0.0), (False, 0, 7.5)]


def test_a_circle_breach_is_new_once_and_again_past_the_backup_circle():
    fence = Fence(FenceSettings(enable=True, radius=50.0))
    assert fence.check(0.0, 40.0) == 0 and fence.breaches == 0
    assert fence.check(0.0, 50.5, 1200) == CIRCLE
    assert (fence.breach_count, fence.breach_time_ms) == (1, 1200)
    assert fence.check(0.0, 60.0) == 0  # still out, within 20 m of where it breached
    assert fence.check(0.0, 71.0) == CIRCLE  # past the backup: a new breach
    assert fence.check(0.0, 10.0) == 0 and fence.breaches == 0  # back inside: cleared
    assert fence.breach_count == 2


def test_disabled_fences_and_a_polygon_fence_with_no_zones_never_breach():
    off = Fence(FenceSettings(enable=False, radius=50.0))
    assert off.check(0.0, 500.0) == 0
    off.enable(True)  # MAV_CMD_DO_FENCE_ENABLE 1
    assert off.check(0.0, 500.0) == CIRCLE
    off.enable(False)
    assert off.breaches == 0
    polygon_only = Fence(FenceSettings(enable=True, types=POLYGON))
    assert polygon_only.present == 0 and polygon_only.check(0.0, 500.0) == 0
    polygon_only.zones = (Zone(True, vertices=SQUARE),)
    assert polygon_only.check(0.0, 25.0) == POLYGON


def test_ardupilots_words_and_rovers_actions():
    assert breach_text(CIRCLE) == "Circle fence breached"
    assert breach_text(CIRCLE | POLYGON) == "Circle and Polygon fences breached"
    assert action_modes(1, 5.0) == ("RTL", "HOLD")
    assert action_modes(2, 5.0) == ("HOLD",)
    assert action_modes(1, 150.0) == ("HOLD",)  # over 100 m out: Rover just holds
    assert action_modes(0, 150.0) == ()  # report only


# --- over a socket ---------------------------------------------------------------------------

def _client(sitl: SitlProcess) -> Client:
    c = Client(sitl.tcp)
    c.conn.wait_heartbeat(timeout=15)
    c.stream_all(10)
    return c


def _param(c: Client, name: str) -> float:
    c.mav.param_request_read_send(1, 1, name.encode(), -1)
    return c.wait("PARAM_VALUE", lambda msg: msg.param_id == name).param_value


def _sail_armed(c: Client):
    """Armed in MANUAL, sheet at half: the boat reaches away east; the override to resend."""
    c.wait("LOCAL_POSITION_NED")  # the position estimate is ready
    c.override(ch1=1500, ch3=1500)
    assert c.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == m.MAV_RESULT_ACCEPTED

    def keep():
        c.override(ch1=1500, ch3=1765)

    return keep


def _upload_fence(c: Client, items: list[tuple[int, float, float, float]]) -> None:
    """(command, param1, north [m], east [m]) from home, as a ground station uploads them."""
    c.mav.mission_count_send(1, 1, len(items), m.MAV_MISSION_TYPE_FENCE)
    for seq, (command, p1, north, east) in enumerate(items):
        c.wait("MISSION_REQUEST_INT", lambda msg, s=seq: msg.seq == s)
        lat, lon, _ = pymap3d.enu2geodetic(east, north, 0.0, *HOME, 0.0)
        c.mav.mission_item_int_send(1, 1, seq, m.MAV_FRAME_GLOBAL, command, 0, 1, p1, 0, 0, 0,
                                    round(lat * 1e7), round(lon * 1e7), 0.0,
                                    m.MAV_MISSION_TYPE_FENCE)
    ack = c.wait("MISSION_ACK", lambda msg: msg.mission_type == m.MAV_MISSION_TYPE_FENCE)
    assert ack.type == m.MAV_MISSION_ACCEPTED


@pytest.mark.e2e
def test_the_fence_parameters_have_ardupilots_defaults_and_no_status_while_disabled():
    with SitlProcess(FAST) as sitl:
        c = _client(sitl)
        try:
            got = {name: _param(c, name) for name in
                   ("FENCE_ENABLE", "FENCE_TYPE", "FENCE_ACTION", "FENCE_RADIUS", "FENCE_MARGIN")}
            assert got == {"FENCE_ENABLE": 0, "FENCE_TYPE": 6, "FENCE_ACTION": 1,
                           "FENCE_RADIUS": 300, "FENCE_MARGIN": 2}
            c.wait("SYS_STATUS")
            with pytest.raises(AssertionError):  # disabled: no FENCE_STATUS
                c.wait("FENCE_STATUS", timeout=2.0)
            ack = c.command(m.MAV_CMD_DO_FENCE_ENABLE, 1)
            assert ack.result == m.MAV_RESULT_ACCEPTED
            status = c.wait("FENCE_STATUS")
            assert (status.breach_status, status.breach_count) == (0, 0)
            assert _param(c, "FENCE_ENABLE") == 0  # not persisted, as ArduPilot's
            assert c.command(m.MAV_CMD_DO_FENCE_ENABLE, 7).result == m.MAV_RESULT_FAILED
        finally:
            c.close()


@pytest.mark.e2e
def test_a_breach_of_the_circle_takes_the_boat_in_rtl_said_as_ardupilot_says_it():
    """FENCE_ENABLE=1, FENCE_RADIUS=25: the boat sailed out past 25 m from home is taken in
    RTL (FENCE_ACTION 1), where this SITL holds: rudder centred, sail eased."""
    with SitlProcess([*FAST, "--param", "FENCE_ENABLE=1", "--param", "FENCE_RADIUS=25"]) as sitl:
        c = _client(sitl)
        try:
            keep = _sail_armed(c)
            text = c.wait("STATUSTEXT", lambda msg: "fence" in msg.text, each=keep, timeout=30)
            assert text.text == "Circle fence breached"
            assert text.severity == m.MAV_SEVERITY_NOTICE
            status = c.wait("FENCE_STATUS", lambda msg: msg.breach_status == 1)
            assert status.breach_count == 1 and status.breach_type == m.FENCE_BREACH_BOUNDARY
            assert c.wait("HEARTBEAT").custom_mode == 11  # RTL
            pos = c.wait("GLOBAL_POSITION_INT")
            east, north, _ = pymap3d.geodetic2enu(pos.lat * 1e-7, pos.lon * 1e-7, 0.0, *HOME,
                                                  0.0)
            assert math.hypot(east, north) >= 25.0
            servo = c.wait("SERVO_OUTPUT_RAW", each=keep)  # the pilot's sticks count no more
            assert (servo.servo1_raw, servo.servo4_raw) == (1500, 2000)
        finally:
            c.close()
    assert any("Circle fence breached" in line and "mode RTL" in line for line in sitl.lines)


@pytest.mark.e2e
def test_an_uploaded_exclusion_circle_breached_holds_with_fence_action_2():
    """A moored boat 40 m east of home, kept clear by 10 m (an exclusion circle uploaded as
    MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION), the home circle off (FENCE_TYPE 4)."""
    args = [*FAST, "--param", "FENCE_ENABLE=1", "--param", "FENCE_TYPE=4", "--param",
            "FENCE_ACTION=2"]
    with SitlProcess(args) as sitl:
        c = _client(sitl)
        try:
            _upload_fence(c, [(m.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, 10.0, 0.0, 40.0)])
            keep = _sail_armed(c)
            text = c.wait("STATUSTEXT", lambda msg: "fence" in msg.text, each=keep, timeout=30)
            assert text.text == "Polygon fence breached"  # AC_Fence names every zone "Polygon"
            assert c.wait("HEARTBEAT").custom_mode == 4  # HOLD
            pos = c.wait("GLOBAL_POSITION_INT")
            east, _, _ = pymap3d.geodetic2enu(pos.lat * 1e-7, pos.lon * 1e-7, 0.0, *HOME, 0.0)
            assert 25.0 <= east <= 45.0  # at the zone, not before it
        finally:
            c.close()


@pytest.mark.e2e
def test_a_current_sets_the_boat_at_its_velocity_over_the_ground():
    """No wind, the boat at rest in 0.5 m/s of water setting south (``--current 0.5,180``):
    the GPS says 0.5 m/s south, the boat goes south at that speed, its heading stays east."""
    args = ["--speedup", "10", "--ekf-settle", "1", "--home", f"{HOME[0]},{HOME[1]},0,90",
            "--wind", "0,0", "--current", "0.5,180"]
    with SitlProcess(args) as sitl:
        c = _client(sitl)
        try:
            assert _param(c, "SIM_TIDE_SPEED") == pytest.approx(0.5)
            assert _param(c, "SIM_TIDE_DIR") == pytest.approx(0.0)  # it comes FROM the north
            first = c.wait("GLOBAL_POSITION_INT")
            later = c.wait("GLOBAL_POSITION_INT",
                           lambda msg: msg.time_boot_ms >= first.time_boot_ms + 10_000)
            assert (later.vx, later.vy) == (-50, 0)  # cm/s north, east
            dt = (later.time_boot_ms - first.time_boot_ms) / 1000.0
            e1, n1, _ = pymap3d.geodetic2enu(first.lat * 1e-7, first.lon * 1e-7, 0, *HOME, 0)
            e2, n2, _ = pymap3d.geodetic2enu(later.lat * 1e-7, later.lon * 1e-7, 0, *HOME, 0)
            assert n2 - n1 == pytest.approx(-0.5 * dt, abs=0.05)
            assert e2 - e1 == pytest.approx(0.0, abs=0.05)
            assert math.degrees(c.wait("ATTITUDE").yaw) == pytest.approx(90.0, abs=1e-3)
        finally:
            c.close()


@pytest.mark.e2e
def test_the_companion_against_the_sitl_in_the_missions_cross_current(tmp_path):
    """The paper slalom in 0.2 m/s of water setting north, across its path: ``sitl_options``
    passes the mission's current on (``--current``), the companion (which is not told of it)
    takes every gate over MAVLink, off the path by about what the offline simulator says."""
    from companion.mission import load_mission
    from companion.sim.simulate import simulate
    from tests.e2e import MISSIONS, fly

    path = tmp_path / "paper-slalom-current.yaml"
    path.write_text((MISSIONS / "paper-slalom.yaml").read_text()
                    + "current:\n  speed_mps: 0.2\n  toward_compass_deg: 0\n")
    offline = simulate(load_mission(path)).summary()
    still = simulate(load_mission(MISSIONS / "paper-slalom.yaml")).summary()
    flight = fly(str(path), tmp_path)
    assert flight.returncode == 0, flight.stdout
    assert flight.gates() == (8, 8)
    assert flight.rms() > 2.0 * still.cross_track_rms  # the water sets it off the path
    assert flight.rms() == pytest.approx(offline.cross_track_rms, abs=0.15)


@pytest.mark.e2e
def test_arming_is_refused_while_the_boat_is_outside_its_fence():
    """The tide takes the boat, disarmed, out of a 25 m circle (no wind, 2 m/s setting
    east): the board sees the breach disarmed, takes no action, and refuses to arm, as
    ArduPilot's pre-arm check ("Vehicle breaching Circle fence")."""
    args = ["--speedup", "10", "--ekf-settle", "1", "--home", f"{HOME[0]},{HOME[1]},0,90",
            "--wind", "0,0", "--current", "2,90", "--param", "FENCE_ENABLE=1",
            "--param", "FENCE_RADIUS=25"]
    with SitlProcess(args) as sitl:
        c = _client(sitl)
        try:
            status = c.wait("FENCE_STATUS", lambda msg: msg.breach_status == 1, timeout=30)
            assert status.breach_count == 1
            assert c.wait("HEARTBEAT").custom_mode == 0  # disarmed: still MANUAL
            c.override(ch1=1500, ch3=1500)
            ack = c.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            assert ack.result == m.MAV_RESULT_FAILED
            c.wait("STATUSTEXT", lambda msg: msg.text == "Arm: Vehicle breaching Circle fence")
        finally:
            c.close()
