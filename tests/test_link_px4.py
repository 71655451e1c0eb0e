"""Px4Link (MAVSDK 4) against the real SITL in its PX4 profile, over loopback UDP and TCP."""

from __future__ import annotations

import math
import re
import signal
import subprocess
import sys
import time
from collections import Counter

import pytest

pytest.importorskip("mavsdk")

from pymavlink import mavutil

from companion.app.records import read_record
from companion.core.frames import heading_to_compass
from companion.core.geo import LocalFrame
from companion.link.base import Actuation, LinkError
from companion.link.px4 import Px4Link, parse_url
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
from tests.sitl_process import ROOT, SitlProcess, free_udp_port

mavlink = mavutil.mavlink
DO_SET_ACTUATOR = mavlink.MAV_CMD_DO_SET_ACTUATOR

HOME = (48.39, -4.49, 0.0, 123.0)
PX4 = ["--profile", "px4", "--speedup", "4", "--ekf-settle", "1"]
MISSION = ROOT / "missions" / "paper-slalom.yaml"
ORIGIN = Origin(48.3904, -4.4861, 90.0)
# MAVSDK resends a lost command after 0.5 s of wall time, which is SPEEDUP x 0.5 s of the
# boat's: x2 keeps a loss at 1 s of rudder held, as a 2 Hz real-time link would
SPEEDUP_LOSSY = 2.0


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


@pytest.mark.e2e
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
            # heartbeat_at moves with the 1 Hz HEARTBEAT, not with the 10 Hz positions
            heartbeats, positions = set(), set()
            while link.telemetry().boot_time < tel.boot_time + 3.0:
                heartbeats.add(link.telemetry().heartbeat_at)
                positions.add(link.telemetry().position_at)
                time.sleep(0.005)
            assert len(heartbeats) <= 5 and len(positions) >= 20, (heartbeats, len(positions))
            tel = link.telemetry()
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
                link.set_mode("ACRO")  # not something MAVSDK can do
            link.set_mode("HOLD")
            assert link.telemetry().mode == "HOLD" != link.manual_mode  # the loop would stop
            link.set_mode("MANUAL")  # DO_SET_MODE with PX4's main mode 1
            assert link.telemetry().mode == "MANUAL"
        finally:
            link.close()
    with pytest.raises(LinkError, match="not open"):
        link.send(0.0, 0.0)

    counts, actuator_cmds = _tlog_counts(tlog)
    px4 = mavutil.mavlink.MAV_AUTOPILOT_PX4
    assert counts[("HEARTBEAT", 1, 1, px4)] >= 1  # from the SITL
    assert counts[("HEARTBEAT", 1, 195)] >= 1  # from us (MAVSDK's companion identity)
    # asynchronous: a value asked for while one is in flight waits, only the newest, so
    # the 4 sends and the release are 6 to 10 commands, every one acknowledged, and the
    # release's safe values are the last on the wire
    assert counts[("COMMAND_LONG", 1, 195, 187)] == len(actuator_cmds)
    assert 6 <= len(actuator_cmds) <= 10
    assert counts[("COMMAND_ACK", 1, 1, 187, mavutil.mavlink.MAV_RESULT_ACCEPTED)] == len(
        actuator_cmds)
    rudder = [c.param1 for c in actuator_cmds if not math.isnan(c.param1)]
    sail = [c.param2 for c in actuator_cmds if not math.isnan(c.param2)]
    assert rudder[0] == 1.0 and sail[0] == 0.0 and rudder[-1] == 0.0 and sail[-1] == 1.0
    set_modes = [f.msg for f in read_tlog(tlog) if f.ours and f.msg.get_type() == "COMMAND_LONG"
                 and f.msg.command == mavlink.MAV_CMD_DO_SET_MODE]
    # PX4 custom modes: HOLD = AUTO (4) / LOITER (3), through Action; MANUAL = main mode 1
    assert list(dict.fromkeys((m.param2, m.param3) for m in set_modes)) == [(4, 3), (1, 0)]
    assert set_modes[-1].param1 == mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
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
    counts, _ = _tlog_counts(out / "run.tlog")
    assert counts[("COMMAND_LONG", 1, 195, 187)] > 100
    assert counts[("COMMAND_LONG", 1, 195, 176)] >= 1  # the hand-back to HOLD


