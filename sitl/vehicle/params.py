"""The board's parameter table, with ArduPilot's names and MAVLink types (:class:`ParamTable`).

Both boards keep ArduPilot's names for what the SITL's hardware reads (``RCMAP_*``, ``RCn_*``,
``SERVOn_*``, ``MODE_CH``, ``INITIAL_MODE``, ``SIM_WIND_*``, ``SIM_TIDE_*``, ``FENCE_*``); the
PX4 profile adds PX4's offboard-loss parameters ``COM_OF_LOSS_T`` and ``COM_OBL_RC_ACT``
(``commander_params.yaml``) and has no ``FENCE_*`` (PX4's geofence is GF_*).
"""

from __future__ import annotations

import builtins
import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.vehicle.fence import FENCE_PARAMS  # AC_Fence's, in the ArduPilot profile only
from sitl.vehicle.profile import Profile

__all__ = ["PARAM_ALIASES", "RC_CHANNELS", "SCHED_LOOP_RATE_HZ", "SERVO_CHANNELS", "SYSID",
           "ParamTable"]

SYSID = 1  # this vehicle's MAVLink system id (MAV_SYSID)
SCHED_LOOP_RATE_HZ = 50.0  # Rover's main loop; SET_MESSAGE_INTERVAL at or above it is refused
RC_CHANNELS = 16
SERVO_CHANNELS = 16
FUNCTION_DISABLED = 0
FUNCTION_THROTTLE = 70
FUNCTION_GROUND_STEERING = 26
FUNCTION_MAINSAIL = 89
RC_OPTION_MAINSAIL = 207
# INITIAL_MODE in Rover's numbers (the SITL's one boot-mode parameter, in both profiles): the
# ArduPilot board boots in MANUAL (0); the PX4 board in Offboard (Rover's GUIDED, 15), the
# companion's steering mode there, as a pilot selecting it before arming would leave it
INITIAL_MODE = {Profile.ARDUPILOT: 0, Profile.PX4: 15}

_INT8, _INT16, _INT32, _REAL32 = (
    mavlink.MAV_PARAM_TYPE_INT8,
    mavlink.MAV_PARAM_TYPE_INT16,
    mavlink.MAV_PARAM_TYPE_INT32,
    mavlink.MAV_PARAM_TYPE_REAL32,
)
_Table = dict[str, tuple[float, int]]  # name -> (default, MAV_PARAM_TYPE)

# old ArduPilot names still answered (ArduPilot converts them on upgrade)
PARAM_ALIASES = {"SYSID_MYGCS": "MAV_GCS_SYSID", "SYSID_THISMAV": "MAV_SYSID"}


def _identity_params(profile: Profile) -> _Table:
    p: _Table = {
        "MAV_SYSID": (SYSID, _INT16),
        "MAV_GCS_SYSID": (255, _INT16),
        "FRAME_CLASS": (2, _INT8),  # 2 = Boat
        "FRAME_TYPE": (0, _INT8),
        "SCHED_LOOP_RATE": (SCHED_LOOP_RATE_HZ, _INT16),
        "INITIAL_MODE": (INITIAL_MODE[profile], _INT8),
        "MODE_CH": (8, _INT8),
    }
    for i in range(1, 7):
        p[f"MODE{i}"] = (0, _INT8)  # all MANUAL, as ArduPilot's defaults
    return p | {
        "ARMING_CHECK": (1, _INT32),
        "ARMING_REQUIRE": (1, _INT8),
        "ARMING_RUDDER": (2, _INT8),
        "RC_OVERRIDE_TIME": (3.0, _REAL32),
        "RCMAP_ROLL": (1, _INT8),
        "RCMAP_PITCH": (2, _INT8),
        "RCMAP_THROTTLE": (3, _INT8),
        "RCMAP_YAW": (4, _INT8),
    }


def _rc_params() -> _Table:
    p: _Table = {}
    for i in range(1, RC_CHANNELS + 1):
        dead_zone = 30 if i in (1, 3) else 0  # Rover's default for steering and throttle
        p |= {
            f"RC{i}_MIN": (1000, _INT16),
            f"RC{i}_MAX": (2000, _INT16),
            f"RC{i}_TRIM": (1500, _INT16),
            f"RC{i}_DZ": (dead_zone, _INT16),
            f"RC{i}_REVERSED": (0, _INT8),
            f"RC{i}_OPTION": (0, _INT16),
        }
    return p


