"""Px4Link (MAVSDK 4) against the real SITL in its PX4 profile, over loopback UDP and TCP:
steering in Offboard with a setpoint stream, and PX4's offboard-loss failsafe when it stops;
the actuator output (DO_SET_ACTUATOR in MANUAL), its command queue and its flight."""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import threading
import time
from itertools import pairwise
from types import SimpleNamespace

import pytest

pytest.importorskip("mavsdk")

from mavsdk.plugins.mavlink_direct import MavlinkDirectError, MavlinkDirectResult
from pymavlink import mavutil

from companion.app.records import read_record
from companion.core.frames import heading_to_compass
from companion.core.geo import LocalFrame
from companion.link.base import Actuation, LinkError
from companion.link.px4 import (
    FAIL_AFTER,
    KEEPALIVE,
    OFFBOARD_RUDDER,
    OFFBOARD_SAIL,
    ActuatorOutput,
    OffboardOutput,
    Px4Link,
    parse_url,
)
from companion.link.px4_actuator import Actuators
from companion.link.px4_offboard import Setpoints
from companion.mission import Origin, load_mission
from tests.e2e import (
    MISSIONS,
    REALTIME,
    companion_cmd,
    fly,
    pilot_takes_over,
    read_tlog,
    read_until,
    short_mission,
    sitl_for,
    start,
)
from tests.sitl_client import Client
from tests.sitl_process import ROOT, SitlProcess, free_udp_port

mavlink = mavutil.mavlink
DO_SET_ACTUATOR = mavlink.MAV_CMD_DO_SET_ACTUATOR
SETPOINT = "SET_ACTUATOR_CONTROL_TARGET"

HOME = (48.39, -4.49, 0.0, 123.0)
PX4 = ["--profile", "px4", "--speedup", "4", "--ekf-settle", "1"]
MISSION = ROOT / "missions" / "paper-slalom.yaml"
ORIGIN = Origin(48.3904, -4.4861, 90.0)
SPEEDUP_LOSSY = 2.0
COM_OF_LOSS_T = 1.0  # [s] PX4's default, the SITL's too
HOLD_ON_LOSS = ["--param", "COM_OBL_RC_ACT=5"]  # the README's setting for a boat: Hold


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


@pytest.mark.e2e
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
            assert tel.mode == link.manual_mode == "OFFBOARD"  # the PX4 profile boots in it
            assert tel.armed is False
            assert math.isfinite(tel.heartbeat_at)
            # the autopilot's own clock moves, and wait_telemetry waits for it
            newer = link.wait_telemetry(tel.boot_time, 5.0)
            assert newer.boot_time > tel.boot_time > 0.0
        finally:
            link.close()
    if record:
        assert (tmp_path / "a.tlog").stat().st_size > 0


def _setpoints(frames) -> list[tuple[float, float, float, int]]:
    """Our Offboard setpoints as (time, rudder, sail, time_usec)."""
    return [(f.t, f.msg.controls[OFFBOARD_RUDDER], f.msg.controls[OFFBOARD_SAIL],
             f.msg.time_usec) for f in frames if f.ours and f.msg.get_type() == SETPOINT]


def _commands(frames, command: int, ours: bool = True) -> list:
    return [f for f in frames if f.ours == ours and f.msg.get_type() == "COMMAND_LONG"
            and f.msg.command == command]


def _main_mode(msg) -> int:
    return (msg.custom_mode >> 16) & 0xFF  # PX4: main << 16 | sub << 24


def _px4_heartbeats(frames) -> list:
    return [f for f in frames if not f.ours and f.msg.get_type() == "HEARTBEAT"
            and f.msg.autopilot == mavlink.MAV_AUTOPILOT_PX4]


