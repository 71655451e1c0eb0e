"""The live loop tacks (issue 7): the real loop, mission, estimate and guidance against a fake
link whose boat is the mission's own model, integrated in-process with the commands the loop
sends (closed loop), on a fake clock that moves only when the loop waits. No process, no
socket: seconds for a whole upwind slalom."""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, replace

import numpy as np
import pytest

from companion.app.loop import LoopSettings, fly
from companion.app.records import read_record, write_record
from companion.core.frames import Wind, heading_to_compass, velocity_to_ned
from companion.core.tacking import BEAT, FOLLOW, RECOVER, RUN
from companion.link.telemetry import estimate
from companion.mission import Start, load_mission, parse_mission
from companion.sim.models import make_model, rk4_step
from companion.sim.simulate import simulate
from tests.test_loop_rules import FRAME, FakeLink

REALISTIC = load_mission("realistic-slalom")


def _in_wind(from_deg: float, mission=REALISTIC):
    return replace(mission, wind=Wind.from_compass(mission.wind.speed, from_deg))


class ModelClock:
    """Mission time that moves only when the loop waits; meanwhile the mission's boat model is
    integrated with the last command the link was sent, and the telemetry box gets the boat
    as the autopilot reports it (position, NED velocity, yaw, yaw rate; the wind from
    ``wind_at(t)`` as a WIND message, if given)."""

    scale = 1.0

    def __init__(self, mission, link: FakeLink, wind_at=None):
        self.mission, self.link, self.wind_at = mission, link, wind_at
        self.model = make_model(mission.boat.model, dict(mission.boat.params))
        s = mission.start
        self.x = tuple(self.model.initial_state(s.x1, s.x2, s.heading, s.speed))
        self.t = 0.0
        self._report()

    def _wind(self) -> Wind:
        return self.wind_at(self.t) if self.wind_at else self.mission.wind

    def _report(self) -> None:
        x1, x2, theta, v = (float(c) for c in self.x[:4])
        lat, lon = FRAME.to_geodetic(x1, x2)
        north, east = velocity_to_ned(v, theta, FRAME.x1_bearing_deg)
        rate = (self.model.derivative(self.x, self._command(), self._wind())[2])
        extra = {}
        if self.wind_at is not None:
            w = self._wind()
            extra = {"wind_at": self.t, "wind_speed": w.speed,
                     "wind_from_compass_deg": w.from_compass_deg(FRAME.x1_bearing_deg)}
        self.link.box.update(
            position_at=self.t, boot_time=self.t, latitude_deg=lat, longitude_deg=lon,
            velocity_north=float(north), velocity_east=float(east), attitude_at=self.t,
            yaw_ned=float(heading_to_compass(theta, FRAME.x1_bearing_deg)),
            yaw_rate_ned=-float(rate), position_ready=True, heartbeat_at=self.t, **extra)

    def _command(self) -> tuple[float, float]:
        sends = [s for s in self.link.sent if s[0] in ("send", "safe")]
        return (sends[-1][1], sends[-1][2]) if sends else (0.0, 0.0)

    def now(self) -> float:
        return self.t

    def sample_time(self, tel) -> float:
        return tel.position_at

    scale = 1.0

    def age(self, tel) -> float:
        return self.t - tel.sampled_at

    def since(self, at: float) -> float:
        return self.t - at

    def align(self, t: float, tel, period: float) -> float:
        return t  # mission time moves only as the loop waits: the grid is its own

    def wait_until(self, t: float, link, stop: threading.Event, **_fresh) -> None:
        u, dt = self._command(), self.mission.step
        while self.t < t - 1e-9:
            h = min(dt, t - self.t)
            self.x = tuple(rk4_step(self.model, self.x, u, self._wind(), h))
            self.t += h
        self._report()


@dataclass
class Flown:
    result: object
    rows: list[dict]
    events: list[str]

    def column(self, name: str) -> np.ndarray:
        return np.array([np.nan if r[name] is None else r[name] for r in self.rows], float)


def _fly(mission, wind_at=None) -> Flown:
    link = FakeLink()
    clock = ModelClock(mission, link, wind_at)
    link.clock = clock
    rows, events = [], []
    result = fly(mission, link, FRAME, clock, LoopSettings(), threading.Event(),
                 on_event=events.append, on_row=rows.append)
    return Flown(result, rows, events)


def test_the_live_loop_beats_upwind_like_the_simulator_and_records_mode_and_tack():
    mission = _in_wind(90.0)  # from the east: the path (toward +x1, east) is dead upwind
    flown = _fly(mission)
    s = flown.result.summary
    assert flown.result.completed and s.all_gates, s.gates_missed
    mode, tack = flown.column("mode"), flown.column("tack")
    assert set(np.unique(mode)) <= {0, 1, 2, 3} and set(np.unique(tack)) <= {-1, 1}
    assert (mode == BEAT).mean() > 0.3  # most of it is a beat
    tacks = np.count_nonzero((np.diff(tack) != 0) & (mode[1:] == BEAT))
    assert tacks >= 6
    assert sum("tack at t = " in e for e in flown.events) == tacks
    assert any(e.startswith("upwind at t = ") for e in flown.events)
    # the same guidance as the simulator: the same time to the last gate (365.7 s both here)
    sim = simulate(mission).summary()
    assert s.time_to_last_gate == pytest.approx(sim.time_to_last_gate, rel=0.02)