def _servo_params() -> _Table:
    p: _Table = {}
    functions = {1: FUNCTION_GROUND_STEERING, 3: FUNCTION_THROTTLE, 4: FUNCTION_MAINSAIL}
    for i in range(1, SERVO_CHANNELS + 1):
        p |= {
            f"SERVO{i}_FUNCTION": (functions.get(i, FUNCTION_DISABLED), _INT16),
            f"SERVO{i}_MIN": (1000, _INT16),
            f"SERVO{i}_MAX": (2000, _INT16),
            f"SERVO{i}_TRIM": (1500, _INT16),
            f"SERVO{i}_REVERSED": (0, _INT8),
        }
    return p


_SAIL_AND_WIND: _Table = {
    "SAIL_ENABLE": (1, _INT8),
    "SAIL_ANGLE_MIN": (0.0, _REAL32),
    "SAIL_ANGLE_MAX": (90.0, _REAL32),
    "SAIL_ANGLE_IDEAL": (25.0, _REAL32),
    "SAIL_HEEL_MAX": (15.0, _REAL32),
    "SAIL_NO_GO_ANGLE": (45.0, _REAL32),
    "SAIL_WNDSPD_MIN": (0.0, _REAL32),
    "SAIL_XTRACK_MAX": (10.0, _REAL32),
    "SAIL_LOIT_RADIUS": (5.0, _REAL32),
    "WNDVN_TYPE": (10, _INT8),  # 10 = SITL true wind
    "WNDVN_SPEED_TYPE": (10, _INT8),
    "SIM_WIND_SPD": (0.0, _REAL32),
    "SIM_WIND_DIR": (0.0, _REAL32),  # the direction the wind comes FROM, compass degrees
    # ArduPilot's SITL tide (SIM_Sailboat.cpp): its speed, and the direction it comes FROM
    "SIM_TIDE_SPEED": (0.0, _REAL32),
    "SIM_TIDE_DIR": (0.0, _REAL32),
    "SIM_SPEEDUP": (1.0, _REAL32),
}
# PX4's names and defaults (commander_params.yaml), in the PX4 profile only
_PX4_OFFBOARD: _Table = {
    "COM_OF_LOSS_T": (1.0, _REAL32),  # [s] no offboard setpoint this long: lost
    "COM_OBL_RC_ACT": (0, _INT32),  # then: 0 Position ... 5 Hold, 7 Disarm
}


def _default_params(profile: Profile = Profile.ARDUPILOT) -> _Table:
    p = _identity_params(profile) | _rc_params() | _servo_params() | _SAIL_AND_WIND
    return p | _PX4_OFFBOARD if profile is Profile.PX4 else p | FENCE_PARAMS


class ParamTable:
    """The board's parameters: name -> value, with the MAVLink type of each.

    >>> t = ParamTable()
    >>> t.set("SYSID_MYGCS", 250), t["MAV_GCS_SYSID"]
    ('MAV_GCS_SYSID', 250.0)
    >>> t.set("NO_SUCH_PARAM", 1.0) is None
    True
    """

    def __init__(self, overrides: dict[str, float] | None = None,
                 profile: Profile = Profile.ARDUPILOT) -> None:
        self._values: dict[str, float] = {}
        self._types: dict[str, int] = {}
        for name, (value, ptype) in _default_params(profile).items():
            self._values[name] = float(value)
            self._types[name] = ptype
        self._names = list(self._values)
        for name, value in (overrides or {}).items():
            if self.set(name, value) is None:
                raise KeyError(name)

    def resolve(self, name: str) -> str | None:
        name = PARAM_ALIASES.get(name, name)
        return name if name in self._values else None

    def __getitem__(self, name: str) -> float:
        return self._values[PARAM_ALIASES.get(name, name)]

    def int(self, name: str) -> builtins.int:  # the method's name hides the type in here
        return round(self[name])

    def __len__(self) -> builtins.int:
        return len(self._names)

    def names(self) -> list[str]:
        return list(self._names)

    def index(self, name: str) -> builtins.int:
        return self._names.index(name)

    def name_at(self, index: builtins.int) -> str | None:
        return self._names[index] if 0 <= index < len(self._names) else None

    def type_of(self, name: str) -> builtins.int:
        return self._types[name]

    def set(self, name: str, value: float) -> str | None:
        """Set a parameter; returns its canonical name, or None when it does not exist.

        Integer parameters are rounded, as ArduPilot stores them.
        """
        canonical = self.resolve(name)
        if canonical is None or not math.isfinite(value):
            return None
        if self._types[canonical] != _REAL32:
            value = float(round(value))
        self._values[canonical] = float(value)
        return canonical