# --- the safety rules end to end: the companion CLI against the SITL's PX4 profile --------
HOLD = ["--param", "INITIAL_MODE=4"]  # the SITL takes Rover's mode numbers; 4 = HOLD (AUTO.LOITER)


def _px4(mission: str = "paper-slalom.yaml"):
    return MISSIONS / mission, load_mission(MISSIONS / mission)


def _actuations(frames) -> list[tuple[float, int, float]]:
    """Our DO_SET_ACTUATOR commands as (time, actuator, value); NaN params are unset."""
    out = []
    for f in frames:
        m = f.msg
        if f.ours and m.get_type() == "COMMAND_LONG" and m.command == DO_SET_ACTUATOR:
            out += [(f.t, i, v) for i, v in ((1, m.param1), (2, m.param2)) if not math.isnan(v)]
    return out


def _main_mode(msg) -> int:
    return (msg.custom_mode >> 16) & 0xFF  # PX4: main << 16 | sub << 24


def _last(actuations, actuator: int) -> float:
    return [v for _, i, v in actuations if i == actuator][-1]


@pytest.mark.e2e
def test_px4_refuses_a_board_not_in_manual_and_commands_nothing(tmp_path):
    path, mission = _px4()
    port = free_udp_port()
    with sitl_for(mission, port, autopilot="px4", lockstep=False, extra=HOLD):
        proc = subprocess.run(companion_cmd(path, port, tmp_path, autopilot="px4",
                                            lockstep=False), capture_output=True, text=True,
                              timeout=60, cwd=ROOT)
    assert proc.returncode == 3, proc.stdout + proc.stderr
    assert "the vehicle is in HOLD, not MANUAL" in proc.stderr and "Traceback" not in proc.stderr
    frames = read_tlog(tmp_path / "run.tlog")
    assert any(_main_mode(f.msg) == 4 for f in frames if f.msg.get_type() == "HEARTBEAT"
               and not f.ours)
    assert not _actuations(frames)  # not even the release: it never commanded the actuators
    assert not [f for f in frames if f.ours and f.msg.get_type() == "COMMAND_LONG"
                and f.msg.command == mavlink.MAV_CMD_DO_SET_MODE]


@pytest.mark.e2e
def test_px4_set_mode_switches_the_board_to_manual_then_steers(tmp_path):
    path, mission = _px4()
    port = free_udp_port()
    with sitl_for(mission, port, autopilot="px4", lockstep=False, extra=HOLD):
        proc = start(companion_cmd(path, port, tmp_path, autopilot="px4", lockstep=False,
                                   extra=["--set-mode"]))
        lines = read_until(proc, "gate 1/8 passed")
        proc.send_signal(signal.SIGTERM)
        out = "".join(lines) + proc.communicate(timeout=30)[0]
    assert proc.returncode == 0, out
    assert "mode MANUAL" in out and "gate 1/8 passed" in out
    frames = read_tlog(tmp_path / "run.tlog")
    switch = next(f for f in frames if f.ours and f.msg.get_type() == "COMMAND_LONG"
                  and f.msg.command == mavlink.MAV_CMD_DO_SET_MODE)
    assert (switch.msg.param1, switch.msg.param2, switch.msg.param3) == (
        mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 1, 0)
    assert any(f.msg.get_type() == "COMMAND_ACK" and f.msg.command == switch.msg.command
               and f.msg.result == mavlink.MAV_RESULT_ACCEPTED for f in frames if not f.ours)
    manual_at = min(f.t for f in frames if not f.ours and f.msg.get_type() == "HEARTBEAT"
                    and f.msg.autopilot == mavlink.MAV_AUTOPILOT_PX4 and _main_mode(f.msg) == 1)
    assert manual_at > switch.t  # it was HOLD until the companion switched it
    assert min(t for t, _, _ in _actuations(frames)) > manual_at  # and steered only then


