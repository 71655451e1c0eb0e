"""The SITL against a real pymavlink client over loopback (TCP and UDP), in a subprocess."""

from __future__ import annotations

import math
import socket

import pytest

from tests.sitl_client import Client, mavlink
from tests.sitl_process import SitlProcess, free_udp_port

FAST = ["--speedup", "10", "--ekf-settle", "1", "--home", "48.39,-4.49,0,90", "--wind", "3,0"]

pytestmark = pytest.mark.e2e  # every test here starts a subprocess


@pytest.fixture(scope="module")
def sitl():
    with SitlProcess(FAST) as proc:
        yield proc


@pytest.fixture
def client(sitl):
    c = Client(sitl.tcp)
    c.conn.wait_heartbeat(timeout=15)
    yield c
    c.override(**{f"ch{i}": 0 for i in range(1, 9)})  # release everything for the next test
    c.set_mode(0)
    c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    c.close()


def _ms_apart(a: int, b: int, ms: int) -> bool:
    """Two time_boot_ms ``ms`` apart, to the 1 ms the SITL's stamp can be early by (it sends
    int(t * 1000) of a float sim time: 32.51 s can read 32509)."""
    return abs(b - a - ms) <= 1


def _set_param(c: Client, name: str, value: float, kind: int) -> None:
    c.mav.param_set_send(1, 1, name.encode(), value, kind)
    echo = c.wait("PARAM_VALUE", lambda m: m.param_id == name)
    assert echo.param_value == pytest.approx(value), (name, echo.param_value)


@pytest.fixture
def params(client):
    """``params(NAME, value, MAV_PARAM_TYPE_*)`` sets a parameter of the shared SITL for one
    test; the old values are put back after it, pass or fail."""
    saved: dict[str, tuple[float, int]] = {}

    def set_(name: str, value: float, kind: int) -> None:
        if name not in saved:
            client.mav.param_request_read_send(1, 1, name.encode(), -1)
            old = client.wait("PARAM_VALUE", lambda m: m.param_id == name)
            saved[name] = (old.param_value, kind)
        _set_param(client, name, value, kind)

    yield set_
    for name, (value, kind) in saved.items():
        _set_param(client, name, value, kind)


def test_identifies_as_an_ardupilot_rover_boat(client):
    hb = client.wait("HEARTBEAT")
    assert hb.type == mavlink.MAV_TYPE_SURFACE_BOAT
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert client.conn.mavlink20()
    ack = client.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    ver = client.wait("AUTOPILOT_VERSION")
    assert ver.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2


def test_manual_arm_override_steers_and_trims(client):
    assert client.set_mode(0).result == mavlink.MAV_RESULT_ACCEPTED
    client.stream_all(10)
    client.wait("LOCAL_POSITION_NED")  # the position estimate is ready
    client.override(ch1=1500, ch3=1500)
    ack = client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert client.wait("HEARTBEAT").base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED

    def keep():
        client.override(ch1=1900, ch3=1765)  # rudder right, sail 50 %

    first = client.wait("ATTITUDE", each=keep)
    servo = client.wait("SERVO_OUTPUT_RAW", lambda m: m.servo1_raw > 1800, each=keep)
    assert servo.servo4_raw == 1500  # 1000 + 10 * 50 %
    later = client.wait(
        "ATTITUDE", lambda m: m.time_boot_ms >= first.time_boot_ms + 20_000, each=keep
    )
    turned = math.degrees((later.yaw - first.yaw) % (2 * math.pi))
    assert 20.0 < turned < 340.0
    assert later.yawspeed > 0.0  # clockwise: right rudder on a moving boat
    assert client.last["VFR_HUD"].groundspeed > 0.3


def test_arming_refused_unless_sticks_neutral(client):
    client.stream_all(10)
    client.wait("LOCAL_POSITION_NED")  # past the position checks, to the stick checks
    client.override(ch1=1700, ch3=1500)
    ack = client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == mavlink.MAV_RESULT_FAILED
    client.wait("STATUSTEXT", lambda m: "Roll (RC1) is not neutral" in m.text)
    client.override(ch1=1500, ch3=1800)
    ack = client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == mavlink.MAV_RESULT_FAILED
    client.wait("STATUSTEXT", lambda m: "Throttle (RC3) is not neutral" in m.text)
    ack = client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED


