"""WGS84 <-> mission frame: the per-cycle conversion agrees with pymap3d, and round-trips."""

from __future__ import annotations

import pymap3d
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.core.frames import ned_to_mission
from companion.core.geo import LocalFrame, Origin


@settings(max_examples=200, deadline=None)
@given(lat0=st.floats(-80, 80), lon0=st.floats(-180, 180), bearing=st.floats(0, 360),
       dlat=st.floats(-0.05, 0.05), dlon=st.floats(-0.05, 0.05))
def test_to_local_is_pymap3d(lat0, lon0, bearing, dlat, dlon):
    frame = LocalFrame(Origin(lat0, lon0, bearing))
    lat, lon = lat0 + dlat, lon0 + dlon
    east, north, _ = pymap3d.geodetic2enu(lat, lon, 0.0, lat0, lon0, 0.0)
    want = ned_to_mission(north, east, bearing)
    got = frame.to_local(lat, lon)
    assert abs(got[0] - want[0]) < 1e-4 and abs(got[1] - want[1]) < 1e-4  # [m], within 5 km


@settings(max_examples=100, deadline=None)
@given(lat0=st.floats(-80, 80), lon0=st.floats(-180, 180), bearing=st.floats(0, 360),
       x1=st.floats(-500, 500), x2=st.floats(-500, 500))
def test_round_trip(lat0, lon0, bearing, x1, x2):
    frame = LocalFrame(Origin(lat0, lon0, bearing))
    back = frame.to_local(*frame.to_geodetic(x1, x2))
    # to_geodetic lays the tangent plane's point on the ellipsoid (it sits d^2/2R above it)
    assert abs(back[0] - x1) < 1e-4 and abs(back[1] - x2) < 1e-4


def test_axes():
    """+x1 along the origin's bearing, +x2 ninety degrees counter-clockwise of it."""
    frame = LocalFrame(Origin(48.39, -4.486, 90.0))  # +x1 east, +x2 north
    x1, x2 = frame.to_local(48.39 + 1e-4, -4.486)  # about 11 m north
    assert abs(x1) < 1e-3 and 11.0 < x2 < 11.2
