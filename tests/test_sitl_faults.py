"""Injected faults and lockstep, seen by a real pymavlink client over loopback."""

from __future__ import annotations

import itertools
import subprocess
import sys
import time

import pytest

from tests.sitl_client import Client, mavlink
from tests.sitl_process import ROOT, SitlProcess

FAST = ["--speedup", "10", "--ekf-settle", "1"]

pytestmark = pytest.mark.e2e  # every test here starts a subprocess


def _connect(sitl: SitlProcess, hz: int = 10) -> Client:
    c = Client(sitl.tcp)
    c.conn.wait_heartbeat(timeout=15)
    c.stream_all(hz)
    return c


def test_gps_dropout_stops_positions_and_reports_no_fix():
    with SitlProcess([*FAST, "--gps-dropout", "3,2"]) as sitl:
        c = _connect(sitl)
        try:
            gone = c.wait("GPS_RAW_INT", lambda m: m.fix_type == mavlink.GPS_FIX_TYPE_NO_FIX)
            assert 3.0 <= gone.time_usec / 1e6 < 5.0
            positions = []
            back = c.wait(
                "GPS_RAW_INT",
                lambda m: m.fix_type == mavlink.GPS_FIX_TYPE_3D_FIX and m.time_usec > 5e6,
                each=lambda: positions.append(c.last.get("GLOBAL_POSITION_INT")),
            )
            assert back.time_usec / 1e6 >= 5.0
            times = {p.time_boot_ms for p in positions if p is not None}
            assert times and not any(3000 < t < 5000 for t in times)
        finally:
            c.close()


def test_wind_shift_and_gusts():
    args = [*FAST, "--wind", "4,0", "--wind-shift", "3,90", "--gusts", "1,2", "--seed", "7"]
    with SitlProcess(args) as sitl:
        c = _connect(sitl)
        try:
            speeds = []
            first = c.wait("WIND")
            assert first.direction == pytest.approx(0.0)
            shifted = c.wait(
                "WIND",
                lambda m: abs(m.direction - 90.0) < 1e-3,
                each=lambda: speeds.append(c.last["WIND"].speed) if "WIND" in c.last else None,
            )
            assert shifted.direction == pytest.approx(90.0)
            assert max(speeds) - min(speeds) > 0.5  # gusts: +-1 m/s over 2 s
            assert min(speeds) >= 2.9 and max(speeds) <= 5.1
        finally:
            c.close()


def test_packet_loss_drops_a_share_of_the_packets():
    with SitlProcess([*FAST, "--loss", "30", "--seed", "1"]) as sitl:
        c = _connect(sitl, hz=20)
        try:
            seqs = []
            while len(seqs) < 400:
                msg = c.recv()
                if msg is not None and msg.get_srcSystem() == 1:
                    seqs.append(msg.get_seq())
            missing = sum((b - a - 1) % 256 for a, b in itertools.pairwise(seqs))
            share = missing / (missing + len(seqs))
            assert 0.15 < share < 0.45
        finally:
            c.close()


def test_latency_delays_every_reply():
    """Measured in SITL time: 300 ms of latency at speed-up 10 is 3 s of simulation between the
    newest telemetry the client holds when it asks and the moment the SITL answers (the reply's
    tc1 is its sim time); with no latency that gap is about one stream period (0.1 s)."""
    with SitlProcess([*FAST, "--latency-ms", "300"]) as sitl:
        c = _connect(sitl)
        try:
            held = c.wait("ATTITUDE", lambda m: m.time_boot_ms >= 1000)
            c.mav.timesync_send(0, 42)
            reply = c.wait("TIMESYNC", lambda m: m.ts1 == 42)
            gap_s = reply.tc1 / 1e9 - held.time_boot_ms / 1e3
            assert gap_s >= 1.5  # half the nominal 3 s: a slow client only lengthens it
        finally:
            c.close()


