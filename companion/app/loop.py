"""The companion's control loop: newest telemetry -> state -> law -> rudder and sail -> link.

Runs at the mission's rate on a clock it is given: :class:`WallClock` (monotonic, optionally
scaled for a faster-than-real-time SITL) or :class:`LockstepClock` (the autopilot's own time,
for a lockstep SITL whose time advances only as it is served). Safety rules, in order, every
cycle:

1. the pilot switched away from the steering mode -> stop commanding at once, send nothing
   more (the autopilot is in charge);
2. telemetry older than ``stale_after`` -> rudder centred, sail eased;
   older than ``stale_after + release_after`` -> release every override and hand back;
3. a stop request (Ctrl-C, SIGTERM) or the mission's end -> release every override and switch
   to the end mode.
"""

from __future__ import annotations

import contextlib
import math
import statistics
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from companion.core.frames import Wind
from companion.core.gates import GateTracker
from companion.core.geo import LocalFrame
from companion.core.law import control_step
from companion.core.metrics import RunSummary, summarize
from companion.link.base import Link, LinkError
from companion.link.telemetry import Telemetry, estimate, telemetry_wind
from companion.mission import Mission

__all__ = ["FlightResult", "LockstepClock", "LoopSettings", "WallClock", "fly"]


@dataclass(frozen=True)
class LoopSettings:
    stale_after: float = 1.0  # [s] of mission time: telemetry older -> safe commands
    release_after: float = 2.0  # [s] more -> release the overrides and hand back
    end_mode: str = "HOLD"
    wind_source: str = "auto"  # auto: the autopilot's WIND when present, else the mission's


class WallClock:
    """Mission time from the monotonic clock, ``scale`` times faster (a SITL's speed-up)."""

    def __init__(self, scale: float = 1.0, monotonic: Callable[[], float] = time.monotonic):
        self.scale, self._monotonic = scale, monotonic
        self._t0 = monotonic()

    def now(self) -> float:
        return (self._monotonic() - self._t0) * self.scale

    def sample_time(self, tel: Telemetry) -> float:
        return (tel.position_at - self._t0) * self.scale

    def age(self, tel: Telemetry) -> float:
        return (self._monotonic() - tel.sampled_at) * self.scale

    def wait_until(self, t: float, link: Link, stop: threading.Event) -> None:
        delay = (t - self.now()) / self.scale
        if delay > 0:
            stop.wait(delay)


class LockstepClock:
    """Mission time is the autopilot's time of its newest position (a lockstep SITL)."""

    def __init__(self, link: Link, monotonic: Callable[[], float] = time.monotonic,
                 scale: float = 1.0):
        self._link, self._monotonic, self.scale = link, monotonic, scale
        self._t0: float | None = None

    def _boot(self, tel: Telemetry) -> float:
        if self._t0 is None and math.isfinite(tel.boot_time):
            self._t0 = tel.boot_time
        return tel.boot_time - (self._t0 or 0.0)

    def now(self) -> float:
        return self._boot(self._link.telemetry())

    def sample_time(self, tel: Telemetry) -> float:
        return self._boot(tel)

    def age(self, tel: Telemetry) -> float:
        # staleness in wall seconds: a lockstep peer that stops answering is stale
        return (self._monotonic() - tel.sampled_at) * self.scale

    def wait_until(self, t: float, link: Link, stop: threading.Event) -> None:
        deadline = self._monotonic() + 0.15  # then re-send: a lost packet
        while not stop.is_set() and self.now() < t - 1e-6 and self._monotonic() < deadline:
            link.wait_telemetry(t - 1e-6 + (self._t0 or 0.0), 0.05)


@dataclass
class FlightResult:
    reason: str  # why the loop ended
    handed_back: bool  # overrides released and end mode requested
    summary: RunSummary | None
    cycles: int = 0
    periods: list[float] = field(default_factory=list)  # [s] wall, between cycles
    compute: list[float] = field(default_factory=list)  # [s] wall, telemetry to link.send
    wind_source: str = ""

    @property
    def completed(self) -> bool:
        return self.reason == "mission complete"

    def timing_lines(self) -> list[str]:
        """Wall-clock figures; jitter is the spread of the period about its mean, which holds
        for any clock (real time, a SITL's speed-up, lockstep)."""
        if len(self.periods) < 2:
            return []
        mean = statistics.mean(self.periods)
        return [
            f"loop period       {mean * 1e3:.2f} ms mean (wall clock)",
            f"loop jitter       {statistics.pstdev(self.periods) * 1e3:.2f} ms std, "
            f"{max(abs(p - mean) for p in self.periods) * 1e3:.2f} ms max",
            f"compute per cycle {statistics.mean(self.compute) * 1e6:.0f} us mean, "
            f"{max(self.compute) * 1e6:.0f} us max",
        ]


