"""The PX4 link's telemetry: MAVSDK's subscriptions, each sample vetted, into the box.

The callbacks run on MAVSDK's one callback thread and only copy values into the link's
:class:`~companion.link.base.TelemetryBox` (through :class:`~companion.link.intake.Intake`):
a blocking MAVSDK call from a callback would deadlock that thread for good. Each subscription
keeps MAVSDK's handle, and :meth:`Px4Telemetry.unsubscribe` gives them back.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from mavsdk.plugins.telemetry import FlightMode
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.core.frames import wind_vector_from
from companion.link.base import TelemetryBox
from companion.link.intake import Intake
from companion.link.plausibility import AttitudeFix, Bounds, PositionFix, gps_fix_fault

__all__ = ["Px4Telemetry"]

# Telemetry's streams this reads, with the handler of each (a method's name)
STREAMS = (("position", "on_position"), ("velocity_ned", "on_velocity"),
           ("attitude_euler", "on_attitude"),
           ("attitude_angular_velocity_body", "on_rates"), ("heading", "on_heading"),
           ("health", "on_health"), ("gps_info", "on_gps_info"), ("armed", "on_armed"),
           ("flight_mode", "on_mode"), ("wind", "on_wind"), ("status_text", "on_status_text"))


class Px4Telemetry:
    """MAVSDK's telemetry callbacks for one PX4 system."""

    def __init__(self, box: TelemetryBox, bounds: Bounds | None,
                 clock: Callable[[], float]) -> None:
        self.box, self._clock = box, clock
        self.intake = Intake(box, bounds)
        self._global_position_ok = False
        self._sysid = 1
        self._handles: list[tuple[Callable[[Any], None], Any]] = []  # unsubscribe, handle

    def subscribe(self, telemetry: Any, direct: Any, sysid: int) -> None:
        """Every stream this reads, and the autopilot's own HEARTBEAT through MavlinkDirect;
        then the mode and arming state of the heartbeat that discovery already consumed."""
        self._sysid = sysid
        for stream, handler in STREAMS:
            handle = getattr(telemetry, f"subscribe_{stream}")(getattr(self, handler))
            self._handles.append((getattr(telemetry, f"unsubscribe_{stream}", _keep), handle))
        handle = direct.subscribe_message("HEARTBEAT", self.on_heartbeat)
        self._handles.append((getattr(direct, "unsubscribe_message", _keep), handle))
        self.box.update(mode=telemetry.flight_mode().name, armed=bool(telemetry.armed()))

    def unsubscribe(self) -> None:
        """MAVSDK's handles given back: no callback comes after this returns."""
        handles, self._handles = self._handles, []
        for unsubscribe, handle in handles:
            unsubscribe(handle)

    def _publish_if(self, ok: bool, changes: dict[str, Any]) -> bool:
        """A vetted sample: its verdict's changes into the box, and whether it may be used."""
        trusted = self.intake.trust(ok, changes)
        self.intake.publish()
        return trusted

    def _health(self, source: str, why: str | None) -> None:
        self.intake.health(source, why)
        self.intake.publish()

    def on_position(self, p: Any, _ud: Any = None) -> None:
        # MAVSDK's position has no time stamp: the autopilot's newest (the attitude's)
        now = self._clock()
        boot = self.box.get().boot_time
        fix = PositionFix(boot if math.isfinite(boot) else 0.0, p.latitude_deg, p.longitude_deg)
        if self._publish_if(*self.intake.vet.position(fix, now)):
            self.box.update(position_at=now, latitude_deg=p.latitude_deg,
                            longitude_deg=p.longitude_deg,
                            position_ready=self._global_position_ok)

    def on_velocity(self, v: Any, _ud: Any = None) -> None:
        finite = math.isfinite(v.north_m_s) and math.isfinite(v.east_m_s)
        if self._publish_if(*self.intake.vet.sample(
                "velocity", None if finite else "a field is NaN or infinite", self._clock())):
            self.box.update(velocity_north=v.north_m_s, velocity_east=v.east_m_s)

    def on_attitude(self, a: Any, _ud: Any = None) -> None:
        now = self._clock()
        # ATTITUDE.time_boot_ms: the autopilot's clock, in the same MAVLink cycle as the
        # position just before it; none (MAVSDK's 0): judged as at the last good one's
        last = self.intake.vet.guard.attitude
        boot = (a.timestamp_us * 1e-6 if a.timestamp_us > 0
                else last.boot_time if last is not None else 0.0)
        fix = AttitudeFix(boot, math.radians(a.yaw_deg) % (2 * math.pi))
        if not self._publish_if(*self.intake.vet.attitude(fix, now)):
            return
        changes: dict[str, Any] = {"yaw_ned": fix.yaw_ned, "attitude_at": now}
        if a.timestamp_us > 0:
            changes["boot_time"] = boot
        self.box.update(**changes)

    def on_rates(self, w: Any, _ud: Any = None) -> None:
        if math.isfinite(w.yaw_rad_s):
            self.box.update(yaw_rate_ned=w.yaw_rad_s)  # body z ~ down for a boat

    def on_heading(self, h: Any, _ud: Any = None) -> None:
        if self.intake.vet.guard.attitude is None and math.isfinite(h.heading_deg):
            self.box.update(yaw_ned=math.radians(h.heading_deg) % (2 * math.pi),
                            attitude_at=self._clock())

    def on_health(self, h: Any, _ud: Any = None) -> None:
        # SYS_STATUS: PX4 refuses to arm before its estimator has a global position
        self._global_position_ok = bool(h.is_global_position_ok)
        self.box.update(position_ready=self._global_position_ok and self.box.get().has_position)
        self._health("estimator", None if self._global_position_ok else
                     "global position not ok (SYS_STATUS, MAVSDK health)")

    def on_gps_info(self, g: Any, _ud: Any = None) -> None:
        self._health("gps", gps_fix_fault(int(g.fix_type)))

    def on_armed(self, armed: Any, _ud: Any = None) -> None:
        self.box.update(armed=bool(armed))

    def on_mode(self, mode: Any, _ud: Any = None) -> None:
        self.box.update(mode=FlightMode(mode).name)

    def on_heartbeat(self, msg: Any, _ud: Any = None) -> None:
        # the autopilot's own HEARTBEAT (not a camera's, a GCS's, nor ours)
        if msg.system_id == self._sysid and msg.component_id == mavlink.MAV_COMP_ID_AUTOPILOT1:
            self.box.update(heartbeat_at=self._clock())

    def on_wind(self, w: Any, _ud: Any = None) -> None:
        if math.isfinite(w.wind_x_ned_m_s) and math.isfinite(w.wind_y_ned_m_s):
            speed, from_deg = wind_vector_from(w.wind_x_ned_m_s, w.wind_y_ned_m_s)
            self.box.update(wind_at=self._clock(), wind_speed=speed,
                            wind_from_compass_deg=from_deg)


    def on_status_text(self, st: Any, _ud: Any = None) -> None:
        """The board's newest text (a failsafe says so: companion.app.takeover)."""
        self.box.update(board_text=str(st.text), board_text_at=self._clock())


def _keep(_handle: Any) -> None:
    """No unsubscribe for this stream (a test's stand-in): MAVSDK's destroy releases it."""
