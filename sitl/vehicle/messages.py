"""The board's MAVLink messages, built from a :class:`BoatView` of the simulated boat: one
builder per telemetry message id (:data:`BUILDERS`, :func:`build_message`), and the replies
HOME_POSITION, AUTOPILOT_VERSION and EKF_STATUS_REPORT."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.core.frames import compass_deg, ned_direction, wrap_pi
from sitl.vehicle.board import Vehicle
from sitl.vehicle.params import RC_CHANNELS

__all__ = ["BUILDERS", "EKF_GOOD", "EKF_NO_POSITION", "BoatView", "autopilot_version",
           "build_message", "deg_to_e7", "ekf_status_report", "home_position"]

Message = Any  # a pymavlink message (pymavlink ships no types)


def deg_to_e7(deg: float) -> int:
    """Degrees -> MAVLink's integer 1e-7 degrees."""
    return round(deg * 1e7)


@dataclass(frozen=True)
class BoatView:
    """What the vehicle's sensors say of the simulated boat at one instant (NED, degrees)."""

    t: float  # [s] since boot
    lat_deg: float
    lon_deg: float
    alt_m: float  # MSL
    north_m: float  # from home
    east_m: float
    vn: float  # [m/s]
    ve: float
    yaw_ned: float  # [rad], clockwise from north, 0..2pi
    yaw_rate_ned: float  # [rad/s], clockwise positive
    wind_from_deg: float  # true wind, compass FROM
    wind_speed: float  # [m/s]
    app_wind_speed: float  # [m/s]
    app_wind_dir_deg: float  # apparent wind FROM, body frame, -180..180, 0 = head to wind
    gps_ok: bool = True
    home_lat_deg: float = 0.0
    home_lon_deg: float = 0.0
    home_alt_m: float = 0.0
    unix_time_s: float = 0.0

    @property
    def ground_speed(self) -> float:
        return math.hypot(self.vn, self.ve)


def _cdeg(yaw_ned: float) -> int:
    """NED radians -> MAVLink's integer centidegrees, 0..35999."""
    return round(compass_deg(yaw_ned) * 100) % 36000


def _boot_ms(t: float) -> int:
    return round(t * 1000) & 0xFFFFFFFF  # int() would read 31.51 s as 31509 ms


_SENSORS = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink.MAV_SYS_STATUS_SENSOR_GPS
    | mavlink.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
    | mavlink.MAV_SYS_STATUS_AHRS
)


# One builder per telemetry message id: (vehicle, view, comm_errors) -> the message(s) to send.
_Builder = Callable[[Vehicle, BoatView, int], list[Message]]


def _sys_status(vehicle: Vehicle, view: BoatView, comm_errors: int) -> list[Message]:
    m = mavlink
    gps_healthy = view.gps_ok and vehicle.position_ready(view.t)
    health = _SENSORS if gps_healthy else _SENSORS & ~m.MAV_SYS_STATUS_SENSOR_GPS
    present, enabled = _SENSORS, _SENSORS
    fence = vehicle.geofence  # AC_Fence::sys_status_present, _enabled, _failed
    if fence.present:
        present |= m.MAV_SYS_STATUS_GEOFENCE
        enabled |= m.MAV_SYS_STATUS_GEOFENCE if fence.enabled else 0
    health |= 0 if fence.breached else m.MAV_SYS_STATUS_GEOFENCE  # healthy unless breached
    errors_comm = min(comm_errors, 65535)
    return [m.MAVLink_sys_status_message(
        present, enabled, health, 200, 12600, -1, -1, 0, errors_comm, 0, 0, 0, 0)]


