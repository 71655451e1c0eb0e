"""The loop's safety rules, fast: the real mission, state estimate and law, a fake link that
records what it is sent and a fake clock that advances simulated time without sleeping."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
import pytest
import yaml

from companion.app.clock import RESEND_S, LockstepClock, WallClock
from companion.app.events import INFO, WARNING
from companion.app.loop import FlightResult, LoopSettings, fly
from companion.app.records import COLUMNS, read_record, write_record
from companion.app.run import board_pwm_map
from companion.core.frames import heading_to_compass
from companion.core.geo import LocalFrame, Origin
from companion.link.actuators import (
    Channel,
    PwmMap,
    normalized_rudder,
    normalized_sail,
    rudder_pwm,
    sail_pwm,
)
from companion.link.base import Actuation, LinkError, TelemetryBox
from companion.mission import EndSpec, Mission, load_mission

MISSION = load_mission("paper-slalom")
FRAME = LocalFrame(Origin(48.38, -4.49, 90.0))
PERIOD = 1.0 / MISSION.rate_hz
SAFE = ("safe", 0.0, math.pi / 2)


@dataclass
class Boat:
    """Sails the mission's path at a steady speed and reports at ``every`` seconds, unless
    ``silent(t)``; the pilot's mode switch comes at ``takeover_at``."""

    x1: float = -10.0
    speed: float = 2.0
    every: float = PERIOD
    silent: object = staticmethod(lambda t: False)
    takeover_at: float = math.inf
    reports: list[float] = field(default_factory=lambda: [-math.inf])
    beats: object = staticmethod(lambda t: True)  # a HEARTBEAT with each call, unless silent


    def position(self, t: float) -> tuple[float, float, float]:
        x1 = self.x1 + self.speed * t
        a, w = 10.0, 10.0  # the paper's x2 = A sin(x1 / L)
        return x1, a * math.sin(x1 / w), math.atan(a / w * math.cos(x1 / w))

    def report(self, t: float, box: TelemetryBox, arrived: float | None = None) -> None:
        """The boat at mission time ``t``, arrived at ``arrived`` on the link's clock."""
        if t >= self.takeover_at and box.get().mode == "MANUAL":
            box.update(mode="ACRO")
        if self.beats(t) and not self.silent(t):
            box.update(heartbeat_at=t if arrived is None else arrived)
        if self.silent(t) or t - self.reports[-1] < self.every - 1e-9:
            return
        self.reports.append(t)
        x1, x2, heading = self.position(t)
        lat, lon = FRAME.to_geodetic(x1, x2)
        yaw = float(heading_to_compass(heading, FRAME.x1_bearing_deg))
        north, east = math.cos(yaw) * self.speed, math.sin(yaw) * self.speed
        at = t if arrived is None else arrived
        box.update(position_at=at, boot_time=t, latitude_deg=lat, longitude_deg=lon,
                   velocity_north=north, velocity_east=east, attitude_at=at, yaw_ned=yaw,
                   yaw_rate_ned=0.0, position_ready=True)


class FakeClock:
    """Mission time that moves only when the loop waits; ``stall`` makes one wait take that
    much longer (the process held up), the boat silent meanwhile."""

    scale = 1.0

    def __init__(self, boat: Boat, link: FakeLink):
        self.t, self.boat, self.link = 0.0, boat, link
        self.stalls: dict[int, float] = {}  # wait number -> extra seconds
        self.waits = 0
        boat.report(0.0, link.box)

    def now(self) -> float:
        return self.t

    def sample_time(self, tel) -> float:
        return tel.position_at

    def age(self, tel) -> float:
        return self.t - tel.sampled_at

    def since(self, at: float) -> float:
        return self.t - at

    def align(self, t: float, tel, period: float) -> float:
        return t  # mission time moves only as the loop waits: the grid is its own

    def wait_until(self, t: float, link, stop: threading.Event, **_fresh) -> None:
        self.waits += 1
        self.t = max(self.t, t) + self.stalls.get(self.waits, 0.0)
        self.boat.report(self.t, self.link.box)


