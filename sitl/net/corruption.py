"""Corrupted telemetry, injected for an interval of simulated time (``--corrupt``): what a bad
proxy, a glitching GPS or a struggling EKF would put on the link. Each kind edits the messages
the SITL is about to send, after they are built, so the physics and every other message stay
true:

========== ================================================================================
kind        what goes out while it lasts
========== ================================================================================
nan-yaw     ATTITUDE.yaw NaN
yaw-jump    ATTITUDE.yaw turned half round (180 deg off the boat's)
null-island GLOBAL_POSITION_INT lat = lon = 0 (what ArduPilot sends with no position)
jump        GLOBAL_POSITION_INT 1 km north of the boat
time-back   GLOBAL_POSITION_INT and ATTITUDE stamped 5 s earlier (time_boot_ms)
ekf         EKF_STATUS_REPORT: no horizontal position (constant-position mode), velocity and
            position variances over 0.8 ("EKF variance"); SYS_STATUS's GPS sensor unhealthy
            (what MAVSDK reads as ``is_global_position_ok``)
gps-2d      GPS_RAW_INT fix_type 2 (a 2D fix)
========== ================================================================================

>>> c = Corruption("jump", 10.0, 1.0)
>>> c.active(9.99), c.active(10.0), c.active(10.99), c.active(11.0)
(False, True, True, False)
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.vehicle.messages import EKF_NO_POSITION

__all__ = ["JUMP_M", "KINDS", "TIME_BACK_S", "Corruption", "corrupt"]

JUMP_M = 1000.0  # [m] north, the "jump" kind
TIME_BACK_S = 5.0  # [s] the "time-back" kind stamps this much earlier
_E7_PER_M = 1e7 / 111_194.9  # degE7 of latitude per metre (mean Earth radius)


def _nan_yaw(msg) -> None:
    msg.yaw = math.nan


def _yaw_jump(msg) -> None:
    msg.yaw = math.remainder(msg.yaw + math.pi, 2 * math.pi)


def _null_island(msg) -> None:
    msg.lat = msg.lon = 0


def _jump(msg) -> None:
    msg.lat += round(JUMP_M * _E7_PER_M)


def _time_back(msg) -> None:
    msg.time_boot_ms = max(0, msg.time_boot_ms - round(TIME_BACK_S * 1000))


def _ekf_bad(msg) -> None:
    msg.flags = EKF_NO_POSITION
    msg.velocity_variance, msg.pos_horiz_variance = 0.9, 1.2


def _gps_unhealthy(msg) -> None:
    msg.onboard_control_sensors_health &= ~mavlink.MAV_SYS_STATUS_SENSOR_GPS


def _fix_2d(msg) -> None:
    msg.fix_type = mavlink.GPS_FIX_TYPE_2D_FIX


_GPI, _ATT = mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mavlink.MAVLINK_MSG_ID_ATTITUDE
# kind -> {message id: how it is edited}
KINDS: dict[str, dict[int, Callable[[object], None]]] = {
    "nan-yaw": {_ATT: _nan_yaw},
    "yaw-jump": {_ATT: _yaw_jump},
    "null-island": {_GPI: _null_island},
    "jump": {_GPI: _jump},
    "time-back": {_GPI: _time_back, _ATT: _time_back},
    "ekf": {mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT: _ekf_bad,
            mavlink.MAVLINK_MSG_ID_SYS_STATUS: _gps_unhealthy},
    "gps-2d": {mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: _fix_2d},
}


@dataclass(frozen=True)
class Corruption:
    """One corruption of the SITL's telemetry: its kind and when it lasts (sim time)."""
    kind: str  # a key of KINDS
    start: float  # [s] sim time
    duration: float  # [s]

    def active(self, t: float) -> bool:
        return self.start <= t < self.start + self.duration


def corrupt(corruptions: tuple[Corruption, ...], t: float, msg_id: int, msgs: list) -> list:
    """``msgs`` (the built messages of ``msg_id``) as the corruptions active at sim time ``t``
    leave them; edited in place."""
    for c in corruptions:
        edit = KINDS[c.kind].get(msg_id)
        if edit is not None and c.active(t):
            for msg in msgs:
                edit(msg)
    return msgs
