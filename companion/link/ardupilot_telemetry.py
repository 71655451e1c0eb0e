"""What an ArduPilot board says about itself, decoded, vetted and gathered for the box.

Each handler takes one decoded pymavlink message and the link's time of arrival; the samples
go through :class:`~companion.link.intake.Intake` (a refused one never reaches the box). The
vehicle the link serves is the given system id, else the first autopilot heard; another
vehicle on the same router is never followed, only logged once.
"""

from __future__ import annotations

import math
import os
from collections import deque
from collections.abc import Callable
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

from companion.link.base import TelemetryBox
from companion.link.intake import Intake
from companion.link.plausibility import (
    AttitudeFix,
    Bounds,
    PositionFix,
    ekf_position_fault,
    gps_fix_fault,
)

__all__ = ["STATUSTEXT_KEPT", "ArduPilotTelemetry", "Target"]

mavlink = mavutil.mavlink
STATUSTEXT_KEPT = 50  # the autopilot's newest texts kept (a refusal's reason is the last)
Handler = Callable[[Any, float], None]


def _deg_e7(value: int) -> float:
    return value * 1e-7


class Target:
    """The vehicle the link serves: its system and component ids, and whether they are fixed
    (given, or the first autopilot's heartbeat heard)."""

    def __init__(self, system: int | None) -> None:
        self.system, self.component = system or 1, 1
        self.locked = system is not None

    @property
    def ids(self) -> tuple[int, int]:
        return self.system, self.component


