"""The background writer: batches off the caller's thread, everything written by close(), a
SIGTERM'd process (which closes its files, as the app does) loses nothing."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time

import pytest

from companion.app.records import RecordWriter, read_record
from companion.link import writer
from companion.link.tlog import TlogWriter
from companion.link.writer import QueuedFile
from tests.sitl_process import ROOT


def _join(items) -> bytes:
    return b"".join(items)


def test_items_are_written_in_the_background_then_the_rest_on_close(tmp_path):
    path = tmp_path / "out.bin"
    out = QueuedFile(path, _join, header=b"H")
    assert path.read_bytes() == b"H"  # the header at once
    for i in range(10):
        out.put(b"%d," % i)
    deadline = time.monotonic() + 5 * writer.PERIOD + 2.0
    while path.read_bytes() == b"H" and time.monotonic() < deadline:
        time.sleep(0.05)
    assert path.read_bytes() == b"H0,1,2,3,4,5,6,7,8,9,"  # one batch, by the writer thread
    out.put(b"last")
    out.close()
    assert path.read_bytes().endswith(b"9,last")
    out.put(b"after")  # ignored once closed
    assert path.read_bytes().endswith(b"last")


def test_put_does_no_io_on_the_callers_thread(tmp_path, monkeypatch):
    out = QueuedFile(tmp_path / "out.bin", _join)
    calls = []
    monkeypatch.setattr(out, "_render", lambda batch: calls.append(len(batch)) or b"")
    t0 = time.perf_counter()
    for _ in range(1000):
        out.put(b"x")
    assert time.perf_counter() - t0 < 0.05 and not calls  # nothing rendered yet
    out.close()
    assert sum(calls) == 1000


def test_a_failed_write_is_raised_by_close(tmp_path):
    def broken(batch):
        raise OSError(28, "No space left on device")

    out = QueuedFile(tmp_path / "out.bin", broken)
    out.put(b"x")
    with pytest.raises(OSError, match="No space"):
        out.close()


def test_tlog_frames_keep_their_stamps_and_order(tmp_path):
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    mav = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    stamps = iter([1000.25, 1000.5, 1000.75])
    tlog = TlogWriter(tmp_path / "run.tlog", clock=lambda: next(stamps))
    for boot_ms in (10, 20, 30):
        tlog.write(mav.system_time_encode(0, boot_ms).pack(mav))
    tlog.close()
    log = mavutil.mavlink_connection(str(tmp_path / "run.tlog"), dialect="ardupilotmega")
    read = []
    while (msg := log.recv_match()) is not None:
        read.append((msg._timestamp, msg.time_boot_ms))
    assert read == [(1000.25, 10), (1000.5, 20), (1000.75, 30)]


def test_record_rows_read_back_whole(tmp_path):
    with RecordWriter(tmp_path / "run.csv", "m.yaml") as record:
        for i in range(250):
            record.write({"t_s": i * 0.02, "x1_m": float(i), "x2_m": -1.5, "next_gate": 2})
    columns = read_record(tmp_path / "run.csv").columns
    assert list(columns["x1_m"]) == [float(i) for i in range(250)]
    assert set(columns["next_gate"]) == {2.0}


_CHILD = """
import signal, sys, threading, time
from companion.app.records import RecordWriter
from companion.link.tlog import TlogWriter
stop = threading.Event()
signal.signal(signal.SIGTERM, lambda *_: stop.set())
record = RecordWriter(sys.argv[1] + "/run.csv", "m.yaml")
tlog = TlogWriter(sys.argv[1] + "/run.tlog")
i = 0
while not stop.is_set():
    record.write({"t_s": i * 0.002, "x1_m": float(i), "x2_m": 0.0})
    tlog.write(bytes([0xFE, 9, i % 256, 1, 1, 0]) + bytes(11))  # a HEARTBEAT-sized frame
    i += 1
    if i == 50:
        print("writing", flush=True)
    time.sleep(0.002)
