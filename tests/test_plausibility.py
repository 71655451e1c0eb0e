"""The sample guard: every true sample of a sailed track passes, each corrupted one is refused,
and a refusal never moves the reference."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from companion.core.geo import DEFAULT_ORIGIN, LocalFrame
from companion.link.plausibility import (
    AttitudeFix,
    Bounds,
    PositionFix,
    SampleGuard,
    attitude_fault,
    position_fault,
)

FRAME = LocalFrame(DEFAULT_ORIGIN)
BOUNDS = Bounds(max_speed=4.0, max_turn_rate=1.5)


def _track(speed: float, turn: float, period: float, n: int):
    """Samples of a boat sailing at ``speed`` and turning at ``turn`` (rad/s, clockwise)."""
    x1 = x2 = 0.0
    yaw = 0.3
    for i in range(n):
        lat, lon = FRAME.to_geodetic(x1, x2)
        t = 5.0 + i * period
        vn, ve = speed * math.cos(yaw), speed * math.sin(yaw)
        yield PositionFix(t, lat, lon, vn, ve), AttitudeFix(t, yaw % (2 * math.pi), turn)
        x2 += vn * period  # the default frame: x1 east, x2 north
        x1 += ve * period
        yaw += turn * period


@settings(max_examples=60, deadline=None)
@given(speed=st.floats(0.0, 4.0), turn=st.floats(-1.5, 1.5),
       period=st.sampled_from([0.02, 0.1, 1.0]))
def test_a_sailed_track_is_believed(speed, turn, period):
    guard = SampleGuard(BOUNDS)
    for pos, att in _track(speed, turn, period, 40):
        assert guard.accept_position(pos) is None
        assert guard.accept_attitude(att) is None
    assert guard.rejected == 0


CORRUPTIONS = {
    "nan latitude": lambda p, a: (PositionFix(p.boot_time, math.nan, p.longitude_deg), None),
    "null island": lambda p, a: (PositionFix(p.boot_time, 0.0, 0.0), None),
    "1 km north": lambda p, a: (PositionFix(p.boot_time, p.latitude_deg + 0.009,
                                            p.longitude_deg), None),
    "time back": lambda p, a: (PositionFix(p.boot_time - 2.0, p.latitude_deg, p.longitude_deg),
                               None),
    "nan yaw": lambda p, a: (None, AttitudeFix(a.boot_time, math.nan)),
    "yaw flipped": lambda p, a: (None, AttitudeFix(a.boot_time, (a.yaw_ned + math.pi)
                                                   % (2 * math.pi))),
    "yaw time back": lambda p, a: (None, AttitudeFix(a.boot_time - 2.0, a.yaw_ned)),
}


@settings(max_examples=40, deadline=None)
@given(kind=st.sampled_from(sorted(CORRUPTIONS)), at=st.integers(1, 30),
       length=st.integers(1, 10))
def test_corrupted_samples_are_refused_and_the_track_resumes(kind, at, length):
    guard = SampleGuard(BOUNDS)
    refused = 0
    for i, (pos, att) in enumerate(_track(3.0, 0.2, 0.1, 40)):
        if at <= i < at + length:
            bad_pos, bad_att = CORRUPTIONS[kind](pos, att)
            if bad_pos is not None:
                before = guard.position
                assert guard.accept_position(bad_pos) is not None
                assert guard.position is before
            if bad_att is not None:
                before = guard.attitude
                assert guard.accept_attitude(bad_att) is not None
                assert guard.attitude is before
            refused += 1
            continue
        assert guard.accept_position(pos) is None, (kind, i)
        assert guard.accept_attitude(att) is None, (kind, i)
    assert guard.rejected == refused > 0


def test_each_rule_says_what_it_saw():
    good = PositionFix(10.0, 48.39, -4.486)
    assert "NaN" in position_fault(None, PositionFix(10.0, math.inf, -4.486), BOUNDS)
    assert "out of range" in position_fault(None, PositionFix(10.0, 91.0, 0.0), BOUNDS)
    assert "speed" in position_fault(None, PositionFix(10.0, 48.39, -4.486, 30.0, 0.0), BOUNDS)
    slack = position_fault(good, PositionFix(10.0, 48.39004, -4.486), BOUNDS)
    assert slack is None  # 4.4 m at once: GPS noise, within the slack
    assert "jumped" in position_fault(good, PositionFix(10.0, 48.3901, -4.486), BOUNDS)
    north = AttitudeFix(1.0, 0.05)
    assert attitude_fault(north, AttitudeFix(1.1, 2 * math.pi - 0.05), BOUNDS) is None  # wraps
    assert "heading jumped" in attitude_fault(north, AttitudeFix(1.1, 1.0), BOUNDS)
