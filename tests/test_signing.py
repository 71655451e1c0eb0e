"""MAVLink 2 signing: the key file, frames signed and checked, and against the SITL: MAVProxy
with the same passphrase, unsigned commands and overrides ignored, the signed companion flying,
a wrong key refused in one line."""

from __future__ import annotations

import hashlib
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from companion.link.signing import (
    EPOCH_2015,
    Signer,
    SigningKeyError,
    Verdict,
    Verifier,
    read_key,
    signing_timestamp,
)
from tests.e2e import fly, read_tlog, short_mission
from tests.sitl_client import Client, mavlink
from tests.sitl_process import MAVPROXY, ROOT, SitlProcess, free_udp_port, mavproxy

PASSPHRASE = "slalom-test-passphrase"
KEY = hashlib.sha256(PASSPHRASE.encode()).digest()
FAST = ["--speedup", "10", "--ekf-settle", "1", "--home", "48.39,-4.49,0,90"]


@pytest.fixture
def key_file(tmp_path) -> Path:
    path = tmp_path / "signing.key"
    path.write_text(PASSPHRASE + "\n")
    return path


def _signed_client(url: str, sysid: int, key: bytes = KEY) -> Client:
    client = Client(url, sysid=sysid)
    client.conn.setup_signing(key, sign_outgoing=True)
    return client


# --- the key file --------------------------------------------------------------------------

def test_the_key_is_mavproxys_for_the_same_passphrase(key_file):
    from MAVProxy.modules.mavproxy_signing import SigningModule

    assert read_key(key_file) == SigningModule.passphrase_to_key(None, PASSPHRASE) == KEY


@pytest.mark.parametrize(("content", "why"), [
    (None, "no such file"), (b"", "is empty"), (b"  \n", "is empty"),
    ("pass wörd".encode(), "not ASCII"), (b"two words", "more than one word"),
])
def test_an_unusable_key_file_is_one_line_naming_it(tmp_path, content, why):
    path = tmp_path / "k"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(SigningKeyError) as err:
        read_key(path)
    assert str(path) in str(err.value) and why in str(err.value)
    assert "\n" not in str(err.value)