@dataclass
class FakeLink:
    """The Link protocol in-process; ``sent`` is every command, release and mode change."""

    autopilot: str = "ardupilot"
    manual_mode: str = "MANUAL"
    end_modes: tuple[str, ...] = ("MANUAL", "HOLD", "ACRO")
    released: str = "overrides released"
    box: TelemetryBox = field(default_factory=TelemetryBox)
    sent: list[tuple] = field(default_factory=list)
    at: list[float] = field(default_factory=list)  # [s] mission time of each of ``sent``
    fail_send_after: float = math.inf  # [s]: every command fails from then on
    fail_set_mode: bool = False
    fail_release: bool = False
    params: dict[str, float] = field(default_factory=dict)
    clock: FakeClock | None = None

    def __post_init__(self) -> None:
        self.box.update(mode="MANUAL", armed=True, heartbeat_at=0.0)

    def open(self, timeout: float) -> None: ...

    def telemetry(self):
        return self.box.get()

    def wait_telemetry(self, after_boot_time: float, timeout: float):
        return self.box.wait_position(after_boot_time, timeout)

    def wait_fresh(self, after_position_at: float, after_attitude_at: float,
                   timeout: float) -> bool:
        return self.box.wait_fresh(after_position_at, after_attitude_at, timeout)

    def request_rates(self, hz: float) -> None: ...

    def read_param(self, name: str, timeout: float = 0.3, tries: int = 10) -> float | None:
        return self.params.get(name)

    def _log(self, *entry) -> None:
        self.sent.append(entry)
        self.at.append(self.clock.t if self.clock else math.nan)

    def set_mode(self, mode: str, timeout: float = 3.0) -> None:
        self._log("mode", mode)
        if self.fail_set_mode:
            raise LinkError(f"the autopilot did not answer the request to switch to {mode}")
        self.box.update(mode=mode)

    def arm(self, timeout: float = 5.0) -> None: ...

    def _send(self, kind: str, rudder: float, sail: float) -> Actuation:
        if self.clock is not None and self.clock.t >= self.fail_send_after:
            raise LinkError("cannot send on fake: the port is gone")
        self._log(kind, rudder, sail)
        pwm = ((rudder_pwm(rudder, PwmMap()), sail_pwm(sail, PwmMap()))
               if self.autopilot == "ardupilot" else ())  # PX4 takes no PWM
        return Actuation(normalized_rudder(rudder), 2.0 * normalized_sail(sail) - 1.0, *pwm)

    def send(self, rudder: float, sail: float) -> Actuation:
        return self._send("send", rudder, sail)

    def send_safe(self) -> Actuation:
        return self._send("safe", 0.0, math.pi / 2)

    def release(self) -> None:
        if self.fail_release:
            raise LinkError("cannot send on fake: the port is gone")
        self._log("release")

    def close(self) -> None: ...

    def kinds(self) -> list[str]:
        return [s[0] for s in self.sent]

    def when(self, kind: str) -> list[float]:
        return [t for s, t in zip(self.sent, self.at, strict=True) if s[0] == kind]


@dataclass
class Run:
    result: FlightResult
    link: FakeLink
    clock: FakeClock
    events: list[str]
    rows: list[dict]

    def last_report_before(self, t: float) -> float:
        return max(r for r in self.clock.boat.reports if r < t)


def run(boat: Boat | None = None, mission: Mission = MISSION, stalls=None, stop_at=math.inf,
        settings: LoopSettings | None = None, **link_options) -> Run:
    boat = boat or Boat()
    link = FakeLink(**link_options)
    clock = FakeClock(boat, link)
    link.clock = clock
    clock.stalls = stalls or {}
    stop = threading.Event()
    events: list[str] = []
    rows: list[dict] = []

    def on_row(row: dict) -> None:
        rows.append(row)
        if row["t_s"] >= stop_at - EPS:
            stop.set()

    result = fly(mission, link, FRAME, clock, settings or LoopSettings(), stop,
                 on_event=events.append, on_row=on_row)
    return Run(result, link, clock, events, rows)


def short(mission: Mission = MISSION, duration: float = 3.0, **end) -> Mission:
    return replace(mission, end=replace(EndSpec(duration, False), **end))


def first_cycle_after(t: float) -> pytest.approx:
    """The mission time of the first cycle past ``t``: at most one period later."""
    return pytest.approx(t + 0.5 * PERIOD, abs=0.5 * PERIOD + EPS)


def blocks(kinds: list[str]) -> list[str]:
    """Runs of the same kind, once each: ["send", "safe", "send", "release", "mode"]."""
    return [k for i, k in enumerate(kinds) if i == 0 or kinds[i - 1] != k]


HAND_BACK = [("release",), ("mode", "HOLD")]
EPS = 1e-6


# --- rule 1: the pilot takes over ---------------------------------------------------------------

def test_pilot_takeover_one_release_nothing_after_no_mode_change():
    r = run(Boat(takeover_at=2.0), mission=short(duration=10))
    assert r.result.reason == "pilot took over (mode ACRO)"
    assert blocks(r.link.kinds()) == ["send", "release"]
    assert r.link.kinds().count("release") == 1
    assert r.link.when("release") == [pytest.approx(2.0)]  # the first cycle that saw it
    assert max(r.link.when("send")) < 2.0
    assert not r.result.handed_back  # the pilot's mode stands: no hand-back to an end mode
    assert r.events[-1] == ("pilot took over (mode ACRO): overrides released; the companion "
                            "stops commanding")