def _gps_raw_int(_vehicle: Vehicle, view: BoatView, _comm_errors: int) -> list[Message]:
    m, t = mavlink, view.t
    if not view.gps_ok:
        return [m.MAVLink_gps_raw_int_message(
            int(t * 1e6), m.GPS_FIX_TYPE_NO_FIX, 0, 0, 0, 65535, 65535, 65535, 65535, 0)]
    return [m.MAVLink_gps_raw_int_message(
        int(t * 1e6), m.GPS_FIX_TYPE_3D_FIX, deg_to_e7(view.lat_deg), deg_to_e7(view.lon_deg),
        round(view.alt_m * 1000), 121, 200, round(view.ground_speed * 100),
        _cdeg(ned_direction(view.vn, view.ve)),  # course over ground
        10)]


def _global_position_int(_vehicle: Vehicle, view: BoatView, _comm_errors: int) -> list[Message]:
    if not view.gps_ok:
        return []
    return [mavlink.MAVLink_global_position_int_message(
        _boot_ms(view.t), deg_to_e7(view.lat_deg), deg_to_e7(view.lon_deg),
        round(view.alt_m * 1000), round((view.alt_m - view.home_alt_m) * 1000),
        round(view.vn * 100), round(view.ve * 100), 0, _cdeg(view.yaw_ned))]


def _local_position_ned(vehicle: Vehicle, view: BoatView, _comm_errors: int) -> list[Message]:
    if not (vehicle.position_ready(view.t) and view.gps_ok):
        return []
    return [mavlink.MAVLink_local_position_ned_message(
        _boot_ms(view.t), view.north_m, view.east_m, 0.0, view.vn, view.ve, 0.0)]


def _attitude(_vehicle: Vehicle, view: BoatView, _comm_errors: int) -> list[Message]:
    yaw = float(wrap_pi(view.yaw_ned))  # ATTITUDE.yaw is in [-pi, pi)
    return [mavlink.MAVLink_attitude_message(
        _boot_ms(view.t), 0.0, 0.0, yaw, 0.0, 0.0, view.yaw_rate_ned)]


def _vfr_hud(_vehicle: Vehicle, view: BoatView, _comm_errors: int) -> list[Message]:
    heading = round(compass_deg(view.yaw_ned)) % 360
    return [mavlink.MAVLink_vfr_hud_message(
        view.ground_speed, view.ground_speed, heading, 0, view.alt_m, 0.0)]


def _servo_output_raw(vehicle: Vehicle, view: BoatView, _comm_errors: int) -> list[Message]:
    servos = vehicle.servo_outputs(view.t)
    return [mavlink.MAVLink_servo_output_raw_message(int(view.t * 1e6) & 0xFFFFFFFF, 0, *servos)]


def _rc_channels(vehicle: Vehicle, view: BoatView, _comm_errors: int) -> list[Message]:
    chans = vehicle.rc_channels(view.t)
    return [mavlink.MAVLink_rc_channels_message(
        _boot_ms(view.t), RC_CHANNELS, *chans, 65535, 65535, 255)]


def _wind(_vehicle: Vehicle, view: BoatView, _comm_errors: int) -> list[Message]:
    return [mavlink.MAVLink_wind_message(view.wind_from_deg % 360.0, view.wind_speed, 0.0)]


def _named_value_float(_vehicle: Vehicle, view: BoatView, _comm_errors: int) -> list[Message]:
    ms, named = _boot_ms(view.t), mavlink.MAVLink_named_value_float_message
    return [named(ms, b"AppWndSpd", view.app_wind_speed),
            named(ms, b"AppWndDir", view.app_wind_dir_deg)]


def _home_position(vehicle: Vehicle, view: BoatView, _comm_errors: int) -> list[Message]:
    return [home_position(view)] if vehicle.position_ready(view.t) else []


def _system_time(_vehicle: Vehicle, view: BoatView, _comm_errors: int) -> list[Message]:
    return [mavlink.MAVLink_system_time_message(int(view.unix_time_s * 1e6), _boot_ms(view.t))]


