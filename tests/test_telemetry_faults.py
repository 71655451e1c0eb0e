"""Telemetry the companion can trust, end to end (issue 9, part 1): the SITL corrupts its
telemetry for about a second at a time, each kind once, spread over the realistic slalom, and
the companion flies it in lockstep (so machine load changes nothing). The record shows every
fault entered and left as a stale stage, no cycle computed from a bad sample, all six gates
passed, and a sane cross-track maximum."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.app.records import read_record
from companion.app.safety import STALE_HEALTH, STALE_REFUSED
from sitl.net.corruption import TIME_BACK_S
from tests.e2e import fly, read_tlog
from tests.sitl_client import mavlink

pytestmark = pytest.mark.e2e  # starts the SITL and the companion

# (kind, SITL time it starts [s], what the record says, what the run says): one second each,
# between the gates (the mission starts about 3 s into the SITL's time, the gates come every
# 17 s from 19 s on)
FAULTS = [
    ("nan-yaw", 9.0, STALE_REFUSED, "heading sample refused: a field is NaN or infinite"),
    ("null-island", 24.0, STALE_REFUSED,
     "position sample refused: latitude and longitude both 0 (no position)"),
    ("jump", 29.0, STALE_REFUSED, "position sample refused: position jumped 1000 m"),
    ("time-back", 42.0, STALE_REFUSED, "sample refused: time went backwards"),
    ("ekf", 47.0, STALE_HEALTH, "autopilot: "),  # EKF (ArduPilot), global position (PX4)
    ("yaw-jump", 60.0, STALE_REFUSED, "heading sample refused: heading jumped 1"),
    ("gps-2d", 78.0, STALE_HEALTH, "autopilot: GPS 2D fix (fix type 2, below 3D)"),
]
DURATION = 1.0


@pytest.fixture(scope="module", params=["ardupilot", "px4"])
def flight(request, tmp_path_factory):
    """One flight per autopilot. PX4: the same SITL corruptions, read through MAVSDK (its
    health's is_global_position_ok from SYS_STATUS for the EKF, gps_info for the fix)."""
    corrupt = [a for kind, start, *_ in FAULTS
               for a in ("--corrupt", f"{kind},{start:g},{DURATION:g}")]
    out = tmp_path_factory.mktemp(f"faults-{request.param}")
    return fly("realistic-slalom.yaml", out, autopilot=request.param, sitl_extra=corrupt)


def _episodes(stale: np.ndarray) -> list[tuple[int, int]]:
    """The [start, end) row ranges of the stale stages."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], (stale > 0).astype(int), [0]])))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True))


def test_every_gate_passed_through_every_fault(flight):
    assert flight.returncode == 0, flight.stdout[-4000:]
    assert flight.gates() == (6, 6)
    summary = flight.summary()
    assert float(summary["cross-track max"].split()[0]) < 5.0, summary
    assert int(summary["stale episodes"]) == len(FAULTS)
    assert int(summary["samples refused"]) >= 5 * 5  # ten a second, five kinds refused
    said = [line for line in flight.sitl_lines if "telemetry corrupted" in line]
    assert len(said) == len(FAULTS)


def test_each_fault_is_a_stale_stage_entered_and_left_and_said_once(flight):
    columns = read_record(flight.out / "run.csv").columns
    stale = columns["stale"]
    episodes = _episodes(stale)
    assert len(episodes) == len(FAULTS), episodes
    for (a, b), (kind, _, code, _) in zip(episodes, FAULTS, strict=True):
        assert set(stale[a:b]) == {code}, kind
        # about a second of it at 10 Hz; the autopilot's word after its 0.5 s of grace
        assert (3 if code == STALE_HEALTH else 8) <= b - a <= 14, (kind, b - a)
        assert b < len(stale) and stale[b] == 0, kind  # left: steering again
        rows = slice(a, b)
        assert np.isnan(columns["x1_m"][rows]).all()  # nothing computed from the telemetry
        assert (columns["rudder_out"][rows] == 0.0).all()  # rudder centred
        assert (columns["sail_out"][rows] == 1.0).all()  # sail eased
    lines = [x for x in flight.stdout.splitlines() if x.endswith("rudder centred, sail eased")]
    assert len(lines) == len(FAULTS), lines
    for line, (kind, _, _, why) in zip(lines, FAULTS, strict=True):
        assert why in line, (kind, line)
    lines = flight.stdout.splitlines()
    assert sum("steering again" in x for x in lines) == len(FAULTS)


def test_no_cycle_was_computed_from_a_bad_sample(flight):
    columns = read_record(flight.out / "run.csv").columns
    steered = columns["stale"] == 0
    x1, x2 = columns["x1_m"][steered], columns["x2_m"][steered]
    heading, t = columns["heading_rad"][steered], columns["t_s"][steered]
    assert np.isfinite(x1).all() and np.isfinite(x2).all() and np.isfinite(heading).all()
    # the course: x1 from the start (-10 m) past the last gate, x2 within the slalom's 5 m
    # (null island is thousands of km away, the jump 1 km north)
    assert x1.min() > -15.0 and x1.max() < 250.0 and np.abs(x2).max() < 10.0
    assert np.abs(columns["cross_track_m"][steered]).max() < 5.0
    # no heading flipped or jumped between two steered cycles, no time going back
    turn = np.abs(np.angle(np.exp(1j * np.diff(heading))))
    assert math.degrees(turn.max()) < 15.0
    assert (np.diff(t) >= 0).all()  # (a lockstep cycle re-sent after 0.15 s repeats its t)


def test_the_corrupted_samples_reached_the_companion(flight):
    """The record's cleanliness is the companion's doing: the bad samples were on its link."""
    incoming = [f.msg for f in read_tlog(flight.out / "run.tlog") if not f.ours]
    gpi = [m for m in incoming if m.get_type() == "GLOBAL_POSITION_INT"]
    att = [m for m in incoming if m.get_type() == "ATTITUDE"]
    ekf = [m for m in incoming if m.get_type() == "EKF_STATUS_REPORT"]
    gps = [m for m in incoming if m.get_type() == "GPS_RAW_INT"]
    assert any(math.isnan(m.yaw) for m in att)
    assert any(m.lat == 0 and m.lon == 0 for m in gpi)
    lats = np.array([m.lat for m in gpi if m.lat]) * 1e-7
    assert (lats.max() - np.median(lats)) * 111_195 > 900.0  # the 1 km jump
    times = [m.time_boot_ms for m in gpi]
    assert min(np.diff(times)) <= -(TIME_BACK_S * 1000 - 200)  # time going back
    assert any(not m.flags & mavlink.EKF_POS_HORIZ_ABS for m in ekf[len(ekf) // 4:])
    assert any(m.fix_type == mavlink.GPS_FIX_TYPE_2D_FIX for m in gps)
    if "PX4 link" not in flight.stdout:
        # the link asked for the autopilot's word at 2 Hz: about two a second over the run
        span = (gpi[-1].time_boot_ms - gpi[0].time_boot_ms) / 1000
        assert 1.5 * span < len(ekf) < 2.5 * span