def test_pilot_takeover_comes_before_the_stale_rules():
    r = run(Boat(silent=lambda t: t > 1.0, takeover_at=2.5), mission=short(duration=10))
    assert r.result.reason == "pilot took over (mode ACRO)"
    assert blocks(r.link.kinds()) == ["send", "safe", "release"]  # no end mode, no more safe


# --- rule 2: stale and lost telemetry ---------------------------------------------------------

def test_stale_telemetry_safe_commands_said_once_per_episode_then_steering_again():
    silent = [(1.05, 2.55), (3.05, 4.55)]
    r = run(Boat(silent=lambda t: any(a < t < b for a, b in silent)), mission=short(duration=6))
    assert r.result.completed
    assert blocks(r.link.kinds()) == ["send", "safe", "send", "safe", "send", "release", "mode"]
    assert all(s == SAFE for s in r.link.sent if s[0] == "safe")  # rudder centred, sail eased
    for quiet, back in silent:
        last = r.last_report_before(quiet)
        safe = [t for t in r.link.when("safe") if quiet < t < back + PERIOD]
        # safe from the first cycle the last sample is over stale_after old, until a fresh one
        assert safe[0] == first_cycle_after(last + 1.0)
        assert safe[-1] == first_cycle_after(back - PERIOD)
        steered = [t for t in r.link.when("send") if t > safe[-1]]
        assert steered[0] == first_cycle_after(back)  # dead reckoning before, steering again
        # the stale cycles' rows: why, and the safe command, but no state and no gate passed
        stale = [row for row in r.rows if safe[0] <= row["t_s"] <= safe[-1]]
        assert len(stale) == len(safe) and all(row["stale"] == 1 for row in stale)
        assert all(math.isnan(row["x1_m"]) and row["rudder_out"] == 0.0 for row in stale)
    said = [e for e in r.events if "rudder centred, sail eased" in e]
    assert len(said) == 2 and all(e.startswith("telemetry 1.") for e in said)
    assert len([e for e in r.events if "steering again" in e]) == 2


def test_lost_telemetry_safe_then_release_and_the_end_mode():
    r = run(Boat(silent=lambda t: t > 1.05), mission=short(duration=10))
    assert r.result.reason.startswith("telemetry lost (3.")
    assert blocks(r.link.kinds()) == ["send", "safe", "release", "mode"]
    assert r.link.sent[-2:] == HAND_BACK and r.result.handed_back
    (release,) = r.link.when("release")
    assert release == first_cycle_after(r.last_report_before(1.05) + 3.0)  # 1 s + 2 s
    assert max(r.link.when("safe")) < release


def test_a_stalled_cycle_past_the_release_limit_still_sends_the_safe_command_first():
    """The process stood still 4 s (a swap storm, a stopped debugger): the first cycle after it
    finds the telemetry already lost, never having been stale."""
    r = run(Boat(silent=lambda t: t > 0.95), mission=short(duration=10), stalls={11: 4.0})
    assert r.result.reason.startswith("telemetry lost (4.")
    assert r.link.kinds()[:-3] == ["send"] * (len(r.link.sent) - 3)
    assert r.link.sent[-3:] == [SAFE, *HAND_BACK]
    assert not [e for e in r.events if "rudder centred" in e]  # no stale episode was seen


def test_staleness_limits_come_from_the_settings():
    r = run(Boat(silent=lambda t: t > 1.05), mission=short(duration=10),
            settings=LoopSettings(stale_after=0.5, release_after=0.5))
    last = r.last_report_before(1.05)
    assert r.link.when("safe")[0] == first_cycle_after(last + 0.5)
    assert r.link.when("release")[0] == first_cycle_after(last + 1.0)


# --- rule 3: a stop request, the mission's end ------------------------------------------------

def test_stop_request_releases_then_the_end_mode():
    r = run(mission=short(duration=10), stop_at=1.0)
    assert r.result.reason == "stopped" and r.result.handed_back
    assert blocks(r.link.kinds()) == ["send", "release", "mode"]
    assert r.link.sent[-2:] == HAND_BACK
    assert max(r.link.when("send")) == pytest.approx(1.0)  # nothing after the request
    assert r.link.when("release")[0] == first_cycle_after(1.0)


def test_the_end_mode_is_the_settings_one_and_not_asked_for_when_already_in_it():
    r = run(mission=short(duration=1), settings=LoopSettings(end_mode="MANUAL"))
    assert r.link.sent[-1] == ("release",) and "mode" not in r.link.kinds()
    r = run(mission=short(duration=1), settings=LoopSettings(end_mode="ACRO"))
    assert r.link.sent[-1] == ("mode", "ACRO")


def _last_gate_at(r: Run) -> float:
    return next(row["t_s"] for row in r.rows if row["next_gate"] == len(MISSION.gates))


