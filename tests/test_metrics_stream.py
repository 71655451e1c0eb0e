"""The live run's summary, computed as the run goes (:class:`RunMetrics`, constant memory),
equals :func:`summarize` on the same samples; and the running timing figures equal those
of the whole series (:class:`Running`)."""

from __future__ import annotations

import math
import statistics
import tracemalloc
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from companion.core.fields import LineField
from companion.core.gates import GateTracker
from companion.core.metrics import BATCH, RunMetrics, Running, summarize
from companion.mission import load_mission
from companion.sim.simulate import simulate, start_states

MISSIONS = Path(__file__).resolve().parents[1] / "missions"


def _streamed(field, gates: int, t, x1, x2, speed, next_gate) -> RunMetrics:
    metrics = RunMetrics(field, gates)
    for k in range(len(t)):
        metrics.add(float(t[k]), float(x1[k]), float(x2[k]), float(speed[k]),
                    int(next_gate[k]))
    return metrics


def _assert_same(got, want) -> None:
    assert got.gates_total == want.gates_total
    assert got.gates_passed == want.gates_passed
    assert got.gates_missed == want.gates_missed
    assert got.time_to_last_gate == want.time_to_last_gate
    # the distances worked out batch by batch (a path through gates starts its Newton from
    # each batch's own guesses) and summed batch by batch: rounding apart
    assert got.cross_track_max == pytest.approx(want.cross_track_max, rel=1e-10)
    assert got.cross_track_rms == pytest.approx(want.cross_track_rms, rel=1e-10)
    assert got.mean_speed == pytest.approx(want.mean_speed, rel=1e-12)
    assert got.duration == pytest.approx(want.duration, rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("name, boats", [("paper-slalom", 3), ("realistic-slalom", 2),
                                         ("buoys", 2), ("van-der-pol", 1)])
def test_streamed_summary_equals_summarize(name: str, boats: int) -> None:
    """Simulated runs, the first boat from the mission's start and the others jittered
    (some miss gates), their gates followed by a tracker as the live loop does: each boat's
    streamed summary is summarize's on the same samples and passes."""
    mission = load_mission(MISSIONS / f"{name}.yaml")
    traj = simulate(mission, start_states(mission, boats, 6.0))
    for boat in range(boats):
        x = traj.state[:, :, boat]
        nxt, pass_time = _tracked(mission.gates, traj.t, x[:, 0], x[:, 1])
        assert np.isfinite(pass_time).sum() == np.isfinite(traj.pass_time[boat]).sum()
        got = _streamed(mission.field, len(mission.gates), traj.t, x[:, 0], x[:, 1], x[:, 3],
                        nxt).summary()
        assert got is not None
        _assert_same(got, summarize(mission.field, traj.t, x[:, 0], x[:, 1], x[:, 3],
                                    pass_time))


def _tracked(gates, t, x1, x2) -> tuple[np.ndarray, np.ndarray]:
    """Per-sample next gate and the pass times, as the live loop's tracker gives them."""
    tracker = GateTracker(gates)
    nxt = np.zeros(len(t), dtype=int)
    for k in range(1, len(t)):
        tracker.update(x1[k - 1], x2[k - 1], x1[k], x2[k], float(t[k]))
        nxt[k] = tracker.next_of()
    return nxt, tracker.pass_time[0]


@pytest.mark.parametrize("cut", [5, BATCH - 1, BATCH, BATCH + 1, 700, None])
def test_streamed_summary_any_length(cut: int | None) -> None:
    """Runs cut short anywhere (before the first gate, at and around a batch's edge, with
    the last gate behind and after it): the same figures as summarize."""
    mission = load_mission(MISSIONS / "paper-slalom.yaml")
    traj = simulate(mission)
    x = traj.state[:cut, :, 0]
    t = traj.t[:cut]
    nxt, pass_time = _tracked(mission.gates, t, x[:, 0], x[:, 1])
    got = _streamed(mission.field, len(mission.gates), t, x[:, 0], x[:, 1], x[:, 3], nxt)
    want = summarize(mission.field, t, x[:, 0], x[:, 1], x[:, 3], pass_time)
    _assert_same(got.summary(), want)


def test_a_skipped_gate_is_missed_and_no_gate_means_the_whole_run() -> None:
    """A jump of the next gate from 0 to 2 passes gate 1 and misses gate 0; with no gate
    passed the cross-track is over every sample."""
    mission = load_mission(MISSIONS / "paper-slalom.yaml")
    field, n = mission.field, len(mission.gates)
    t = np.arange(10.0)
    x1, x2, speed = t * 3.0, np.full(10, 2.0), np.full(10, 1.5)
    skip = np.array([0, 0, 0, 2, 2, 2, 2, 2, 2, 2])
    got = _streamed(field, n, t, x1, x2, speed, skip).summary()
    pass_time = np.full(n, np.nan)
    pass_time[1] = 3.0
    _assert_same(got, summarize(field, t, x1, x2, speed, pass_time))
    assert got.gates_passed == (1,) and got.gates_missed[:2] == (0, 2)
    none = _streamed(field, n, t, x1, x2, speed, np.zeros(10, dtype=int)).summary()
    _assert_same(none, summarize(field, t, x1, x2, speed, np.full(n, np.nan)))


def test_no_sample_no_summary() -> None:
    mission = load_mission(MISSIONS / "paper-slalom.yaml")
    assert RunMetrics(mission.field, len(mission.gates)).summary() is None


def test_memory_does_not_grow_with_the_samples() -> None:
    """What the metrics hold after 20,000 samples is what they held after 2,000: nothing
    per sample is kept."""
    mission = load_mission(MISSIONS / "paper-slalom.yaml")
    mission = replace(mission)
    metrics = RunMetrics(mission.field, len(mission.gates))
    timing = Running()

    def feed(k0: int, k1: int) -> None:
        for k in range(k0, k1):
            metrics.add(k * 0.1, k * 0.3, math.sin(k * 0.03), 3.0, min(k // 300, 8))
            timing.add(0.1 + 1e-4 * math.sin(k))

    tracemalloc.start()
    try:
        feed(0, 2000)
        held = tracemalloc.get_traced_memory()[0]
        feed(2000, 20000)
        grown = tracemalloc.get_traced_memory()[0] - held
    finally:
        tracemalloc.stop()
    assert grown < 8_000, f"{grown} bytes more after 18,000 samples"
    assert metrics.summary() is not None and timing.n == 20000


@pytest.mark.parametrize("values", [[0.1], [0.1, 0.12], [0.02 + 1e-3 * math.sin(k) ** 3
                                                         for k in range(5000)]])
def test_running_equals_the_whole_series(values: list[float]) -> None:
    r = Running()
    for v in values:
        r.add(v)
    mean = statistics.mean(values)
    assert r.n == len(values)
    assert r.mean == pytest.approx(mean, rel=1e-12)
    assert r.pstdev == pytest.approx(statistics.pstdev(values), rel=1e-9, abs=1e-15)
    assert (r.lo, r.hi) == (min(values), max(values))
    assert r.max_deviation == pytest.approx(max(abs(v - mean) for v in values), rel=1e-9)


def test_two_gates_passed_in_one_move_both_count_and_a_jumped_one_is_missed():
    """The live loop hands on its tracker's events: two gates close together, passed in one
    cycle, are both passed; a gate the tracker looked past (a race course's lookahead) is
    missed. Without the events, a jump of two counts only the gate before the new count."""
    line = LineField((0.0, 0.0), (100.0, 0.0))
    told, guessed = RunMetrics(line, 3), RunMetrics(line, 3)
    for metrics, passes in ((told, (0, 1)), (guessed, None)):
        metrics.add(0.0, 0.0, 0.0, 3.0, 0)
        metrics.add(0.1, 0.3, 0.0, 3.0, 2, passes)
        metrics.add(0.2, 0.6, 0.0, 3.0, 3, None if passes is None else (2,))
    assert told.summary().gates_passed == (0, 1, 2) and told.summary().gates_missed == ()
    assert guessed.summary().gates_missed == (0,)
    looked_past = RunMetrics(line, 3)
    looked_past.add(0.0, 0.0, 0.0, 3.0, 0)
    looked_past.add(0.1, 0.3, 0.0, 3.0, 2, (1,))
    summary = looked_past.summary()
    assert summary.gates_passed == (1,) and summary.gates_missed == (0, 2)
    assert summary.time_to_last_gate is None