def test_a_light_air_run_is_said_when_it_begins_and_at_each_gybe():
    """The ArduPilot-like boat 150 m dead downwind in 1 m/s, where its polar runs at 151 deg
    on both gybes (RUN): the live loop says the run once when it begins and each gybe once,
    as it says a beat and its tacks (it said neither)."""
    from tests.test_tacking import _RUN_YAML

    mission = parse_mission(_RUN_YAML.replace("WIND", "1.0").replace("-400", "-150"),
                            "run.yaml")
    flown = _fly(mission)
    assert flown.result.summary.all_gates, flown.result.summary.gates_missed
    mode, tack = flown.column("mode"), flown.column("tack")
    running = (mode[1:] == RUN) & (mode[:-1] == RUN)
    gybes = np.count_nonzero(running & (np.diff(tack) != 0))
    assert gybes >= 2
    assert sum(e.startswith("gybe at t = ") for e in flown.events) == gybes
    begins = np.count_nonzero((mode[1:] == RUN) & (mode[:-1] != RUN)) + int(mode[0] == RUN)
    assert sum("running on" in e for e in flown.events) == begins >= 1
    assert not any("tack at t = " in e for e in flown.events)


def test_a_reach_follows_the_paper_law_and_never_beats():
    flown = _fly(_in_wind(0.0))  # from the north: a beam reach along the path
    assert flown.result.summary.all_gates
    assert np.all(flown.column("mode") == FOLLOW)
    assert not any("tack" in e or "irons" in e for e in flown.events)


def test_a_mid_run_wind_shift_of_60_deg_turns_the_reach_into_a_beat():
    """The autopilot's WIND goes from the north (a reach) to 60 deg at t = 40 s: the tack
    decisions follow the reported wind, not the mission's."""
    mission = _in_wind(0.0)
    shifted = Wind.from_compass(mission.wind.speed, 60.0)

    def wind_at(t: float) -> Wind:
        return mission.wind if t < 40.0 else shifted

    flown = _fly(mission, wind_at)
    t, mode = flown.column("t_s"), flown.column("mode")
    assert flown.result.summary.all_gates, flown.result.summary.gates_missed
    assert np.all(mode[t < 40.0] == FOLLOW)
    assert np.any(mode[t >= 40.0] == BEAT)
    toward = flown.column("wind_toward_rad")
    assert toward[t > 41.0] == pytest.approx(shifted.toward, abs=1e-6)
    assert "wind: from the autopilot WIND message" in flown.events


def test_from_a_start_head_to_wind_at_rest_it_gets_out_of_irons(tmp_path):
    mission = _in_wind(90.0)
    mission = replace(mission, start=Start(-10.0, -2.0, 0.0, 0.0))  # bow east, into the wind
    flown = _fly(mission)
    mode, speed = flown.column("mode"), flown.column("speed_mps")
    assert mode[0] == RECOVER or mode[1] == RECOVER
    assert any(e.startswith("in irons at t = ") for e in flown.events)
    assert speed[: 100].min() < 0.0  # it makes sternway (the estimate's speed is signed)
    assert flown.result.summary.all_gates
    # the record keeps mode and tack
    path = tmp_path / "run.csv"
    write_record(path, mission.source, flown.rows)
    c = read_record(path).columns
    assert np.array_equal(c["mode"], mode) and np.array_equal(c["tack"], flown.column("tack"))


def test_the_paper_boat_does_not_tack_and_records_blank_modes():
    paper = load_mission("paper-slalom")
    flown = _fly(replace(paper, end=replace(paper.end, duration=5.0)))
    assert all(r["mode"] is None and r["tack"] is None for r in flown.rows)


def test_the_estimate_sees_sternway():
    from companion.link.telemetry import Telemetry

    yaw = math.radians(30.0)
    back = Telemetry(latitude_deg=48.38, longitude_deg=-4.49, velocity_north=-math.cos(yaw),
                     velocity_east=-math.sin(yaw), yaw_ned=yaw)
    assert estimate(back, FRAME, 0.0).speed == pytest.approx(-1.0)


def test_the_loop_takes_the_missions_guidance_from_the_core_not_the_simulator():
    import ast
    from pathlib import Path

    import companion.app.loop as loop
    import companion.core.tacking as tacking
    import companion.sim.simulate as simulate

    tree = ast.parse(Path(loop.__file__).read_text(encoding="utf-8"))
    imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    imported |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    assert not [m for m in imported if m and m.startswith("companion.sim")]
    assert simulate.tacking_for is tacking.tacking_for  # one definition, the simulator's too
    assert simulate.corridor_for is tacking.corridor_for