def _steer_while(link: Px4Link, rudder: float, sail: float, ok, timeout: float = 10.0):
    """Send the command every 50 ms, as a loop would, until ``ok(telemetry)``."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        link.send(rudder, sail)
        if ok(link.telemetry()):
            return link.telemetry()
        time.sleep(0.05)
    raise AssertionError(f"not reached within {timeout} s: {link.telemetry()}")


@pytest.mark.e2e
def test_offboard_setpoints_steer_the_boat_and_both_directions_are_in_the_tlog(tmp_path):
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
            # heartbeat_at moves with the 1 Hz HEARTBEAT, not with the 10 Hz positions
            heartbeats, positions = set(), set()
            while link.telemetry().boot_time < tel.boot_time + 3.0:
                heartbeats.add(link.telemetry().heartbeat_at)
                positions.add(link.telemetry().position_at)
                time.sleep(0.005)
            assert len(heartbeats) <= 5 and len(positions) >= 20, (heartbeats, len(positions))
            assert link.telemetry().mode == link.manual_mode == "OFFBOARD"
            link.arm()  # in Offboard: safe setpoints stream first, or PX4 would refuse
            tel = link.telemetry()
            assert tel.armed
            # full right rudder, sail half out: -1..1 on the wire, in one setpoint
            assert link.send(math.pi / 4, math.pi / 4) == Actuation(1.0, 0.0)
            turned = _steer_while(link, math.pi / 4, math.pi / 4,
                                  lambda t: abs(_turn(tel.yaw_ned, t.yaw_ned)) > math.radians(20))
            assert _turn(tel.yaw_ned, turned.yaw_ned) > 0.0, "turned left on right rudder"
            # hold it 1.5 s of the autopilot's time: at least one SERVO_OUTPUT_RAW (1 Hz) of it
            _steer_while(link, math.pi / 4, math.pi / 4,
                         lambda t: t.boot_time > turned.boot_time + 1.5)
            assert link.send(-math.pi / 8, 0.0) == Actuation(-0.5, -1.0)
            assert link.send_safe() == Actuation(0.0, 1.0)
            link.set_mode("OFFBOARD")  # already there: nothing to do
            with pytest.raises(LinkError, match="ACRO"):
                link.set_mode("ACRO")  # not something MAVSDK can do
            released_at = time.time()
            link.release()
            # a slow end-mode switch: the safe stream holds Offboard past COM_OF_LOSS_T (1 s of
            # the board's time, 0.25 s here), so PX4's failsafe never races the switch
            time.sleep(0.75)
            assert link.telemetry().mode == "OFFBOARD"
            link.set_mode("HOLD")
            assert link.telemetry().mode == "HOLD" != link.manual_mode  # the loop would stop
            link.set_mode("MANUAL")  # DO_SET_MODE with PX4's main mode 1
            assert link.telemetry().mode == "MANUAL"
            link.set_mode("OFFBOARD")  # armed: the stream first, then main mode 6
            assert link.telemetry().mode == "OFFBOARD"
            link.release()
        finally:
            link.close()
    with pytest.raises(LinkError, match="not open"):
        link.send(0.0, 0.0)

    frames = read_tlog(tlog)
    assert _px4_heartbeats(frames)  # from the SITL
    assert [f for f in frames if f.ours and f.msg.get_type() == "HEARTBEAT"
            and f.msg.get_srcComponent() == 195]  # from us (MAVSDK's companion identity)
    assert not _commands(frames, DO_SET_ACTUATOR)  # no actuator value that would persist
    sp = _setpoints(frames)
    assert (1.0, 0.0) in {(r, s) for _, r, s, _ in sp}
    assert all(f.msg.group_mlx == 0 and f.msg.target_system == 1 for f in frames
               if f.ours and f.msg.get_type() == SETPOINT)
    # a stream: from the arming lead to the first release, never a gap PX4 would time out on
    first_release = next(i for i, (_, r, s, _) in enumerate(sp) if i and (r, s) == (0.0, 1.0)
                         and sp[i - 1][1:3] == (-0.5, -1.0)) + 1
    gaps = [b[0] - a[0] for a, b in pairwise(sp[:first_release])]
    assert max(gaps) < KEEPALIVE + 0.1, max(gaps)
    # a repeat keeps its time_usec, a new value gets a new one
    stamps = {}
    for _, r, s, stamp in sp:
        stamps.setdefault(stamp, set()).add((r, s))
    assert all(len(v) == 1 for v in stamps.values())
    # the rudder output moved: servo 1 = 1500 + 500 * value (2000 at full right)
    assert any(f.msg.get_type() == "SERVO_OUTPUT_RAW" and f.msg.servo1_raw == 2000
               for f in frames if not f.ours)
    # PX4 custom modes: HOLD = AUTO (4) / LOITER (3) through Action; MANUAL 1; OFFBOARD 6
    modes = [(m.msg.param2, m.msg.param3) for m in _commands(frames, mavlink.MAV_CMD_DO_SET_MODE)]
    assert list(dict.fromkeys(modes)) == [(4, 3), (1, 0), (6, 0)]
    hold, manual, offboard = (next(m for m in _commands(frames, mavlink.MAV_CMD_DO_SET_MODE)
                                   if (m.msg.param2, m.msg.param3) == mode)
                              for mode in ((4, 3), (1, 0), (6, 0)))
    assert offboard.msg.param1 == mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    # released in Offboard: safe setpoints, unbroken, until the board reported HOLD; then none
    held_at = min(f.t for f in _px4_heartbeats(frames) if _main_mode(f.msg) == 4)
    kept = [(t, r, s) for t, r, s, _ in sp if released_at <= t < held_at]
    while kept and kept[0][1:] != (0.0, 1.0):  # logged by MAVSDK's thread after the release
        kept.pop(0)
    assert kept and all((r, s) == (0.0, 1.0) for _, r, s in kept)
    assert kept[-1][0] - kept[0][0] > 0.7 and hold.t > kept[0][0] + 0.7
    assert max(b[0] - a[0] for a, b in pairwise(kept)) < KEEPALIVE + 0.1
    assert not [t for t, *_ in sp if held_at + 0.3 < t < manual.t]
    # the stream ran again before the switch to Offboard, for the lead
    lead = [t for t, *_ in sp if manual.t < t < offboard.t]
    assert offboard.t - min(lead) > 0.9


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



@pytest.mark.e2e
def test_slalom_run_flies_every_gate_through_the_px4_link(tmp_path):
    """The companion CLI against the SITL's PX4 profile at the mission's start, in lockstep
    (nothing here is about real time; the lossy and takeover runs below are)."""
    mission = load_mission(MISSION)
    lat, lon = LocalFrame(ORIGIN).to_geodetic(mission.start.x1, mission.start.x2)
    heading = math.degrees(float(heading_to_compass(mission.start.heading,
                                                    ORIGIN.x1_bearing_deg)))
    port = free_udp_port()
    sitl_args = ["--profile", "px4", "--lockstep", "--lockstep-period", "0.1",
                 "--home", f"{lat:.8f},{lon:.8f},0,"
                 f"{heading:.3f}", "--wind", "2,0", "--start-speed", f"{mission.start.speed:g}",
                 "--duration", "400"]
    out = tmp_path / "run"
    with SitlProcess(sitl_args, (f"udpout:127.0.0.1:{port}",)):
        done = subprocess.run(
            [sys.executable, "-m", "companion.app.cli", "run", str(MISSION), "--autopilot", "px4",
             "--connect", f"udpin://127.0.0.1:{port}",
             "--origin", f"{ORIGIN.latitude_deg},{ORIGIN.longitude_deg}", "--arm",
             "--lockstep", "--out", str(out)],
            cwd=ROOT, capture_output=True, text=True, timeout=150)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-2000:]
    summary = (out / "summary.txt").read_text()
    passed = re.search(r"gates passed\s+(\d+)/(\d+)", summary)
    assert passed and passed.group(1) == passed.group(2) == str(len(mission.gates)), summary
    rms = float(re.search(r"cross-track RMS\s+([\d.]+) m", summary).group(1))
    assert rms < 0.5, summary
    columns = read_record(out / "run.csv").columns
    assert max(columns["next_gate"]) == len(mission.gates)
    assert set(columns["rudder_out"]) - {0.0}, "the rudder never moved"
    assert all(-1.0 <= v <= 1.0 for v in columns["rudder_out"])  # PX4: -1..1
    assert all(math.isnan(v) for v in columns["rudder_pwm"])  # no PWM went on PX4's wire
    frames = read_tlog(out / "run.tlog")
    assert len(_setpoints(frames)) > 100 and not _commands(frames, DO_SET_ACTUATOR)
    hand_back = _commands(frames, mavlink.MAV_CMD_DO_SET_MODE)[-1].msg
    assert (hand_back.param2, hand_back.param3) == (4, 3)  # the hand-back to HOLD


# --- the safety rules end to end: the companion CLI against the SITL's PX4 profile --------
HOLD = ["--param", "INITIAL_MODE=4"]  # the SITL takes Rover's mode numbers; 4 = HOLD (AUTO.LOITER)


def _px4(mission: str = "paper-slalom.yaml"):
    return MISSIONS / mission, load_mission(MISSIONS / mission)


@pytest.mark.e2e
def test_px4_refuses_a_board_not_in_offboard_and_sends_nothing(tmp_path):
    path, mission = _px4()
    port = free_udp_port()
    with sitl_for(mission, port, autopilot="px4", lockstep=False, extra=HOLD):
        proc = subprocess.run(companion_cmd(path, port, tmp_path, autopilot="px4",
                                            lockstep=False), capture_output=True, text=True,
                              timeout=60, cwd=ROOT)
    assert proc.returncode == 3, proc.stdout + proc.stderr
    assert "the vehicle is in HOLD, not OFFBOARD" in proc.stderr and "Traceback" not in proc.stderr
    frames = read_tlog(tmp_path / "run.tlog")
    assert any(_main_mode(f.msg) == 4 for f in _px4_heartbeats(frames))
    # not a setpoint: a stream could put a board whose failsafe left Offboard back into it
    assert not _setpoints(frames)
    assert not _commands(frames, mavlink.MAV_CMD_DO_SET_MODE)


@pytest.mark.e2e
def test_px4_set_mode_streams_first_then_switches_to_offboard_and_steers(tmp_path):
    path, mission = _px4()
    port = free_udp_port()
    with sitl_for(mission, port, autopilot="px4", lockstep=False, extra=HOLD):
        proc = start(companion_cmd(path, port, tmp_path, autopilot="px4", lockstep=False,
                                   extra=["--set-mode"]))
        lines = read_until(proc, "gate 1/8 passed")
        proc.send_signal(signal.SIGTERM)
        out = "".join(lines) + proc.communicate(timeout=30)[0]
    assert proc.returncode == 0, out
    assert "mode OFFBOARD" in out and "gate 1/8 passed" in out
    frames = read_tlog(tmp_path / "run.tlog")
    switch = _commands(frames, mavlink.MAV_CMD_DO_SET_MODE)[0]
    assert (switch.msg.param1, switch.msg.param2, switch.msg.param3) == (
        mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0)
    assert any(f.msg.get_type() == "COMMAND_ACK" and f.msg.command == switch.msg.command
               and f.msg.result == mavlink.MAV_RESULT_ACCEPTED for f in frames if not f.ours)
    offboard_at = min(f.t for f in _px4_heartbeats(frames) if _main_mode(f.msg) == 6)
    assert offboard_at > switch.t  # it was HOLD until the companion switched it
    sp = _setpoints(frames)
    assert switch.t - sp[0][0] > 0.9  # the stream came first, a second of it
    assert all((r, s) == (0.0, 1.0) for t, r, s, _ in sp if t < offboard_at)  # safe till then
    assert {(r, s) for t, r, s, _ in sp if t > offboard_at} - {(0.0, 1.0)}  # then it steered


@pytest.mark.e2e
@REALTIME
def test_px4_twenty_percent_packet_loss_still_every_gate(tmp_path):
    """On the wall clock, with a fifth of the packets lost each way: the stream never starves
    PX4 for COM_OF_LOSS_T, and every gate is passed."""
    flight = fly(short_mission(tmp_path), tmp_path, autopilot="px4", lockstep=False,
                 speedup=SPEEDUP_LOSSY, sitl_extra=["--loss", "20", "--seed", "3"])
    assert flight.returncode == 0, flight.stdout[-3000:]
    passed, total = flight.gates()
    assert passed == total == 4
    assert flight.rms() < 0.5
    t = read_record(tmp_path / "run.csv").columns["t_s"]
    assert len(t) >= 0.9 * 10 * (t[-1] - t[0])  # the loop kept its 10 Hz in mission time
    assert not [line for line in flight.sitl_lines if "offboard signal lost" in line]


@pytest.mark.e2e
def test_px4_silent_autopilot_safe_setpoints_then_the_stream_stops(tmp_path):
    flight = fly("paper-slalom.yaml", tmp_path, autopilot="px4",
                 sitl_extra=["--silence-after", "30"])
    assert flight.returncode == 3, flight.stdout[-3000:]
    assert "telemetry lost" in flight.summary()["reason"]
    out = flight.stdout
    safe_at = out.index("old: rudder centred, sail eased")
    assert out.index("telemetry lost", safe_at) < out.index(
        OffboardOutput.released, safe_at)
    frames = read_tlog(tmp_path / "run.tlog")
    last_in = max(f.t for f in frames if not f.ours)
    after = [(r, s) for t, r, s, _ in _setpoints(frames) if t > last_in]
    assert after and after[-1] == (0.0, 1.0)  # safe setpoints, a safe one last


@pytest.mark.e2e
@REALTIME
def test_px4_pilot_mode_change_one_release_and_nothing_after(tmp_path):
    """The pilot flips to ACRO from a ground station: the companion sends one safe setpoint
    and nothing more (no stream, no mode change)."""
    path, mission = _px4()
    port = free_udp_port()
    with sitl_for(mission, port, autopilot="px4", tcp=True, lockstep=False,
                  speedup=2.0) as sitl:
        proc = start(companion_cmd(path, port, tmp_path, autopilot="px4", lockstep=False,
                                   speedup=2.0))
        switched, centred, out = pilot_takes_over(
            sitl, proc, 15_000,
            lambda gcs: gcs.command(mavlink.MAV_CMD_DO_SET_MODE,
                                    mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 5, 0))  # ACRO
    assert proc.returncode == 3, out
    assert f"pilot took over (mode ACRO): {OffboardOutput.released}" in out
    assert centred.time_usec / 1e6 - switched < 2.0  # ACRO's sticks: the rudder centred
    frames = read_tlog(tmp_path / "run.tlog")
    acro_seen = min(f.t for f in _px4_heartbeats(frames) if _main_mode(f.msg) == 5)
    sp = _setpoints(frames)
    assert sp[0][0] < acro_seen
    after = [(r, s) for t, r, s, _ in sp if t > acro_seen]
    # the release is last and sent once; before it at most the cycle or two on their way
    # while MAVSDK handed the ACRO heartbeat (logged on receipt) to its callback thread
    assert after[-1] == (0.0, 1.0) and len(after) <= 4, after
    # and no mode change (MAVSDK's own REQUEST_MESSAGE aside): the pilot's mode stands
    assert not [f for f in frames if f.ours and f.t > acro_seen
                and f.msg.get_type() == "COMMAND_LONG"
                and f.msg.command != mavlink.MAV_CMD_REQUEST_MESSAGE]


@pytest.mark.e2e
def test_px4_sigterm_hands_back_to_hold_and_leaves_a_complete_log(tmp_path):
    path, mission = _px4()
    port = free_udp_port()
    with sitl_for(mission, port, autopilot="px4", lockstep=False):
        proc = start(companion_cmd(path, port, tmp_path, autopilot="px4", lockstep=False))
        lines = read_until(proc, "gate 1/8 passed")
        proc.send_signal(signal.SIGTERM)
        out = "".join(lines) + proc.communicate(timeout=30)[0]
    assert proc.returncode == 0, out
    assert "SIGTERM: stopping" in out
    assert f"stopped: {OffboardOutput.released}" in out and "switched to HOLD" in out
    frames = read_tlog(tmp_path / "run.tlog")
    sp = _setpoints(frames)
    assert sp[-1][1:3] == (0.0, 1.0)
    hold = _commands(frames, mavlink.MAV_CMD_DO_SET_MODE)[-1]
    assert (hold.msg.param2, hold.msg.param3) == (4, 3)  # then HOLD (AUTO.LOITER)
    # safe setpoints until the board reported HOLD (a lost or slow switch never lets PX4's
    # offboard-loss failsafe in first), then none
    held_at = min(f.t for f in _px4_heartbeats(frames) if _main_mode(f.msg) == 4 and f.t > hold.t)
    assert all((r, s) == (0.0, 1.0) for t, r, s, _ in sp if t >= hold.t)
    assert sp[-1][0] < held_at + 0.3
    record = read_record(tmp_path / "run.csv")
    assert record.columns["next_gate"][-1] >= 1  # the record runs to the signal
    assert (tmp_path / "summary.txt").read_text().startswith("paper-slalom: stopped")


@pytest.mark.e2e
@REALTIME
def test_px4_sigkill_mid_run_px4_failsafe_within_com_of_loss_t(tmp_path):
    """The companion is killed mid-run (no hand-back at all): the SITL keeps its last
    setpoint until COM_OF_LOSS_T has passed without one, then, at once, Hold (COM_OBL_RC_ACT
    5), rudder centred and sail eased: measured on the SITL's clock."""
    path, mission = _px4()
    port = free_udp_port()
    with sitl_for(mission, port, autopilot="px4", tcp=True, lockstep=False,
                  extra=HOLD_ON_LOSS) as sitl:
        proc = start(companion_cmd(path, port, tmp_path, autopilot="px4", lockstep=False))
        read_until(proc, "gate 1/8 passed")
        watcher = Client(sitl.tcp, sysid=250)
        try:
            watcher.stream_all(20)
            watcher.wait("SERVO_OUTPUT_RAW")
            os.kill(proc.pid, signal.SIGKILL)
            # the SITL's time of the kill: its answer to a TIMESYNC sent right after, read in
            # the same turn as the companion's last datagrams (a lagging SITL stamps both late)
            watcher.mav.timesync_send(0, 4242)
            marker = watcher.wait("TIMESYNC", lambda m: m.ts1 == 4242 and m.tc1 != 0)
            killed_at = (marker.tc1 - 1) / 1e9  # [s] SITL time
            proc.wait(10)
            samples = []
            safe = watcher.wait("SERVO_OUTPUT_RAW", lambda m: samples.append(m) or (
                m.servo1_raw, m.servo4_raw) == (1500, 2000), timeout=30)
            hold = watcher.wait("HEARTBEAT", lambda m: m.autopilot == mavlink.MAV_AUTOPILOT_PX4
                                and (_main_mode(m), m.custom_mode >> 24) == (4, 3))
        finally:
            watcher.close()
    assert proc.returncode == -signal.SIGKILL
    went_safe = safe.time_usec / 1e6 - killed_at
    print(f"SIGKILL at SITL t={killed_at:.2f} s: outputs safe {went_safe:.2f} s later")
    # safe within COM_OF_LOSS_T and a margin (a 100 Hz physics step, a 20 Hz sample) ...
    assert went_safe <= COM_OF_LOSS_T + 0.1, (went_safe, [x for x in sitl.lines if "lost" in x])
    # ... and not before: it is PX4's timeout that did it, the last setpoint held till then
    # (sent at most a cycle or a keepalive before the kill)
    assert went_safe >= COM_OF_LOSS_T - 0.3, went_safe
    assert len(samples) > 1 and (samples[-2].servo1_raw, samples[-2].servo4_raw) != (1500, 2000)
    assert hold.system_status == mavlink.MAV_STATE_CRITICAL  # PX4: a failsafe is in force
    assert "Failsafe activated" in watcher.texts
    lost = next(line for line in sitl.lines if "offboard signal lost" in line)
    at, last = map(float, re.search(r"at t=([\d.]+) s \(last setpoint: ([\d.]+) s", lost).groups())
    assert COM_OF_LOSS_T < at - last <= COM_OF_LOSS_T + 0.02  # one 100 Hz physics step
    assert at - killed_at <= COM_OF_LOSS_T + 0.02 and "failsafe Hold" in lost  # out of Offboard