def test_mission_ends_linger_seconds_after_the_last_gate():
    r = run(Boat(x1=220.0))  # the shipped mission: 400 s at most, 5 s after the last gate
    passed = _last_gate_at(r)
    assert 5.0 < passed < 10.0
    assert r.result.completed and r.result.reason == "the last gate passed, with 1 of 8"
    assert r.rows[-1]["t_s"] == first_cycle_after(passed + 5.0 - EPS)
    assert f"gate 8/8 passed at t = {passed:.1f} s" in r.events
    assert r.link.sent[-2:] == HAND_BACK and r.link.when("release")[0] == r.rows[-1]["t_s"]


def test_mission_ends_at_its_duration_gates_or_not():
    r = run(mission=short(duration=3.0, after_last_gate=True, linger=5.0))
    assert r.result.completed and r.result.reason.startswith("duration reached with 0 of")
    assert r.rows[-1]["t_s"] == first_cycle_after(3.0 - EPS) and r.rows[-1]["next_gate"] == 0
    r = run(Boat(x1=220.0), mission=short(duration=9.0, after_last_gate=True, linger=5.0))
    assert r.rows[-1]["t_s"] == first_cycle_after(9.0 - EPS)  # the linger never outlasts it
    r = run(Boat(x1=220.0), mission=short(duration=14.0, after_last_gate=False))
    assert _last_gate_at(r) < 10.0 and r.rows[-1]["t_s"] == first_cycle_after(14.0 - EPS)


# --- failures on the way out -------------------------------------------------------------------

@pytest.mark.parametrize(("silent", "stage"), [(lambda t: False, "send"),
                                               (lambda t: t > 0.5, "safe")])
def test_a_link_failing_mid_flight_hands_back_and_raises_nothing(silent, stage):
    r = run(Boat(silent=silent), mission=short(duration=10), fail_send_after=2.0)
    assert r.result.reason == "link failed: cannot send on fake: the port is gone"
    assert r.link.kinds()[-3] == stage and r.link.sent[-2:] == HAND_BACK
    assert r.result.handed_back and r.result.summary is not None
    assert "link failed: cannot send on fake: the port is gone: overrides released" in r.events


def test_an_end_mode_switch_failing_is_reported_as_an_incomplete_hand_back():
    r = run(mission=short(duration=1), fail_set_mode=True)
    assert r.result.completed
    assert r.link.sent[-2:] == HAND_BACK  # released first, whatever the mode switch does
    assert r.events[-1] == ("hand-back incomplete: the autopilot did not answer the request "
                            "to switch to HOLD")


def test_a_release_failing_is_reported_and_not_counted_as_handed_back():
    r = run(mission=short(duration=1), fail_release=True)
    assert not r.result.handed_back and "mode" not in r.link.kinds()
    assert r.events[-1] == "hand-back incomplete: cannot send on fake: the port is gone"


# --- on the wall clock: a cycle on fresh telemetry -------------------------------------------
# These wait for real (tens of milliseconds): what they test is when a wait ends.

def test_a_new_state_is_a_new_position_and_a_new_attitude():
    box = TelemetryBox()
    box.update(position_at=1.0, attitude_at=1.0)
    got: list[bool] = []
    waiter = threading.Thread(target=lambda: got.append(box.wait_fresh(1.0, 1.0, 5.0)))
    waiter.start()
    box.update(position_at=2.0)  # half a state: the attitude is the old one
    waiter.join(0.02)
    assert waiter.is_alive()
    box.update(attitude_at=2.0)
    waiter.join(2.0)
    assert got == [True]
    assert not box.wait_fresh(2.0, 1.0, timeout=0.0)


def _wait(clock: WallClock, link: FakeLink, t: float, opens: float = -math.inf,
          feed_after: float | None = None, stop_after: float | None = None,
          used=None) -> float:
    """Wall seconds ``clock.wait_until`` took, a new state arriving ``feed_after`` seconds in;
    ``used``: the last cycle's telemetry (default: the link's now)."""
    stop = threading.Event()
    used = used or link.telemetry()
    timers = []
    if feed_after is not None:
        timers.append(threading.Timer(feed_after, lambda: link.box.update(
            position_at=time.monotonic(), attitude_at=time.monotonic())))
    if stop_after is not None:
        timers.append(threading.Timer(stop_after, stop.set))
    waiter = threading.Thread(target=clock.wait_until, args=(t, link, stop), daemon=True,
                              kwargs={"fresh_after": used, "opens": opens})
    start = time.monotonic()
    for timer in [*timers, waiter]:
        timer.start()
    waiter.join(2.0)  # a wait that does not end fails the test, not the run
    took = time.monotonic() - start if not waiter.is_alive() else math.inf
    stop.set()
    for timer in timers:
        timer.cancel()
    return took


