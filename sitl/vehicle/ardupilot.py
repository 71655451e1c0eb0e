"""What an ArduPilot Rover sailboat does, with no sockets and no clock of its own.

This module holds the vehicle's behaviour as ArduPilot Rover 4.6/master shows it on its own
sailboat SITL, so that :mod:`sitl.net.server` only moves bytes and keeps time:

* the parameter table with ArduPilot's names (:class:`ParamTable`), and in the PX4 profile
  PX4's offboard-loss parameters ``COM_OF_LOSS_T`` and ``COM_OBL_RC_ACT``;
* the PX4 profile's Offboard mode: SET_ACTUATOR_CONTROL_TARGET setpoints drive rudder and sail,
  Offboard is refused while armed without them, and PX4's offboard-loss failsafe
  (:meth:`Vehicle.tick`);
* modes (:class:`RoverMode`, ArduPilot's numbers, and the PX4 encoding for the PX4 profile),
  the mode switch on ``MODE_CH``, arming and its checks (:class:`Vehicle`);
* RC override rules (GCS system id only, 0 releases, 65535 leaves, ``RC_OVERRIDE_TIME``);
* PWM -> steering and mainsail -> servo outputs -> model inputs (rudder, sail angle);
* the telemetry schedule (:class:`StreamScheduler`: 1 Hz per stream by default,
  ``REQUEST_DATA_STREAM`` up to 25 Hz, ``SET_MESSAGE_INTERVAL`` refused at 50 Hz or more);
* MAVLink message building from a :class:`BoatView` of the simulated boat.

Every time ``t`` is simulated seconds since boot, passed in by the caller.

Sources: ArduPilot ``Rover/`` (modes, ``GCS_Mavlink.cpp``), ``libraries/AR_Motors``
(sailboat mainsail output), ``libraries/RC_Channel`` (override, dead zone),
``libraries/SITL/SIM_Sailboat.cpp`` (servo 1 = rudder, servo 4 = mainsail, 1000-2000 us =
0-90 deg of boom). PX4 profile: PX4-Autopilot ``src/modules/commander``
(``commander_params.yaml``: COM_OF_LOSS_T 1 s, COM_OBL_RC_ACT; ``HealthAndArmingChecks/checks/
offboardCheck.cpp``: the signal is lost when the last setpoint is older than COM_OF_LOSS_T;
``failsafe/failsafe.cpp`` ``checkModeFallback``: the COM_OBL_RC_ACT action, at once, cleared
when the signal returns; ``UserModeIntention.cpp`` and ``Commander.cpp``: armed, a mode that
cannot run is refused with TEMPORARILY_REJECTED, "Switching to Offboard is currently not
available"), ``src/modules/mavlink/mavlink_receiver.cpp`` of v1.13 (SET_ACTUATOR_CONTROL_TARGET:
proof of life always, the controls applied only in Offboard).

>>> v = Vehicle(ParamTable())
>>> v.mode is RoverMode.MANUAL, v.armed
(True, False)
>>> round(steering_from_pwm(1900, trim=1500, low=1000, high=2000, dead_zone=30), 3)
0.787
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum, IntEnum

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.core.frames import compass_deg, ned_direction, wrap_pi

__all__ = [
    "ARM_FORCE_MAGIC",
    "OFFBOARD_LOSS_ACTIONS",
    "OFFBOARD_RUDDER",
    "OFFBOARD_SAIL",
    "REQUEST_DATA_STREAM_MAX_HZ",
    "SERVO_MAINSAIL",
    "SERVO_STEERING",
    "BoatView",
    "CommandResult",
    "ParamTable",
    "Profile",
    "RoverMode",
    "StreamScheduler",
    "Vehicle",
    "deg_to_e7",
    "mainsail_percent_from_pwm",
    "steering_from_pwm",
]

ARM_FORCE_MAGIC = 21196  # param2 of MAV_CMD_COMPONENT_ARM_DISARM: arm/disarm skipping checks
SYSID = 1  # this vehicle's MAVLink system id (MAV_SYSID)
COMPID = mavlink.MAV_COMP_ID_AUTOPILOT1
REQUEST_DATA_STREAM_MAX_HZ = 25.0  # ArduPilot clamps requested stream rates
SCHED_LOOP_RATE_HZ = 50.0  # Rover's main loop; SET_MESSAGE_INTERVAL at or above it is refused
DEFAULT_STREAM_HZ = 1.0
RC_CHANNELS = 16
SERVO_CHANNELS = 16
SERVO_STEERING = 1  # the boat's rudder servo is wired to output 1 (SIM_Sailboat.cpp)
SERVO_MAINSAIL = 4  # the mainsail winch to output 4
RUDDER_MAX_RAD = math.pi / 4  # full steering = the model's |u1| limit
SAIL_MAX_RAD = math.pi / 2  # boom fully eased
FUNCTION_DISABLED = 0
FUNCTION_THROTTLE = 70
FUNCTION_GROUND_STEERING = 26
FUNCTION_MAINSAIL = 89
RC_OPTION_MAINSAIL = 207
OVERRIDE_RELEASE = 0  # channels 1-8: give the channel back to the radio
OVERRIDE_IGNORE = 65535  # UINT16_MAX: leave the channel as it is
OVERRIDE_RELEASE_HIGH = 65534  # channels 9-18: UINT16_MAX - 1 releases
RADIO_NEUTRAL_US = 1500  # SITL's radio: every stick centred
MODE_SWITCH_EDGES_US = (1231, 1361, 1491, 1621, 1750)  # positions 1..6 of MODE_CH


def deg_to_e7(deg: float) -> int:
    """Degrees -> MAVLink's integer 1e-7 degrees."""
    return round(deg * 1e7)


