"""The loop's safety rules, fast: the real mission, state estimate and law, a fake link that
records what it is sent and a fake clock that advances simulated time without sleeping."""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field, replace

import numpy as np
import pytest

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
    reported_at: float = -math.inf

    def position(self, t: float) -> tuple[float, float, float]:
        x1 = self.x1 + self.speed * t
        a, w = 10.0, 10.0  # the paper's x2 = A sin(x1 / L)
        return x1, a * math.sin(x1 / w), math.atan(a / w * math.cos(x1 / w))

    def report(self, t: float, box: TelemetryBox) -> None:
        if t >= self.takeover_at and box.get().mode == "MANUAL":
            box.update(mode="ACRO")
        if self.silent(t) or t - self.reported_at < self.every - 1e-9:
            return
        self.reported_at = t
        x1, x2, heading = self.position(t)
        lat, lon = FRAME.to_geodetic(x1, x2)
        yaw = float(heading_to_compass(heading, FRAME.x1_bearing_deg))
        north, east = math.cos(yaw) * self.speed, math.sin(yaw) * self.speed
        box.update(position_at=t, boot_time=t, latitude_deg=lat, longitude_deg=lon,
                   velocity_north=north, velocity_east=east, attitude_at=t, yaw_ned=yaw,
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
    fail_send_after: float = math.inf  # [s] of sends: LinkError from then on
    fail_set_mode: bool = False
    params: dict[str, float] = field(default_factory=dict)
    clock: FakeClock | None = None

    def __post_init__(self) -> None:
        self.box.update(mode="MANUAL", armed=True, heartbeat_at=0.0)

    def open(self, timeout: float) -> None: ...

    def telemetry(self):
        return self.box.get()

    def wait_telemetry(self, after_boot_time: float, timeout: float):
        return self.box.wait_position(after_boot_time, timeout)

    def request_rates(self, hz: float) -> None: ...

    def read_param(self, name: str, timeout: float = 0.3, tries: int = 10) -> float | None:
        return self.params.get(name)

    def set_mode(self, mode: str, timeout: float = 3.0) -> None:
        self.sent.append(("mode", mode))
        if self.fail_set_mode:
            raise LinkError(f"the autopilot did not answer the request to switch to {mode}")
        self.box.update(mode=mode)

    def arm(self, timeout: float = 5.0) -> None: ...

    def _send(self, kind: str, rudder: float, sail: float) -> Actuation:
        if self.clock is not None and self.clock.t >= self.fail_send_after:
            raise LinkError("cannot send on fake: the port is gone")
        self.sent.append((kind, rudder, sail))
        pwm = ((rudder_pwm(rudder, PwmMap()), sail_pwm(sail, PwmMap()))
               if self.autopilot == "ardupilot" else ())  # PX4 takes no PWM
        return Actuation(normalized_rudder(rudder), 2.0 * normalized_sail(sail) - 1.0, *pwm)

    def send(self, rudder: float, sail: float) -> Actuation:
        return self._send("send", rudder, sail)

    def send_safe(self) -> Actuation:
        return self._send("safe", 0.0, math.pi / 2)

    def release(self) -> None:
        self.sent.append(("release",))

    def close(self) -> None: ...

    def kinds(self) -> list[str]:
        return [s[0] for s in self.sent]


@dataclass
class Run:
    result: FlightResult
    link: FakeLink
    clock: FakeClock
    events: list[str]
    rows: list[dict]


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
        if row["t_s"] >= stop_at:
            stop.set()

    result = fly(mission, link, FRAME, clock, settings or LoopSettings(), stop,
                 on_event=events.append, on_row=on_row)
    return Run(result, link, clock, events, rows)


def short(mission: Mission = MISSION, duration: float = 3.0, **end) -> Mission:
    return replace(mission, end=replace(EndSpec(duration, False), **end))


# --- the board's channel map -----------------------------------------------------------------

BOARD = {"RCMAP_ROLL": 1, "RCMAP_THROTTLE": 3, "RC1_DZ": 30, **{
    f"RC{n}_{k}": v for n in (1, 3, 9) for k, v in
    (("MIN", 1100), ("TRIM", 1500), ("MAX", 1900), ("REVERSED", 0), ("OPTION", 0))}}


def test_board_map_reads_the_steering_and_sail_channels():
    pwm = board_pwm_map(FakeLink(params={**BOARD, "RC1_REVERSED": 1}), MISSION)
    assert (pwm.rudder.number, pwm.rudder.min, pwm.rudder.reversed) == (1, 1100, True)
    assert (pwm.sail.number, pwm.sail.max, pwm.deadzone) == (3, 1900, 30)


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
