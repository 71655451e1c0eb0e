"""Properties of the one place where conventions meet (companion/frames.py), over every compass
bearing of +x1: the mission frame (CCW from +x1), compass/NED (clockwise from north) and wind
FROM vs TOWARD."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from companion.core.frames import (
    apparent_wind_angle_deg,
    compass_deg,
    compass_to_heading,
    heading_rate_to_yaw_rate,
    heading_to_compass,
    mission_to_ned,
    ned_direction,
    ned_to_mission,
    velocity_to_ned,
    wind_from_to_toward,
    wind_toward_to_from,
    wrap_pi,
)

TOL = 1e-9

bearings = st.floats(0.0, 360.0)  # x1_bearing_deg
angles = st.floats(-4 * math.pi, 4 * math.pi)  # radians, either convention, unwrapped
compass_degs = st.floats(-720.0, 720.0)
metres = st.floats(-1e4, 1e4)


def same_angle(a: float, b: float) -> bool:
    """Equal as directions (radians, modulo 2 pi)."""
    return abs(float(wrap_pi(float(a) - float(b)))) < TOL


def same_deg(a: float, b: float) -> bool:
    """Equal as directions (degrees, modulo 360)."""
    return abs((float(a) - float(b) + 180.0) % 360.0 - 180.0) < TOL * 180.0 / math.pi


@given(bearings, angles)
def test_a_metre_along_a_compass_yaw_lands_along_its_mission_heading(bearing, yaw):
    north, east = math.cos(yaw), math.sin(yaw)  # 1 m toward compass yaw
    dx1, dx2 = ned_to_mission(north, east, bearing)
    assert math.hypot(dx1, dx2) == pytest.approx(1.0)
    assert same_angle(math.atan2(dx2, dx1), compass_to_heading(yaw, bearing))


@given(bearings)
def test_plus_x1_is_at_its_bearing_and_x2_ninety_degrees_counter_clockwise(bearing):
    n1, e1 = mission_to_ned(1.0, 0.0, bearing)
    n2, e2 = mission_to_ned(0.0, 1.0, bearing)
    assert same_deg(compass_deg(ned_direction(n1, e1)), bearing)
    assert same_deg(compass_deg(ned_direction(n2, e2)), bearing - 90.0)


@given(bearings, metres, metres)
def test_ned_and_mission_round_trip(bearing, a, b):
    assert mission_to_ned(*ned_to_mission(a, b, bearing), bearing) == pytest.approx(
        (a, b), abs=1e-9
    )
    assert ned_to_mission(*mission_to_ned(a, b, bearing), bearing) == pytest.approx(
        (a, b), abs=1e-9
    )


@given(bearings, compass_degs)
def test_wind_from_and_toward_round_trip(bearing, from_deg):
    toward = wind_from_to_toward(from_deg, bearing)
    back = wind_toward_to_from(toward, bearing)
    assert 0.0 <= back < 360.0
    assert same_deg(back, from_deg)
    assert same_angle(wind_from_to_toward(back, bearing), toward)


@given(bearings, compass_degs)
def test_the_wind_blows_toward_the_opposite_of_where_it_comes_from(bearing, from_deg):
    toward_compass = heading_to_compass(wind_from_to_toward(from_deg, bearing), bearing)
    assert same_deg(math.degrees(toward_compass), from_deg + 180.0)


@given(bearings, angles)
def test_heading_to_compass_inverts_compass_to_heading(bearing, yaw):
    heading = compass_to_heading(yaw, bearing)
    assert -math.pi <= heading < math.pi
    back = heading_to_compass(heading, bearing)
    assert 0.0 <= back <= 2 * math.pi
    assert same_angle(back, yaw)
    assert same_angle(compass_to_heading(heading_to_compass(yaw, bearing), bearing), yaw)


@given(bearings, angles, st.floats(0.0, 20.0))
def test_velocity_points_along_the_compass_yaw_of_its_heading(bearing, heading, speed):
    vn, ve = velocity_to_ned(speed, heading, bearing)
    assert math.hypot(vn, ve) == pytest.approx(speed)
    if speed > 1e-6:
        assert same_angle(ned_direction(vn, ve), heading_to_compass(heading, bearing))


@given(bearings, angles, st.floats(-2.0, 2.0))
def test_yaw_rate_is_the_heading_rate_seen_clockwise(bearing, heading, rate):
    dt = 1e-3
    yaw0 = heading_to_compass(heading, bearing)
    yaw1 = heading_to_compass(heading + rate * dt, bearing)
    assert abs(float(wrap_pi(yaw1 - yaw0)) - heading_rate_to_yaw_rate(rate) * dt) < 1e-9


@given(angles)
def test_compass_deg_is_degrees_in_0_360(yaw):
    deg = compass_deg(yaw)
    assert 0.0 <= deg <= 360.0
    assert same_deg(deg, math.degrees(yaw))


@given(bearings, angles, angles, st.floats(0.1, 20.0))
def test_apparent_wind_angle_is_the_from_direction_off_the_bow_in_any_frame(
    bearing, heading, toward, speed
):
    """Air over the boat blowing TOWARD ``toward`` (mission) comes FROM the compass direction
    opposite; the vane reads that minus the boat's compass yaw, whatever the bearing of x1."""
    a1, a2 = speed * math.cos(toward), speed * math.sin(toward)
    angle = apparent_wind_angle_deg(a1, a2, heading)
    assert -180.0 <= angle < 180.0
    an, ae = mission_to_ned(a1, a2, bearing)
    from_compass = compass_deg(ned_direction(-an, -ae))
    assert same_deg(angle, from_compass - compass_deg(heading_to_compass(heading, bearing)))


def test_apparent_wind_on_the_nose_and_over_starboard():
    assert apparent_wind_angle_deg(-3.0, 0.0, 0.0) == 0.0  # heading +x1, air toward -x1
    assert apparent_wind_angle_deg(0.0, 3.0, 0.0) == 90.0  # from -x2: the starboard side
    assert apparent_wind_angle_deg(0.0, -3.0, 0.0) == -90.0  # from +x2: port
    assert apparent_wind_angle_deg(3.0, 0.0, 0.0) == -180.0  # dead astern, in [-180, 180)