class Profile(Enum):
    """Which autopilot the SITL claims to be in its HEARTBEAT."""

    ARDUPILOT = "ardupilot"
    PX4 = "px4"


class RoverMode(IntEnum):
    """ArduPilot Rover's mode numbers (HEARTBEAT custom_mode)."""

    MANUAL = 0
    ACRO = 1
    STEERING = 3
    HOLD = 4
    LOITER = 5
    AUTO = 10
    RTL = 11
    SMART_RTL = 12
    GUIDED = 15


# PX4 custom_mode = main_mode << 16 | sub_mode << 24 (px4_custom_mode.h)
_PX4_MAIN_MANUAL, _PX4_MAIN_ALTCTL, _PX4_MAIN_POSCTL, _PX4_MAIN_AUTO = 1, 2, 3, 4
_PX4_MAIN_ACRO, _PX4_MAIN_OFFBOARD, _PX4_MAIN_STABILIZED = 5, 6, 7
_PX4_SUB_LOITER, _PX4_SUB_MISSION, _PX4_SUB_RTL, _PX4_SUB_LAND = 3, 4, 5, 6
_PX4_MODES: dict[RoverMode, tuple[int, int]] = {
    RoverMode.MANUAL: (_PX4_MAIN_MANUAL, 0),
    RoverMode.ACRO: (_PX4_MAIN_ACRO, 0),
    RoverMode.HOLD: (_PX4_MAIN_AUTO, _PX4_SUB_LOITER),
    RoverMode.AUTO: (_PX4_MAIN_AUTO, _PX4_SUB_MISSION),
    RoverMode.RTL: (_PX4_MAIN_AUTO, _PX4_SUB_RTL),
    RoverMode.GUIDED: (_PX4_MAIN_OFFBOARD, 0),
}


# PX4 Offboard (the GUIDED slot of the PX4 profile): SET_ACTUATOR_CONTROL_TARGET group 0, as
# PX4 v1.13's ground-vehicle mixer reads it: control 2 (yaw) steers, control 3 (throttle) is
# here the sail, -1 sheet tight .. +1 fully eased
OFFBOARD_RUDDER, OFFBOARD_SAIL = 2, 3
# COM_OBL_RC_ACT -> (PX4's name of the action, the main and sub mode PX4 then reports).
# Failsafe::fromOffboardLossActParam; Terminate shows as MANUAL, as PX4 encodes termination
OFFBOARD_LOSS_ACTIONS: dict[int, tuple[str, int, int]] = {
    0: ("Position", _PX4_MAIN_POSCTL, 0),
    1: ("Altitude", _PX4_MAIN_ALTCTL, 0),
    2: ("Stabilized", _PX4_MAIN_STABILIZED, 0),
    3: ("Return", _PX4_MAIN_AUTO, _PX4_SUB_RTL),
    4: ("Land", _PX4_MAIN_AUTO, _PX4_SUB_LAND),
    5: ("Hold", _PX4_MAIN_AUTO, _PX4_SUB_LOITER),
    6: ("Terminate", _PX4_MAIN_MANUAL, 0),
    7: ("Disarm", _PX4_MAIN_OFFBOARD, 0),
}


def px4_custom_mode(mode: RoverMode) -> int:
    main, sub = _PX4_MODES.get(mode, (_PX4_MAIN_MANUAL, 0))
    return (main << 16) | (sub << 24)


def mode_from_px4(main: int, sub: int) -> RoverMode | None:
    for mode, (m, s) in _PX4_MODES.items():
        if m == main and (s == sub or (sub == 0 and m != _PX4_MAIN_AUTO)):
            return mode
    if main == _PX4_MAIN_AUTO and sub == 0:
        return RoverMode.HOLD
    return None


# ----------------------------------------------------------------------------- parameters

_INT8, _INT16, _INT32, _REAL32 = (
    mavlink.MAV_PARAM_TYPE_INT8,
    mavlink.MAV_PARAM_TYPE_INT16,
    mavlink.MAV_PARAM_TYPE_INT32,
    mavlink.MAV_PARAM_TYPE_REAL32,
)

# old ArduPilot names still answered (ArduPilot converts them on upgrade)
PARAM_ALIASES = {"SYSID_MYGCS": "MAV_GCS_SYSID", "SYSID_THISMAV": "MAV_SYSID"}


