"""Gate passing: segment crossing, direction, order, and fast boats."""

import math

import numpy as np
import pytest

from companion.core.fields import SineSlalomField
from companion.core.gates import Gate, GateTracker, crosses, sine_gates

GATE = Gate(center=(10.0, 0.0), width=4.0, direction=0.0)  # passed going +x1


def test_crossing_forward_inside_the_gate():
    assert crosses(GATE, 9.5, 1.0, 10.5, 1.2)


def test_no_crossing_outside_the_ends_or_backward_or_short():
    assert not crosses(GATE, 9.5, 2.5, 10.5, 2.5)  # beside the gate
    assert not crosses(GATE, 10.5, 0.0, 9.5, 0.0)  # backward
    assert not crosses(GATE, 8.0, 0.0, 9.9, 0.0)  # not yet there


def test_a_fast_boat_cannot_skip_a_gate_between_samples():
    assert crosses(GATE, -100.0, 0.0, 300.0, 0.5)


def test_diagonal_move_is_judged_where_it_meets_the_line():
    assert crosses(GATE, 9.0, -3.0, 11.0, 3.0)  # meets the line at x2 = 0
    assert not crosses(GATE, 9.0, 1.0, 11.0, 5.0)  # meets it at x2 = 3, past the end


def test_vectorised_crossing_matches_scalar():
    rng = np.random.default_rng(5)
    a1, b1 = rng.uniform(5, 10, 500), rng.uniform(10, 15, 500)
    a2, b2 = rng.uniform(-5, 5, (2, 500))
    batch = crosses(GATE, a1, a2, b1, b2)
    assert batch.any() and not batch.all()
    for i in range(500):
        assert bool(crosses(GATE, a1[i], a2[i], b1[i], b2[i])) == bool(batch[i])


def test_tracker_in_order_counts_skipped_gates_as_missed():
    gates = (GATE, Gate((20.0, 0.0), 4.0, 0.0), Gate((30.0, 0.0), 4.0, 0.0))
    tr = GateTracker(gates)
    tr.update(9.0, 0.0, 11.0, 0.0, 1.0)
    tr.update(19.0, 10.0, 21.0, 10.0, 2.0)  # around gate 1
    tr.update(29.0, 0.0, 31.0, 0.0, 3.0)
    assert tr.passed[0].tolist() == [True, False, True]
    assert tr.done[0]
    assert tr.pass_time[0, 2] == 3.0


def test_one_move_through_two_gates_passes_both():
    gates = (GATE, Gate((12.0, 0.0), 4.0, 0.0))
    tr = GateTracker(gates)
    events = tr.update(9.0, 0.0, 13.0, 0.0, 1.0)
    assert events == [(0, 0), (0, 1)]


def test_batch_tracker_matches_one_boat_trackers():
    gates = (GATE, Gate((20.0, 0.0), 4.0, 0.0))
    rng = np.random.default_rng(6)
    steps = np.stack([rng.uniform(-0.5, 1.5, (60, 8)), rng.uniform(-0.25, 0.25, (60, 8))], 1)
    path = np.cumsum(steps, axis=0) + np.array([[[0.0], [-1.0]]])  # along x, wandering in y
    batch = GateTracker(gates, n=8)
    ones = [GateTracker(gates) for _ in range(8)]
    for k in range(1, 60):
        batch.update(path[k - 1, 0], path[k - 1, 1], path[k, 0], path[k, 1], float(k))
        for i, tr in enumerate(ones):
            tr.update(*(float(v) for v in (path[k - 1, 0, i], path[k - 1, 1, i], path[k, 0, i],
                                            path[k, 1, i])), float(k))
    for i, tr in enumerate(ones):
        assert np.array_equal(tr.pass_time[0], batch.pass_time[i], equal_nan=True)
        assert tr.next_of() == batch.next_of(i) == int(batch.next_gate[i])
        assert tr.done_of() == batch.done_of(i) == bool(batch.done[i])
    assert len({batch.next_of(i) for i in range(8)}) > 1, "every boat fared alike"


def test_the_scalar_view_follows_the_arrays_gate_by_gate():
    gates = (GATE, Gate((20.0, 0.0), 4.0, 0.0))
    tr = GateTracker(gates)
    seen = [(tr.next_of(), tr.done_of())]
    tr.update(9.0, 0.0, 11.0, 0.0, 1.0)
    seen.append((tr.next_of(), tr.done_of()))
    tr.update(19.0, 0.0, 21.0, 0.0, 2.0)
    seen.append((tr.next_of(), tr.done_of()))
    assert seen == [(0, False), (1, False), (2, True)]
    assert type(tr.next_of()) is int and tr.next_of() == int(tr.next_gate[0])


@pytest.mark.parametrize("direction", [1, -1])
def test_sine_gates_stand_on_the_extrema_across_the_path(direction):
    f = SineSlalomField(10.0, 10.0, 0.1, direction=direction)
    gates = sine_gates(f, "extrema", 3.0, 4, 0.0)
    xs = [g.center[0] for g in gates]
    assert np.all(np.diff(xs) * direction > 0)  # in sailing order
    for g in gates:
        assert abs(g.center[1]) == pytest.approx(10.0)
        assert math.cos(g.direction) == pytest.approx(direction)  # tangent is flat at a crest
        assert float(f.cross_track(*g.center)) == pytest.approx(0.0, abs=1e-9)
