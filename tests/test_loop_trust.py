"""Telemetry the companion can trust, fast: the loop's reaction to a refused sample and to the
autopilot's word that its position is not good (the fake link and clock of
``test_loop_rules``), and the links' receive paths judging each sample before it is used."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from types import SimpleNamespace

import pytest

from companion.app.loop import LoopSettings
from companion.app.safety import STALE_HEALTH, STALE_REFUSED
from companion.link.plausibility import Bounds
from sitl.net.corruption import Corruption, corrupt
from sitl.vehicle.ardupilot import ekf_status_report
from tests.test_loop_rules import (
    EPS,
    HAND_BACK,
    PERIOD,
    SAFE,
    Boat,
    blocks,
    first_cycle_after,
    run,
    short,
)

REFUSED = "position sample refused: latitude and longitude both 0 (no position)"
NO_FIX = "GPS 2D fix (fix type 2, below 3D)"


@dataclass
class DoubtedBoat(Boat):
    """A :class:`Boat` whose link refuses its samples while ``refused(t)`` (none reaches the
    box: the link's counters and reason do), and whose autopilot says its position is not
    good while ``unhealthy(t)`` (its samples still come)."""

    refused: object = staticmethod(lambda t: False)
    unhealthy: object = staticmethod(lambda t: False)
    count: int = 0
    doubt_since: float | None = None
    bad_since: float | None = None
    doubted: list[float] = field(default_factory=list)

    def report(self, t, box, arrived=None) -> None:
        if self.silent(t) or t - self.reports[-1] < self.every - 1e-9:
            return
        if self.unhealthy(t):
            self.bad_since = t if self.bad_since is None else self.bad_since
            box.update(unhealthy=NO_FIX, unhealthy_since=self.bad_since)
        elif self.bad_since is not None:
            self.bad_since = None
            box.update(unhealthy="", unhealthy_since=math.nan)
        if self.refused(t):  # as the link does: the sample dropped, counted, the reason said
            self.reports.append(t)
            self.doubted.append(t)
            self.count += 1
            self.doubt_since = t if self.doubt_since is None else self.doubt_since
            box.update(refused=self.count, refused_at=t, distrust=REFUSED,
                       distrust_at=self.doubt_since)
            return
        if self.doubt_since is not None:
            self.doubt_since = None
            box.update(distrust="", distrust_at=-math.inf)
        super().report(t, box, arrived)


def _steered(rows):
    return [row for row in rows if row["stale"] == 0]


# --- a refused sample: stale at once ---------------------------------------------------------

def test_a_refused_sample_is_stale_at_once_said_once_and_no_cycle_uses_it():
    r = run(DoubtedBoat(refused=lambda t: 2.0 - EPS < t < 3.0 - EPS),
            mission=short(duration=5))
    assert r.result.completed
    assert blocks(r.link.kinds()) == ["send", "safe", "send", *[k for k, *_ in HAND_BACK]]
    safe = r.link.when("safe")
    assert safe[0] == pytest.approx(2.0)  # the first cycle that saw it, not stale_after later
    assert safe[-1] == first_cycle_after(3.0 - 2 * PERIOD)
    assert all(s == SAFE for s in r.link.sent if s[0] == "safe")
    assert min(t for t in r.link.when("send") if t > 2.0) == pytest.approx(3.0)
    said = [e for e in r.events if "rudder centred" in e]
    assert said == [f"{REFUSED}: rudder centred, sail eased"]
    assert "telemetry trusted again: steering again" in r.events
    stale = [row for row in r.rows if row["stale"]]
    assert [row["t_s"] for row in stale] == pytest.approx(safe)
    assert all(row["stale"] == STALE_REFUSED and math.isnan(row["x1_m"])
               and math.isnan(row["cross_track_m"]) for row in stale)
    # the gates and the metrics saw the steered cycles only: one sample each, none doubted
    doubted = r.clock.boat.doubted
    assert not [row for row in _steered(r.rows) if row["t_s"] in doubted]
    assert len(_steered(r.rows)) == r.result.cycles
    assert (r.result.refused, r.result.stale_episodes) == (len(doubted), 1)
    assert r.result.trust_lines() == [f"samples refused   {len(doubted)}",
                                      "stale episodes    1"]


def test_one_refusal_in_a_stale_episode_is_not_said_again():
    """The telemetry first goes quiet (old), then a refused sample comes: one episode, said
    once (as old telemetry), steering again only once a good sample comes."""
    boat = DoubtedBoat(silent=lambda t: 1.05 < t < 2.45,
                       refused=lambda t: 2.45 < t < 2.75)
    r = run(boat, mission=short(duration=4))
    assert blocks(r.link.kinds())[:3] == ["send", "safe", "send"]
    assert len([e for e in r.events if "rudder centred" in e]) == 1
    assert r.result.stale_episodes == 1
    codes = [row["stale"] for row in r.rows if row["stale"]]
    assert codes[0] == 1 and codes[-1] == STALE_REFUSED  # old first, then refused


def test_refused_for_release_after_hands_back():
    r = run(DoubtedBoat(refused=lambda t: t > 2.0 - EPS), mission=short(duration=10))
    assert r.result.reason.startswith("telemetry not trusted for 2.")
    assert r.result.reason.endswith(f"({REFUSED})")
    assert blocks(r.link.kinds()) == ["send", "safe", "release", "mode"]
    assert r.link.sent[-2:] == HAND_BACK and r.result.handed_back
    # release_after (2 s) after the episode began, before the age rule's 3 s
    assert r.link.when("release")[0] == first_cycle_after(4.0)


# --- the autopilot's word: stale after the grace period --------------------------------------

def test_a_bad_word_shorter_than_the_grace_is_said_but_flown_through():
    r = run(DoubtedBoat(unhealthy=lambda t: 2.0 - EPS < t < 2.3), mission=short(duration=4))
    assert "safe" not in r.link.kinds()
    assert f"autopilot at t = 2.0 s: {NO_FIX}" in r.events
    assert "autopilot at t = 2.3 s: its position is good again" in r.events
    assert not [row for row in r.rows if row["stale"]]


def test_a_bad_word_counts_as_stale_after_the_grace_until_it_is_good():
    r = run(DoubtedBoat(unhealthy=lambda t: 2.0 - EPS < t < 3.5 - EPS),
            mission=short(duration=5))
    assert r.result.completed
    safe = r.link.when("safe")
    assert safe[0] == first_cycle_after(2.5)  # 0.5 s of grace
    assert safe[-1] == first_cycle_after(3.5 - 2 * PERIOD)
    assert min(t for t in r.link.when("send") if t > 2.5) == pytest.approx(3.5)
    said = [e for e in r.events if "rudder centred" in e]
    assert said == [f"autopilot: {NO_FIX}: rudder centred, sail eased"]
    assert all(row["stale"] == STALE_HEALTH for row in r.rows if row["stale"])
    assert r.result.stale_episodes == 1 and r.result.refused == 0


def test_a_bad_word_that_lasts_hands_back_after_grace_and_release_after():
    r = run(DoubtedBoat(unhealthy=lambda t: t > 2.0 - EPS), mission=short(duration=10))
    assert r.result.reason.startswith("telemetry not trusted for 2.")
    assert f"(autopilot: {NO_FIX})" in r.result.reason
    assert r.link.when("release")[0] == first_cycle_after(4.5)  # 0.5 + 2 s


def test_the_grace_comes_from_the_settings():
    r = run(DoubtedBoat(unhealthy=lambda t: 2.0 - EPS < t < 3.0), mission=short(duration=4),
            settings=LoopSettings(health_grace=0.15))
    assert r.link.when("safe")[0] == first_cycle_after(2.15)


# --- the ArduPilot link's receive path ---------------------------------------------------------

def _ardupilot(bounds: Bounds | None = None):
    from companion.link.ardupilot import ArduPilotLink

    clock = SimpleNamespace(t=100.0)
    link = ArduPilotLink("udpin:127.0.0.1:0", clock=lambda: clock.t, bounds=bounds)
    return link, clock


def _mavlink():
    from companion.link.ardupilot import mavlink

    return mavlink


LAT, LON = 483904000, -44861000  # degE7


def _position(link, now: float, ms: int, lat: int = LAT, lon: int = LON, fast: bool = False):
    m = _mavlink()
    if fast:  # one unsigned MAVLink 2 frame in a datagram: the link unpacks it itself
        board = m.MAVLink(None, srcSystem=1, srcComponent=1)
        frame = board.global_position_int_encode(ms, lat, lon, 0, 0, 120, -50, 0, 9000)
        assert link._datagram(frame.pack(board))
    else:
        msg = m.MAVLink_global_position_int_message(ms, lat, lon, 0, 0, 120, -50, 0, 9000)
        link._on_global_position_int(msg, now)
    link._publish()
    return link.telemetry()


def _attitude(link, now: float, ms: int, yaw: float, fast: bool = False):
    m = _mavlink()
    if fast:
        board = m.MAVLink(None, srcSystem=1, srcComponent=1)
        assert link._datagram(board.attitude_encode(ms, 0.0, 0.0, yaw, 0.0, 0.0, 0.1)
                              .pack(board))
    else:
        link._on_attitude(m.MAVLink_attitude_message(ms, 0.0, 0.0, yaw, 0.0, 0.0, 0.1), now)
    link._publish()
    return link.telemetry()


@pytest.mark.parametrize("fast", [False, True])
@pytest.mark.parametrize(("bad", "why"), [
    ({"lat": 0, "lon": 0}, "latitude and longitude both 0"),
    ({"lat": LAT + 89_932}, "position jumped 1000 m in 0.10 s"),  # 1 km north
    ({"ms": 1_000}, "time went backwards (1.000 s after 2.000 s)"),
])
def test_the_ardupilot_link_drops_a_bad_position_and_says_why(bad, why, fast):
    link, clock = _ardupilot()
    good = _position(link, clock.t, 2_000, fast=fast)
    clock.t += 0.1
    tel = _position(link, clock.t, **{"ms": 2_100, **bad}, fast=fast)
    assert (tel.latitude_deg, tel.boot_time, tel.position_at) == (
        good.latitude_deg, 2.0, good.position_at)  # nothing of it reached the box
    assert tel.refused == 1 and tel.refused_at == clock.t
    assert tel.distrust.startswith("position sample refused: ") and why in tel.distrust
    assert tel.distrust_at == clock.t
    clock.t += 0.1
    again = _position(link, clock.t, 2_200, fast=fast)  # judged against the last good one
    assert (again.distrust, again.distrust_at, again.refused) == ("", -math.inf, 1)
    assert again.boot_time == 2.2 and again.position_at == clock.t


@pytest.mark.parametrize("fast", [False, True])
def test_the_ardupilot_link_drops_a_nan_or_flipped_heading(fast):
    link, clock = _ardupilot()
    _position(link, clock.t, 2_000)
    good = _attitude(link, clock.t, 2_000, 0.5, fast=fast)
    for k, yaw in enumerate((math.nan, 0.5 - math.pi), start=1):
        clock.t += 0.1
        tel = _attitude(link, clock.t, 2_000 + 100 * k, yaw, fast=fast)
        assert tel.yaw_ned == good.yaw_ned and tel.attitude_at == good.attitude_at
        assert tel.refused == k and tel.distrust.startswith("heading sample refused: ")
        assert tel.distrust_at == pytest.approx(100.1)  # the episode's first refusal
    assert "NaN" not in tel.distrust and "heading jumped 180 deg" in tel.distrust
    clock.t += 0.1
    assert _attitude(link, clock.t, 2_300, 0.55, fast=fast).distrust == ""


def test_a_position_and_a_heading_refused_together_clear_one_by_one():
    link, clock = _ardupilot()
    _position(link, clock.t, 2_000)
    _attitude(link, clock.t, 2_000, 0.5)
    clock.t += 0.1
    _position(link, clock.t, 2_100, lat=0, lon=0)
    tel = _attitude(link, clock.t, 2_100, math.nan)
    assert tel.distrust.count("refused") == 2 and tel.refused == 2
    clock.t += 0.1
    assert _position(link, clock.t, 2_200).distrust.startswith("heading sample refused")
    assert _attitude(link, clock.t, 2_200, 0.5).distrust == ""


def test_the_speed_bound_is_the_links():
    link, clock = _ardupilot(Bounds(max_speed=100.0))
    _position(link, clock.t, 2_000)
    clock.t += 1.0  # 100 m/s for 1 s and 5 m of slack: 100 m north is plausible
    assert _position(link, clock.t, 3_000, lat=LAT + 8_993).distrust == ""


def test_the_ardupilot_link_reads_the_ekf_and_the_gps_fix():
    m = _mavlink()
    link, clock = _ardupilot()
    _position(link, clock.t, 5_000)
    bad = ekf_status_report(False)
    link._on_ekf_status_report(bad, clock.t)
    link._publish()
    tel = link.telemetry()
    assert tel.unhealthy.startswith("EKF horizontal position not good") and (
        tel.unhealthy_since == 5.0)  # the autopilot's newest time
    _position(link, clock.t, 5_400)
    link._on_gps_raw_int(m.MAVLink_gps_raw_int_message(5_400_000, 2, LAT, LON, 0, 200, 300,
                                                       0, 0, 5), clock.t)
    link._publish()
    tel = link.telemetry()
    assert tel.unhealthy.endswith("; GPS 2D fix (fix type 2, below 3D)")
    assert tel.unhealthy_since == 5.0 and tel.unhealthy_for == pytest.approx(0.4)
    link._on_ekf_status_report(ekf_status_report(True), clock.t)
    link._publish()
    assert link.telemetry().unhealthy == NO_FIX  # the episode goes on while one is bad
    link._on_gps_raw_int(m.MAVLink_gps_raw_int_message(5_500_000, 3, LAT, LON, 0, 200, 300,
                                                       0, 0, 9), clock.t)
    link._publish()
    tel = link.telemetry()
    assert (tel.unhealthy, tel.unhealthy_for) == ("", 0.0)


def test_the_ekf_rule_is_rovers_armed_and_disarmed():
    """Disarmed a predicted absolute position will do; armed it must be the real one, not in
    constant-position mode (Rover::ekf_position_ok)."""
    m = _mavlink()
    link, clock = _ardupilot()
    predicted = ekf_status_report(True)
    predicted.flags &= ~m.EKF_POS_HORIZ_ABS
    for armed, expected in ((False, ""), (True, "EKF horizontal position not good")):
        link._pending["armed"] = armed
        link._on_ekf_status_report(predicted, clock.t)
        link._publish()
        assert link.telemetry().unhealthy.startswith(expected)


# --- the PX4 link's MAVSDK callbacks ------------------------------------------------------------

class _Subscriptions:
    """MAVSDK's Telemetry and MavlinkDirect as far as the link's subscriptions go."""

    def __init__(self):
        self.callbacks = {}

    def __getattr__(self, name):
        if name.startswith("subscribe_"):
            return lambda *args: self.callbacks.__setitem__(name[len("subscribe_"):],
                                                            args[-1])
        raise AttributeError(name)

    def flight_mode(self):
        return SimpleNamespace(name="OFFBOARD")

    def armed(self):
        return True


def _px4():
    from companion.link.px4 import Px4Link

    clock = SimpleNamespace(t=50.0)
    link = Px4Link("udpin://127.0.0.1:14540", clock=lambda: clock.t)
    tel, direct = _Subscriptions(), _Subscriptions()
    link._tel, link._direct = tel, direct
    link._system = SimpleNamespace(get_system_id=lambda: 1)
    link._subscribe()
    return link, clock, tel.callbacks


def test_the_px4_link_judges_each_sample_and_reads_the_health_and_fix():
    link, clock, on = _px4()
    on["health"](SimpleNamespace(is_global_position_ok=True), None)
    on["attitude_euler"](SimpleNamespace(yaw_deg=30.0, timestamp_us=7_000_000), None)
    on["position"](SimpleNamespace(latitude_deg=48.3904, longitude_deg=-4.4861), None)
    good = link.telemetry()
    assert good.distrust == "" and good.latitude_deg == 48.3904 and good.boot_time == 7.0
    clock.t += 0.1
    on["position"](SimpleNamespace(latitude_deg=0.0, longitude_deg=0.0), None)
    on["attitude_euler"](SimpleNamespace(yaw_deg=math.nan, timestamp_us=7_100_000), None)
    on["velocity_ned"](SimpleNamespace(north_m_s=math.nan, east_m_s=0.0), None)
    tel = link.telemetry()
    assert (tel.latitude_deg, tel.yaw_ned, tel.position_at) == (
        good.latitude_deg, good.yaw_ned, good.position_at)
    assert tel.refused == 3 and tel.distrust.count("sample refused") == 3
    on["gps_info"](SimpleNamespace(fix_type=2), None)
    on["health"](SimpleNamespace(is_global_position_ok=False), None)
    tel = link.telemetry()
    assert tel.unhealthy.startswith(NO_FIX) and "global position not ok" in tel.unhealthy
    assert tel.unhealthy_since == 7.0 and not tel.position_ready


# --- the SITL's corruptions ---------------------------------------------------------------------

def test_the_sitl_corrupts_only_inside_the_interval_and_only_its_messages():
    m = _mavlink()

    def built():
        return [m.MAVLink_global_position_int_message(9_000, LAT, LON, 0, 0, 0, 0, 0, 0)]

    faults = (Corruption("null-island", 10.0, 1.0), Corruption("time-back", 10.5, 1.0))
    gpi = m.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
    assert (corrupt(faults, 9.9, gpi, built())[0].lat, corrupt(faults, 11.5, gpi, built())[0]
            .time_boot_ms) == (LAT, 9_000)
    both = corrupt(faults, 10.6, gpi, built())[0]
    assert (both.lat, both.lon, both.time_boot_ms) == (0, 0, 4_000)
    att = [m.MAVLink_attitude_message(9_000, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)]
    assert corrupt(faults, 10.2, m.MAVLINK_MSG_ID_ATTITUDE, att)[0].time_boot_ms == 9_000
    flipped = corrupt((Corruption("yaw-jump", 0.0, 1.0),), 0.5, m.MAVLINK_MSG_ID_ATTITUDE, att)
    assert flipped[0].yaw == pytest.approx(1.0 - math.pi)
    ekf = corrupt((Corruption("ekf", 0.0, 1.0),), 0.5, m.MAVLINK_MSG_ID_EKF_STATUS_REPORT,
                  [ekf_status_report(True)])[0]
    assert ekf.flags == ekf_status_report(False).flags and ekf.pos_horiz_variance > 0.8