def _default_params(profile: Profile = Profile.ARDUPILOT) -> dict[str, tuple[float, int]]:
    # the PX4 profile boots in Offboard (disarmed PX4 takes any mode), the companion's steering
    # mode there, as a pilot selecting it before arming would leave it
    initial = RoverMode.GUIDED if profile is Profile.PX4 else RoverMode.MANUAL
    p: dict[str, tuple[float, int]] = {
        "MAV_SYSID": (SYSID, _INT16),
        "MAV_GCS_SYSID": (255, _INT16),
        "FRAME_CLASS": (2, _INT8),  # 2 = Boat
        "FRAME_TYPE": (0, _INT8),
        "SCHED_LOOP_RATE": (SCHED_LOOP_RATE_HZ, _INT16),
        "INITIAL_MODE": (int(initial), _INT8),
        "MODE_CH": (8, _INT8),
    }
    for i in range(1, 7):
        p[f"MODE{i}"] = (int(RoverMode.MANUAL), _INT8)
    p |= {
        "ARMING_CHECK": (1, _INT32),
        "ARMING_REQUIRE": (1, _INT8),
        "ARMING_RUDDER": (2, _INT8),
        "RC_OVERRIDE_TIME": (3.0, _REAL32),
        "RCMAP_ROLL": (1, _INT8),
        "RCMAP_PITCH": (2, _INT8),
        "RCMAP_THROTTLE": (3, _INT8),
        "RCMAP_YAW": (4, _INT8),
    }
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
    functions = {1: FUNCTION_GROUND_STEERING, 3: FUNCTION_THROTTLE, 4: FUNCTION_MAINSAIL}
    for i in range(1, SERVO_CHANNELS + 1):
        p |= {
            f"SERVO{i}_FUNCTION": (functions.get(i, FUNCTION_DISABLED), _INT16),
            f"SERVO{i}_MIN": (1000, _INT16),
            f"SERVO{i}_MAX": (2000, _INT16),
            f"SERVO{i}_TRIM": (1500, _INT16),
            f"SERVO{i}_REVERSED": (0, _INT8),
        }
    p |= {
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
        "SIM_SPEEDUP": (1.0, _REAL32),
    }
    if profile is Profile.PX4:  # PX4's names and defaults (commander_params.yaml)
        p |= {
            "COM_OF_LOSS_T": (1.0, _REAL32),  # [s] no offboard setpoint this long: lost
            "COM_OBL_RC_ACT": (0, _INT32),  # then: 0 Position ... 5 Hold, 7 Disarm
        }
    return p


class ParamTable:
    """ArduPilot's parameters: name -> value, with the MAVLink type of each.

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

    def int(self, name: str) -> int:
        return round(self[name])

    def __len__(self) -> int:
        return len(self._names)

    def names(self) -> list[str]:
        return list(self._names)

    def index(self, name: str) -> int:
        return self._names.index(name)

    def name_at(self, index: int) -> str | None:
        return self._names[index] if 0 <= index < len(self._names) else None

    def type_of(self, name: str) -> int:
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


# ------------------------------------------------------------------------- PWM mappings


def steering_from_pwm(
    pwm: int, trim: int, low: int, high: int, dead_zone: int, reversed_: bool = False
) -> float:
    """An RC channel's PWM -> steering in -1..1: zero within ``dead_zone`` of ``trim``, then
    linear to ``low``/``high`` (RC_Channel::pwm_to_angle_dz). Above trim is positive (right).
    """
    if pwm <= 0:
        return 0.0
    if pwm > trim + dead_zone:
        s = (pwm - trim - dead_zone) / max(high - trim - dead_zone, 1)
    elif pwm < trim - dead_zone:
        s = (pwm - trim + dead_zone) / max(trim - dead_zone - low, 1)
    else:
        s = 0.0
    s = min(max(s, -1.0), 1.0)
    return -s if reversed_ else s


def mainsail_percent_from_pwm(pwm: int, trim: int, high: int, dead_zone: int) -> float:
    """The throttle stick as the mainsail input, 0..100 %: 0 up to ``trim + dead_zone``
    (1530 us by default: sheet tight), linear to 100 at ``high`` (fully eased)."""
    if pwm <= 0:
        return 0.0
    start = trim + dead_zone
    return min(max(100.0 * (pwm - start) / max(high - start, 1), 0.0), 100.0)


def _angle_output(s: float, trim: int, low: int, high: int, reversed_: bool) -> int:
    """A -1..1 servo function (steering) -> PWM about the servo's trim."""
    if reversed_:
        s = -s
    return round(trim + s * (high - trim) if s >= 0 else trim + s * (trim - low))


def _range_output(percent: float, low: int, high: int, reversed_: bool) -> int:
    """A 0..100 % servo function (mainsail) -> PWM from min to max."""
    frac = percent / 100.0
    if reversed_:
        frac = 1.0 - frac
    return round(low + frac * (high - low))


def model_inputs_from_servos(servos: list[int]) -> tuple[float, float]:
    """What the boat's hardware does with the servo outputs (SIM_Sailboat.cpp): output 1 is
    the rudder, (pwm - 1500) / 500 of full deflection (u1 = s pi/4, positive turns clockwise);
    output 4 the mainsail, 1000..2000 us = boom 0..90 deg (u2, radians). 0 us centres the
    rudder and leaves the sheet tight."""
    steer_pwm = servos[SERVO_STEERING - 1]
    sail_pwm = servos[SERVO_MAINSAIL - 1]
    s = 0.0 if steer_pwm <= 0 else min(max((steer_pwm - 1500) / 500.0, -1.0), 1.0)
    boom = 0.0 if sail_pwm <= 0 else min(max((sail_pwm - 1000) / 1000.0, 0.0), 1.0)
    return s * RUDDER_MAX_RAD, boom * SAIL_MAX_RAD