def test_every_command_refuses_a_bad_key_file_with_exit_2(tmp_path, capsys):
    from companion.app.cli import main
    from sitl.cli import main as sitl_main

    missing = str(tmp_path / "nope.key")
    for argv in (["run", "paper-slalom", "--connect", "udpin:127.0.0.1:1", "--signing-key",
                  missing],
                 ["calibrate", "--connect", "udpin:127.0.0.1:1", "--signing-key", missing],
                 ["demo", "--signing-key", missing]):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and missing in err and "no such file" in err, (argv, err)
    assert sitl_main(["--signing-key", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(tmp_path) in err and "directory" in err


# --- frames ---------------------------------------------------------------------------------

def _heartbeat_frame(sysid: int = 1) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
    return bytes(mavlink.MAVLink_heartbeat_message(10, 3, 0, 0, 4, 3).pack(mav))


def test_the_signing_timestamp_is_mavlinks_10_us_since_2015():
    now = time.time()
    assert abs(signing_timestamp(now) - (now - EPOCH_2015) * 1e5) < 1
    signer = Signer(KEY, clock=lambda: now)
    stamps = []
    for _ in range(3):
        frame = signer.sign(_heartbeat_frame(), mavlink.MAVLink_heartbeat_message.crc_extra)
        stamps.append(int.from_bytes(frame[-12:-6], "little"))
    assert stamps[0] == signing_timestamp(now) and stamps == [stamps[0] + i for i in range(3)]


def test_our_signatures_and_pymavlinks_agree():
    signed = Signer(KEY, link_id=7).sign_message(_heartbeat_frame())
    rx = mavlink.MAVLink(None)
    rx.signing.secret_key = KEY
    msg = rx.decode(bytearray(signed))
    assert msg.get_signed() and msg.get_link_id() == 7 and msg.type == 10
    tx = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    tx.signing.secret_key, tx.signing.sign_outgoing = KEY, True
    tx.signing.timestamp = signing_timestamp()
    frame = mavlink.MAVLink_heartbeat_message(10, 3, 0, 0, 4, 3).pack(tx)
    assert Verifier(KEY).check(frame) is Verdict.SIGNED


def test_the_verifier_refuses_unsigned_forged_replayed_and_stale_frames():
    verifier = Verifier(KEY)
    signer = Signer(KEY)
    first = signer.sign_message(_heartbeat_frame())
    assert verifier.check(_heartbeat_frame()) is Verdict.UNSIGNED
    assert verifier.check(Signer(b"\1" * 32).sign_message(_heartbeat_frame())) is Verdict.BAD
    assert verifier.check(first) is Verdict.SIGNED
    assert verifier.check(first) is Verdict.BAD  # the same frame again: a replay
    tampered = bytearray(signer.sign_message(_heartbeat_frame()))
    tampered[10] ^= 1
    assert verifier.check(bytes(tampered)) is Verdict.BAD
    # a forgery far in the future does not move the stream: the next good frame passes
    future = Signer(b"\2" * 32, clock=lambda: time.time() + 1e6).sign_message(_heartbeat_frame())
    assert verifier.check(future) is Verdict.BAD
    assert verifier.check(signer.sign_message(_heartbeat_frame())) is Verdict.SIGNED
    # a new stream more than a minute behind the clock is refused (as MAVLink's C library)
    old = Signer(KEY, clock=lambda: time.time() - 120).sign_message(_heartbeat_frame(sysid=9))
    assert verifier.check(old) is Verdict.BAD
    assert verifier.counts == {Verdict.SIGNED: 2, Verdict.UNSIGNED: 1, Verdict.BAD: 5}


# --- against the SITL -----------------------------------------------------------------------

@pytest.mark.e2e
@pytest.mark.skipif(not Path(MAVPROXY).exists(), reason="MAVProxy is not installed")
def test_mavproxy_with_the_same_passphrase_talks_to_the_signed_sitl(tmp_path, key_file):
    with SitlProcess([*FAST, "--signing-key", str(key_file)]) as sitl:
        watcher = _signed_client(sitl.tcp, sysid=250)
        try:
            watcher.conn.wait_heartbeat(timeout=15)
            assert watcher.wait("HEARTBEAT").custom_mode == 0  # MANUAL
            with mavproxy(sitl.tcp, tmp_path, "signing,param,mode",
                           f"signing key {PASSPHRASE}; mode 4") as proc:
                # its signed mode change is obeyed, its parameter download answered
                watcher.wait("HEARTBEAT", lambda m: m.custom_mode == 4, timeout=30)
                lines = []
                assert proc.stdout is not None
                for line in proc.stdout:
                    lines.append(line)
                    if "Saved" in line and "parameters" in line:
                        break
                assert "Detected vehicle 1:1" in "".join(lines), "".join(lines)
                assert (tmp_path / "mav.parm").exists(), "".join(lines)
        finally:
            watcher.close()


@pytest.mark.e2e
@pytest.mark.skipif(not Path(MAVPROXY).exists(), reason="MAVProxy is not installed")
def test_mavproxy_signing_setup_turns_signing_on_in_the_sitl(tmp_path, key_file):
    """The README's set-up: MAVProxy's 'signing setup PASSPHRASE' on a board without a key;
    from then on the key file's holder is obeyed and an unsigned client is not."""
    with SitlProcess(FAST) as sitl:
        with mavproxy(sitl.tcp, tmp_path, "signing", f"signing setup {PASSPHRASE}"):
            deadline = time.monotonic() + 20
            while not any("signing on" in line for line in sitl.lines):
                assert time.monotonic() < deadline, sitl.lines
                time.sleep(0.1)
        signed = _signed_client(sitl.tcp, sysid=250, key=read_key(key_file))
        plain = Client(sitl.tcp, sysid=251)
        try:
            signed.conn.wait_heartbeat(timeout=15)
            plain.mav.command_long_send(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0,
                                        mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 0, 0, 0,
                                        0, 0)
            assert signed.set_mode(4).result == mavlink.MAV_RESULT_ACCEPTED
            with pytest.raises(AssertionError):
                plain.wait("COMMAND_ACK", timeout=2)
        finally:
            signed.close()
            plain.close()


@pytest.mark.e2e
def test_unsigned_commands_and_overrides_are_ignored(key_file):
    with SitlProcess([*FAST, "--signing-key", str(key_file)]) as sitl:
        watcher = _signed_client(sitl.tcp, sysid=250)
        stranger = Client(sitl.tcp, sysid=255)  # the GCS id, but no key
        gcs = _signed_client(sitl.tcp, sysid=255)
        try:
            watcher.conn.wait_heartbeat(timeout=15)
            watcher.stream_all(10)
            watcher.wait("RC_CHANNELS", lambda m: m.chan1_raw == 1500)
            for _ in range(20):  # 2 s of sim time
                stranger.override(ch1=2000, ch3=2000)
                stranger.mav.command_long_send(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                               1, 21196, 0, 0, 0, 0, 0)
                msg = watcher.wait("RC_CHANNELS")
                assert msg.chan1_raw == 1500 and msg.chan3_raw == 1500
            assert watcher.wait("SERVO_OUTPUT_RAW").servo1_raw == 1500
            hb = watcher.wait("HEARTBEAT")
            assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED  # the arm was ignored
            # positive control: the same override, signed, moves them
            gcs.override(ch1=2000, ch3=2000)
            moved = watcher.wait("RC_CHANNELS", lambda m: m.chan1_raw != 1500)
            assert moved.chan1_raw == 2000 and moved.chan3_raw == 2000
            # and a signed frame replayed by someone else is ignored too
            frame = gcs.mav.rc_channels_override_encode(1, 1, 1000, *[65535] * 7).pack(gcs.mav)
            gcs.conn.write(frame)
            watcher.wait("RC_CHANNELS", lambda m: m.chan1_raw == 1000)
            with socket.create_connection(("127.0.0.1", sitl.ports["tcpin"])) as replayer:
                gcs.override(ch1=2000)
                watcher.wait("RC_CHANNELS", lambda m: m.chan1_raw == 2000)
                replayer.sendall(frame)
                for _ in range(10):
                    assert watcher.wait("RC_CHANNELS").chan1_raw == 2000
            gcs.override(ch1=0, ch3=0)
        finally:
            for client in (watcher, stranger, gcs):
                client.close()
        sitl.stop()
    log = "\n".join(sitl.lines)
    assert "ignoring unsigned messages from tcp:" in log
    assert "ignoring badly signed messages" in log
    stop = next(line for line in sitl.lines if "stopped at" in line)
    unsigned = int(stop.split(" unsigned and ")[0].rsplit(" ", 1)[1])
    assert unsigned >= 40 and " 1 badly signed ignored" in stop  # overrides, arms, heartbeats


@pytest.mark.e2e
def test_the_signed_demo_flies_every_gate_signed_both_ways(tmp_path, key_file):
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "companion.app.cli", "demo", short_mission(tmp_path),
         "--lockstep", "--signing-key", str(key_file), "--out", str(out)],
        capture_output=True, text=True, timeout=120, cwd=ROOT,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "gates passed      4/4" in proc.stdout
    sitl_log = (out / "sitl.log").read_text()
    assert "signing on" in sitl_log and "0 unsigned and 0 badly signed ignored" in sitl_log
    frames = read_tlog(out / "run.tlog")
    ours = [f for f in frames if f.ours]
    assert len(ours) > 100 and len(frames) > len(ours) + 100
    assert all(f.msg.get_header().incompat_flags & 1 for f in frames)  # every frame signed


@pytest.mark.e2e
def test_the_signed_px4_link_flies_every_gate(tmp_path, key_file):
    key = ["--signing-key", str(key_file)]
    flight = fly(short_mission(tmp_path), tmp_path, autopilot="px4", sitl_extra=key,
                 companion_extra=key, timeout=120)
    assert flight.returncode == 0, flight.stdout
    assert flight.gates() == (4, 4)
    assert any("0 unsigned and 0 badly signed ignored" in line for line in flight.sitl_lines)
    frames = read_tlog(tmp_path / "run.tlog")
    assert frames and all(f.msg.get_header().incompat_flags & 1 for f in frames)


def _run_against(tmp_path, sitl_args, companion_args, autopilot="ardupilot"):
    port = free_udp_port()
    url = f"udpin://127.0.0.1:{port}" if autopilot == "px4" else f"udpin:127.0.0.1:{port}"
    with SitlProcess(["--profile", autopilot, "--lockstep", *sitl_args],
                     links=[f"udpout:127.0.0.1:{port}"]):
        started = time.monotonic()
        proc = subprocess.run(
            [sys.executable, "-m", "companion.app.cli", "run", "paper-slalom", "--connect", url,
             "--autopilot", autopilot, "--origin", "48.38,-4.49,90", "--lockstep", "--arm",
             "--timeout", "3", "--out", str(tmp_path / "out"), *companion_args],
            capture_output=True, text=True, timeout=60, cwd=ROOT,
        )  # fmt: skip
    return proc, time.monotonic() - started


@pytest.mark.e2e
@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_a_wrong_key_is_refused_in_one_line_within_the_timeout(tmp_path, key_file, autopilot):
    wrong = tmp_path / "wrong.key"
    wrong.write_text("not-the-passphrase\n")
    proc, took = _run_against(tmp_path, ["--signing-key", str(key_file)],
                              ["--signing-key", str(wrong)], autopilot)
    assert proc.returncode == 3, proc.stdout + proc.stderr
    refusal = [line for line in proc.stderr.splitlines() if line.startswith("slalom run:")]
    assert len(refusal) == 1 and "signed with another key than the signing key" in refusal[0]
    assert took < 15


@pytest.mark.e2e
def test_a_key_against_an_unsigned_board_is_refused_in_one_line(tmp_path, key_file):
    proc, _ = _run_against(tmp_path, [], ["--signing-key", str(key_file)])
    assert proc.returncode == 3, proc.stdout + proc.stderr
    refusal = proc.stderr.strip().splitlines()[-1]
    assert "came unsigned" in refusal and "signing key" in refusal
