"""The fence's geometry (companion.core.fence): clearance, area, validity, the zone grown by a
margin, a course's closest approach; floats and arrays alike."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from companion.core.fence import Fence, Zone, polyline_clearance, segments_cross

SQUARE = [(0.0, 0.0), (100.0, 0.0), (100.0, 60.0), (0.0, 60.0)]


def test_clearance_is_the_signed_distance_to_the_line_on_the_allowed_side():
    pond = Zone.polygon(SQUARE, inclusion=True)
    rock = Zone.polygon([(40.0, 20.0), (60.0, 20.0), (50.0, 40.0)], inclusion=False)
    assert pond.clearance(10.0, 30.0) == pytest.approx(10.0)  # 10 m in from the west side
    assert pond.clearance(-4.0, 30.0) == pytest.approx(-4.0)
    assert pond.clearance(110.0, 70.0) == pytest.approx(-math.hypot(10.0, 10.0))
    assert rock.clearance(50.0, 10.0) == pytest.approx(10.0)  # below its base
    assert rock.clearance(50.0, 25.0) < 0.0  # inside the rock
    fence = Fence((pond, rock))
    assert fence.allows(20.0, 30.0) and not fence.allows(50.0, 25.0)
    assert not fence.allows(-1.0, 30.0)
    nearest = fence.nearest(50.0, 15.0)
    assert nearest is not None and nearest[0] is rock


def test_a_batch_of_positions_gives_what_each_alone_gives():
    zones = [Zone.polygon(SQUARE, True), Zone.circle((30.0, 30.0), 12.0, False),
             Zone.polygon([(0.0, 0.0), (50.0, 80.0), (100.0, 0.0), (50.0, 30.0)], True)]
    rng = np.random.default_rng(1)
    x1, x2 = rng.uniform(-20, 120, 200), rng.uniform(-20, 90, 200)
    for zone in zones:
        batch = zone.clearance(x1, x2)
        one = [zone.clearance(float(a), float(b)) for a, b in zip(x1, x2, strict=True)]
        assert np.allclose(batch, one)
    fence = Fence(tuple(zones))
    assert np.array_equal(fence.allows(x1, x2), np.array(
        [fence.allows(float(a), float(b)) for a, b in zip(x1, x2, strict=True)]))


def test_area_by_the_shoelace_formula_either_way_round():
    assert Zone.polygon(SQUARE, True).area == pytest.approx(6000.0)
    assert Zone.polygon(SQUARE[::-1], False).area == pytest.approx(6000.0)
    assert Zone.circle((0.0, 0.0), 10.0, True).area == pytest.approx(100.0 * math.pi)


def test_a_polygon_of_fewer_than_3_vertices_or_crossing_itself_is_no_fence():
    assert "at least 3 vertices, got 2" in Zone.polygon(SQUARE[:2], True).problem()
    bow_tie = Zone.polygon([(0.0, 0.0), (10.0, 10.0), (10.0, 0.0), (0.0, 10.0)], True)
    assert bow_tie.self_crossing() == (0, 2)
    assert "crosses itself" in bow_tie.problem()
    assert "no area" in Zone.polygon([(0, 0), (1, 1), (2, 2)], True).problem()
    assert "radius > 0" in Zone.circle((0.0, 0.0), 0.0, False).problem()
    assert Zone.polygon(SQUARE, True).problem() is None
    closed = Zone.polygon([*SQUARE, SQUARE[0]], True)  # the ring closed on its first vertex
    assert closed.problem() is None and closed.vertices == tuple(SQUARE)
    # a concave polygon (an L) is a fence: its sides touch only their neighbours
    ell = Zone.polygon([(0, 0), (20, 0), (20, 5), (5, 5), (5, 20), (0, 20)], True)
    assert ell.problem() is None and ell.area == pytest.approx(175.0)


@given(st.floats(0.5, 20.0), st.floats(-5.0, 105.0), st.floats(-5.0, 65.0))
def test_grown_by_a_margin_every_side_is_that_margin_further_out(margin, x1, x2):
    """Offset as AP_OADijkstra moves a fence's vertices out by its margin: a point's clearance
    from the grown exclusion zone is its clearance from the zone less the margin, for a convex
    zone wherever the point is nearest a side (not a corner)."""
    square = Zone.polygon(SQUARE, inclusion=False)
    grown = square.kept_clear(margin)
    assert grown.area == pytest.approx((100 + 2 * margin) * (60 + 2 * margin))
    if 0.0 <= x1 <= 100.0 or 0.0 <= x2 <= 60.0:  # nearest a side, not a corner
        assert grown.clearance(x1, x2) == pytest.approx(square.clearance(x1, x2) - margin,
                                                        abs=1e-9)
    shrunk = Zone.polygon(SQUARE, inclusion=True).kept_clear(margin)  # inclusion: inward
    assert shrunk.area == pytest.approx((100 - 2 * margin) * (60 - 2 * margin))


def test_a_triangle_grown_keeps_each_vertex_margin_from_both_its_sides():
    tri = Zone.polygon([(0.0, 0.0), (30.0, 0.0), (10.0, 25.0)], inclusion=False)
    grown = tri.kept_clear(3.0)
    for (a, b), vertex in zip(tri.edges, grown.vertices[1:] + grown.vertices[:1], strict=True):
        # the grown vertex after side ab's end lies 3 m off the line through a and b
        d1, d2 = b[0] - a[0], b[1] - a[1]
        off = abs((vertex[0] - a[0]) * d2 - (vertex[1] - a[1]) * d1) / math.hypot(d1, d2)
        assert off == pytest.approx(3.0)
    assert Zone.circle((0.0, 0.0), 5.0, False).kept_clear(2.0).radius == 7.0
    assert Zone.circle((0.0, 0.0), 50.0, True).kept_clear(2.0).radius == 48.0


def test_the_course_s_closest_approach_to_each_zone():
    pond = Zone.polygon(SQUARE, True)
    moored = Zone.circle((50.0, 30.0), 5.0, False)
    along = [(10.0, 20.0), (50.0, 20.0), (90.0, 20.0)]
    assert polyline_clearance(pond, along) == pytest.approx(10.0)
    assert polyline_clearance(moored, along) == pytest.approx(5.0)
    through = [(10.0, 30.0), (90.0, 30.0)]  # straight through the moored boat
    assert polyline_clearance(moored, through) == pytest.approx(-5.0)
    out = [(10.0, 30.0), (130.0, 30.0)]  # leaves the pond by 30 m
    assert polyline_clearance(pond, out) == pytest.approx(-30.0)
    rock = Zone.polygon([(40.0, 25.0), (60.0, 25.0), (50.0, 35.0)], False)
    assert polyline_clearance(rock, [(10.0, 30.0), (90.0, 30.0)]) == 0.0  # crosses between points
    assert Fence((pond, moored)).course_clearance(along) == pytest.approx([10.0, 5.0])


def test_segments_cross_and_touch():
    assert segments_cross((0, 0), (10, 10), (0, 10), (10, 0))
    assert segments_cross((0, 0), (10, 0), (10, 0), (10, 5))  # touching at an end
    assert not segments_cross((0, 0), (10, 0), (0, 1), (10, 1))
    assert segments_cross((0, 0), (10, 0), (5, 0), (15, 0))  # overlapping along a part