# --------------------------------------------------------------------------- the vehicle


@dataclass(frozen=True)
class CommandResult:
    """A MAV_RESULT and the STATUSTEXT ArduPilot sends with it, if any."""

    result: int
    text: str | None = None
    severity: int = mavlink.MAV_SEVERITY_CRITICAL

    @property
    def ok(self) -> bool:
        return self.result == mavlink.MAV_RESULT_ACCEPTED


ACCEPTED = CommandResult(mavlink.MAV_RESULT_ACCEPTED)
UNSUPPORTED = CommandResult(mavlink.MAV_RESULT_UNSUPPORTED)


@dataclass
class _Override:
    pwm: int
    since: float  # [s] sim time of the last override of this channel


@dataclass
class Vehicle:
    """Mode, arming, RC input with overrides and the servo outputs of one Rover sailboat."""

    params: ParamTable
    profile: Profile = Profile.ARDUPILOT
    ekf_settle_s: float = 3.0  # [s] after boot before the position estimate is ready
    mode: RoverMode = RoverMode.MANUAL
    armed: bool = False
    _overrides: dict[int, _Override] = field(default_factory=dict)
    _servo_direct: dict[int, int] = field(default_factory=dict)  # DO_SET_SERVO
    _actuators: dict[int, float] = field(default_factory=dict)  # DO_SET_ACTUATOR (PX4)
    _switch_position: int | None = None
    override_count: int = 0  # accepted RC_CHANNELS_OVERRIDE messages
    ignored_override_count: int = 0
    # PX4 Offboard: the last setpoint's sim time (any mode: proof of life), its time_usec, and
    # the (rudder, sail) it set while armed in Offboard; the offboard-loss failsafe in force
    offboard_at: float | None = None
    _offboard_stamp: int | None = None
    _offboard: tuple[float, float] | None = None
    failsafe: str | None = None  # the COM_OBL_RC_ACT action PX4 took (the mode it reports)
    _failsafe_mode: tuple[int, int] = (0, 0)
    _t: float = 0.0  # [s] the latest sim time the vehicle was told

    def __post_init__(self) -> None:
        self.mode = RoverMode(self.params.int("INITIAL_MODE"))

    # ---- time-dependent state
    def position_ready(self, t: float) -> bool:
        return t >= self.ekf_settle_s

    # ---- RC input
    def rc_override(self, sender_sysid: int, target_system: int, chans: list[int], t: float):
        """RC_CHANNELS_OVERRIDE (chan1_raw..chan18_raw in ``chans``). Obeyed only from the GCS
        system id (MAV_GCS_SYSID) and addressed to this vehicle; returns whether it was."""
        timeout = self.params["RC_OVERRIDE_TIME"]
        if (
            sender_sysid != self.params.int("MAV_GCS_SYSID")
            or target_system not in (0, self.params.int("MAV_SYSID"))
            or timeout == 0.0
        ):
            self.ignored_override_count += 1
            return False
        for i, value in enumerate(chans, start=1):
            if i > RC_CHANNELS:
                break
            if i <= 8:
                if value == OVERRIDE_IGNORE:
                    continue
                if value == OVERRIDE_RELEASE:
                    self._overrides.pop(i, None)
                    continue
            else:
                if value in (0, OVERRIDE_IGNORE):
                    continue
                if value == OVERRIDE_RELEASE_HIGH:
                    self._overrides.pop(i, None)
                    continue
            self._overrides[i] = _Override(int(value), t)
        self.override_count += 1
        self.update_mode_switch(t)
        return True

    def channel_pwm(self, channel: int, t: float) -> int:
        """The effective input of an RC channel: a live override, else the radio."""
        o = self._overrides.get(channel)
        timeout = self.params["RC_OVERRIDE_TIME"]
        if o is not None and (timeout < 0 or t - o.since <= timeout):
            return o.pwm
        return RADIO_NEUTRAL_US

    def rc_channels(self, t: float) -> list[int]:
        return [self.channel_pwm(i, t) for i in range(1, RC_CHANNELS + 1)]

    def _rc(self, channel: int, suffix: str) -> int:
        return self.params.int(f"RC{channel}_{suffix}")

    def steering_input(self, t: float) -> float:
        ch = self.params.int("RCMAP_ROLL")
        return steering_from_pwm(
            self.channel_pwm(ch, t),
            self._rc(ch, "TRIM"),
            self._rc(ch, "MIN"),
            self._rc(ch, "MAX"),
            self._rc(ch, "DZ"),
            bool(self._rc(ch, "REVERSED")),
        )

    def mainsail_channel(self) -> int:
        for ch in range(1, RC_CHANNELS + 1):
            if self._rc(ch, "OPTION") == RC_OPTION_MAINSAIL:
                return ch
        return self.params.int("RCMAP_THROTTLE")

    def mainsail_input(self, t: float) -> float:
        ch = self.mainsail_channel()
        return mainsail_percent_from_pwm(
            self.channel_pwm(ch, t), self._rc(ch, "TRIM"), self._rc(ch, "MAX"), self._rc(ch, "DZ")
        )

    def _neutral(self, channel: int, t: float) -> bool:
        return abs(self.channel_pwm(channel, t) - self._rc(channel, "TRIM")) <= self._rc(
            channel, "DZ"
        )

    # ---- modes
    def set_mode(self, mode: int) -> CommandResult:
        try:
            new = RoverMode(mode)
        except ValueError:
            return CommandResult(mavlink.MAV_RESULT_FAILED, f"Mode change to {mode} failed")
        if self.profile is Profile.PX4:
            if (new is RoverMode.GUIDED and self.armed
                    and not self.offboard_signal(self._t)):
                # armed, PX4 refuses a mode that cannot run: Offboard needs the stream first
                return CommandResult(mavlink.MAV_RESULT_TEMPORARILY_REJECTED,
                                     "Switching to Offboard is currently not available")
            self.failsafe = None  # the pilot's new choice ends the offboard-loss failsafe
            self._offboard = None  # Offboard applies only setpoints that come in it
        self.mode = new
        return ACCEPTED

    # ---- PX4 Offboard
    def offboard_setpoint(self, group: int, controls: list[float], stamp: int,
                          t: float) -> bool:
        """SET_ACTUATOR_CONTROL_TARGET (PX4 profile): proof of life in any mode; armed in
        Offboard, group 0's control 2 steers (-1..1) and control 3 sets the sail (-1 tight ..
        1 eased). Returns whether it is a new setpoint (its time_usec changed: a repeat of the
        same setpoint does not advance lockstep time)."""
        if self.profile is not Profile.PX4:
            return False
        self._t = t
        self.offboard_at = t
        new = stamp != self._offboard_stamp
        self._offboard_stamp = stamp
        if group == 0 and self.mode is RoverMode.GUIDED and self.armed:
            rudder, sail = controls[OFFBOARD_RUDDER], controls[OFFBOARD_SAIL]
            if math.isfinite(rudder) and math.isfinite(sail):
                self._offboard = (min(max(rudder, -1.0), 1.0), min(max(sail, -1.0), 1.0))
        return new

    def offboard_signal(self, t: float) -> bool:
        """PX4's offboard check: a setpoint within the last COM_OF_LOSS_T seconds."""
        return self.offboard_at is not None and t - self.offboard_at <= self.params[
            "COM_OF_LOSS_T"]

    def tick(self, t: float) -> CommandResult | None:
        """PX4's offboard-loss failsafe, run as time passes (PX4 profile): armed, the pilot's
        mode Offboard and no setpoint for COM_OF_LOSS_T -> the COM_OBL_RC_ACT action at once
        (a mode fallback: no COM_FAIL_ACT_T hold first), the outputs safe; the action ends when
        setpoints come again (back to Offboard) or the pilot picks a mode. Terminate never ends,
        Disarm disarms. Returns the STATUSTEXT to send when it engages."""
        self._t = t
        if self.profile is not Profile.PX4:
            return None
        lost = self.armed and self.mode is RoverMode.GUIDED and not self.offboard_signal(t)
        if lost and self.failsafe is None:
            action = self.params.int("COM_OBL_RC_ACT")
            name, main, sub = OFFBOARD_LOSS_ACTIONS.get(action, OFFBOARD_LOSS_ACTIONS[5])
            self._offboard = None
            if name == "Disarm":
                self.armed = False
            else:
                self.failsafe, self._failsafe_mode = name, (main, sub)
            return CommandResult(mavlink.MAV_RESULT_ACCEPTED, "Failsafe activated")
        if not lost and self.failsafe is not None and self.failsafe != "Terminate":
            self.failsafe = None
        return None

    def set_px4_mode(self, main: int, sub: int) -> CommandResult:
        mode = mode_from_px4(main, sub)
        if mode is None:
            return CommandResult(mavlink.MAV_RESULT_FAILED, f"Mode {main}/{sub} not supported")
        return self.set_mode(mode)

    def update_mode_switch(self, t: float) -> None:
        """The mode switch on MODE_CH: a change of switch position selects MODE1..MODE6."""
        pwm = self.channel_pwm(self.params.int("MODE_CH"), t)
        if not 900 <= pwm <= 2200:
            return
        position = sum(pwm >= edge for edge in MODE_SWITCH_EDGES_US) + 1
        if self._switch_position is not None and position != self._switch_position:
            self.set_mode(self.params.int(f"MODE{position}"))
        self._switch_position = position

    # ---- arming
    def arm(self, t: float, force: bool = False) -> CommandResult:
        if self.armed:
            return ACCEPTED
        if not force and self.params.int("ARMING_CHECK") != 0:
            failure = self.arming_failure(t)
            if failure is not None:
                return CommandResult(mavlink.MAV_RESULT_FAILED, f"Arm: {failure}")
        self.armed = True
        return CommandResult(
            mavlink.MAV_RESULT_ACCEPTED, "Arming motors", mavlink.MAV_SEVERITY_INFO
        )

    def arming_failure(self, t: float) -> str | None:
        if not self.position_ready(t):
            return "AHRS: waiting for home"
        if (self.profile is Profile.PX4 and self.mode is RoverMode.GUIDED
                and not self.offboard_signal(t)):
            return "no offboard signal (stream setpoints before arming in Offboard)"
        roll, throttle = self.params.int("RCMAP_ROLL"), self.params.int("RCMAP_THROTTLE")
        if not self._neutral(roll, t):
            return f"Roll (RC{roll}) is not neutral"
        if not self._neutral(throttle, t):
            return f"Throttle (RC{throttle}) is not neutral"
        return None

    def disarm(self) -> CommandResult:
        was = self.armed
        self.armed = False
        self._offboard = None
        return CommandResult(
            mavlink.MAV_RESULT_ACCEPTED,
            "Disarming motors" if was else None,
            mavlink.MAV_SEVERITY_INFO,
        )

    # ---- outputs
    def do_set_servo(self, channel: int, pwm: int) -> CommandResult:
        """MAV_CMD_DO_SET_SERVO: only on an output with no function, as ArduPilot."""
        if not 1 <= channel <= SERVO_CHANNELS:
            return CommandResult(mavlink.MAV_RESULT_FAILED)
        if self.params.int(f"SERVO{channel}_FUNCTION") != FUNCTION_DISABLED:
            return CommandResult(mavlink.MAV_RESULT_FAILED, f"Channel {channel} is already in use")
        self._servo_direct[channel] = int(pwm)
        return ACCEPTED

    def do_set_actuator(self, values: list[float]) -> CommandResult:
        """MAV_CMD_DO_SET_ACTUATOR (PX4 profile): value 1 -> rudder (-1..1), value 2 -> sail
        (-1..1 -> boom 0..90 deg); NaN leaves an actuator as it is."""
        if self.profile is not Profile.PX4:
            return UNSUPPORTED
        for i, value in enumerate(values[:2], start=1):
            if math.isfinite(value):
                if not -1.0 <= value <= 1.0:
                    return CommandResult(mavlink.MAV_RESULT_DENIED)
                self._actuators[i] = float(value)
        return ACCEPTED

    def autonomous_hold(self) -> bool:
        """Modes that do not pass the sticks through; with nothing to navigate to the boat
        holds: rudder centred, sail fully eased (ArduPilot's HOLD for a sailboat). In the PX4
        profile, so does every offboard-loss failsafe action; Offboard itself is not one."""
        if self.failsafe is not None:
            return True
        if self.profile is Profile.PX4 and self.mode is RoverMode.GUIDED:
            return False
        return self.mode not in (RoverMode.MANUAL, RoverMode.ACRO)

    def servo_outputs(self, t: float) -> list[int]:
        """SERVO1..SERVO16 PWM. Live while disarmed, as on ArduPilot's sailboat. PX4 Offboard:
        the last setpoint's rudder and sail, the radio's before any."""
        if self.autonomous_hold():
            steering, sail = 0.0, 100.0
        elif self._offboard is not None:
            steering, sail = self._offboard[0], 50.0 * (self._offboard[1] + 1.0)
        else:
            steering, sail = self.steering_input(t), self.mainsail_input(t)
        out = []
        for i in range(1, SERVO_CHANNELS + 1):
            function = self.params.int(f"SERVO{i}_FUNCTION")
            low, high = self.params.int(f"SERVO{i}_MIN"), self.params.int(f"SERVO{i}_MAX")
            trim, rev = (
                self.params.int(f"SERVO{i}_TRIM"),
                bool(self.params.int(f"SERVO{i}_REVERSED")),
            )
            if function == FUNCTION_GROUND_STEERING:
                out.append(_angle_output(steering, trim, low, high, rev))
            elif function == FUNCTION_MAINSAIL:
                out.append(_range_output(sail, low, high, rev))
            elif function == FUNCTION_THROTTLE:
                out.append(trim)  # no motor: throttle held at zero
            else:
                out.append(self._servo_direct.get(i, 0))
        if self.profile is Profile.PX4:
            if 1 in self._actuators:
                out[SERVO_STEERING - 1] = round(1500 + 500 * self._actuators[1])
            if 2 in self._actuators:
                out[SERVO_MAINSAIL - 1] = round(1000 + 500 * (self._actuators[2] + 1.0))
        return out

    def model_inputs(self, t: float) -> tuple[list[int], float, float]:
        """(servo outputs, u1 rudder [rad, + turns clockwise], u2 sail [rad])."""
        servos = self.servo_outputs(t)
        u1, u2 = model_inputs_from_servos(servos)
        return servos, u1, u2

    # ---- identity
    def heartbeat(self) -> mavlink.MAVLink_heartbeat_message:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.mode in (RoverMode.MANUAL, RoverMode.ACRO):
            base |= mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        else:
            base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.mode is RoverMode.AUTO:
            base |= mavlink.MAV_MODE_FLAG_AUTO_ENABLED
        if self.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        if self.profile is Profile.PX4 and self.failsafe is not None:
            main, sub = self._failsafe_mode
            autopilot, custom = mavlink.MAV_AUTOPILOT_PX4, (main << 16) | (sub << 24)
        elif self.profile is Profile.PX4:
            autopilot, custom = mavlink.MAV_AUTOPILOT_PX4, px4_custom_mode(self.mode)
        else:
            autopilot, custom = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, int(self.mode)
        status = mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY
        if self.failsafe is not None:
            status = mavlink.MAV_STATE_CRITICAL  # PX4: vehicle_status.failsafe
        return mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_SURFACE_BOAT, autopilot, base, custom, status, 3
        )