# --- the actuator output (PX4 v1.14+): DO_SET_ACTUATOR in MANUAL ---------------------------
def test_the_output_sets_the_steering_mode_and_what_a_release_leaves():
    offboard, actuator = Px4Link("udpin://127.0.0.1:14540"), Px4Link(
        "udpin://127.0.0.1:14540", output="actuator")
    assert (offboard.output, offboard.manual_mode) == ("offboard", "OFFBOARD")
    assert (actuator.output, actuator.manual_mode) == ("actuator", "MANUAL")
    assert "until PX4 leaves Offboard" in offboard.released
    assert actuator.released == "actuators left safe (rudder centred, sail eased)"
    assert OffboardOutput.note is None and "does not time out" in ActuatorOutput.note
    with pytest.raises(LinkError, match="unknown PX4 output 'servo': one of offboard, actuator"):
        Px4Link("udpin://127.0.0.1:14540", output="servo")


def test_a_board_refusing_offboard_is_told_of_the_actuator_output_and_its_cost():
    """PX4 v1.14+ never sees the setpoints: it refuses Offboard, and the refusal says what to
    do instead and what that costs."""
    link = Px4Link("udpin://127.0.0.1:14540")
    link._system = SimpleNamespace(get_system_id=lambda: 1)
    rejected = json.dumps({"result": mavlink.MAV_RESULT_TEMPORARILY_REJECTED})
    link._direct = SimpleNamespace(send_command=lambda _m: SimpleNamespace(fields_json=rejected))
    link._output = OffboardOutput(link._direct, 1, time.monotonic, lambda _line: None)
    with pytest.raises(LinkError) as refused:
        link._set_main_mode(6, "OFFBOARD")
    text = str(refused.value)
    assert text.startswith("the autopilot refused to switch to OFFBOARD "
                           "(MAV_RESULT_TEMPORARILY_REJECTED), although the setpoints have "
                           "streamed for 1 s: PX4 v1.14 and later")
    assert "--px4-output actuator" in text and "until the boat is disarmed" in text
    with pytest.raises(LinkError, match=r"refused to switch to MANUAL: MAV_RESULT_TEMP"):
        link._set_main_mode(1, "MANUAL")  # no advice where it would not help