class ArduPilotTelemetry:
    """The handlers of the messages that say where the boat is and what the board does."""

    def __init__(self, box: TelemetryBox, target: Target, bounds: Bounds | None,
                 url: str, log: Callable[[str], None]) -> None:
        self.box, self.target, self._url, self._log = box, target, url, log
        self.intake = Intake(box, bounds)
        self._others: set[int] = set()
        self.statustext: deque[str] = deque(maxlen=STATUSTEXT_KEPT)

    def handlers(self) -> dict[int, Handler]:
        """The message ids this decodes, with their handlers."""
        return {
            mavlink.MAVLINK_MSG_ID_HEARTBEAT: self.on_heartbeat,
            mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self.on_global_position_int,
            mavlink.MAVLINK_MSG_ID_ATTITUDE: self.on_attitude,
            mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self.on_local_position_ned,
            mavlink.MAVLINK_MSG_ID_WIND: self.on_wind,
            mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT: self.on_ekf_status_report,
            mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: self.on_gps_raw_int,
            mavlink.MAVLINK_MSG_ID_STATUSTEXT: self.on_statustext,
            mavlink.MAVLINK_MSG_ID_FENCE_STATUS: self.on_fence_status,
        }

    def fast_handlers(self) -> dict[int, Callable[..., None]]:
        """The handlers of what the receive path unpacks itself (``ardupilot_framing.FAST``):
        they take the fields FAST picks, then the time of arrival; the heartbeat's takes the
        frame's source system and component first."""
        return {
            mavlink.MAVLINK_MSG_ID_HEARTBEAT: self.heartbeat,
            mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self.position,
            mavlink.MAVLINK_MSG_ID_ATTITUDE: self.attitude,
            mavlink.MAVLINK_MSG_ID_WIND: self.wind,
            mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT: self.ekf_status,
            mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: self.gps_fix,
        }

    def publish(self) -> None:
        self.intake.publish()

    def on_heartbeat(self, msg: Any, now: float) -> None:
        self.heartbeat(msg.get_srcSystem(), msg.get_srcComponent(), msg.autopilot,
                       msg.custom_mode, msg.base_mode, now)

    def heartbeat(self, sysid: int, component: int, autopilot: int, custom_mode: int,
                  base_mode: int, now: float) -> None:
        """A HEARTBEAT's source and fields."""
        if autopilot == mavlink.MAV_AUTOPILOT_INVALID or component != 1:
            return  # ground stations, companions, other components
        if not self.target.locked:
            self.target.system, self.target.locked = sysid, True
        elif sysid != self.target.system:
            if sysid not in self._others:
                self._others.add(sysid)
                self._log(f"another vehicle (system {sysid}) is on {self._url}: ignored, this "
                          f"link serves system {self.target.system}")
            return
        mode = mavutil.mode_mapping_rover.get(custom_mode, f"MODE{custom_mode}")
        armed = bool(base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        self.intake.pending.update(heartbeat_at=now, mode=mode, armed=armed)

    def on_global_position_int(self, msg: Any, now: float) -> None:
        self.position(msg.time_boot_ms, msg.lat, msg.lon, msg.vx, msg.vy, msg.hdg, now)

    def position(self, time_boot_ms: int, lat: int, lon: int, vx: int, vy: int, hdg: int,
                 now: float) -> None:
        """GLOBAL_POSITION_INT's fields (degE7, cm/s, cdeg; ``hdg`` 65535 for none)."""
        fix = PositionFix(time_boot_ms / 1000.0, _deg_e7(lat), _deg_e7(lon), vx / 100.0,
                          vy / 100.0)
        intake = self.intake
        if not intake.trust(*intake.vet.position(fix, now)):
            return
        yaw = intake.current("yaw_ned")
        if not math.isfinite(yaw) and hdg != 65535:  # no attitude yet: the course will do
            yaw = math.radians(hdg / 100.0)
        intake.pending.update(position_at=now, boot_time=fix.boot_time,
                              latitude_deg=fix.latitude_deg, longitude_deg=fix.longitude_deg,
                              velocity_north=fix.velocity_north,
                              velocity_east=fix.velocity_east, yaw_ned=yaw)

    def on_attitude(self, msg: Any, now: float) -> None:
        self.attitude(msg.time_boot_ms, msg.yaw, msg.yawspeed, now)

    def attitude(self, time_boot_ms: int, yaw: float, yawspeed: float, now: float) -> None:
        """ATTITUDE's fields (ms, rad, rad/s)."""
        fix = AttitudeFix(time_boot_ms / 1000.0, yaw % (2 * math.pi), yawspeed)
        intake = self.intake
        if intake.trust(*intake.vet.attitude(fix, now)):
            intake.pending.update(attitude_at=now, yaw_ned=fix.yaw_ned, yaw_rate_ned=yawspeed)

    def on_ekf_status_report(self, msg: Any, now: float) -> None:
        self.ekf_status(msg.flags, msg.velocity_variance, msg.pos_horiz_variance,
                        msg.compass_variance, now)

    def ekf_status(self, flags: int, velocity_variance: float, pos_horiz_variance: float,
                   compass_variance: float, now: float) -> None:
        """EKF_STATUS_REPORT's fields."""
        self.intake.health("ekf", ekf_position_fault(
            flags, velocity_variance, pos_horiz_variance, compass_variance,
            self.intake.current("armed")))

    def on_gps_raw_int(self, msg: Any, now: float) -> None:
        self.gps_fix(msg.fix_type, now)

    def gps_fix(self, fix_type: int, now: float) -> None:
        """GPS_RAW_INT's fix type."""
        self.intake.health("gps", gps_fix_fault(fix_type))

    def on_local_position_ned(self, msg: Any, now: float) -> None:
        if not self.box.get().position_ready:  # once: the waiters want the change only
            self.intake.pending["position_ready"] = True  # sent once the EKF is ready

    def on_wind(self, msg: Any, now: float) -> None:
        self.wind(msg.direction, msg.speed, now)

    def wind(self, direction: float, speed: float, now: float) -> None:
        """WIND's fields (deg the wind comes from, m/s)."""
        if not (math.isfinite(speed) and math.isfinite(direction)):
            return  # refused: a NaN wind would reach the sail
        self.intake.pending.update(wind_at=now, wind_speed=speed,
                                   wind_from_compass_deg=direction % 360.0)

    def on_statustext(self, msg: Any, now: float) -> None:
        self.statustext.append(msg.text)
        self.intake.pending.update(board_text=msg.text, board_text_at=now)
        self._log(f"autopilot: {msg.text}")

    def on_fence_status(self, msg: Any, now: float) -> None:
        """FENCE_STATUS: whether the board's fence is breached (it says so on a breach, and
        streams it while a fence is enabled)."""
        self.intake.pending.update(fence_breached=bool(msg.breach_status), fence_status_at=now)