# --------------------------------------------------------------------------- telemetry

# ArduPilot's stream groups (GCS_Mavlink.cpp of Rover): which messages each data stream carries
STREAM_GROUPS: dict[int, tuple[int, ...]] = {
    mavlink.MAV_DATA_STREAM_EXTENDED_STATUS: (
        mavlink.MAVLINK_MSG_ID_SYS_STATUS,
        mavlink.MAVLINK_MSG_ID_GPS_RAW_INT,
    ),
    mavlink.MAV_DATA_STREAM_POSITION: (
        mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
        mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    ),
    mavlink.MAV_DATA_STREAM_RC_CHANNELS: (
        mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,
        mavlink.MAVLINK_MSG_ID_RC_CHANNELS,
    ),
    mavlink.MAV_DATA_STREAM_EXTRA1: (mavlink.MAVLINK_MSG_ID_ATTITUDE,),
    mavlink.MAV_DATA_STREAM_EXTRA2: (mavlink.MAVLINK_MSG_ID_VFR_HUD,),
    mavlink.MAV_DATA_STREAM_EXTRA3: (
        mavlink.MAVLINK_MSG_ID_WIND,
        mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT,
        mavlink.MAVLINK_MSG_ID_HOME_POSITION,
        mavlink.MAVLINK_MSG_ID_SYSTEM_TIME,
        mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT,
    ),
}
STREAMED = tuple(m for group in STREAM_GROUPS.values() for m in group)


