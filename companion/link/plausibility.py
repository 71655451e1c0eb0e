"""Plausibility of telemetry samples, before any of them is used.

A sample is judged against the last one that was accepted: a position may not move further
than the boat could have sailed since (its speed bound, plus the GPS's own noise), a heading
may not turn faster than the boat can turn (over one second at most: headings wrap, and a
reach that grew on would soon admit a yaw flipped half round), and the autopilot's time may
not run backwards.
NaN or infinite fields, and latitude = longitude = 0 (what ArduPilot sends while it has no
position, "null island"), are refused outright. A refused sample is not the new reference: the
next one is judged against the last good one, so one bad sample cannot let others through.

The autopilot's own word on its position is judged here too: :func:`ekf_position_fault`
(EKF_STATUS_REPORT, ArduPilot Rover's rule) and :func:`gps_fix_fault` (below a 3D fix).
:class:`Doubts` keeps what is wrong by source, and since when, for the link to publish.

Pure functions; the link's receive thread calls :class:`Vetting` (a :class:`SampleGuard` and
the doubts), drops what it refuses and puts the changes it returns into its telemetry box.

>>> b = Bounds(max_speed=5.0)
>>> good = PositionFix(boot_time=10.0, latitude_deg=48.39, longitude_deg=-4.486)
>>> position_fault(good, PositionFix(10.1, 48.39, -4.486), b) is None
True
>>> position_fault(good, PositionFix(10.1, 48.399, -4.486), b)  # 1 km north in 0.1 s
'position jumped 1001 m in 0.10 s (at most 5.5 m)'
>>> position_fault(good, PositionFix(9.9, 48.39, -4.486), b)
'time went backwards (9.900 s after 10.000 s)'
>>> position_fault(None, PositionFix(0.5, 0.0, 0.0), b)
'latitude and longitude both 0 (no position)'
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from companion.core.frames import wrap_pi

__all__ = ["EKF_VARIANCE_LIMIT", "AttitudeFix", "Bounds", "Doubts", "PositionFix", "SampleGuard",
           "Vetting", "attitude_fault", "ekf_position_fault", "gps_fix_fault", "position_fault"]

EARTH_RADIUS = 6_371_008.8  # [m] mean; the bounds are metres of slack, not survey accuracy
HEADING_HORIZON = 1.0  # [s]: past this since the last good heading the loop is stale anyway
# EKF_STATUS_FLAGS (MAVLink common/ardupilotmega) the horizontal position rule reads
EKF_POS_HORIZ_ABS, EKF_CONST_POS_MODE, EKF_PRED_POS_HORIZ_ABS = 16, 128, 512
EKF_VARIANCE_LIMIT = 0.8  # ArduPilot's FS_EKF_THRESH default: a variance this large is bad
GPS_FIX_3D = 3  # GPS_FIX_TYPE_3D_FIX; DGPS (4) and RTK (5, 6) are better still
_FIX_NAMES = {0: "no GPS", 1: "no fix", 2: "2D fix"}


@dataclass(frozen=True)
class Bounds:
    """What the boat can do, with slack for sensor noise; SI units."""

    max_speed: float = 5.0  # [m/s] over ground, the fastest the boat can sail
    max_turn_rate: float = math.radians(120.0)  # [rad/s] the fastest it can turn
    position_slack: float = 5.0  # [m] GPS noise: a jump this small is always plausible
    heading_slack: float = math.radians(20.0)  # [rad] compass noise


# The samples are named tuples, not frozen dataclasses: one of each is made for every position
# and attitude received, and a tuple is made in one step (a frozen dataclass sets each field)
class PositionFix(NamedTuple):
    """A position sample as the link received it, before it is judged."""
    boot_time: float  # [s] the autopilot's time of the sample
    latitude_deg: float
    longitude_deg: float
    velocity_north: float = 0.0  # [m/s]
    velocity_east: float = 0.0  # [m/s]


class AttitudeFix(NamedTuple):
    """A heading sample as the link received it, before it is judged."""
    boot_time: float  # [s] the autopilot's time of the sample
    yaw_ned: float  # [rad] clockwise from north
    yaw_rate_ned: float = 0.0  # [rad/s]


def _distance(a: PositionFix, b: PositionFix) -> float:
    """Great-circle distance [m] (haversine): exact enough at a few metres to many km."""
    p1, p2 = math.radians(a.latitude_deg), math.radians(b.latitude_deg)
    dp, dl = p2 - p1, math.radians(b.longitude_deg - a.longitude_deg)
    h = math.sin(dp / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2 * EARTH_RADIUS * math.asin(min(1.0, math.sqrt(h)))


def _backwards(last_time: float, new_time: float) -> str | None:
    if new_time < last_time:
        return f"time went backwards ({new_time:.3f} s after {last_time:.3f} s)"
    return None


def position_fault(last: PositionFix | None, new: PositionFix, bounds: Bounds) -> str | None:
    """Why ``new`` cannot be believed after the accepted ``last``, or None if it can."""
    if not all(map(math.isfinite, new)):
        return "a field is NaN or infinite"
    if new.latitude_deg == 0.0 and new.longitude_deg == 0.0:
        return "latitude and longitude both 0 (no position)"
    if not (-90.0 <= new.latitude_deg <= 90.0 and -180.0 <= new.longitude_deg <= 180.0):
        return "latitude or longitude out of range"
    speed = math.hypot(new.velocity_north, new.velocity_east)
    if speed > 2 * bounds.max_speed:
        return f"speed {speed:.1f} m/s"
    if last is None:
        return None
    if why := _backwards(last.boot_time, new.boot_time):
        return why
    dt = new.boot_time - last.boot_time
    moved, reach = _distance(last, new), bounds.max_speed * dt + bounds.position_slack
    if moved > reach:
        return f"position jumped {moved:.0f} m in {dt:.2f} s (at most {reach:.1f} m)"
    return None


def attitude_fault(last: AttitudeFix | None, new: AttitudeFix, bounds: Bounds) -> str | None:
    """Why the heading ``new`` cannot be believed after the accepted ``last``, or None."""
    if not all(map(math.isfinite, new)):
        return "a field is NaN or infinite"
    if last is None:
        return None
    if why := _backwards(last.boot_time, new.boot_time):
        return why
    dt = new.boot_time - last.boot_time
    turned = abs(float(wrap_pi(new.yaw_ned - last.yaw_ned)))
    # headings wrap: a reach growing without end would soon admit any heading (a yaw flipped
    # half round among them), so it grows for HEADING_HORIZON at most
    reach = bounds.max_turn_rate * min(dt, HEADING_HORIZON) + bounds.heading_slack
    if turned > reach:
        return (f"heading jumped {math.degrees(turned):.0f} deg in {dt:.2f} s "
                f"(at most {math.degrees(reach):.0f} deg)")
    return None


class SampleGuard:
    """The last accepted position and heading, and the count of refused samples. Not
    thread-safe by itself: one receiving thread owns it."""

    def __init__(self, bounds: Bounds = Bounds()):
        self.bounds = bounds
        self.position: PositionFix | None = None
        self.attitude: AttitudeFix | None = None
        self.rejected = 0

    def accept_position(self, fix: PositionFix) -> str | None:
        """None and ``fix`` becomes the reference, or why it is refused."""
        why = position_fault(self.position, fix, self.bounds)
        if why is None:
            self.position = fix
        else:
            self.rejected += 1
        return why

    def accept_attitude(self, fix: AttitudeFix) -> str | None:
        why = attitude_fault(self.attitude, fix, self.bounds)
        if why is None:
            self.attitude = fix
        else:
            self.rejected += 1
        return why


class Doubts:
    """What is wrong now, by source ("position", "heading"; "ekf", "gps"), and since when
    something has been: one episode lasts while any source is wrong. Pure bookkeeping for one
    receiving thread.

    >>> d = Doubts()
    >>> d.note("position", "null island", at=3.0), d.text, d.since
    (True, 'null island', 3.0)
    >>> d.note("heading", "NaN", at=3.5), d.since  # the same episode goes on
    (True, 3.0)
    >>> d.note("position", None, at=4.0), d.text
    (True, 'NaN')
    >>> d.note("heading", None, at=4.1), d.text, d.since
    (True, '', nan)
    """

    def __init__(self) -> None:
        self.reasons: dict[str, str] = {}
        self.since = math.nan  # when the episode began (the caller's clock); NaN: none

    def note(self, source: str, why: str | None, at: float) -> bool:
        """Record the newest verdict of ``source`` (None: good); whether anything changed."""
        if why is None:
            if self.reasons.pop(source, None) is None:
                return False
            if not self.reasons:
                self.since = math.nan
            return True
        if not self.reasons:
            self.since = at
        changed = self.reasons.get(source) != why
        self.reasons[source] = why
        return changed

    @property
    def text(self) -> str:
        """Every current reason, "" when nothing is wrong."""
        return "; ".join(self.reasons.values())


class Vetting:
    """One link's judgement of its telemetry: the :class:`SampleGuard`, the doubts about its
    samples (by kind, on the link's clock) and the autopilot's word on its position (by
    report, on the autopilot's time). Each call returns the :class:`Telemetry` changes to put
    into the box ({} for none); the sample calls also whether the sample may be used. Owned
    by one receiving thread.

    >>> v = Vetting()
    >>> v.position(PositionFix(1.0, 0.0, 0.0), now=5.0)
    (False, {'refused': 1, 'refused_at': 5.0, 'distrust': 'position sample refused: \
latitude and longitude both 0 (no position)', 'distrust_at': 5.0})
    >>> v.position(PositionFix(1.1, 48.39, -4.486), now=5.1)
    (True, {'distrust': '', 'distrust_at': -inf})
    >>> v.health("gps", gps_fix_fault(2), boot_time=math.nan)
    {'unhealthy': 'GPS 2D fix (fix type 2, below 3D)', 'unhealthy_since': 0.0}
    """

    def __init__(self, bounds: Bounds = Bounds()):
        self.guard = SampleGuard(bounds)
        self.distrust = Doubts()  # by sample kind, since the link's clock
        self.health_doubts = Doubts()  # by report (ekf, gps, estimator), the autopilot's time

    def position(self, fix: PositionFix, now: float) -> tuple[bool, dict]:
        return self.verdict("position", self.guard.accept_position(fix), now)

    def attitude(self, fix: AttitudeFix, now: float) -> tuple[bool, dict]:
        return self.verdict("heading", self.guard.accept_attitude(fix), now)

    def sample(self, kind: str, why: str | None, now: float) -> tuple[bool, dict]:
        """A sample the guard does not judge itself (PX4's velocity): ``why`` it is refused,
        or None; a refusal is counted with the guard's."""
        if why is not None:
            self.guard.rejected += 1
        return self.verdict(kind, why, now)

    def verdict(self, kind: str, why: str | None, now: float) -> tuple[bool, dict]:
        """Whether the sample of ``kind`` the guard judged (``why`` refused, or None) may be
        used, and the changes: a refusal, or the good sample that ends one."""
        if why is not None:
            self.distrust.note(kind, f"{kind} sample refused: {why}", now)
            return False, {"refused": self.guard.rejected, "refused_at": now,
                           "distrust": self.distrust.text, "distrust_at": self.distrust.since}
        if self.distrust.note(kind, None, now):
            return True, {"distrust": self.distrust.text, "distrust_at": self.distrust.since
                          if self.distrust.reasons else -math.inf}
        return True, {}

    def health(self, source: str, why: str | None, boot_time: float) -> dict:
        """The autopilot's word on its position from ``source`` (``why`` it is not good, or
        None), stamped with its own newest time (0 before any: bad since boot, as far as the
        link knows)."""
        at = boot_time if math.isfinite(boot_time) else 0.0
        if self.health_doubts.note(source, why, at):
            return {"unhealthy": self.health_doubts.text,
                    "unhealthy_since": self.health_doubts.since}
        return {}


def ekf_position_fault(flags: int, velocity_variance: float, pos_horiz_variance: float,
                       compass_variance: float, armed: bool) -> str | None:
    """Why an EKF_STATUS_REPORT says the horizontal position is not good, or None.

    ArduPilot Rover's own rule (``Rover::ekf_position_ok``, ``Rover/ekf_check.cpp``): armed,
    the absolute horizontal position must be good (EKF_POS_HORIZ_ABS) and the filter not in
    constant-position mode (EKF_CONST_POS_MODE, no aiding at all); disarmed a predicted one
    (EKF_PRED_POS_HORIZ_ABS) will do. Its EKF failsafe also trips when two of the compass,
    velocity and position variances reach FS_EKF_THRESH (0.8), the "EKF variance" message.

    >>> ekf_position_fault(0x33F, 0.1, 0.1, 0.1, armed=True) is None
    True
    >>> ekf_position_fault(0x3A7, 0.1, 0.1, 0.1, armed=True)
    'EKF horizontal position not good (EKF_STATUS_REPORT flags 0x3a7)'
    >>> ekf_position_fault(0x33F, 0.9, 1.2, 0.1, armed=True)
    'EKF variance (velocity 0.90, position 1.20, compass 0.10)'
    """
    if armed:
        good = bool(flags & EKF_POS_HORIZ_ABS) and not flags & EKF_CONST_POS_MODE
    else:
        good = bool(flags & (EKF_POS_HORIZ_ABS | EKF_PRED_POS_HORIZ_ABS))
    if not good:
        return f"EKF horizontal position not good (EKF_STATUS_REPORT flags 0x{flags:x})"
    variances = (velocity_variance, pos_horiz_variance, compass_variance)
    if sum(not v < EKF_VARIANCE_LIMIT for v in variances) >= 2:  # NaN counts as too large
        return ("EKF variance (velocity {:.2f}, position {:.2f}, compass {:.2f})"
                .format(*variances))
    return None


def gps_fix_fault(fix_type: int) -> str | None:
    """Why a GPS fix type (GPS_RAW_INT.fix_type, MAVSDK's FixType: the same numbers) is not
    good enough, or None: anything below a 3D fix.

    >>> gps_fix_fault(3) is None, gps_fix_fault(6) is None, gps_fix_fault(2)
    (True, True, 'GPS 2D fix (fix type 2, below 3D)')
    """
    if fix_type >= GPS_FIX_3D:
        return None
    return f"GPS {_FIX_NAMES.get(fix_type, 'fix')} (fix type {fix_type}, below 3D)"