def fly(
    mission: Mission,
    link: Link,
    frame: LocalFrame,
    clock: WallClock | LockstepClock,
    settings: LoopSettings,
    stop: threading.Event,
    on_event: Callable[[str], None] = print,
    on_row: Callable[[dict], None] | None = None,
) -> FlightResult:
    """Fly ``mission`` through ``link`` until it ends, the pilot takes over, the telemetry is
    lost or ``stop`` is set. The link must be open, in the steering mode."""
    period = 1.0 / mission.rate_hz
    tracker = GateTracker(mission.gates)
    result = FlightResult(reason="", handed_back=False, summary=None)
    fixed_wind = mission.wind or Wind(0.0, 0.0)
    t_next = clock.now()
    last_pos: tuple[float, float] | None = None
    end_at = mission.end.duration
    wall_prev: float | None = None
    wind_said = ""
    stale = False
    times, x1s, x2s, speeds = [], [], [], []

    while True:
        clock.wait_until(t_next, link, stop)
        if stop.is_set():
            result.reason = "stopped"
            break
        wall = time.perf_counter()
        tel = link.telemetry()
        now = clock.now()
        if tel.mode != link.manual_mode:
            # one release gives the pilot the sticks now, not RC_OVERRIDE_TIME later; no
            # command follows it, and no mode change: the pilot chose one
            result.reason = f"pilot took over (mode {tel.mode})"
            with contextlib.suppress(LinkError, OSError):
                link.release()
            on_event(f"{result.reason}: {link.released}; the companion stops commanding")
            return _finish(result, mission, tracker, times, x1s, x2s, speeds)
        age = clock.age(tel)
        if age > settings.stale_after + settings.release_after:
            result.reason = f"telemetry lost ({age:.1f} s old)"
            if not stale:  # a stalled cycle jumped the safe stage: the board still gets it
                with contextlib.suppress(LinkError, OSError):
                    link.send_safe()
            break
        if age > settings.stale_after:
            if not stale:
                on_event(f"telemetry {age:.1f} s old: rudder centred, sail eased")
            stale = True
            try:
                link.send_safe()
            except LinkError as exc:
                result.reason = f"link failed: {exc}"
                break
            t_next = now + period
            continue
        if stale:
            on_event(f"telemetry back ({age:.2f} s old): steering again")
        stale = False

        state = estimate(tel, frame, now - clock.sample_time(tel))
        wind = (telemetry_wind(tel, frame, tel.position_at, 5.0 / clock.scale)
                if settings.wind_source != "mission" else None)
        source = "autopilot WIND" if wind is not None else "mission"
        if source != wind_said:
            on_event(f"wind: from the {source} message" if wind else "wind: the mission's")
            wind_said = source
        wind = wind or fixed_wind
        cmd = control_step(mission.field, mission.gains, state, wind.toward)
        try:
            out = link.send(float(cmd.rudder), float(cmd.sail))
        except LinkError as exc:
            result.reason = f"link failed: {exc}"
            break
        result.compute.append(time.perf_counter() - wall)
        if wall_prev is not None:
            result.periods.append(wall - wall_prev)
        wall_prev = wall

        if last_pos is not None:
            for _, g in tracker.update(last_pos[0], last_pos[1], state.x1, state.x2, now):
                on_event(f"gate {g + 1}/{len(mission.gates)} passed at t = {now:.1f} s")
        last_pos = (state.x1, state.x2)
        times.append(now)
        x1s.append(state.x1)
        x2s.append(state.x2)
        speeds.append(state.speed)
        row = {
            "t_s": now, "x1_m": state.x1, "x2_m": state.x2, "heading_rad": state.heading,
            "speed_mps": state.speed, "wind_speed_mps": wind.speed,
            "wind_toward_rad": wind.toward, "omega_hat_radps": float(cmd.omega_hat),
            "rudder_rad": float(cmd.rudder), "sail_rad": float(cmd.sail),
            "rudder_pwm": out.rudder, "sail_pwm": out.sail,
            "next_gate": int(tracker.next_gate[0]),
            "cross_track_m": float(mission.field.cross_track(state.x1, state.x2)),
        }
        result.cycles += 1
        if on_row is not None:
            on_row(row)
        if mission.end.after_last_gate and tracker.done[0] and end_at > now + mission.end.linger:
            end_at = now + mission.end.linger
        if now >= end_at:
            result.reason = "mission complete"
            break
        t_next += period
        if t_next < now:  # late: skip the missed cycles rather than burst
            t_next = now + period

    result.wind_source = wind_said
    _hand_back(link, settings, result, on_event)
    return _finish(result, mission, tracker, times, x1s, x2s, speeds)


def _hand_back(link: Link, settings: LoopSettings, result: FlightResult,
               on_event: Callable[[str], None]) -> None:
    """Release every override, then ask for the end mode; never raise: this is the exit."""
    try:
        link.release()
        result.handed_back = True
        on_event(f"{result.reason}: {link.released}")
        if link.telemetry().mode != settings.end_mode:
            link.set_mode(settings.end_mode, timeout=2.0)
            on_event(f"switched to {settings.end_mode}")
    except (LinkError, OSError) as exc:
        on_event(f"hand-back incomplete: {exc}")


def _finish(result, mission, tracker, times, x1s, x2s, speeds) -> FlightResult:
    import numpy as np

    if times:
        result.summary = summarize(mission.field, np.array(times), np.array(x1s),
                                   np.array(x2s), np.array(speeds), tracker.pass_time[0])
    return result