class StreamScheduler:
    """Per-client telemetry timing on simulated time: every message at 1 Hz until asked.

    >>> s = StreamScheduler()
    >>> s.request_data_stream(mavlink.MAV_DATA_STREAM_EXTRA1, 100, start=True)
    25.0
    >>> s.set_message_interval(mavlink.MAVLINK_MSG_ID_ATTITUDE, 10_000).text
    'Requested rate too fast'
    """

    def __init__(self) -> None:
        self.interval_s: dict[int, float] = {m: 1.0 / DEFAULT_STREAM_HZ for m in STREAMED}
        self._next: dict[int, float] = {m: 0.0 for m in STREAMED}
        self._last: dict[int, float] = {m: 0.0 for m in STREAMED}  # sim time last sent

    def request_data_stream(self, stream_id: int, rate_hz: float, start: bool) -> float:
        """REQUEST_DATA_STREAM: returns the rate applied (Hz, 0 = stopped)."""
        rate = min(float(rate_hz), REQUEST_DATA_STREAM_MAX_HZ) if start else 0.0
        if stream_id == mavlink.MAV_DATA_STREAM_ALL:
            ids = STREAMED
        else:
            ids = STREAM_GROUPS.get(stream_id, ())
        for m in ids:
            self._set(m, 1.0 / rate if rate > 0 else 0.0)
        return rate

    def set_message_interval(self, msg_id: int, interval_us: float) -> CommandResult:
        """MAV_CMD_SET_MESSAGE_INTERVAL: -1 stops, 0 restores the default, else microseconds."""
        if msg_id not in self.interval_s:
            return CommandResult(mavlink.MAV_RESULT_DENIED)
        if interval_us < 0:
            self._set(msg_id, 0.0)
        elif interval_us == 0:
            self._set(msg_id, 1.0 / DEFAULT_STREAM_HZ)
        else:
            if interval_us < 1e6 / SCHED_LOOP_RATE_HZ:
                return CommandResult(mavlink.MAV_RESULT_DENIED, "Requested rate too fast")
            self._set(msg_id, interval_us * 1e-6)
        return ACCEPTED

    def interval_us(self, msg_id: int) -> int:
        """For MESSAGE_INTERVAL: -1 = not sent, 0 = unknown message."""
        if msg_id not in self.interval_s:
            return 0
        interval = self.interval_s[msg_id]
        return -1 if interval <= 0 else round(interval * 1e6)

    def _set(self, msg_id: int, interval_s: float) -> None:
        self.interval_s[msg_id] = interval_s
        if interval_s > 0:  # a faster rate takes effect from the last send, not the old slot
            self._next[msg_id] = min(self._next[msg_id], self._last[msg_id] + interval_s)

    def due(self, t: float) -> list[int]:
        """The messages due at sim time t; each is then scheduled one interval later."""
        out = []
        for m, interval in self.interval_s.items():
            if interval <= 0:
                continue
            if t + 1e-9 >= self._next[m]:
                out.append(m)
                self._last[m] = t
                nxt = self._next[m] + interval
                self._next[m] = nxt if nxt > t else t + interval
        return out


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
_Builder = Callable[[Vehicle, BoatView, int], list]


