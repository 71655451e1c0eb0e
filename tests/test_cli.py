"""The command line as a user runs it: sim with its outputs, plot, check, the batch."""

from __future__ import annotations

import subprocess
import sys

import numpy as np

from companion.records import read_record
from sitl.testing import ROOT
from tests.conftest import MISSIONS

PNG = b"\x89PNG\r\n\x1a\n"


def slalom(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "companion.cli", *args], capture_output=True,
                          text=True, timeout=120, cwd=ROOT)


def test_sim_prints_the_summary_and_writes_plot_and_csv(tmp_path):
    png, csv = tmp_path / "run.png", tmp_path / "run.csv"
    proc = slalom("sim", str(MISSIONS / "paper-slalom.yaml"), "--plot", str(png), "--csv",
                  str(csv))
    assert proc.returncode == 0, proc.stderr
    assert "gates passed      8/8" in proc.stdout
    assert "cross-track RMS" in proc.stdout and "time to last gate" in proc.stdout
    assert png.read_bytes()[:8] == PNG
    record = read_record(csv)
    t, gate = record.columns["t_s"], record.columns["next_gate"]
    assert np.all(np.diff(t) > 0) and gate[0] == 0 and gate[-1] == 8
    assert np.nanmax(np.abs(record.columns["rudder_rad"])) <= np.pi / 4 + 1e-9
    # and 'slalom plot' draws that record, finding the mission from its header
    out = tmp_path / "again.png"
    proc = slalom("plot", str(csv), "-o", str(out))
    assert proc.returncode == 0, proc.stderr
    assert out.read_bytes()[:8] == PNG


def test_sim_without_anticipation_misses_and_says_which(tmp_path):
    proc = slalom("sim", str(MISSIONS / "paper-slalom.yaml"), "--no-anticipation")
    assert proc.returncode == 1  # gates missed
    assert "classical (no anticipation)" in proc.stdout
    assert "(missed: 0)" in proc.stdout


def test_batch_of_boats(tmp_path):
    proc = slalom("sim", str(MISSIONS / "paper-slalom.yaml"), "--boats", "16")
    assert proc.returncode == 0, proc.stderr
    assert "batch: 16/16 boats passed every gate" in proc.stdout


def test_check_warns_of_the_no_go_zone(tmp_path):
    proc = slalom("check", str(MISSIONS / "paper-slalom.yaml"))
    assert proc.returncode == 0
    assert "45 deg off the wind" in proc.stdout and "no-go zone" in proc.stdout
    proc = slalom("check", str(MISSIONS / "realistic-slalom.yaml"))
    assert proc.returncode == 0 and "no-go" not in proc.stdout


def test_plot_refuses_a_file_that_is_not_a_record(tmp_path):
    bad = tmp_path / "x.csv"
    bad.write_text("a,b\n1,2\n")
    proc = slalom("plot", str(bad))
    assert proc.returncode == 2
    assert "not a slalom-companion record" in proc.stderr and "Traceback" not in proc.stderr


def test_bad_option_is_one_line(tmp_path):
    proc = slalom("sim", str(MISSIONS / "paper-slalom.yaml"), "--boats", "many")
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0
    assert "--boats: expected a whole number, got 'many'" in proc.stderr
