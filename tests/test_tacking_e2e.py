"""Sailing upwind over MAVLink (issue 7): ``slalom demo`` starts the SITL boat in its own
process and flies the companion against it over UDP, lockstep. The realistic slalom, cut to
its first gates so each run is a few seconds, with the wind from straight ahead, through a
60 deg wind shift mid-run, from a start head to wind, and on the ArduPilot-like boat."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from companion.app.records import read_record
from companion.core.tacking import BEAT, FOLLOW, RECOVER
from companion.mission import load_mission
from companion.sim.simulate import simulate
from tests.e2e import MISSIONS
from tests.sitl_process import ROOT

pytestmark = pytest.mark.e2e  # every test here starts the demo (and it the SITL)


def _mission(tmp: Path, *, wind_from: float, gates: int, heading: float = 0.0,
             model: str = "realistic") -> Path:
    """missions/realistic-slalom.yaml with its wind, first gates, start heading [deg, mission
    frame] and boat changed."""
    text = (MISSIONS / "realistic-slalom.yaml").read_text()
    for old, new in (("  from_compass_deg: 0", f"  from_compass_deg: {wind_from:g}"),
                     ("  count: 6", f"  count: {gates}"),
                     ("  heading_deg: 0", f"  heading_deg: {heading:g}"),
                     ("  model: realistic", f"  model: {model}")):
        assert old in text
        text = text.replace(old, new, 1)
    path = tmp / f"slalom-{wind_from:g}-{gates}-{heading:g}-{model}.yaml"
    path.write_text(text)
    return path


def _demo(mission: Path, out: Path, *extra: str) -> tuple[str, dict[str, np.ndarray]]:
    proc = subprocess.run(
        [sys.executable, "-m", "companion.app.cli", "demo", str(mission), "--lockstep",
         "--out", str(out), *extra],
        capture_output=True, text=True, timeout=180, cwd=ROOT)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert (out / "run.png").exists()
    return proc.stdout, read_record(out / "run.csv").columns


def _time_to_last_gate(stdout: str) -> float:
    line = next(x for x in stdout.splitlines() if "time to last gate" in x)
    return float(line.split()[-2])


def test_demo_beats_through_every_gate_with_the_wind_from_straight_ahead(tmp_path):
    # the path runs east (+x1), the wind from the east; the boat starts close-hauled-ish at
    # rest, 60 deg off the wind
    path = _mission(tmp_path, wind_from=90, gates=3, heading=-60)
    out, c = _demo(path, tmp_path / "out")
    assert "gates passed      3/3" in out
    # the run began with the feasibility report: every leg a beat
    assert "[companion] feasibility in the mission's wind (3 m/s from 90 deg)" in out
    assert "[companion] tacks needed on 3 of 3 legs" in out
    assert "beating on" in out and "tack at t = " in out
    mode, tack = c["mode"], c["tack"]
    assert (mode == BEAT).mean() > 0.3
    assert np.count_nonzero(np.diff(tack) != 0) >= 3
    # the same guidance in the simulator takes about as long
    sim = simulate(load_mission(path)).summary().time_to_last_gate
    assert _time_to_last_gate(out) == pytest.approx(sim, rel=0.15)


def test_demo_through_a_60_deg_wind_shift_mid_run(tmp_path):
    """From the north: a beam reach; at SITL time 35 s (about 31 s into the flight, past
    gate 1) the wind comes from 60 deg: the path is then 30 deg off it, a beat."""
    path = _mission(tmp_path, wind_from=0, gates=4)
    out, c = _demo(path, tmp_path / "out", "--wind-shift", "35,60")
    assert "gates passed      4/4" in out
    assert "wind: from the autopilot WIND message" in out
    toward = c["wind_toward_rad"]
    before, after = toward[0], toward[-1]
    assert np.degrees(abs(np.angle(np.exp(1j * (after - before))))) == pytest.approx(60, abs=1)
    shifted = np.flatnonzero(np.abs(toward - after) < 1e-3)[0]
    assert c["t_s"][shifted] > 20.0  # mid-run, after gate 1
    assert np.all(c["mode"][:shifted] == FOLLOW)  # the reach: the paper's law only
    assert np.any(c["mode"][shifted:] == BEAT)  # the beat, in the wind the autopilot reports


def test_demo_from_a_start_head_to_wind_gets_out_of_irons(tmp_path):
    path = _mission(tmp_path, wind_from=90, gates=2, heading=0)  # bow east, into the wind
    out, c = _demo(path, tmp_path / "out")
    assert "gates passed      2/2" in out
    first = next(x for x in out.splitlines() if "in irons at t = " in x)
    assert float(first.split("t = ")[1].split()[0]) < 1.0
    assert c["mode"][0] == RECOVER
    start = c["t_s"] < 15.0
    assert c["speed_mps"][start].min() < 0.0  # sternway, as the telemetry shows it
    assert np.any(c["mode"][start] == BEAT)  # and out of it, sailing


def test_demo_flies_the_missions_model_the_ardupilot_like_boat(tmp_path):
    path = _mission(tmp_path, wind_from=90, gates=3, heading=-60, model="ardupilot")
    out, c = _demo(path, tmp_path / "out")
    assert "ardupilot model" in out and "gates passed      3/3" in out
    assert np.any(c["mode"] == BEAT)
    # the SITL flew the ArduPilot-like boat: its time, not the realistic boat's (twice as long)
    mission = load_mission(path)
    sim = simulate(mission).summary().time_to_last_gate
    other = simulate(replace(mission, boat=replace(mission.boat, model="realistic")))
    assert other.summary().time_to_last_gate > 1.4 * sim
    assert _time_to_last_gate(out) == pytest.approx(sim, rel=0.15)