def _sys_status(vehicle: Vehicle, view: BoatView, comm_errors: int) -> list:
    m = mavlink
    gps_healthy = view.gps_ok and vehicle.position_ready(view.t)
    health = _SENSORS if gps_healthy else _SENSORS & ~m.MAV_SYS_STATUS_SENSOR_GPS
    errors_comm = min(comm_errors, 65535)
    return [m.MAVLink_sys_status_message(
        _SENSORS, _SENSORS, health, 200, 12600, -1, -1, 0, errors_comm, 0, 0, 0, 0)]


def _gps_raw_int(_vehicle: Vehicle, view: BoatView, _comm_errors: int) -> list:
    m, t = mavlink, view.t
    if not view.gps_ok:
        return [m.MAVLink_gps_raw_int_message(
            int(t * 1e6), m.GPS_FIX_TYPE_NO_FIX, 0, 0, 0, 65535, 65535, 65535, 65535, 0)]
    return [m.MAVLink_gps_raw_int_message(
        int(t * 1e6), m.GPS_FIX_TYPE_3D_FIX, deg_to_e7(view.lat_deg), deg_to_e7(view.lon_deg),
        round(view.alt_m * 1000), 121, 200, round(view.ground_speed * 100),
        _cdeg(ned_direction(view.vn, view.ve)),  # course over ground
        10)]