class _Direct:
    """MavlinkDirect's blocking send_command, each call answered by the test."""

    def __init__(self):
        self.sent: list[dict] = []
        self._answers: dict[int, tuple[object, int]] = {}
        self._cond = threading.Condition()

    def send_command(self, message):
        with self._cond:
            i = len(self.sent)
            self.sent.append(json.loads(message.fields_json))
            self._cond.notify_all()
            assert self._cond.wait_for(lambda: i in self._answers, 5.0)
            result, mav_result = self._answers.pop(i)
        if result != MavlinkDirectResult.SUCCESS:
            raise MavlinkDirectError(result, "send_command()", message)
        return SimpleNamespace(fields_json=json.dumps({"command": DO_SET_ACTUATOR,
                                                       "result": mav_result}))

    def wait_sent(self, n: int) -> None:
        with self._cond:
            assert self._cond.wait_for(lambda: len(self.sent) >= n, 5.0)

    def values(self) -> list[tuple[float, float]]:
        with self._cond:
            return [(f["param1"], f["param2"]) for f in self.sent]

    def answer(self, result=MavlinkDirectResult.SUCCESS,
               mav_result: int = mavlink.MAV_RESULT_ACCEPTED) -> None:
        """The answer to the newest command, which is in flight."""
        with self._cond:
            self._answers[len(self.sent) - 1] = (result, mav_result)
            self._cond.notify_all()