def test_silence_after_stops_everything():
    """The stream runs at 10 Hz up to the cut (5 s of sim time), then nothing comes, not even
    a heartbeat, while the SITL's simulation goes on: a silent autopilot, not a dead one."""
    with SitlProcess([*FAST, "--silence-after", "5"]) as sitl:
        c = _connect(sitl)
        try:
            last = c.wait("ATTITUDE", lambda m: m.time_boot_ms >= 4800)  # 10 Hz: one per 0.1 s
            assert last.time_boot_ms < 5000
            late = []
            end = time.monotonic() + 1.5  # 15 s of sim time at speed-up 10
            while time.monotonic() < end:
                msg = c.recv(timeout=0.2)
                if msg is not None:
                    late.append(msg)
            assert all(getattr(m, "time_boot_ms", 0) < 5000 for m in late), late
            assert not [m for m in late if m.get_type() == "HEARTBEAT"]  # the 5 s one is cut
            assert sitl.proc.poll() is None  # silent, still running
        finally:
            c.close()
        sitl.stop()
    stopped = [line for line in sitl.lines if "SITL: stopped at t=" in line]
    assert stopped, sitl.lines
    sim_end = float(stopped[-1].split("t=")[1].split()[0])
    assert sim_end > 10.0  # its clock ran on well past the cut while nothing was sent


def _lockstep_run(overrides: int) -> tuple[list[int], tuple[float, float]]:
    args = ["--lockstep", "--ekf-settle", "0.5", "--start-speed", "2", "--home", "48,-4,0,90"]
    with SitlProcess(args) as sitl:
        c = Client(sitl.tcp)
        try:
            c.conn.wait_heartbeat(timeout=15)
            c.stream_all(10)
            c.wait("ATTITUDE")  # the snapshot a new client gets at once
            times = []
            for k in range(1, overrides + 1):
                c.override(ch1=1700, ch3=1800)
                att = c.wait("ATTITUDE", lambda m, k=k: m.time_boot_ms >= 100 * k)
                times.append(att.time_boot_ms)
            pos = c.last["LOCAL_POSITION_NED"]  # sent just before ATTITUDE in each window
            assert pos.time_boot_ms == times[-1]
            # no override: time stands still, only heartbeats come
            c.wait("HEARTBEAT")
            c.mav.request_data_stream_send(1, 1, mavlink.MAV_DATA_STREAM_EXTRA1, 10, 1)
            c.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_ATTITUDE)
            assert c.wait("ATTITUDE").time_boot_ms == times[-1]
            return times, (pos.x, pos.y)
        finally:
            c.close()


def test_lockstep_advances_one_period_per_override_and_repeats():
    times, pos = _lockstep_run(30)
    assert times == [100 * k for k in range(1, 31)]
    _, pos2 = _lockstep_run(30)
    assert pos2 == pos  # same inputs, same boat: machine load does not matter
    assert pos[1] > 4.0  # it sailed east at about 2 m/s for 3 s


@pytest.mark.parametrize(
    ("args", "option"),
    [
        (["--wind", "abc"], "--wind"),
        (["--home", "95,0,0,0"], "--home"),
        (["--speedup", "0"], "--speedup"),
        (["--link", "serial:/dev/x"], "--link"),
        (["--model-param", "nope=1"], "--model-param"),
        (["--param", "NO_SUCH_PARAM=1"], "--param"),
        (["--gps-dropout", "5"], "--gps-dropout"),
        (["--corrupt", "bogus,1,1"], "--corrupt"),
        (["--corrupt", "jump,1"], "--corrupt"),
    ],
)
def test_bad_cli_input_is_one_line_and_exit_2(args, option):
    proc = subprocess.run(
        [sys.executable, "-m", "sitl.cli", "--link", "tcpin:127.0.0.1:0", *args],
        cwd=ROOT, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and option in lines[0] and "Traceback" not in proc.stderr