def test_stale_override_expires_after_rc_override_time(client):
    client.stream_all(10)
    client.override(ch1=2000)
    sent = client.wait("SERVO_OUTPUT_RAW", lambda m: m.servo1_raw == 2000)
    back = client.wait("SERVO_OUTPUT_RAW", lambda m: m.servo1_raw == 1500)
    held_s = (back.time_usec - sent.time_usec) / 1e6
    assert 2.0 < held_s <= 3.5  # RC_OVERRIDE_TIME = 3 s of sim time
    assert client.wait("RC_CHANNELS").chan1_raw == 1500  # back to the radio: sticks centred


def test_override_from_another_system_id_is_ignored(sitl):
    stranger = Client(sitl.tcp, sysid=42)
    try:
        stranger.conn.wait_heartbeat(timeout=15)
        stranger.stream_all(10)
        for _ in range(30):
            stranger.override(ch1=2000, ch3=2000)
            msg = stranger.wait("SERVO_OUTPUT_RAW")
            assert msg.servo1_raw == 1500 and msg.servo4_raw == 1000
        assert stranger.wait("RC_CHANNELS").chan1_raw == 1500
        # the same override from the GCS id (255) is obeyed: the stranger's was refused for
        # its system id, not for its content
        gcs = Client(sitl.tcp)
        try:
            gcs.override(ch1=2000, ch3=2000)
            moved = stranger.wait("SERVO_OUTPUT_RAW", lambda m: m.servo1_raw != 1500)
            assert moved.servo1_raw == 2000 and moved.servo4_raw == 2000
        finally:
            gcs.override(ch1=0, ch3=0)
            gcs.close()
    finally:
        stranger.close()


def test_release_and_leave_as_is(client):
    client.stream_all(10)
    client.override(ch1=1900, ch3=2000)
    client.wait("RC_CHANNELS", lambda m: m.chan1_raw == 1900 and m.chan3_raw == 2000)
    client.override(ch1=0)  # release ch1; ch3 is 65535: unchanged
    rc = client.wait("RC_CHANNELS", lambda m: m.chan1_raw == 1500)
    assert rc.chan3_raw == 2000


def test_stream_rates_requested_and_refused(client):
    client.mav.request_data_stream_send(1, 1, mavlink.MAV_DATA_STREAM_EXTRA1, 100, 1)
    a = client.wait("ATTITUDE")
    b = client.wait("ATTITUDE")
    c = client.wait("ATTITUDE")
    assert 30 <= c.time_boot_ms - b.time_boot_ms <= 50  # capped at 25 Hz: 40 ms
    assert b.time_boot_ms > a.time_boot_ms
    ack = client.command(
        mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, 10_000
    )
    assert ack.result == mavlink.MAV_RESULT_DENIED
    client.wait("STATUSTEXT", lambda m: "Requested rate too fast" in m.text)
    ack = client.command(
        mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_VFR_HUD, 200_000
    )
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    pos = [client.wait("GLOBAL_POSITION_INT").time_boot_ms for _ in range(2)]
    assert _ms_apart(*pos, 1000), pos  # the other streams stay at 1 Hz
    client.command(mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_VFR_HUD)
    assert client.wait("MESSAGE_INTERVAL").interval_us == 200_000
    client.mav.request_data_stream_send(1, 1, mavlink.MAV_DATA_STREAM_ALL, 1, 1)


def test_each_client_gets_the_rates_it_asked_for(sitl):
    a, b = Client(sitl.tcp), Client(sitl.tcp, sysid=254)
    try:
        a.mav.request_data_stream_send(1, 1, mavlink.MAV_DATA_STREAM_EXTRA1, 20, 1)
        a.wait("ATTITUDE")
        fast = [a.wait("ATTITUDE").time_boot_ms for _ in range(3)]
        slow = [b.wait("ATTITUDE").time_boot_ms for _ in range(3)]
        assert _ms_apart(fast[1], fast[2], 50), fast
        assert _ms_apart(slow[1], slow[2], 1000), slow
    finally:
        a.close()
        b.close()


def test_do_set_servo_refused_on_a_used_channel(client):
    ack = client.command(mavlink.MAV_CMD_DO_SET_SERVO, 1, 1800)
    assert ack.result == mavlink.MAV_RESULT_FAILED
    client.wait("STATUSTEXT", lambda m: "Channel 1 is already in use" in m.text)
    ack = client.command(mavlink.MAV_CMD_DO_SET_SERVO, 6, 1234)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    client.stream_all(10)
    client.wait("SERVO_OUTPUT_RAW", lambda m: m.servo6_raw == 1234)