def _link_with_state() -> FakeLink:
    link = FakeLink()
    link.box.update(position_at=time.monotonic(), attitude_at=time.monotonic())
    return link


def test_the_wait_ends_when_a_new_state_arrives_not_at_the_tick():
    clock, link = WallClock(), _link_with_state()
    took = _wait(clock, link, t=clock.now() + 2.0, feed_after=0.01)
    assert 0.01 <= took < 1.0


def test_the_wait_ends_at_the_tick_when_the_telemetry_is_late():
    clock, link = WallClock(), _link_with_state()
    took = _wait(clock, link, t=clock.now() + 0.03)
    assert 0.03 <= took < 1.0
    assert _wait(clock, link, t=clock.now() - 1.0) < 0.01  # a tick already past: at once


def test_the_wait_never_ends_before_the_period_opens():
    clock, link = WallClock(), _link_with_state()
    used = link.telemetry()
    link.box.update(position_at=time.monotonic(), attitude_at=time.monotonic())
    took = _wait(clock, link, t=clock.now() + 2.0, opens=clock.now() + 0.03, used=used)
    assert 0.03 <= took < 1.0  # new telemetry waiting: at the opening, not before


def test_the_wait_ends_on_a_stop_request():
    clock, link = WallClock(), _link_with_state()
    assert _wait(clock, link, t=clock.now() + 5.0, stop_after=0.01) < 1.0


@dataclass
class WallLink(FakeLink):
    """Notes, at each command, how long ago (wall) the state it acted on arrived."""

    lag: list[float] = field(default_factory=list)

    def send(self, rudder: float, sail: float) -> Actuation:
        self.lag.append(time.monotonic() - self.box.get().position_at)
        return super().send(rudder, sail)


SCALE = 3.0  # the SITL's speed-up, as it were: a mission period is 33 ms of wall time
WALL_PERIOD = PERIOD / SCALE


def fly_fed(duration: float, report_at: Callable[[int], float | None]) -> tuple[FlightResult,
                                                                                 WallLink]:
    """Fly on the wall clock, the boat reporting at wall time ``report_at(k)`` after the
    start for k = 0, 1, ... until it says None; stopped if it is not over in 5 s."""
    boat, link, clock = Boat(every=0.0), WallLink(), WallClock(scale=SCALE)
    done, stop = threading.Event(), threading.Event()

    def feed() -> None:
        k = 0
        while (at := report_at(k)) is not None:
            if done.wait(max(0.0, clock._t0 + at - time.monotonic())):
                return
            boat.report(clock.now(), link.box, arrived=time.monotonic())
            k += 1

    boat.report(0.0, link.box, arrived=time.monotonic())
    feeder, watchdog = threading.Thread(target=feed), threading.Timer(5.0, stop.set)
    feeder.start()
    watchdog.start()
    try:
        result = fly(short(duration=duration), link, FRAME, clock, LoopSettings(), stop,
                     on_event=lambda _: None)
    finally:
        done.set()
        watchdog.cancel()
        feeder.join()
    return result, link