def test_actuator_commands_one_in_flight_both_values_in_it_the_newest_waits():
    direct, now = _Direct(), [0.0]
    a = Actuators(direct, 1, lambda: now[0])
    a.set(0.1, -1.0)
    direct.wait_sent(1)
    fields = direct.sent[0]
    assert fields["command"] == DO_SET_ACTUATOR and fields["target_system"] == 1
    assert (fields["param1"], fields["param2"], fields["param7"]) == (0.1, -1.0, 0.0)
    assert [fields[f"param{i}"] for i in range(3, 7)] == [0.0] * 4  # MavlinkDirect: no NaN
    a.set(0.2, -1.0)
    a.set(0.3, -0.5)
    assert direct.values() == [(0.1, -1.0)]  # one in flight; the others wait
    direct.answer()
    direct.wait_sent(2)
    assert direct.values() == [(0.1, -1.0), (0.3, -0.5)]  # only the newest went
    direct.answer(result=MavlinkDirectResult.TIMEOUT)  # lost: the same values again
    direct.wait_sent(3)
    assert direct.values()[-1] == (0.3, -0.5) and len(direct.sent) == 3
    a.set(0.4, 0.0)
    direct.answer(result=MavlinkDirectResult.TIMEOUT)  # lost, but newer values wait: those
    direct.wait_sent(4)
    assert direct.values()[-1] == (0.4, 0.0) and len(direct.sent) == 4
    a.check()  # failing, but not for long
    now[0] = FAIL_AFTER + 0.5
    with pytest.raises(LinkError, match=r"no actuator command acknowledged for 2\.5 s "
                                        r"\(TIMEOUT\): is the autopilot still there\?"):
        a.check()
    direct.answer()
    assert a.wait_idle(5.0)
    a.check()  # acknowledged again
    assert a.drain(1.0) and len(direct.sent) == 4  # nothing in flight: MAVSDK may go


