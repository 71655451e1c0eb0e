"""What the autopilot last told us, as one immutable snapshot, and the state estimate made
from it. Units are SI; angles as MAVLink gives them (NED yaw, wind FROM) are converted to the
mission frame only in :func:`estimate`, through :mod:`companion.core.frames`."""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.core.frames import Wind, compass_to_heading, yaw_rate_to_heading_rate
from companion.core.geo import LocalFrame
from companion.core.law import BoatState

__all__ = ["MAX_PREDICTION", "Telemetry", "estimate", "signed_speed", "telemetry_wind"]

MAX_PREDICTION = 1.0  # [s]: never dead-reckon further than this; past it the data is stale


@dataclass(frozen=True)
class Telemetry:
    """The newest values from the autopilot; times are the link's monotonic clock [s]."""

    heartbeat_at: float = -math.inf  # when the autopilot's last HEARTBEAT arrived
    mode: str = "UNKNOWN"  # ArduPilot Rover / PX4 mode name, e.g. MANUAL, HOLD
    armed: bool = False
    position_at: float = -math.inf  # when the newest position arrived
    boot_time: float = math.nan  # the autopilot's own time of that position [s]
    latitude_deg: float = math.nan
    longitude_deg: float = math.nan
    velocity_north: float = math.nan  # [m/s]
    velocity_east: float = math.nan  # [m/s]
    attitude_at: float = -math.inf  # when the newest heading (yaw, yaw rate) arrived
    yaw_ned: float = math.nan  # [rad], clockwise from north
    yaw_rate_ned: float = 0.0  # [rad/s], clockwise positive
    position_ready: bool = False  # the autopilot's position estimate is usable
    wind_at: float = -math.inf
    wind_speed: float = math.nan  # [m/s]
    wind_from_compass_deg: float = math.nan  # the direction the true wind comes FROM
    # plausibility (companion.link.plausibility): refused samples never reach the fields above
    refused: int = 0  # samples refused so far
    refused_at: float = -math.inf  # when the newest refused sample arrived
    distrust: str = ""  # why the newest position or heading was refused; "" once a good one came
    distrust_at: float = -math.inf  # when the refusals began (the episode's first)
    # the autopilot's own word on its position (EKF_STATUS_REPORT, GPS fix; PX4's health)
    unhealthy: str = ""  # what it says is wrong; "" when its position is good
    unhealthy_since: float = math.nan  # the autopilot's time [s] (as boot_time) it began
    # what the board says of a mode it takes by itself (companion.app.takeover): its newest
    # STATUSTEXT, and its fence's state (FENCE_STATUS)
    board_text: str = ""
    board_text_at: float = -math.inf  # when it arrived
    fence_breached: bool = False  # FENCE_STATUS.breach_status of the newest one
    fence_status_at: float = -math.inf  # when the newest FENCE_STATUS arrived

    @property
    def has_position(self) -> bool:
        return math.isfinite(self.position_at) and math.isfinite(self.latitude_deg)

    @property
    def unhealthy_for(self) -> float:
        """How long [s of the autopilot's time] it has said its position is not good; 0 when
        it is good."""
        if not self.unhealthy:
            return 0.0
        return max(0.0, self.boot_time - self.unhealthy_since) if math.isfinite(
            self.unhealthy_since) else math.inf

    @property
    def sampled_at(self) -> float:
        """When the older of position and heading arrived: the state is as old as that."""
        return min(self.position_at, self.attitude_at)

    @property
    def ground_speed(self) -> float:
        return math.hypot(self.velocity_north, self.velocity_east)


def telemetry_wind(tel: Telemetry, frame: LocalFrame, now: float, max_age: float) -> Wind | None:
    """The autopilot's wind in the mission frame, if it reported one lately and it is usable
    (a finite speed above 0.05 m/s and a finite direction: a NaN one would make a NaN sail)."""
    fresh = now - tel.wind_at <= max_age
    if (fresh and math.isfinite(tel.wind_speed) and tel.wind_speed > 0.05
            and math.isfinite(tel.wind_from_compass_deg)):
        return Wind.from_compass(tel.wind_speed, tel.wind_from_compass_deg, frame.x1_bearing_deg)
    return None


def signed_speed(tel: Telemetry) -> float:
    """The velocity along the bow [m/s] from the NED velocity and yaw: negative in sternway.

    >>> round(signed_speed(Telemetry(velocity_north=-1.0, velocity_east=0.0, yaw_ned=0.0)), 9)
    -1.0
    """
    if not math.isfinite(tel.yaw_ned):
        return tel.ground_speed
    return tel.velocity_north * math.cos(tel.yaw_ned) + tel.velocity_east * math.sin(tel.yaw_ned)


def estimate(tel: Telemetry, frame: LocalFrame, ahead: float) -> BoatState:
    """The boat's state ``ahead`` seconds after the telemetry sample, in the mission frame.

    Between samples (ArduPilot streams at up to 25 Hz, the law may run at 50) the state is
    dead-reckoned at constant speed and yaw rate; ``ahead`` is clamped to [0, MAX_PREDICTION].
    Heading is the yaw (the paper's model has no leeway); speed is signed: the GPS velocity
    along the heading, negative when the boat makes sternway (in irons, the rudder then
    works backwards), the ground speed when there is no yaw yet.
    """
    dt = min(max(ahead, 0.0), MAX_PREDICTION)
    x1, x2 = frame.to_local(tel.latitude_deg, tel.longitude_deg)
    heading = float(compass_to_heading(tel.yaw_ned, frame.x1_bearing_deg))
    turn = float(yaw_rate_to_heading_rate(tel.yaw_rate_ned))  # a float in, a float out
    speed = signed_speed(tel)
    if dt > 0.0:
        mid = heading + 0.5 * turn * dt  # midpoint heading: exact for constant turn to O(dt^3)
        x1 += speed * math.cos(mid) * dt
        x2 += speed * math.sin(mid) * dt
        heading += turn * dt
    return BoatState(x1=x1, x2=x2, heading=heading, speed=speed)