# EKF_STATUS_REPORT flags as ArduPilot's EKF3 sets them on a boat (AP_NavEKF3_Outputs.cpp,
# send_status_report): with a position, everything but the terrain and constant-position
# bits; without one (settling, no GPS) attitude and height only, in constant-position mode
EKF_GOOD = (mavlink.EKF_ATTITUDE | mavlink.EKF_VELOCITY_HORIZ | mavlink.EKF_VELOCITY_VERT
            | mavlink.EKF_POS_HORIZ_REL | mavlink.EKF_POS_HORIZ_ABS | mavlink.EKF_POS_VERT_ABS
            | mavlink.EKF_PRED_POS_HORIZ_REL | mavlink.EKF_PRED_POS_HORIZ_ABS)
EKF_NO_POSITION = (mavlink.EKF_ATTITUDE | mavlink.EKF_VELOCITY_VERT | mavlink.EKF_POS_VERT_ABS
                   | mavlink.EKF_CONST_POS_MODE)


def ekf_status_report(good: bool) -> mavlink.MAVLink_ekf_status_report_message:
    """Good: small variances; not: no horizontal position and the velocity and position
    variances over FS_EKF_THRESH (0.8), ArduPilot's "EKF variance"."""
    if good:
        return mavlink.MAVLink_ekf_status_report_message(EKF_GOOD, 0.05, 0.04, 0.02, 0.03, 0.0)
    return mavlink.MAVLink_ekf_status_report_message(EKF_NO_POSITION, 0.9, 1.2, 0.1, 0.03, 0.0)


def _ekf_status(vehicle: Vehicle, view: BoatView, _comm_errors: int) -> list[Message]:
    return [ekf_status_report(vehicle.position_ready(view.t) and view.gps_ok)]


def _autopilot_version(_vehicle: Vehicle, _view: BoatView, _comm_errors: int) -> list[Message]:
    return [autopilot_version()]


BUILDERS: dict[int, _Builder] = {
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: _sys_status,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: _gps_raw_int,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: _global_position_int,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: _local_position_ned,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: _attitude,
    mavlink.MAVLINK_MSG_ID_VFR_HUD: _vfr_hud,
    mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: _servo_output_raw,
    mavlink.MAVLINK_MSG_ID_RC_CHANNELS: _rc_channels,
    mavlink.MAVLINK_MSG_ID_WIND: _wind,
    mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: _named_value_float,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: _home_position,
    mavlink.MAVLINK_MSG_ID_SYSTEM_TIME: _system_time,
    mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT: _ekf_status,
    mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION: _autopilot_version,
}


def build_message(msg_id: int, vehicle: Vehicle, view: BoatView,
                  comm_errors: int = 0) -> list[Message]:
    """The telemetry message(s) for one scheduled id (see :data:`BUILDERS`); empty when there
    is nothing to say (an id without a builder, LOCAL_POSITION_NED before the estimate is
    ready, positions during a GPS dropout). ``comm_errors`` (corrupt frames received) goes in
    SYS_STATUS.errors_comm."""
    builder = BUILDERS.get(msg_id)
    return builder(vehicle, view, comm_errors) if builder is not None else []


def home_position(view: BoatView) -> mavlink.MAVLink_home_position_message:
    """HOME_POSITION of the boat's home."""
    return mavlink.MAVLink_home_position_message(
        deg_to_e7(view.home_lat_deg),
        deg_to_e7(view.home_lon_deg),
        round(view.home_alt_m * 1000),
        0.0,
        0.0,
        0.0,
        [1.0, 0.0, 0.0, 0.0],
        0.0,
        0.0,
        0.0,
        int(view.t * 1e6),
    )


def autopilot_version() -> mavlink.MAVLink_autopilot_version_message:
    """AUTOPILOT_VERSION with the capabilities the SITL has (MAVLink 2, mission INT, ...)."""
    caps = (
        mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
        | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
        | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    )
    version = (4 << 24) | (6 << 16) | (0 << 8) | 255  # 4.6.0 official
    return mavlink.MAVLink_autopilot_version_message(
        caps, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0x1209, 0x5741, 0x51A11C, [0] * 18
    )