def test_an_actuator_refusal_is_a_link_error_at_the_next_send_and_the_release_still_goes():
    direct = _Direct()
    out = ActuatorOutput(direct, 1, lambda: 0.0, lambda _line: None)
    out.release(lambda: True)
    assert not direct.sent  # never commanded: nothing to leave safe
    out.send(0.5, -1.0)
    direct.wait_sent(1)
    direct.answer(mav_result=mavlink.MAV_RESULT_DENIED)
    assert out._actuators.wait_idle(5.0)
    with pytest.raises(LinkError, match=r"the autopilot refused to set the rudder and sail "
                                        r"\(DO_SET_ACTUATOR\): MAV_RESULT_DENIED"):
        out.send(0.5, -1.0)
    out.release(lambda: False)  # sent even after the refusal, in any mode
    direct.wait_sent(2)
    assert direct.values() == [(0.5, -1.0), (0.0, 1.0)]
    direct.answer()
    assert out.close()  # nothing in flight: at once
    out.release(lambda: True)
    assert len(direct.sent) == 2  # closed: nothing more goes out


@pytest.mark.e2e
def test_px4_actuator_output_flies_the_gates_and_hands_back(tmp_path):
    """--px4-output actuator in lockstep, the short slalom: the board switched to MANUAL,
    DO_SET_ACTUATOR commands (both values in each, every one acknowledged), no setpoint, then
    the safe values and HOLD; the run said once, at start, that PX4 keeps the values."""
    flight = fly(short_mission(tmp_path), tmp_path, autopilot="px4",
                 companion_extra=["--px4-output", "actuator", "--set-mode"])
    assert flight.returncode == 0, flight.stdout[-3000:]
    passed, total = flight.gates()
    assert passed == total == 4
    assert flight.rms() < 0.5
    out = flight.stdout
    assert out.count("which PX4 does not time out") == 1
    assert out.index("does not time out") < out.index("position ready")
    assert "all 4 gates passed: actuators left safe (rudder centred, sail eased)" in out
    frames = read_tlog(tmp_path / "run.tlog")
    assert not _setpoints(frames)
    commands = _commands(frames, DO_SET_ACTUATOR)
    assert len(commands) > 100
    assert all(math.isfinite(c.msg.param1) and math.isfinite(c.msg.param2)
               and c.msg.param7 == 0.0 for c in commands)
    assert {round(c.msg.param1, 3) for c in commands} - {0.0}, "the rudder never moved"
    acks = [f.msg for f in frames if not f.ours and f.msg.get_type() == "COMMAND_ACK"
            and f.msg.command == DO_SET_ACTUATOR]
    assert len(acks) == len(commands)
    assert all(a.result == mavlink.MAV_RESULT_ACCEPTED for a in acks)
    last = commands[-1]
    assert (last.msg.param1, last.msg.param2) == (0.0, 1.0)  # left safe, last (queued behind
    # the command in flight, so maybe just after the HOLD switch: PX4 keeps it in any mode)
    assert acks[-1].result == mavlink.MAV_RESULT_ACCEPTED  # and the board has it
    modes = _commands(frames, mavlink.MAV_CMD_DO_SET_MODE)
    assert (modes[0].msg.param2, modes[0].msg.param3) == (1, 0)  # into MANUAL first
    # steered only then: before it, only the lockstep pre-flight's sticks-neutral values (that
    # SITL's clock moves only when served), rudder centred, sheet tight
    assert {(c.msg.param1, c.msg.param2) for c in commands if c.t < modes[0].t} <= {(0.0, -1.0)}
    hand_back = modes[-1]
    assert (hand_back.msg.param2, hand_back.msg.param3) == (4, 3)
    assert any(_main_mode(f.msg) == 4 and f.t > hand_back.t for f in _px4_heartbeats(frames))