def test_unsupported_command_is_acked_unsupported(client):
    ack = client.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10)
    assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED


def test_hold_centres_rudder_and_eases_sail(client):
    client.stream_all(10)
    client.override(ch1=1900, ch3=1500)
    client.wait("SERVO_OUTPUT_RAW", lambda m: m.servo1_raw > 1800 and m.servo4_raw == 1000)
    assert client.set_mode(4).result == mavlink.MAV_RESULT_ACCEPTED
    client.wait("HEARTBEAT", lambda m: m.custom_mode == 4)
    client.override(ch1=1900)
    client.wait("SERVO_OUTPUT_RAW", lambda m: m.servo1_raw == 1500 and m.servo4_raw == 2000)


def test_mode_switch_on_channel_8(client, params):
    """MODE_CH (8) at 1900 us is switch position 6, so MODE6 (HOLD here); released, the
    radio's 1500 us is position 4, MODE4 (MANUAL)."""
    params("MODE6", 4, mavlink.MAV_PARAM_TYPE_INT8)
    assert client.wait("HEARTBEAT").custom_mode == 0  # MANUAL before the switch moves
    client.override(ch8=1900)
    assert client.wait("HEARTBEAT", lambda m: m.custom_mode != 0).custom_mode == 4
    client.override(ch8=0)
    assert client.wait("HEARTBEAT", lambda m: m.custom_mode != 4).custom_mode == 0


def test_wind_reports_the_direction_it_comes_from(client, params):
    client.mav.request_data_stream_send(1, 1, mavlink.MAV_DATA_STREAM_EXTRA3, 10, 1)
    wind = client.wait("WIND")
    assert wind.direction == pytest.approx(0.0, abs=0.01) and wind.speed == pytest.approx(3.0)
    params("SIM_WIND_DIR", 270.0, mavlink.MAV_PARAM_TYPE_REAL32)
    client.wait("WIND", lambda m: abs(m.direction - 270.0) < 0.01)
    client.wait("NAMED_VALUE_FLOAT", lambda m: m.name == "AppWndDir")


def test_timesync_and_home(client):
    client.mav.timesync_send(0, 123456)
    reply = client.wait("TIMESYNC", lambda m: m.ts1 == 123456)
    assert reply.tc1 > 0
    client.wait("LOCAL_POSITION_NED")
    ack = client.command(mavlink.MAV_CMD_GET_HOME_POSITION)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    home = client.wait("HOME_POSITION")
    assert home.latitude == 483900000 and home.longitude == -44900000


def test_garbage_and_broken_frames_are_counted_and_ignored(sitl, client):
    good = client.conn.mav
    frame = mavlink.MAVLink_param_request_read_message(1, 1, b"RC_OVERRIDE_TIME", -1).pack(good)
    bad_crc = bytearray(frame)
    bad_crc[-1] ^= 0xFF
    with socket.create_connection(("127.0.0.1", sitl.ports["tcpin"])) as raw:
        raw.sendall(b"\x00garbage\xfe\xfd\x55" * 50 + bytes(bad_crc) + frame[: len(frame) // 2])
        raw.sendall(bytes(range(256)) * 4)
    client.mav.param_request_read_send(1, 1, b"RC_OVERRIDE_TIME", -1)
    value = client.wait("PARAM_VALUE", lambda m: m.param_id == "RC_OVERRIDE_TIME")
    assert value.param_value == pytest.approx(3.0)
    status = client.wait("SYS_STATUS", lambda m: m.errors_comm > 0)
    assert status.errors_comm > 0


def test_udpout_link_reaches_a_listening_client():
    port = free_udp_port()
    gcs = Client(f"udpin:127.0.0.1:{port}")
    try:
        with SitlProcess(FAST, links=[f"udpout:127.0.0.1:{port}"]):
            hb = gcs.wait("HEARTBEAT")
            assert hb.type == mavlink.MAV_TYPE_SURFACE_BOAT
            # the SITL answers where the GCS's packets come from
            gcs.mav.param_request_read_send(1, 1, b"MAV_GCS_SYSID", -1)
            assert (
                gcs.wait("PARAM_VALUE", lambda m: m.param_id == "MAV_GCS_SYSID").param_value == 255
            )
    finally:
        gcs.close()
