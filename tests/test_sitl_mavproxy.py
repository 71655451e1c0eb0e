"""MAVProxy (the PyPI package, headless, its state in a temp dir) against the SITL."""

from __future__ import annotations

import time
from pathlib import Path

import pymap3d
import pytest

from sitl.vehicle.params import ParamTable
from tests.sitl_client import Client, mavlink
from tests.sitl_process import MAVPROXY, SitlProcess, start_mavproxy, stop_process

pytestmark = [
    pytest.mark.e2e,
    pytest.mark.skipif(not Path(MAVPROXY).exists(), reason="MAVProxy is not installed"),
]


def _parm_file(path: Path) -> dict[str, float]:
    values = {}
    for line in path.read_text().splitlines():
        parts = line.split()
        if len(parts) >= 2 and not line.startswith("#"):
            values[parts[0]] = float(parts[1])
    return values


def test_mavproxy_downloads_parameters_and_changes_mode(tmp_path):
    with SitlProcess(["--speedup", "5", "--ekf-settle", "1"]) as sitl:
        watcher = Client(sitl.tcp, sysid=250)
        watcher.conn.wait_heartbeat(timeout=15)
        assert watcher.wait("HEARTBEAT").custom_mode == 0  # boots in MANUAL
        proc = start_mavproxy(sitl.tcp, tmp_path, "param,mode,wp,rc,cmdlong", "mode 4; wp list")
        try:
            # MAVProxy's "mode 4" is HOLD on a Rover; the SITL's heartbeat shows it
            hb = watcher.wait("HEARTBEAT", lambda m: m.custom_mode == 4, timeout=30)
            assert hb.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
            parm = tmp_path / "mav.parm"
            lines: list[str] = []
            assert proc.stdout is not None
            for line in proc.stdout:
                lines.append(line)
                if "Saved" in line and "parameters" in line:
                    break
            assert parm.exists(), "".join(lines)
            got = _parm_file(parm)
            table = ParamTable()
            assert set(got) == set(table.names())
            assert got["RC_OVERRIDE_TIME"] == pytest.approx(3.0)
            assert got["SERVO1_FUNCTION"] == 26 and got["SERVO4_FUNCTION"] == 89
            assert got["MAV_GCS_SYSID"] == 255
        finally:
            stop_process(proc)
            watcher.close()
    tlog = tmp_path / "mav.tlog"
    assert tlog.exists()
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(tlog))
    kinds = set()
    while (msg := log.recv_match()) is not None:
        kinds.add(msg.get_type())
        if msg.get_type() == "MISSION_COUNT":
            assert msg.count == 1  # ArduPilot's empty mission: home only
    assert {"MISSION_COUNT", "PARAM_VALUE", "HEARTBEAT", "GLOBAL_POSITION_INT"} <= kinds


def test_a_fence_loaded_and_enabled_by_mavproxys_fence_module_is_enforced(tmp_path):
    """As a user does it: MAVProxy's ``fence load`` of a waypoint file with an exclusion circle
    (a moored boat 40 m east of home, kept 10 m clear) and ``fence enable``
    (MAV_CMD_DO_FENCE_ENABLE); the boat sailed at it is taken in RTL, as FENCE_ACTION 1 says,
    and MAVProxy's fence module reads the breach from SYS_STATUS."""
    home = (48.39, -4.49)
    lat, lon, _ = pymap3d.enu2geodetic(40.0, 0.0, 0.0, *home, 0.0)
    fence_file = tmp_path / "fence.txt"
    fence_file.write_text("QGC WPL 110\n"
                          f"0\t0\t0\t{mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION}\t10\t0\t0\t0\t"
                          f"{lat:.8f}\t{lon:.8f}\t0\t1\n")
    args = ["--speedup", "5", "--ekf-settle", "1", "--home", f"{home[0]},{home[1]},0,90",
            "--wind", "3,0"]
    with SitlProcess(args) as sitl:
        pilot = Client(sitl.tcp)  # the boat's radio, as the other tests' overrides
        pilot.conn.wait_heartbeat(timeout=15)
        pilot.stream_all(10)
        proc = start_mavproxy(sitl.tcp, tmp_path, "fence,cmdlong",
                              f"fence load {fence_file}; fence enable",
                              "--target-system", "1", "--target-component", "1")
        try:
            status = pilot.wait("FENCE_STATUS", timeout=30)  # enabled, and a fence present
            assert status.breach_status == 0
            # the enable can be answered before MAVProxy's upload is done (its commands run
            # together): ask for the stored fence until the upload has ended, 10 s at most
            stored = 0
            for _ in range(20):
                pilot.mav.mission_request_list_send(1, 1, mavlink.MAV_MISSION_TYPE_FENCE)
                stored = pilot.wait("MISSION_COUNT", lambda m: m.mission_type ==
                                    mavlink.MAV_MISSION_TYPE_FENCE).count
                if stored:
                    break
                time.sleep(0.5)
            assert stored == 1
            pilot.override(ch1=1500, ch3=1500)
            ack = pilot.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            assert ack.result == mavlink.MAV_RESULT_ACCEPTED
            text = pilot.wait("STATUSTEXT", lambda m: "fence" in m.text, timeout=30,
                              each=lambda: pilot.override(ch1=1500, ch3=1765))
            assert text.text == "Polygon fence breached"  # AC_Fence's name for every zone
            assert pilot.wait("HEARTBEAT").custom_mode == 11  # RTL
            pilot.wait("SYS_STATUS", lambda m: not m.onboard_control_sensors_health
                       & mavlink.MAV_SYS_STATUS_GEOFENCE)
            pilot.wait("SYS_STATUS")  # MAVProxy gets it too, a second later at the most
            pilot.wait("SYS_STATUS")
        finally:
            stop_process(proc)
            pilot.close()
    assert proc.stdout is not None
    said = proc.stdout.read()
    assert "Sent all 1 fence items" in said and "DO_FENCE_ENABLE: ACCEPTED" in said
    assert "fence breach" in said