@pytest.mark.e2e
def test_px4_actuator_commands_keep_nothing_per_command_in_mavsdk(tmp_path):
    """Hundreds of DO_SET_ACTUATOR through a live link, every one acknowledged, and MAVSDK's
    Python wrapper holds no callback for any of them (its send_command_async would keep one
    per command for the life of the plugin: 10 a second at 10 Hz, without end)."""
    port = free_udp_port()
    with SitlProcess([*PX4, *_home()], (f"udpout:127.0.0.1:{port}",)):
        link = Px4Link(f"udpin://127.0.0.1:{port}", output="actuator",
                       tlog=str(tmp_path / "a.tlog"))
        link.open(10.0)
        try:
            _wait(link, lambda t: t.position_ready)
            link.set_mode("MANUAL")
            link.arm()
            for i in range(300):
                link.send(0.3 * math.sin(i / 20.0), 0.5)
                time.sleep(0.01)
            link.release()
            assert link._output is not None and link._output._actuators.wait_idle(5.0)
            kept = getattr(link._direct, "_callbacks", [])  # the wrapper's own list, if any
            assert len(kept) == 0
        finally:
            link.close()
    frames = read_tlog(tmp_path / "a.tlog")
    commands = _commands(frames, DO_SET_ACTUATOR)
    acks = [f for f in frames if not f.ours and f.msg.get_type() == "COMMAND_ACK"
            and f.msg.command == DO_SET_ACTUATOR]
    assert 20 < len(commands) == len(acks)  # one in flight at a time, the newest values next
    assert all(a.msg.result == mavlink.MAV_RESULT_ACCEPTED for a in acks)
    assert (commands[-1].msg.param1, commands[-1].msg.param2) == (0.0, 1.0)  # left safe


