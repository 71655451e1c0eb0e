"""Px4Link (MAVSDK 4) against the real SITL in its PX4 profile, over loopback UDP and TCP."""

from __future__ import annotations

import math
import re
import subprocess
import sys
import time
from collections import Counter

import pytest

pytest.importorskip("mavsdk")

from pymavlink import mavutil

from companion.frames import heading_to_compass
from companion.geo import LocalFrame
from companion.link import Actuation, LinkError
from companion.link_px4 import Px4Link, parse_url
from companion.mission import Origin, load_mission
from companion.records import read_record
from sitl.testing import ROOT, SitlProcess, free_udp_port

HOME = (48.39, -4.49, 0.0, 123.0)
PX4 = ["--profile", "px4", "--speedup", "4", "--ekf-settle", "1"]
MISSION = ROOT / "missions" / "paper-slalom.yaml"
ORIGIN = Origin(48.3904, -4.4861, 90.0)


def _home(home=HOME) -> list[str]:
    return ["--home", ",".join(f"{v:.8f}" for v in home)]


def _wait(link: Px4Link, ok, timeout: float = 10.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        tel = link.telemetry()
        if ok(tel):
            return tel
        time.sleep(0.02)
    raise AssertionError(f"not reached within {timeout} s: {link.telemetry()}")


def _turn(a: float, b: float) -> float:
    """b - a in radians, wrapped to [-pi, pi): clockwise positive for NED yaws."""
    return (b - a + math.pi) % (2 * math.pi) - math.pi


@pytest.mark.parametrize("url, record", [
    ("udpin:127.0.0.1:{port}", False),  # pymavlink spelling; MAVSDK opens the socket
    ("tcpout://127.0.0.1:{port}", True),  # raw:// connection, the socket is ours
])
def test_px4link_discovers_the_boat_and_reads_home_heading_and_mode(url, record, tmp_path):
    links = ("tcpin:127.0.0.1:0",) if url.startswith("tcp") else None
    port = None if links else free_udp_port()
    links = links or (f"udpout:127.0.0.1:{port}",)
    with SitlProcess([*PX4, *_home(), "--wind", "0,0", "--start-speed", "0"], links) as sitl:
        port = port or sitl.ports["tcpin"]
        link = Px4Link(url.format(port=port), tlog=str(tmp_path / "a.tlog") if record else None)
        link.open(10.0)
        try:
            tel = _wait(link, lambda t: t.position_ready and t.has_position)
            assert link.autopilot == "px4"
            assert tel.latitude_deg == pytest.approx(HOME[0], abs=1e-6)
            assert tel.longitude_deg == pytest.approx(HOME[1], abs=1e-6)
            assert math.degrees(tel.yaw_ned) == pytest.approx(HOME[3], abs=0.05)
            assert tel.ground_speed == pytest.approx(0.0, abs=0.02)
            assert tel.mode == link.manual_mode == "MANUAL"
            assert tel.armed is False
            assert math.isfinite(tel.heartbeat_at)
            # the autopilot's own clock moves, and wait_telemetry waits for it
            newer = link.wait_telemetry(tel.boot_time, 5.0)
            assert newer.boot_time > tel.boot_time > 0.0
        finally:
            link.close()
    if record:
        assert (tmp_path / "a.tlog").stat().st_size > 0


def _tlog_counts(path) -> tuple[Counter, list]:
    log = mavutil.mavlink_connection(str(path))
    counts, rudder_cmds = Counter(), []
    while (msg := log.recv_match()) is not None:
        kind = msg.get_type()
        key = (kind, msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "COMMAND_LONG":
            key += (msg.command,)
            if msg.command == mavutil.mavlink.MAV_CMD_DO_SET_ACTUATOR:
                rudder_cmds.append(msg)
        if kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
            key += (msg.autopilot,)
        if kind == "COMMAND_ACK":
            key += (msg.command, msg.result)
        if kind == "SERVO_OUTPUT_RAW":
            key += (msg.servo1_raw,)
        counts[key] += 1
    return counts, rudder_cmds


def test_send_is_acked_turns_the_boat_and_both_directions_are_in_the_tlog(tmp_path):
    port = free_udp_port()
    home = (*HOME[:3], 90.0)
    args = [*PX4, *_home(home), "--wind", "3,0", "--start-speed", "2"]
    tlog = tmp_path / "px4.tlog"
    with SitlProcess(args, (f"udpout:127.0.0.1:{port}",)):
        link = Px4Link(f"udpin://127.0.0.1:{port}", tlog=str(tlog))
        link.open(10.0)
        try:
            link.request_rates(10.0)
            tel = _wait(link, lambda t: t.position_ready and t.ground_speed > 0.5)
            assert math.degrees(tel.yaw_ned) == pytest.approx(90.0, abs=1.0)
            link.arm()
            assert link.telemetry().armed
            # full right rudder, sail half out: -1..1 on the wire, each command acked
            assert link.send(math.pi / 4, math.pi / 4) == Actuation(1.0, 0.0)
            turned = _wait(link, lambda t: abs(_turn(tel.yaw_ned, t.yaw_ned)) > math.radians(20))
            assert _turn(tel.yaw_ned, turned.yaw_ned) > 0.0, "turned left on right rudder"
            assert turned.boot_time > tel.boot_time
            # hold it 1.5 s of the autopilot's time: at least one SERVO_OUTPUT_RAW (1 Hz) of it
            _wait(link, lambda t: t.boot_time > turned.boot_time + 1.5)
            assert link.send(-math.pi / 8, 0.0) == Actuation(-0.5, -1.0)
            assert link.send_safe() == Actuation(0.0, 1.0)
            link.release()
            link.set_mode("MANUAL")  # already there: nothing to do
            with pytest.raises(LinkError, match="ACRO"):
                link.set_mode("ACRO")  # not something MAVSDK's Action can do
            link.set_mode("HOLD")
            assert link.telemetry().mode == "HOLD" != link.manual_mode  # the loop would stop
        finally:
            link.close()
    with pytest.raises(LinkError, match="not open"):
        link.send(0.0, 0.0)

    counts, actuator_cmds = _tlog_counts(tlog)
    px4 = mavutil.mavlink.MAV_AUTOPILOT_PX4
    assert counts[("HEARTBEAT", 1, 1, px4)] >= 1  # from the SITL
    assert counts[("HEARTBEAT", 1, 195)] >= 1  # from us (MAVSDK's companion identity)
    assert counts[("COMMAND_LONG", 1, 195, 187)] == len(actuator_cmds) >= 8  # 4 sends x 2
    assert counts[("COMMAND_ACK", 1, 1, 187, mavutil.mavlink.MAV_RESULT_ACCEPTED)] >= 8
    assert counts[("GLOBAL_POSITION_INT", 1, 1)] >= 10
    first_rudder = actuator_cmds[0]
    assert first_rudder.param1 == 1.0 and math.isnan(first_rudder.param2)
    assert first_rudder.param7 == 0.0  # actuator set 0
    # the rudder output moved: servo 1 = 1500 + 500 * value (2000 at full right)
    assert any(key[0] == "SERVO_OUTPUT_RAW" and key[3] == 2000 for key in counts)


@pytest.mark.parametrize("record", [False, True])
def test_no_autopilot_is_a_link_error(record, tmp_path):
    port = free_udp_port()
    link = Px4Link(f"udpin://127.0.0.1:{port}", tlog=str(tmp_path / "x.tlog") if record else None)
    with pytest.raises(LinkError, match=rf"no autopilot heartbeat on udpin://127.0.0.1:{port}"):
        link.open(1.0)


@pytest.mark.parametrize("url", ["udp://:14540", "bogus", "udpin://127.0.0.1:port",
                                 "udpout://0.0.0.0:14540", "serial://:57600", "udpin:1.2.3.4"])
def test_a_bad_url_is_a_link_error_naming_it(url):
    with pytest.raises(LinkError, match=re.escape(repr(url))):
        Px4Link(url)


def test_pymavlink_urls_are_converted():
    assert parse_url("udpout:10.0.0.2:14580").url == "udpout://10.0.0.2:14580"
    assert parse_url("udp:0.0.0.0:14540").url == "udpin://0.0.0.0:14540"
    assert parse_url("serial:///dev/ttyAMA0:921600").url == "serial:///dev/ttyAMA0:921600"


def test_slalom_run_flies_every_gate_through_the_px4_link(tmp_path):
    """The companion CLI against the SITL's PX4 profile at the mission's start."""
    mission = load_mission(MISSION)
    lat, lon = LocalFrame(ORIGIN).to_geodetic(mission.start.x1, mission.start.x2)
    heading = math.degrees(float(heading_to_compass(mission.start.heading,
                                                    ORIGIN.x1_bearing_deg)))
    port = free_udp_port()
    sitl_args = ["--profile", "px4", "--speedup", "4", "--home", f"{lat:.8f},{lon:.8f},0,"
                 f"{heading:.3f}", "--wind", "2,0", "--start-speed", f"{mission.start.speed:g}",
                 "--duration", "400"]
    out = tmp_path / "run"
    with SitlProcess(sitl_args, (f"udpout:127.0.0.1:{port}",)):
        done = subprocess.run(
            [sys.executable, "-m", "companion.cli", "run", str(MISSION), "--autopilot", "px4",
             "--connect", f"udpin://127.0.0.1:{port}",
             "--origin", f"{ORIGIN.latitude_deg},{ORIGIN.longitude_deg}", "--arm",
             "--speedup", "4", "--out", str(out)],
            cwd=ROOT, capture_output=True, text=True, timeout=150)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-2000:]
    summary = (out / "summary.txt").read_text()
    passed = re.search(r"gates passed\s+(\d+)/(\d+)", summary)
    assert passed and passed.group(1) == passed.group(2) == str(len(mission.gates)), summary
    rms = float(re.search(r"cross-track RMS\s+([\d.]+) m", summary).group(1))
    assert rms < 0.5, summary
    columns = read_record(out / "run.csv").columns
    assert max(columns["next_gate"]) == len(mission.gates)
    assert set(columns["rudder_pwm"]) - {0.0}, "the rudder never moved"
    assert all(-1.0 <= v <= 1.0 for v in columns["rudder_pwm"])  # PX4: -1..1, not PWM
    counts, _ = _tlog_counts(out / "run.tlog")
    assert counts[("COMMAND_LONG", 1, 195, 187)] > 100
    assert counts[("COMMAND_LONG", 1, 195, 176)] >= 1  # the hand-back to HOLD
