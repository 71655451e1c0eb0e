"""The companion process and the SITL process over real UDP on loopback: the judged runs."""

from __future__ import annotations

import itertools
import math
import signal
import subprocess
import sys

import pytest

from companion.app.demo import sitl_options
from companion.app.records import read_record
from companion.mission import Origin, load_mission, placed
from tests.e2e import (
    MISSIONS,
    ORIGIN,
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
from tests.sitl_client import Client, mavlink
from tests.sitl_process import ROOT, free_udp_port

RC_OVERRIDE = "RC_CHANNELS_OVERRIDE"

pytestmark = pytest.mark.e2e  # every test here starts a subprocess


def _overrides(frames):
    return [f for f in frames if f.ours and f.msg.get_type() == RC_OVERRIDE]


def _board_heartbeats(frames):
    """The autopilot's HEARTBEATs in the companion's tlog: a tlog with none could not show
    that the companion commanded nothing."""
    return [f.msg for f in frames if not f.ours and f.msg.get_type() == "HEARTBEAT"]


@pytest.fixture(scope="module")
def paper_flight(tmp_path_factory):
    """One lockstep flight of the paper's slalom, read by the tests that only look at it."""
    return fly("paper-slalom.yaml", tmp_path_factory.mktemp("paper-flight"))


@pytest.mark.xdist_group("paper-flight")  # one worker, one flight
def test_paper_slalom_every_gate_and_a_tlog_pymavlink_reads(paper_flight, tmp_path):
    flight = paper_flight
    assert flight.returncode == 0, flight.stdout
    passed, total = flight.gates()
    assert passed == total == 8
    assert flight.rms() < 0.5
    frames = read_tlog(flight.out / "run.tlog")
    kinds_in = {f.msg.get_type() for f in frames if not f.ours}
    kinds_out = {f.msg.get_type() for f in frames if f.ours}
    assert {"HEARTBEAT", "GLOBAL_POSITION_INT", "ATTITUDE", "WIND"} <= kinds_in
    assert {"HEARTBEAT", RC_OVERRIDE, "COMMAND_LONG"} <= kinds_out
    ours_hb = [f.msg for f in frames if f.ours and f.msg.get_type() == "HEARTBEAT"]
    assert all(m.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER and m.get_srcComponent() == 191
               for m in ours_hb)
    # while it steers the loop carries the heartbeat: never a second without one (1.5 s of
    # slack for a loaded machine; the board's GCS failsafe waits 5 s)
    steering = [f.t for f in _overrides(frames) if f.msg.chan1_raw not in (0, 65535)]
    beats = [f.t for f in frames if f.ours and f.msg.get_type() == "HEARTBEAT"
             and steering[0] < f.t < steering[-1]]
    gaps = [b - a for a, b in itertools.pairwise([steering[0], *beats, steering[-1]])]
    assert len(beats) >= (steering[-1] - steering[0]) - 2 and max(gaps) <= 1.5, gaps
    # the run ends handing back: the last override releases both channels, then HOLD
    last = _overrides(frames)[-1].msg
    assert (last.chan1_raw, last.chan3_raw) == (0, 0)
    modes = [f.msg for f in frames if f.ours and f.msg.get_type() == "COMMAND_LONG"
             and f.msg.command == mavlink.MAV_CMD_DO_SET_MODE]
    assert modes[-1].param2 == 4  # HOLD
    record = read_record(flight.out / "run.csv")
    assert len(record.columns["t_s"]) > 500
    assert record.columns["next_gate"][-1] == 8
    assert set(record.columns["rudder_pwm"]) - {1500.0}  # PWM, per cycle
    # 'slalom plot' draws the live record as it draws an offline one
    drawn = subprocess.run([sys.executable, "-m", "companion.app.cli", "plot",
                            str(flight.out / "run.csv"), "-o", str(tmp_path / "run.png")],
                           capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert drawn.returncode == 0, drawn.stderr
    assert (tmp_path / "run.png").read_bytes()[:4] == b"\x89PNG"


def _commands(frames, command: int) -> list:
    return [f.msg for f in frames if f.ours and f.msg.get_type() == "COMMAND_LONG"
            and f.msg.command == command]


@pytest.mark.parametrize(("mission", "autopilot", "px4_output"), [
    ("slalom-westward.yaml", "ardupilot", None),
    ("paper-slalom.yaml", "px4", "offboard"),
    ("slalom-westward.yaml", "px4", "actuator"),
])
def test_every_gate_in_both_profiles_and_another_wind(tmp_path, mission, autopilot, px4_output):
    extra = ["--px4-output", px4_output] if px4_output else []
    if px4_output == "actuator":
        extra.append("--set-mode")  # the PX4 profile boots in Offboard; this one steers in MANUAL
    flight = fly(mission, tmp_path, autopilot=autopilot, companion_extra=extra)
    assert flight.returncode == 0, flight.stdout
    passed, total = flight.gates()
    assert passed == total == len(load_mission(MISSIONS / mission).gates)
    assert flight.rms() < 0.5
    frames = read_tlog(tmp_path / "run.tlog")
    setpoints = [f.msg for f in frames if f.ours
                 and f.msg.get_type() == "SET_ACTUATOR_CONTROL_TARGET"]
    actuators = _commands(frames, mavlink.MAV_CMD_DO_SET_ACTUATOR)
    if autopilot == "px4":  # no RC override; each output puts only its own on the wire
        assert not _overrides(frames)
        assert any(f.msg.get_type() == "HEARTBEAT" and f.msg.autopilot ==
                   mavlink.MAV_AUTOPILOT_PX4 for f in frames if not f.ours)
    if px4_output == "offboard":  # Offboard setpoints, never a DO_SET_ACTUATOR (it persists)
        assert len(setpoints) > 100 and not actuators
    elif px4_output == "actuator":  # DO_SET_ACTUATOR, rudder and sail in one command, no stream
        assert len(actuators) > 100 and not setpoints
        assert all(-1.0 <= m.param1 <= 1.0 and -1.0 <= m.param2 <= 1.0 and m.param7 == 0.0
                   for m in actuators)
        assert (actuators[-1].param1, actuators[-1].param2) == (0.0, 1.0)  # left safe last
        assert "PX4 does not time out" in flight.stdout
        modes = [(m.param2, m.param3) for m in _commands(frames, mavlink.MAV_CMD_DO_SET_MODE)]
        assert modes[0] == (1, 0) and modes[-1] == (4, 3)  # into MANUAL, then HOLD at the end


def test_a_rotated_mission_frame_flies_the_same(tmp_path):
    """The paper's slalom laid with +x1 at compass 37 deg instead of east, its wind turned
    with it (from 307 deg): the same course relative to the wind, so every conversion (WGS84,
    NED yaw, wind from) must agree for the gates to be passed."""
    text = (MISSIONS / "paper-slalom.yaml").read_text()
    rotated = tmp_path / "rotated.yaml"
    rotated.write_text(text.replace("  from_compass_deg: 0 ", "  from_compass_deg: 307 ", 1))
    origin = Origin(ORIGIN.latitude_deg, ORIGIN.longitude_deg, 37.0)
    flight = fly(str(rotated), tmp_path / "run", origin=origin)
    assert flight.returncode == 0, flight.stdout
    passed, total = flight.gates()
    assert passed == total == 8
    assert flight.rms() < 0.5
    home = load_mission(MISSIONS / "paper-slalom.yaml").start
    # the SITL was told the compass wind of the file and a compass heading of 37 + 0
    sitl = " ".join(sitl_options(placed(load_mission(rotated), origin), origin, "ardupilot",
                                 1.0, True))
    assert "--wind 2,307.000" in sitl and f",{37.0 - math.degrees(home.heading):.3f}" in sitl


@pytest.mark.xdist_group("paper-flight")
def test_companion_raises_the_one_hertz_default_rates(paper_flight):
    """The SITL streams at ArduPilot's 1 Hz until asked; the requests are on the wire and the
    positions then come at the control rate."""
    flight = paper_flight
    assert flight.returncode == 0, flight.stdout
    frames = read_tlog(flight.out / "run.tlog")
    requests = {int(f.msg.param1): f.msg.param2 for f in frames if f.ours
                and f.msg.get_type() == "COMMAND_LONG"
                and f.msg.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL}
    assert requests[mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT] == pytest.approx(1e5)  # 10 Hz
    assert requests[mavlink.MAVLINK_MSG_ID_ATTITUDE] == pytest.approx(1e5)
    acks = [f.msg for f in frames if not f.ours and f.msg.get_type() == "COMMAND_ACK"
            and f.msg.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL]
    assert acks and all(a.result == mavlink.MAV_RESULT_ACCEPTED for a in acks)
    boot = [f.msg.time_boot_ms for f in frames if not f.ours
            and f.msg.get_type() == "GLOBAL_POSITION_INT"]
    gaps = [b - a for a, b in itertools.pairwise(boot)]
    assert max(gaps[:2]) >= 900  # before the request: ArduPilot's default 1 Hz
    assert sorted(gaps)[len(gaps) // 2] <= 110  # then 10 Hz in the SITL's own time


@REALTIME
def test_twenty_percent_packet_loss_still_every_gate(tmp_path):
    """Real time at x4 (the retries are timed in wall seconds), over the first 4 gates."""
    flight = fly(short_mission(tmp_path), tmp_path, lockstep=False, speedup=4.0,
                 sitl_extra=["--loss", "20", "--seed", "3"])
    assert flight.returncode == 0, flight.stdout
    passed, total = flight.gates()
    assert passed == total == 4
    assert flight.rms() < 0.5


def test_silent_autopilot_safe_then_released_within_the_limit(tmp_path):
    """The SITL stops sending 30 s in: rudder centred and sail eased once the telemetry is
    stale_after (1 s) old, every override released by stale_after + release_after (3 s)."""
    flight = fly("paper-slalom.yaml", tmp_path, sitl_extra=["--silence-after", "30"])
    assert flight.returncode == 3, flight.stdout
    assert "telemetry lost" in flight.summary()["reason"]
    frames = read_tlog(tmp_path / "run.tlog")
    last_in = max(f.t for f in frames if not f.ours)
    after = [f for f in _overrides(frames) if f.t > last_in]
    safe = [f.msg for f in after if (f.msg.chan1_raw, f.msg.chan3_raw) == (1500, 2000)]
    assert safe, "no safe command after the link went silent"
    release = [f for f in after if (f.msg.chan1_raw, f.msg.chan3_raw) == (0, 0)]
    assert release and release[-1] is after[-1]  # released last, nothing after
    # lockstep: staleness counts wall seconds (1 s safe, 3 s released), each +1 cycle of slack
    assert release[0].t - last_in < 3.0 + 0.5
    steering = [f for f in after if f.msg.chan1_raw not in (0, 1500)]
    assert all(f.t - last_in < 1.0 + 0.5 for f in steering)  # dead reckoning, then safe only


@REALTIME
def test_pilot_mode_change_stops_every_override(tmp_path):
    """The pilot flips to ACRO (sticks straight to the servos): the companion sends one
    release and nothing more, so the rudder is the radio's again well before the
    RC_OVERRIDE_TIME (3 s) a silent companion would cost."""
    mission_path = MISSIONS / "paper-slalom.yaml"
    mission = load_mission(mission_path)
    port = free_udp_port()
    with sitl_for(mission, port, tcp=True, lockstep=False, speedup=2.0) as sitl:
        proc = start(companion_cmd(mission_path, port, tmp_path, lockstep=False, speedup=2.0))
        switched, radio, out = pilot_takes_over(sitl, proc, 15_000,  # past gate 1
                                                lambda gcs: gcs.set_mode(1))  # ACRO
    assert proc.returncode == 3, out
    assert "pilot took over (mode ACRO): overrides released" in out
    assert "taken by          the pilot (mode ACRO)" in out  # its own line in the summary
    assert radio.time_usec / 1e6 - switched < 2.0  # heartbeat (1 Hz) + one cycle, not 3 s
    frames = read_tlog(tmp_path / "run.tlog")
    acro_seen = min(f.t for f in frames if not f.ours and f.msg.get_type() == "HEARTBEAT"
                    and f.msg.custom_mode == 1)
    assert _overrides(frames)[0].t < acro_seen
    after = [f.msg for f in _overrides(frames) if f.t > acro_seen]
    # the cycle that read its snapshot just before the heartbeat came in may still steer
    # once; then exactly one release, and it is the last override
    assert 1 <= len(after) <= 2
    assert (after[-1].chan1_raw, after[-1].chan3_raw) == (0, 0)
    assert all((m.chan1_raw, m.chan3_raw) != (0, 0) for m in after[:-1])
    assert not [f for f in frames if f.ours and f.t > acro_seen
                and f.msg.get_type() == "COMMAND_LONG"]  # the pilot's mode stands


def test_sigterm_releases_and_leaves_a_complete_log(tmp_path):
    mission_path = MISSIONS / "paper-slalom.yaml"
    mission = load_mission(mission_path)
    port = free_udp_port()
    with sitl_for(mission, port, lockstep=False, speedup=4.0):
        proc = start(companion_cmd(mission_path, port, tmp_path, lockstep=False, speedup=4.0))
        lines = read_until(proc, "gate 1/8 passed")
        proc.send_signal(signal.SIGTERM)
        out = "".join(lines) + proc.communicate(timeout=30)[0]
    assert proc.returncode == 0, out
    assert "SIGTERM: stopping" in out and "overrides released" in out
    frames = read_tlog(tmp_path / "run.tlog")
    last = _overrides(frames)[-1].msg
    assert (last.chan1_raw, last.chan3_raw) == (0, 0)
    record = read_record(tmp_path / "run.csv")
    assert record.columns["next_gate"][-1] >= 1  # the record runs to the signal
    assert (tmp_path / "summary.txt").read_text().startswith("paper-slalom: stopped")


def test_disarmed_without_arm_is_refused_clearly(tmp_path):
    mission_path = MISSIONS / "paper-slalom.yaml"
    mission = load_mission(mission_path)
    port = free_udp_port()
    with sitl_for(mission, port, lockstep=False, speedup=4.0):
        cmd = [c for c in companion_cmd(mission_path, port, tmp_path, lockstep=False)
               if c != "--arm"]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert proc.returncode == 3
    assert "disarmed: arm it from the radio or ground station, or pass --arm" in proc.stderr
    assert "Traceback" not in proc.stderr
    frames = read_tlog(tmp_path / "run.tlog")
    beats = _board_heartbeats(frames)
    assert beats and not any(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED for m in beats)
    assert not [f for f in _overrides(frames) if f.msg.chan1_raw not in (0, 65535, 1500)]


def test_no_autopilot_is_a_clear_error(tmp_path):
    port = free_udp_port()
    proc = subprocess.run(companion_cmd(MISSIONS / "paper-slalom.yaml", port, tmp_path,
                                        extra=["--timeout", "2"]),
                          capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert proc.returncode == 3
    assert "no heartbeat from an autopilot" in proc.stderr and "Traceback" not in proc.stderr


def test_refuses_a_board_not_in_manual(tmp_path):
    mission_path = MISSIONS / "paper-slalom.yaml"
    port = free_udp_port()
    with sitl_for(load_mission(mission_path), port, extra=["--param", "INITIAL_MODE=4"]):
        proc = subprocess.run(companion_cmd(mission_path, port, tmp_path), capture_output=True,
                              text=True, timeout=60, cwd=ROOT)
    assert proc.returncode == 3
    assert "the vehicle is in HOLD, not MANUAL" in proc.stderr and "Traceback" not in proc.stderr
    frames = read_tlog(tmp_path / "run.tlog")
    assert [m for m in _board_heartbeats(frames) if m.custom_mode == 4]  # HOLD, on the wire
    assert not [f for f in _overrides(frames) if f.msg.chan1_raw not in (0, 65535, 1500)]
    assert not [f for f in frames if f.ours and f.msg.get_type() == "COMMAND_LONG"
                and f.msg.command == mavlink.MAV_CMD_DO_SET_MODE and f.msg.param2 == 0]


def test_wait_manual_flies_once_the_pilot_switches(tmp_path):
    mission_path = MISSIONS / "paper-slalom.yaml"
    port = free_udp_port()
    with sitl_for(load_mission(mission_path), port, tcp=True,
                  extra=["--param", "INITIAL_MODE=4"]) as sitl:
        proc = start(companion_cmd(mission_path, port, tmp_path, extra=["--wait-manual"]))
        lines = read_until(proc, "waiting for the pilot to switch into MANUAL (now HOLD)")
        gcs = Client(sitl.tcp, sysid=250)
        try:
            gcs.set_mode(0)  # the pilot hands the boat over
        finally:
            gcs.close()
        out = "".join(lines) + proc.communicate(timeout=120)[0]
    assert proc.returncode == 0, out
    assert "the pilot switched to MANUAL: the companion takes the boat" in out
    assert "gates passed      8/8" in out


def test_sigterm_while_waiting_for_the_pilot_exits_cleanly(tmp_path):
    mission_path = MISSIONS / "paper-slalom.yaml"
    port = free_udp_port()
    with sitl_for(load_mission(mission_path), port, extra=["--param", "INITIAL_MODE=4"]):
        proc = start(companion_cmd(mission_path, port, tmp_path, extra=["--wait-manual"]))
        lines = read_until(proc, "waiting for the pilot")
        proc.send_signal(signal.SIGTERM)
        out = "".join(lines) + proc.communicate(timeout=30)[0]
    assert proc.returncode == 0, out
    assert "stopped before the flight began" in out
    frames = read_tlog(tmp_path / "run.tlog")
    assert [m for m in _board_heartbeats(frames) if m.custom_mode == 4]  # HOLD, on the wire
    assert not [f for f in _overrides(frames) if f.msg.chan1_raw not in (0, 65535, 1500)]


@REALTIME
def test_a_killed_companion_leaves_only_overrides_that_expire(tmp_path):
    """SIGKILL: no hand-back runs, yet the board drops the last override after
    RC_OVERRIDE_TIME (3 s) and the rudder returns to the radio's neutral."""
    mission_path = MISSIONS / "paper-slalom.yaml"
    port = free_udp_port()
    with sitl_for(load_mission(mission_path), port, lockstep=False, speedup=2.0,
                  tcp=True) as sitl:
        proc = start(companion_cmd(mission_path, port, tmp_path, lockstep=False, speedup=2.0))
        read_until(proc, "flying paper-slalom")
        gcs = Client(sitl.tcp, sysid=250)
        try:
            gcs.stream_all(10)
            steered = gcs.wait("SERVO_OUTPUT_RAW", lambda m: abs(m.servo1_raw - 1500) > 40)
            proc.kill()
            proc.wait(timeout=10)
            killed_at = gcs.wait("SERVO_OUTPUT_RAW").time_usec / 1e6
            neutral = gcs.wait("SERVO_OUTPUT_RAW", lambda m: m.servo1_raw == 1500, timeout=30)
            later = gcs.wait("SERVO_OUTPUT_RAW",
                             lambda m: m.time_usec / 1e6 > neutral.time_usec / 1e6 + 2.0)
        finally:
            gcs.close()
    assert steered.servo1_raw != 1500
    assert neutral.time_usec / 1e6 - killed_at <= 3.0 + 0.5  # RC_OVERRIDE_TIME, sim seconds
    assert later.servo1_raw == 1500  # and it stays with the radio