@pytest.mark.e2e
def test_px4_actuator_output_refused_is_a_link_error_at_the_next_send():
    """The ArduPilot profile has no DO_SET_ACTUATOR (UNSUPPORTED): refused, not lost, so the
    next send raises."""
    port = free_udp_port()
    with SitlProcess(["--speedup", "4", "--ekf-settle", "1"], (f"udpout:127.0.0.1:{port}",)):
        link = Px4Link(f"udpin://127.0.0.1:{port}", output="actuator")
        link.open(10.0)
        try:
            link.send(0.1, 0.2)  # returns at once: the answer comes later
            deadline = time.monotonic() + 10.0  # a failure bound, not a figure
            with pytest.raises(LinkError, match=r"refused to set the rudder and sail "
                                                r"\(DO_SET_ACTUATOR\): MAV_RESULT_UNSUPPORTED"):
                while time.monotonic() < deadline:
                    link.send(0.1, 0.2)
                    time.sleep(0.01)
        finally:
            link.close()


class _Sink:
    """MavlinkDirect's send_message: what the setpoint stream sends, in order."""

    def __init__(self):
        self.sent: list[tuple[float, float]] = []
        self._lock = threading.Lock()

    def send_message(self, message) -> None:
        controls = json.loads(message.fields_json)["controls"]
        with self._lock:
            self.sent.append((controls[OFFBOARD_RUDDER], controls[OFFBOARD_SAIL]))

    def count(self) -> int:
        with self._lock:
            return len(self.sent)


def test_safe_setpoints_kept_for_the_end_mode_stop_once_the_board_leaves_offboard():
    """Released in Offboard, the stream goes on with safe values (the end-mode switch comes
    next); if the board leaves Offboard otherwise (the pilot's mode), it stops by itself within
    a keep-alive, with nothing left for a later switch back to Offboard to pick up."""
    sink, offboard = _Sink(), [True]
    stream = Setpoints(sink, 1, time.monotonic, lambda _line: None)
    try:
        stream.stream(0.5, -1.0)
        stream.keep_safe(lambda: offboard[0])
        time.sleep(4 * KEEPALIVE)
        kept = sink.count()
        assert kept >= 3 and sink.sent[0] == (0.5, -1.0)
        assert set(sink.sent[1:]) == {(0.0, 1.0)}  # safe ones only after the release
        offboard[0] = False
        time.sleep(2 * KEEPALIVE)
        stopped = sink.count()
        time.sleep(3 * KEEPALIVE)
        assert sink.count() == stopped and not stream.streaming
    finally:
        stream.close()
