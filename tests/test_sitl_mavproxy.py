"""MAVProxy (the PyPI package, headless, its state in a temp dir) against the SITL."""

from __future__ import annotations

from pathlib import Path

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
