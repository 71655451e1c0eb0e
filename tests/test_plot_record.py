"""A run's picture drawn from its record file, read a row at a time (companion.app.plot):
the same columns as :func:`read_record` reads, thinned evenly for a long record with every
change of the guidance's mode or tack kept, and the PNG written."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from companion.app.plot import plot_record, read_track
from companion.app.records import read_record, write_record
from companion.mission import load_mission

MISSIONS = Path(__file__).resolve().parents[1] / "missions"


def _rows(n: int, tacking: bool = True):
    """A record's rows: a boat along x1, beating (mode 1) on alternate tacks in stretches,
    and a stale row (no position) every 50."""
    for k in range(n):
        stale = k % 50 == 49
        yield {"t_s": 0.1 * k, "x1_m": math.nan if stale else 0.5 * k,
               "x2_m": math.nan if stale else math.sin(0.01 * k),
               "cross_track_m": math.nan if stale else abs(math.sin(0.01 * k)) * 0.1,
               "next_gate": k // 400, "stale": 1 if stale else 0,
               "mode": (1 if (k // 130) % 2 else 0) if tacking else None,
               "tack": ((k // 37) % 2) * 2 - 1 if tacking else None}


def test_read_track_equals_read_record(tmp_path: Path) -> None:
    path = tmp_path / "run.csv"
    write_record(path, "missions/paper-slalom.yaml", _rows(1000))
    track, record = read_track(path), read_record(path)
    assert track.mission_path == record.mission_path == "missions/paper-slalom.yaml"
    for got, name in ((track.t, "t_s"), (track.x1, "x1_m"), (track.x2, "x2_m"),
                      (track.mode, "mode"), (track.tack, "tack"),
                      (track.cross_track, "cross_track_m")):
        np.testing.assert_array_equal(got, record.columns[name])


def test_a_long_record_is_thinned_keeping_every_turn(tmp_path: Path) -> None:
    path = tmp_path / "run.csv"
    write_record(path, "m.yaml", _rows(5000))
    full, thin = read_track(path), read_track(path, max_points=500)
    changes = int(np.count_nonzero((np.diff(full.mode) != 0) | (np.diff(full.tack) != 0)))
    assert len(thin.t) <= 500 + changes + 1
    assert len(thin.t) < len(full.t) // 4
    # every change of mode or tack is still there, at its own time
    def turns(tr):
        at = np.flatnonzero((np.diff(tr.mode) != 0) | (np.diff(tr.tack) != 0)) + 1
        return set(np.round(tr.t[at], 6))
    assert turns(full) <= turns(thin)
    assert np.all(np.diff(thin.t) > 0)
    write_record(path, "m.yaml", _rows(5000, tacking=False))  # blank mode and tack
    assert len(read_track(path, max_points=500).t) <= 501


def test_plot_record_writes_the_picture(tmp_path: Path) -> None:
    mission = load_mission(MISSIONS / "paper-slalom.yaml")
    path, png = tmp_path / "run.csv", tmp_path / "run.png"
    write_record(path, str(MISSIONS / "paper-slalom.yaml"), _rows(800, tacking=False))
    plot_record(mission, path, png, title="from the record")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("text, why", [("x,y\n1,2\n", "not a slalom-companion record"),
                                       ("# slalom-companion record; mission: m.yaml\n"
                                        "t_s,x1_m\n1,2\n", "missing columns x2_m"),
                                       ("# slalom-companion record; mission: m.yaml\n"
                                        "t_s,x1_m,x2_m\n1,2,zz\n", "x2_m: not a number"),
                                       ("# slalom-companion record; mission: m.yaml\n"
                                        "t_s,x1_m,x2_m\n", "no samples")])
def test_a_bad_record_is_refused_in_one_line(tmp_path: Path, text: str, why: str) -> None:
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(ValueError, match=why) as err:
        read_track(path)
    assert "\n" not in str(err.value) and str(path) in str(err.value)
