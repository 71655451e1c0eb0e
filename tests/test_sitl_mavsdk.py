"""MAVSDK 4.x (the native binding) against the SITL: discovery, telemetry, set_actuator."""

from __future__ import annotations

import math
import time

import pytest

from tests.sitl_client import Client, mavlink
from tests.sitl_process import SitlProcess

mavsdk = pytest.importorskip("mavsdk")
from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk  # noqa: E402
from mavsdk.plugins.action import Action, ActionResult  # noqa: E402
from mavsdk.plugins.telemetry import Telemetry  # noqa: E402

HOME = (48.39, -4.49, 0.0, 90.0)
ARGS = ["--speedup", "5", "--ekf-settle", "1", "--home", ",".join(map(str, HOME))]

pytestmark = pytest.mark.e2e  # every test here starts a subprocess


def _until(getter, ok, timeout: float = 15.0):
    """Poll a MAVSDK getter (cached values, NaN before the first message) until ``ok``."""
    end = time.monotonic() + timeout
    value = getter()
    while time.monotonic() < end:
        value = getter()
        if ok(value):
            return value
        time.sleep(0.05)
    raise AssertionError(f"not reached: {value}")


@pytest.mark.parametrize("profile", ["px4", "ardupilot"])
def test_mavsdk_discovers_the_boat_and_reads_position_and_heading(profile):
    with (
        SitlProcess([*ARGS, "--profile", profile]) as sitl,
        Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as sdk,
    ):
        port = sitl.ports["tcpin"]
        assert sdk.add_any_connection(f"tcpout://127.0.0.1:{port}") == ConnectionResult.SUCCESS
        system = sdk.first_autopilot(15.0)
        assert system is not None
        tel = Telemetry(system)
        pos = _until(tel.position, lambda p: not math.isnan(p.latitude_deg))
        assert pos.latitude_deg == pytest.approx(HOME[0], abs=1e-5)
        assert pos.longitude_deg == pytest.approx(HOME[1], abs=1e-5)
        heading = _until(tel.heading, lambda h: not math.isnan(h.heading_deg))
        assert heading.heading_deg == pytest.approx(HOME[3], abs=0.5)
        assert tel.armed() is False


def test_set_actuator_in_px4_profile_is_acked_and_moves_the_rudder():
    with (
        SitlProcess([*ARGS, "--profile", "px4", "--start-speed", "2"]) as sitl,
        Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as sdk,
    ):
        watcher = Client(sitl.tcp)
        try:
            hb = watcher.wait("HEARTBEAT")
            assert hb.autopilot == mavlink.MAV_AUTOPILOT_PX4
            watcher.stream_all(10)
            assert watcher.wait("SERVO_OUTPUT_RAW").servo1_raw == 1500
            assert sdk.add_any_connection(f"tcpout://127.0.0.1:{sitl.ports['tcpin']}") == (
                ConnectionResult.SUCCESS
            )
            system = sdk.first_autopilot(15.0)
            assert system is not None
            action = Action(system)
            assert action.set_actuator(1, 0.8) == ActionResult.SUCCESS  # rudder
            assert action.set_actuator(2, 1.0) == ActionResult.SUCCESS  # sail fully eased
            servo = watcher.wait("SERVO_OUTPUT_RAW", lambda m: m.servo1_raw == 1900)
            assert servo.servo4_raw == 2000
            att = watcher.wait("ATTITUDE", lambda m: m.time_boot_ms > servo.time_usec // 1000)
            assert att.yawspeed > 0.05  # the boat turns clockwise
        finally:
            watcher.close()
