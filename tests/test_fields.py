"""Each field's Jacobian against finite differences, and one boat against a batch."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.core.fields import LineField, SineSlalomField, VanDerPolField

FIELDS = [
    SineSlalomField(amplitude=10.0, wavelength=10.0, gain=0.1),
    SineSlalomField(amplitude=4.0, wavelength=7.0, gain=0.3, direction=-1),
    LineField((0.0, 0.0), (10.0, 0.0)),
    LineField((-3.0, 2.0), (5.0, 9.0)),
    VanDerPolField(mu=0.01),
]
coord = st.floats(min_value=-40.0, max_value=40.0, allow_nan=False)


def _fd_jacobian(field, p1, p2, h=1e-6):
    rows = []
    for i in range(2):
        cols = []
        for j in range(2):
            dp = np.array([h if j == 0 else 0.0, h if j == 1 else 0.0])
            plus = field.value(p1 + dp[0], p2 + dp[1])[i]
            minus = field.value(p1 - dp[0], p2 - dp[1])[i]
            cols.append((plus - minus) / (2 * h))
        rows.append(cols)
    return np.array(rows, dtype=float)


@pytest.mark.parametrize("field", FIELDS, ids=lambda f: type(f).__name__)
@settings(max_examples=60, deadline=None)
@given(p1=coord, p2=coord)
def test_jacobian_matches_finite_differences(field, p1, p2):
    jac = np.array(field.jacobian(p1, p2), dtype=float)
    assert jac == pytest.approx(_fd_jacobian(field, p1, p2), abs=1e-5, rel=1e-5)


@pytest.mark.parametrize("field", FIELDS, ids=lambda f: type(f).__name__)
def test_batch_equals_one_boat_at_a_time(field):
    rng = np.random.default_rng(1)
    p1, p2 = rng.uniform(-30, 30, 50), rng.uniform(-30, 30, 50)
    a, b = field.value(p1, p2)
    jac = field.jacobian(p1, p2)
    for i in range(50):
        assert (a[i], b[i]) == pytest.approx(field.value(float(p1[i]), float(p2[i])))
        one = field.jacobian(float(p1[i]), float(p2[i]))
        assert np.array(one, float) == pytest.approx(np.array(jac, float)[:, :, i])


def test_sine_field_points_along_the_path_on_it_and_back_to_it_off_it():
    f = SineSlalomField(amplitude=10.0, wavelength=10.0, gain=0.1)
    x1 = np.linspace(-50, 50, 101)
    a, b = f.value(x1, f.path_x2(x1))
    assert b / a == pytest.approx(np.cos(x1 / 10.0))  # the path's slope
    _, b_above = f.value(x1, f.path_x2(x1) + 1.0)
    assert np.all(b_above < b)  # above the path the field turns down toward it


def test_sine_cross_track_is_the_true_distance():
    f = SineSlalomField(amplitude=10.0, wavelength=10.0, gain=0.1)
    s = np.linspace(0, 200, 200_001)  # 1 mm apart: brute force to within a millimetre
    curve = np.stack([s, f.path_x2(s)], -1)
    rng = np.random.default_rng(2)
    pts = np.stack([rng.uniform(20, 180, 60), rng.uniform(-14, 14, 60)], -1)
    brute = np.array([np.min(np.linalg.norm(curve - p, axis=-1)) for p in pts])
    got = f.cross_track(pts[:, 0], pts[:, 1])
    assert got == pytest.approx(brute, abs=2e-3)
    # at the crest the vertical offset and the distance agree, on the slope they do not
    assert float(f.cross_track(0.0, 1.0)) < 1.0 / np.sqrt(2) + 1e-3


def test_van_der_pol_cycle_is_a_closed_orbit_of_the_field():
    f = VanDerPolField()
    cycle = f.limit_cycle()
    a, b = f.value(cycle[:, 0], cycle[:, 1])
    tangent = np.roll(cycle, -1, axis=0) - np.roll(cycle, 1, axis=0)
    cos = (a * tangent[:, 0] + b * tangent[:, 1]) / (np.hypot(a, b) * np.hypot(*tangent.T))
    assert np.min(cos) > 0.999  # the polyline runs along the field everywhere
    assert np.max(np.abs(cycle[:, 0])) == pytest.approx(20.1, abs=0.2)  # ~2/sqrt(mu)