def _global_position_int(_vehicle: Vehicle, view: BoatView, _comm_errors: int) -> list:
    if not view.gps_ok:
        return []
    return [mavlink.MAVLink_global_position_int_message(
        _boot_ms(view.t), deg_to_e7(view.lat_deg), deg_to_e7(view.lon_deg),
        round(view.alt_m * 1000), round((view.alt_m - view.home_alt_m) * 1000),
        round(view.vn * 100), round(view.ve * 100), 0, _cdeg(view.yaw_ned))]


def _local_position_ned(vehicle: Vehicle, view: BoatView, _comm_errors: int) -> list:
    if not (vehicle.position_ready(view.t) and view.gps_ok):
        return []
    return [mavlink.MAVLink_local_position_ned_message(
        _boot_ms(view.t), view.north_m, view.east_m, 0.0, view.vn, view.ve, 0.0)]


def _attitude(_vehicle: Vehicle, view: BoatView, _comm_errors: int) -> list:
    yaw = float(wrap_pi(view.yaw_ned))  # ATTITUDE.yaw is in [-pi, pi)
    return [mavlink.MAVLink_attitude_message(
        _boot_ms(view.t), 0.0, 0.0, yaw, 0.0, 0.0, view.yaw_rate_ned)]


def _vfr_hud(_vehicle: Vehicle, view: BoatView, _comm_errors: int) -> list:
    heading = round(compass_deg(view.yaw_ned)) % 360
    return [mavlink.MAVLink_vfr_hud_message(
        view.ground_speed, view.ground_speed, heading, 0, view.alt_m, 0.0)]


def _servo_output_raw(vehicle: Vehicle, view: BoatView, _comm_errors: int) -> list:
    servos = vehicle.servo_outputs(view.t)
    return [mavlink.MAVLink_servo_output_raw_message(int(view.t * 1e6) & 0xFFFFFFFF, 0, *servos)]


def _rc_channels(vehicle: Vehicle, view: BoatView, _comm_errors: int) -> list:
    chans = vehicle.rc_channels(view.t)
    return [mavlink.MAVLink_rc_channels_message(
        _boot_ms(view.t), RC_CHANNELS, *chans, 65535, 65535, 255)]


def _wind(_vehicle: Vehicle, view: BoatView, _comm_errors: int) -> list:
    return [mavlink.MAVLink_wind_message(view.wind_from_deg % 360.0, view.wind_speed, 0.0)]


def _named_value_float(_vehicle: Vehicle, view: BoatView, _comm_errors: int) -> list:
    ms, named = _boot_ms(view.t), mavlink.MAVLink_named_value_float_message
    return [named(ms, b"AppWndSpd", view.app_wind_speed),
            named(ms, b"AppWndDir", view.app_wind_dir_deg)]


def _home_position(vehicle: Vehicle, view: BoatView, _comm_errors: int) -> list:
    return [home_position(view)] if vehicle.position_ready(view.t) else []


def _system_time(_vehicle: Vehicle, view: BoatView, _comm_errors: int) -> list:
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


def _ekf_status(vehicle: Vehicle, view: BoatView, _comm_errors: int) -> list:
    return [ekf_status_report(vehicle.position_ready(view.t) and view.gps_ok)]


def _autopilot_version(_vehicle: Vehicle, _view: BoatView, _comm_errors: int) -> list:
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


def build_message(msg_id: int, vehicle: Vehicle, view: BoatView, comm_errors: int = 0) -> list:
    """The telemetry message(s) for one scheduled id (see :data:`BUILDERS`); empty when there
    is nothing to say (an id without a builder, LOCAL_POSITION_NED before the estimate is
    ready, positions during a GPS dropout). ``comm_errors`` (corrupt frames received) goes in
    SYS_STATUS.errors_comm."""
    builder = BUILDERS.get(msg_id)
    return builder(vehicle, view, comm_errors) if builder is not None else []


def home_position(view: BoatView) -> mavlink.MAVLink_home_position_message:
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