@pytest.mark.e2e
@REALTIME
def test_px4_twenty_percent_packet_loss_still_every_gate(tmp_path):
    """Lost commands and acks (MAVSDK retries each after 0.5 s of wall time) neither stall
    the loop nor end the run."""
    flight = fly(short_mission(tmp_path), tmp_path, autopilot="px4", lockstep=False,
                 speedup=SPEEDUP_LOSSY, sitl_extra=["--loss", "20", "--seed", "3"])
    assert flight.returncode == 0, flight.stdout[-3000:]
    passed, total = flight.gates()
    assert passed == total == 4
    assert flight.rms() < 0.5
    # the loop kept its 10 Hz in mission time: a cycle blocked on an ack would not
    t = read_record(tmp_path / "run.csv").columns["t_s"]
    assert len(t) >= 0.9 * 10 * (t[-1] - t[0])
    frames = read_tlog(tmp_path / "run.tlog")
    sent = [f for f in frames if f.ours and f.msg.get_type() == "COMMAND_LONG"
            and f.msg.command == DO_SET_ACTUATOR]
    acked = [f for f in frames if not f.ours and f.msg.get_type() == "COMMAND_ACK"
             and f.msg.command == DO_SET_ACTUATOR]
    assert len(acked) < 0.8 * len(sent)  # the loss did hit the commands


@pytest.mark.e2e
def test_px4_silent_autopilot_safe_values_then_released(tmp_path):
    flight = fly("paper-slalom.yaml", tmp_path, autopilot="px4",
                 sitl_extra=["--silence-after", "30"])
    assert flight.returncode == 3, flight.stdout[-3000:]
    assert "telemetry lost" in flight.summary()["reason"]
    out = flight.stdout
    safe_at = out.index("old: rudder centred, sail eased")
    assert out.index("telemetry lost", safe_at) < out.index(
        "actuators left safe (rudder centred, sail eased)", safe_at)
    frames = read_tlog(tmp_path / "run.tlog")
    last_in = max(f.t for f in frames if not f.ours)
    after = [a for a in _actuations(frames) if a[0] > last_in]
    assert (1, 0.0) in {(i, v) for _, i, v in after}  # the safe rudder went out
    assert _last(after, 1) == 0.0 and _last(after, 2) == 1.0  # and the safe values last


@pytest.mark.e2e
@REALTIME
def test_px4_pilot_mode_change_one_release_and_nothing_after(tmp_path):
    """The pilot flips to ACRO from a ground station: the companion leaves the actuators
    safe once (PX4 keeps DO_SET_ACTUATOR values) and commands nothing more."""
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
    assert ("pilot took over (mode ACRO): actuators left safe (rudder centred, sail eased)"
            in out)
    assert centred.time_usec / 1e6 - switched < 2.0  # a heartbeat (1 Hz) and a cycle
    frames = read_tlog(tmp_path / "run.tlog")
    acro_seen = min(f.t for f in frames if not f.ours and f.msg.get_type() == "HEARTBEAT"
                    and f.msg.autopilot == mavlink.MAV_AUTOPILOT_PX4 and _main_mode(f.msg) == 5)
    actuations = _actuations(frames)
    assert actuations[0][0] < acro_seen
    after = [(i, v) for t, i, v in actuations if t > acro_seen]
    # the release is last and sent once; before it at most the one cycle that was on its way
    # while MAVSDK handed the ACRO heartbeat (logged on receipt) to its callback thread: at
    # most one value per actuator, and maybe only the sail's (one command in flight per
    # actuator, so that cycle's rudder value can have been overtaken by the release's)
    assert after[-2:] == [(1, 0.0), (2, 1.0)], after
    in_flight = [i for i, _ in after[:-2]]
    assert len(in_flight) == len(set(in_flight)) <= 2, after
    # and no mode change (MAVSDK's own REQUEST_MESSAGE aside): the pilot's mode stands
    assert not [f for f in frames if f.ours and f.t > acro_seen
                and f.msg.get_type() == "COMMAND_LONG"
                and f.msg.command not in (DO_SET_ACTUATOR, mavlink.MAV_CMD_REQUEST_MESSAGE)]