def test_on_the_wall_clock_each_command_follows_its_telemetry_at_most_once_a_period():
    """The boat reports half a period off the loop's tick for 0.6 s, then falls silent: the
    commands follow each report at once (a tick would leave them half a period late), one a
    period; then the tick carries on alone (dead reckoning, the stale rules every period)."""
    result, link = fly_fed(1.0, lambda k: (k + 0.5) * WALL_PERIOD if k < 6 else None)
    assert result.completed
    assert result.cycles <= round(1.0 / PERIOD) + 2  # one a period, the first at 0, the last
    fed = sorted(link.lag[1:7])  # the cycles on the six reports
    assert fed[len(fed) // 2] < WALL_PERIOD / 4, link.lag
    assert 3 <= result.cycles - 7 <= 5  # the silent 0.4 s: the tick, once a period


def test_telemetry_out_of_phase_with_the_grid_moves_the_grid_to_it():
    """A report right after the start uses the first period; the rest come at the loop's
    rate half a period before each period opens, each arriving in a period already used. The
    grid moves into phase: the commands follow their reports at once, not half a period late
    (and the loop does not wake twice a cycle), still one a period."""
    result, link = fly_fed(1.0, lambda k: 0.25 * WALL_PERIOD if k == 0
                           else (k - 0.4) * WALL_PERIOD if k < 9 else None)
    assert result.completed
    assert result.cycles <= round(1.0 / PERIOD) + 2
    fed = sorted(link.lag[3:9])  # once moved (the cycle that finds the phase is late)
    assert fed[len(fed) // 2] < WALL_PERIOD / 4, link.lag


def test_telemetry_faster_than_the_rate_still_one_cycle_a_period():
    """A ground station asked for 40 Hz: the 10 Hz law still runs ten times a second."""
    result, _ = fly_fed(0.6, lambda k: (k + 1) * WALL_PERIOD / 4 if k < 100 else None)
    assert result.completed
    # one in each period of the grid (0.6 s: six), and the first at 0 and the one past the end
    slots = round(0.6 / PERIOD)
    assert slots <= result.cycles <= slots + 2


# --- the board's channel map -----------------------------------------------------------------

BOARD = {"RCMAP_ROLL": 1, "RCMAP_THROTTLE": 3, "RC1_DZ": 30, "RC3_DZ": 50, **{
    f"RC{n}_{k}": v for n in (1, 3, 9) for k, v in
    (("MIN", 1100), ("TRIM", 1500), ("MAX", 1900), ("REVERSED", 0), ("OPTION", 0))}}


def test_board_map_reads_the_steering_and_sail_channels():
    pwm = board_pwm_map(FakeLink(params={**BOARD, "RC1_REVERSED": 1}), MISSION)
    assert (pwm.rudder.number, pwm.rudder.min, pwm.rudder.reversed) == (1, 1100, True)
    assert (pwm.sail.number, pwm.sail.max) == (3, 1900)
    assert (pwm.rudder_deadzone, pwm.sail_deadzone) == (30, 50)  # each channel its own RCn_DZ


@pytest.mark.parametrize(("name", "role"), [("RCMAP_ROLL", "steering"),
                                            ("RCMAP_THROTTLE", "the mainsail")])
def test_a_channel_past_eight_is_refused_in_one_line(name, role):
    with pytest.raises(LinkError) as err:
        board_pwm_map(FakeLink(params={**BOARD, name: 9}), MISSION)
    assert str(err.value) == (f"{name} = 9: an RC override reaches channels 1..8 only; map "
                              f"{role} to 1..8")


@pytest.mark.parametrize("number", [0, 9])
def test_the_ardupilot_link_never_overrides_a_channel_it_cannot_reach(number):
    from companion.link.ardupilot import ArduPilotLink

    link = ArduPilotLink("udpin:127.0.0.1:9", pwm=PwmMap(rudder=Channel(number)))
    with pytest.raises(LinkError, match=r"channels 1\.\.8 only"):
        link.send(0.1, 0.2)  # refused before anything reaches the (unopened) connection


# --- what the record says was sent -------------------------------------------------------------

def test_the_record_holds_pwm_only_where_pwm_was_sent(tmp_path):
    ardupilot = run(mission=short(duration=0.5)).rows
    px4 = run(mission=short(duration=0.5), autopilot="px4").rows
    for rows in (ardupilot, px4):
        assert all(-1.0 <= r["rudder_out"] <= 1.0 and -1.0 <= r["sail_out"] <= 1.0 for r in rows)
        assert {r["rudder_out"] for r in rows} - {0.0}, "the rudder never moved"
    assert all(1000 <= r["rudder_pwm"] <= 2000 and 1500 <= r["sail_pwm"] <= 2000
               for r in ardupilot)
    assert all(r["rudder_pwm"] is None and r["sail_pwm"] is None for r in px4)
    write_record(tmp_path / "px4.csv", "paper-slalom", px4)
    c = read_record(tmp_path / "px4.csv").columns
    assert np.isnan(c["rudder_pwm"]).all() and np.isnan(c["sail_pwm"]).all()
    assert c["rudder_out"] == pytest.approx([r["rudder_out"] for r in px4], abs=1e-6)


OLD_HEADER = ("t_s,x1_m,x2_m,heading_rad,speed_mps,wind_speed_mps,wind_toward_rad,"
              "omega_hat_radps,rudder_rad,sail_rad,rudder_pwm,sail_pwm,next_gate,cross_track_m")


@pytest.mark.parametrize(("pwm", "out"), [
    ("-0.5,0.2", (-0.5, 0.2, math.nan, math.nan)),  # PX4 wrote its -1..1 values there
    ("1235,1660", (-0.5, 0.2, 1235.0, 1660.0)),  # ArduPilot: PWM, *_out from the angles
])
def test_a_record_from_before_the_out_columns_reads_into_them(tmp_path, pwm, out):
    sail = 0.6 * math.pi / 2  # 2 * 0.6 - 1 = 0.2
    path = tmp_path / "old.csv"
    path.write_text("# slalom-companion record; mission: paper-slalom\n" + OLD_HEADER + "\n"
                    f"0.1,1,2,0,1,2,-1.57,0,{-math.pi / 8},{sail},{pwm},0,0.5\n")
    c = read_record(path).columns
    got = (c["rudder_out"][0], c["sail_out"][0], c["rudder_pwm"][0], c["sail_pwm"][0])
    assert got == pytest.approx(out, nan_ok=True)


def test_an_old_offline_record_gains_only_blank_columns(tmp_path):
    path = tmp_path / "sim.csv"
    path.write_text("# slalom-companion record; mission: paper-slalom\n" + OLD_HEADER + "\n"
                    "0.1,1,2,0,1,2,-1.57,0,0.1,0.2,,,0,0.5\n")
    c = read_record(path).columns
    assert set(COLUMNS) <= set(c)
    assert all(np.isnan(c[k][0]) for k in ("rudder_out", "sail_out", "rudder_pwm", "sail_pwm"))


# --- a stop request after a takeover the loop has not seen yet ----------------------------------

def test_a_stop_after_an_unseen_takeover_releases_and_leaves_the_pilots_mode():
    # stop set at the cycle of t = 1.0; the pilot switches before the next cycle looks
    r = run(Boat(takeover_at=1.0 + 0.5 * PERIOD), mission=short(duration=10), stop_at=1.0)
    assert r.result.reason == "stopped" and not r.result.handed_back
    assert blocks(r.link.kinds()) == ["send", "release"]  # no switch to the end mode
    assert r.events[-1] == ("stopped: overrides released; the pilot switched to ACRO: the "
                            "mode is left as it is")


def test_calibrates_hand_back_is_the_loops_and_leaves_the_pilots_mode(capsys):
    from companion.app.run import _hand_back_quietly

    link = FakeLink()
    link.box.update(mode="ACRO")
    _hand_back_quietly(link, "HOLD")
    assert link.kinds() == ["release"]
    link = FakeLink()
    _hand_back_quietly(link, "HOLD")
    assert link.sent == HAND_BACK


# --- the autopilot's heartbeat -------------------------------------------------------------------

def test_heartbeats_stopping_while_positions_come_hand_back_with_the_reason():
    r = run(Boat(beats=lambda t: t < 1.0), mission=short(duration=10))
    assert r.result.reason.startswith("autopilot heartbeat lost (3.")
    assert r.result.reason.endswith("s since the last): its mode is unknown")
    assert blocks(r.link.kinds()) == ["send", "safe", "release", "mode"]
    assert r.link.when("release")[0] == pytest.approx(r.last_report_before(1.0) + 3.0,
                                                      abs=PERIOD + EPS)


def test_the_heartbeat_bound_is_the_release_limit_when_longer():
    r = run(Boat(beats=lambda t: t < 1.0), mission=short(duration=10),
            settings=LoopSettings(stale_after=2.0, release_after=2.0))
    assert r.result.reason.startswith("autopilot heartbeat lost (4.")


# --- one channel for the rudder and the sail, a mainsail past 8 -----------------------------------

def test_the_rudder_and_the_sail_on_one_board_channel_are_refused_in_one_line():
    with pytest.raises(LinkError) as err:
        board_pwm_map(FakeLink(params={**BOARD, "RCMAP_THROTTLE": 1}), MISSION)
    assert str(err.value).startswith("the rudder and the mainsail are both on channel 1: ")
    assert "\n" not in str(err.value)


def test_a_mainsail_option_past_eight_is_refused_not_passed_over_for_the_throttle():
    with pytest.raises(LinkError) as err:
        board_pwm_map(FakeLink(params={**BOARD, "RC9_OPTION": 207}), MISSION)
    assert str(err.value).startswith("RC9_OPTION = 207 (MainSail): an RC override reaches "
                                     "channels 1..8 only; ")
    pwm = board_pwm_map(FakeLink(params={**BOARD, "RC3_OPTION": 207}), MISSION)
    assert pwm.sail.number == 3


def test_a_mission_with_the_rudder_and_the_sail_on_one_channel_is_refused(tmp_path):
    import yaml

    from companion.mission import MissionError
    from companion.mission.shipped import find_shipped

    doc = yaml.safe_load(find_shipped("paper-slalom").read_text())
    doc["companion"] = {"rudder": {"channel": 2}, "sail": {"channel": 2}}
    path = tmp_path / "shared.yaml"
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(MissionError, match=r"companion\.sail: channel 2 is the rudder's too"):
        load_mission(path)


def test_everything_silent_is_telemetry_lost_not_the_heartbeat():
    r = run(Boat(silent=lambda t: t > 1.05, beats=lambda t: t < 0.5), mission=short(duration=10))
    assert r.result.reason.startswith("telemetry lost (3.")


# --- a race course: an item missed ------------------------------------------------------------

@dataclass
class StraightBoat(Boat):
    """Sails along x2 = 0 toward +x1, whatever it is told."""

    def position(self, t: float) -> tuple[float, float, float]:
        return self.x1 + self.speed * t, 0.0, 0.0


@pytest.mark.parametrize(("centers", "missed", "passed"), [
    # gate 2 30 m beside the line: gate 3, on it, is passed first (the tracker looks one
    # ahead), which leaves gate 2 missed
    (((0, 0), (40, 30), (80, 0), (120, 0)), (1,), (0, 2, 3)),
    # gates 2 and 3 beside it: the boat leaves gate 2's part of the course 10 m past its end
    # (BEYOND_M), and gate 4 passed first leaves gate 3 missed
    (((0, 0), (40, 30), (80, 30), (120, 0), (160, 0)), (1, 2), (0, 3, 4)),
], ids=["looked past", "left behind"])
def test_an_item_the_boat_sails_past_is_said_missed_at_once_and_the_next_ones_count(
        centers, missed, passed, tmp_path):
    """Whatever it is told, the boat sails a straight line that misses some gates: each is
    said missed (a WARNING to the ground station) as the boat leaves it behind, before the
    next gate passed, and the summary has them missed and the others passed."""
    path = tmp_path / "beside.yaml"
    path.write_text(yaml.safe_dump({
        "name": "beside", "path": {"kind": "through_gates"},
        "gates": [{"center": list(c), "width_m": 5, "direction_deg": 0} for c in centers],
        "wind": {"speed_mps": 3, "from_compass_deg": 0}, "boat": {"model": "paper"},
        "end": {"after_last_gate": True, "linger_s": 2, "duration_s": 150}}))
    r = run(StraightBoat(), mission=load_mission(path))
    n = len(centers)
    said = [(str(e), getattr(e, "severity", None)) for e in r.events]
    told = [(text.split(" at t = ")[0], severity) for text, severity in said
            if text.startswith("gate ") and " at t = " in text]
    want = sorted([(f"gate {g + 1}/{n} missed", WARNING) for g in missed]
                  + [(f"gate {g + 1}/{n} passed", INFO) for g in passed],
                  key=lambda item: int(item[0].split()[1].split("/")[0]))
    assert told == want
    assert all("sailing on to the next" in text for text, _ in said if " missed at " in text)
    assert r.result.completed and r.result.summary is not None
    assert r.result.summary.gates_passed == passed
    assert r.result.summary.gates_missed == missed


# --- lockstep: one command per state --------------------------------------------------------

def _lockstep_link(position_at: float) -> FakeLink:
    link = FakeLink()
    link.box.update(position_at=position_at, attitude_at=position_at, boot_time=10.0,
                    latitude_deg=48.0, longitude_deg=-4.0, yaw_ned=0.0, position_ready=True)
    return link


def _answer_after(link: FakeLink, delay: float, boot_time: float) -> threading.Thread:
    def answer() -> None:
        time.sleep(delay)
        now = time.monotonic()
        link.box.update(position_at=now, attitude_at=now, boot_time=boot_time)
    thread = threading.Thread(target=answer)
    thread.start()
    return thread


def test_lockstep_waits_for_a_late_answer_rather_than_cycle_again_on_the_same_state():
    """The SITL's answer comes 0.3 s late, longer than the 0.15 s a re-send used to wait: the
    wait ends with it, not before (a second cycle on the old state would step the SITL twice
    on one state)."""
    link = _lockstep_link(time.monotonic())
    clock = LockstepClock(link, patience=1.0)
    assert clock.now() == 0.0  # the autopilot's time, from its first position
    late = _answer_after(link, 0.3, 10.1)
    clock.wait_until(0.1, link, threading.Event(), fresh_after=link.telemetry())
    answered = clock.now()  # as the wait ended, before the answer's thread is joined
    late.join()
    assert answered == pytest.approx(0.1)


def test_lockstep_silent_the_wait_ends_once_the_telemetry_is_stale_then_a_cycle_a_resend():
    """No answer: the wait ends once the newest telemetry is ``patience`` old (the loop's
    staleness rules then act), and with it already that old, after RESEND_S each time (no
    busy loop); a mode the pilot chose ends it at once."""
    link = _lockstep_link(time.monotonic() - 0.6)
    clock = LockstepClock(link, patience=0.8)
    clock.now()
    clock.wait_until(0.1, link, threading.Event(), fresh_after=link.telemetry())
    assert clock.age(link.telemetry()) >= 0.8 and clock.now() == 0.0
    began = time.monotonic()
    clock.wait_until(0.1, link, threading.Event(), fresh_after=link.telemetry())
    assert time.monotonic() - began >= RESEND_S
    switch = threading.Timer(0.1, lambda: link.box.update(mode="ACRO"))
    fresh = _lockstep_link(time.monotonic())
    link.box.update(position_at=fresh.box.get().position_at,
                    attitude_at=fresh.box.get().attitude_at)
    switch.start()
    clock.wait_until(0.1, link, threading.Event(), fresh_after=link.telemetry())
    switch.join()
    assert link.telemetry().mode == "ACRO"
    assert clock.age(link.telemetry()) < 0.8  # it ended for the mode, not for the age