record.write({"t_s": i * 0.002, "x1_m": -1.0, "x2_m": 0.0})  # after the signal, like a hand-back
record.close()
tlog.close()
print(i, flush=True)
"""


def test_the_writer_works_out_the_cross_track_the_loop_leaves_out(tmp_path):
    """Rows without ``cross_track_m`` (the live loop's) get the field's distance for their
    position, computed in the writer; a row that has one keeps it; a stale row (no position)
    stays blank."""
    from companion.mission import load_mission

    field = load_mission("paper-slalom").field
    rows = [{"t_s": 0.0, "x1_m": 3.0, "x2_m": 7.0},
            {"t_s": 0.1, "x1_m": 4.0, "x2_m": -2.0, "cross_track_m": 0.5},
            {"t_s": 0.2, "x1_m": math.nan, "x2_m": math.nan, "stale": 1},
            {"t_s": 0.3, "x1_m": 12.0, "x2_m": 1.0}]
    with RecordWriter(tmp_path / "run.csv", "m.yaml",
                      cross_track=lambda x1, x2, _: field.cross_track(x1, x2)) as record:
        for row in rows:
            record.write(row)
    xte = read_record(tmp_path / "run.csv").columns["cross_track_m"]
    assert xte[0] == pytest.approx(float(field.cross_track(3.0, 7.0)), rel=1e-5)
    assert xte[3] == pytest.approx(float(field.cross_track(12.0, 1.0)), rel=1e-5)
    assert xte[1] == 0.5 and math.isnan(xte[2])
    assert xte[0] > 0.1 and xte[3] > 0.1  # off the path: a distance, not a zero
    assert "cross_track_m" not in rows[0]  # the caller's row is left as it was


def test_sigterm_loses_no_row_and_no_frame(tmp_path):
    """A process writing rows and frames as fast as a control loop, stopped by SIGTERM in the
    middle of a batch: the file holds every row and every frame it put, the last included."""
    proc = subprocess.Popen([sys.executable, "-c", _CHILD, str(tmp_path)], cwd=ROOT,
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "writing"
    time.sleep(writer.PERIOD * 2.3)  # a few batches written, one under way
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=10)
    n = int(out.split()[-1])
    x1 = read_record(tmp_path / "run.csv").columns["x1_m"]
    assert list(x1) == [float(i) for i in range(n)] + [-1.0]
    tlog = (tmp_path / "run.tlog").read_bytes()
    assert len(tlog) == n * (8 + 17)


@pytest.mark.e2e
def test_a_sigterm_companion_keeps_every_cycle_and_every_frame(tmp_path):
    """The companion against the SITL, SIGTERM mid-flight: every cycle's row is in run.csv,
    its PWM the override that cycle sent, the last cycle included; run.tlog runs to the end
    (the release, the HOLD request and the board's answer to it)."""
    from companion.mission import load_mission
    from tests.e2e import MISSIONS, companion_cmd, read_tlog, read_until, sitl_for, start
    from tests.sitl_client import mavlink
    from tests.sitl_process import free_udp_port

    mission_path = MISSIONS / "paper-slalom.yaml"
    port = free_udp_port()
    with sitl_for(load_mission(mission_path), port, lockstep=False, speedup=4.0):
        proc = start(companion_cmd(mission_path, port, tmp_path, lockstep=False, speedup=4.0))
        read_until(proc, "flying paper-slalom")
        time.sleep(3.0 + writer.PERIOD / 2)  # in the middle of a batch
        proc.send_signal(signal.SIGTERM)
        out = proc.communicate(timeout=30)[0]
    assert proc.returncode == 0, out
    frames = read_tlog(tmp_path / "run.tlog")
    overrides = [f.msg for f in frames
                 if f.ours and f.msg.get_type() == "RC_CHANNELS_OVERRIDE"]
    steering = [(m.chan1_raw, m.chan3_raw) for m in overrides if m.chan1_raw not in (0, 65535)]
    columns = read_record(tmp_path / "run.csv").columns
    rows = list(zip(columns["rudder_pwm"].astype(int), columns["sail_pwm"].astype(int),
                    strict=True))
    assert len(rows) > 100
    assert rows == steering[-len(rows):]  # each cycle's row, the last one too
    assert len(steering) - len(rows) <= 1  # only the arming's neutral sticks have no row
    assert (overrides[-1].chan1_raw, overrides[-1].chan3_raw) == (0, 0)
    hold = [i for i, f in enumerate(frames) if f.ours and f.msg.get_type() == "COMMAND_LONG"
            and f.msg.command == mavlink.MAV_CMD_DO_SET_MODE and f.msg.param2 == 4]
    assert hold and [f for f in frames[hold[-1]:] if not f.ours
                     and f.msg.get_type() == "COMMAND_ACK"
                     and f.msg.command == mavlink.MAV_CMD_DO_SET_MODE]