@pytest.mark.e2e
def test_px4_sigterm_leaves_the_actuators_safe_and_a_complete_log(tmp_path):
    path, mission = _px4()
    port = free_udp_port()
    with sitl_for(mission, port, autopilot="px4", lockstep=False):
        proc = start(companion_cmd(path, port, tmp_path, autopilot="px4", lockstep=False))
        lines = read_until(proc, "gate 1/8 passed")
        proc.send_signal(signal.SIGTERM)
        out = "".join(lines) + proc.communicate(timeout=30)[0]
    assert proc.returncode == 0, out
    assert "SIGTERM: stopping" in out
    assert "stopped: actuators left safe (rudder centred, sail eased)" in out
    frames = read_tlog(tmp_path / "run.tlog")
    actuations = _actuations(frames)
    assert _last(actuations, 1) == 0.0 and _last(actuations, 2) == 1.0
    last_cmd = max(t for t, _, _ in actuations)
    acks = [f.msg for f in frames if not f.ours and f.msg.get_type() == "COMMAND_ACK"
            and f.msg.command == DO_SET_ACTUATOR and f.t >= last_cmd]
    assert acks and acks[-1].result == mavlink.MAV_RESULT_ACCEPTED  # the board has them
    modes = [f.msg for f in frames if f.ours and f.msg.get_type() == "COMMAND_LONG"
             and f.msg.command == mavlink.MAV_CMD_DO_SET_MODE]
    assert (modes[-1].param2, modes[-1].param3) == (4, 3)  # then HOLD (AUTO.LOITER)
    record = read_record(tmp_path / "run.csv")
    assert record.columns["next_gate"][-1] >= 1  # the record runs to the signal
    assert (tmp_path / "summary.txt").read_text().startswith("paper-slalom: stopped")


@pytest.mark.e2e
def test_px4_a_refusal_is_a_link_error_at_the_next_send():
    """An ArduPilot board answers MAVSDK's actuator command (DO_SET_SERVO there) with FAILED
    on a channel that has a function: refused, not lost, so the next send raises."""
    port = free_udp_port()
    with SitlProcess(["--speedup", "4", "--ekf-settle", "1"], (f"udpout:127.0.0.1:{port}",)):
        link = Px4Link(f"udpin://127.0.0.1:{port}")
        link.open(10.0)
        try:
            link.send(0.1, 0.2)  # returns at once: the answer comes later
            deadline = time.monotonic() + 10.0  # a failure bound, not a figure
            with pytest.raises(LinkError, match="refused to set the rudder: FAILED"):
                while time.monotonic() < deadline:
                    link.send(0.1, 0.2)
                    time.sleep(0.01)
        finally:
            link.close()


@pytest.mark.e2e
def test_px4_a_silent_autopilot_is_a_link_error_only_after_a_run_of_failures():
    port = free_udp_port()
    with SitlProcess([*PX4, "--silence-after", "4"], (f"udpout:127.0.0.1:{port}",)):
        link = Px4Link(f"udpin://127.0.0.1:{port}")
        link.open(10.0)
        try:
            sends = 0
            deadline = time.monotonic() + 20.0  # a failure bound, not a figure
            with pytest.raises(LinkError, match=r"no actuator command acknowledged for 2\.\d "
                                                r"s \(TIMEOUT\)"):
                while time.monotonic() < deadline:
                    link.send(0.1, 0.2)
                    sends += 1
                    time.sleep(0.02)
            assert sends > 50  # the first timeouts did not end it
        finally:
            link.close()
