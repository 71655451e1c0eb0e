"""What both boards share, with no sockets and no clock of its own: arming and its checks, RC
input with overrides (GCS system id only, 0 releases, 65535 leaves, ``RC_OVERRIDE_TIME``), the
mode switch on ``MODE_CH``, the servo outputs and the model's inputs, and the HEARTBEAT.

:class:`Vehicle` is the common vehicle; :class:`sitl.vehicle.ardupilot.ArduPilotBoard` and
:class:`sitl.vehicle.px4.Px4Board` are the two boards over it, each with its own mode type
and what its autopilot alone does (PX4's Offboard, DO_SET_ACTUATOR). Every time ``t`` is
simulated seconds since boot, passed in by the caller.

Sources: ArduPilot ``Rover/`` (modes, ``GCS_Mavlink.cpp``), ``libraries/AR_Motors`` (sailboat
mainsail output), ``libraries/RC_Channel`` (override, dead zone).
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.vehicle.params import (
    FUNCTION_DISABLED,
    FUNCTION_GROUND_STEERING,
    FUNCTION_MAINSAIL,
    FUNCTION_THROTTLE,
    RC_CHANNELS,
    RC_OPTION_MAINSAIL,
    SERVO_CHANNELS,
    ParamTable,
)
from sitl.vehicle.pwm import (
    angle_output,
    mainsail_percent_from_pwm,
    model_inputs_from_servos,
    range_output,
    steering_from_pwm,
)

__all__ = ["ACCEPTED", "ARM_FORCE_MAGIC", "COMPID", "UNSUPPORTED", "CommandResult", "Notice",
           "Vehicle"]

ARM_FORCE_MAGIC = 21196  # param2 of MAV_CMD_COMPONENT_ARM_DISARM: arm/disarm skipping checks
COMPID = mavlink.MAV_COMP_ID_AUTOPILOT1
OVERRIDE_RELEASE = 0  # channels 1-8: give the channel back to the radio
OVERRIDE_IGNORE = 65535  # UINT16_MAX: leave the channel as it is
OVERRIDE_RELEASE_HIGH = 65534  # channels 9-18: UINT16_MAX - 1 releases
RADIO_NEUTRAL_US = 1500  # SITL's radio: every stick centred
MODE_SWITCH_EDGES_US = (1231, 1361, 1491, 1621, 1750)  # positions 1..6 of MODE_CH


def _switch_position(pwm: int) -> int:
    """The position 1..6 of a mode switch reading ``pwm`` [us]."""
    return sum(pwm >= edge for edge in MODE_SWITCH_EDGES_US) + 1


HOLD_INPUTS = (0.0, 100.0)  # (steering, sail %) of a sailboat holding: rudder centred, eased


@dataclass(frozen=True)
class CommandResult:
    """A MAV_RESULT and the STATUSTEXT the autopilot sends with it, if any."""

    result: int
    text: str | None = None
    severity: int = mavlink.MAV_SEVERITY_CRITICAL

    @property
    def ok(self) -> bool:
        return self.result == mavlink.MAV_RESULT_ACCEPTED


ACCEPTED = CommandResult(mavlink.MAV_RESULT_ACCEPTED)
UNSUPPORTED = CommandResult(mavlink.MAV_RESULT_UNSUPPORTED)


@dataclass(frozen=True)
class Notice:
    """What a board says on its own as time passes (PX4's failsafe): the STATUSTEXT it sends
    every client, and the line the SITL prints."""

    text: str
    log: str
    severity: int = mavlink.MAV_SEVERITY_CRITICAL


@dataclass(frozen=True)
class Geofence:
    """What SYS_STATUS says of the board's fence (MAV_SYS_STATUS_GEOFENCE): present, enabled
    (and not report-only), breached; set by :mod:`sitl.net.fence`."""

    present: bool = False
    enabled: bool = False
    breached: bool = False
    arm_refusal: str | None = None  # AC_Fence::pre_arm_check's, if any


@dataclass
class _Override:
    pwm: int
    since: float  # [s] sim time of the last override of this channel


class Vehicle:
    """Arming, RC input with overrides and the servo outputs of one sailboat board; the two
    boards add their modes (:meth:`set_mode` and what the HEARTBEAT says of them)."""

    autopilot = mavlink.MAV_AUTOPILOT_GENERIC  # HEARTBEAT.autopilot
    keeps_home_item = False  # whether item 0 of the mission is the home (ArduPilot's is)

    def __init__(self, params: ParamTable, ekf_settle_s: float = 3.0) -> None:
        self.params = params
        self.ekf_settle_s = ekf_settle_s  # [s] after boot before the position estimate is ready
        self.armed = False
        self.override_count = 0  # accepted RC_CHANNELS_OVERRIDE messages
        self.ignored_override_count = 0
        self._overrides: dict[int, _Override] = {}
        self._servo_direct: dict[int, int] = {}  # DO_SET_SERVO
        # the radio's switch position from boot on (ArduPilot reads the switch every loop),
        # so that a first override moving it changes the mode. Unknown until the first
        # override, that override's position was taken for the switch's own and the mode
        # stayed: a test sent first to a fresh SITL saw no mode change
        self._switch_position = _switch_position(RADIO_NEUTRAL_US)
        self.geofence = Geofence()  # none until the board's fence says otherwise

    # ---- what each board says of its modes
    def select_mode_number(self, number: int) -> CommandResult:
        """A mode from the ArduPilot-named parameters (``INITIAL_MODE``, ``MODEn``), in Rover's
        numbers."""
        raise NotImplementedError

    def do_set_mode(self, p: list[float]) -> CommandResult:
        """MAV_CMD_DO_SET_MODE with its seven params."""
        raise NotImplementedError

    def set_mode_message(self, custom_mode: int) -> CommandResult:
        """The SET_MODE message (custom mode flag set)."""
        raise NotImplementedError

    def custom_mode(self) -> int:
        """HEARTBEAT.custom_mode."""
        raise NotImplementedError

    def manual_input(self) -> bool:
        """Whether the mode passes the sticks through (MAV_MODE_FLAG_MANUAL_INPUT_ENABLED)."""
        raise NotImplementedError

    def auto_flag(self) -> bool:
        """Whether the mode flies a mission (MAV_MODE_FLAG_AUTO_ENABLED)."""
        raise NotImplementedError

    def autonomous_hold(self) -> bool:
        """Whether the board holds (rudder centred, sail fully eased): ArduPilot's HOLD for a
        sailboat, and the modes that have nothing to navigate to here."""
        raise NotImplementedError

    # ---- what only one board does (the other ignores or refuses it)
    def critical(self) -> bool:
        """A failsafe in force (HEARTBEAT system_status MAV_STATE_CRITICAL)."""
        return False

    def tick(self, t: float) -> Notice | None:
        """Whatever the board does as time passes, with what it then says."""
        return None

    def offboard_setpoint(self, group: int, controls: list[float], stamp: int,
                          t: float) -> bool:
        """SET_ACTUATOR_CONTROL_TARGET; returns whether it is a new setpoint (ArduPilot
        ignores the message)."""
        return False

    def do_set_actuator(self, p: list[float]) -> CommandResult:
        """MAV_CMD_DO_SET_ACTUATOR with its seven params."""
        return UNSUPPORTED

    def mode_arming_failure(self, t: float) -> str | None:
        """Why the mode forbids arming, if it does."""
        return None

    def commanded(self, t: float) -> tuple[float, float] | None:
        """(steering -1..1, sail %) set by the autopilot's own commands, if any."""
        return None

    def actuator_outputs(self, out: list[int]) -> None:
        """Outputs set directly by command, over everything else (PX4's actuator set)."""

    # ---- time-dependent state
    def position_ready(self, t: float) -> bool:
        return t >= self.ekf_settle_s

    # ---- RC input
    def rc_override(self, sender_sysid: int, target_system: int, chans: list[int],
                    t: float) -> bool:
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
        for i, value in enumerate(chans[:RC_CHANNELS], start=1):
            self._override_channel(i, int(value), t)
        self.override_count += 1
        self.update_mode_switch(t)
        return True

    def _override_channel(self, i: int, value: int, t: float) -> None:
        """Channels 1-8: 65535 leaves, 0 releases; 9-18: 0 and 65535 leave, 65534 releases."""
        leave = (OVERRIDE_IGNORE,) if i <= 8 else (0, OVERRIDE_IGNORE)
        release = OVERRIDE_RELEASE if i <= 8 else OVERRIDE_RELEASE_HIGH
        if value in leave:
            return
        if value == release:
            self._overrides.pop(i, None)
            return
        self._overrides[i] = _Override(value, t)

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
    def update_mode_switch(self, t: float) -> None:
        """The mode switch on MODE_CH: a change of switch position selects MODE1..MODE6."""
        pwm = self.channel_pwm(self.params.int("MODE_CH"), t)
        if not 900 <= pwm <= 2200:
            return
        position = _switch_position(pwm)
        if position != self._switch_position:
            self.select_mode_number(self.params.int(f"MODE{position}"))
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
        mode_failure = self.mode_arming_failure(t)
        if mode_failure is not None:
            return mode_failure
        if self.geofence.arm_refusal is not None:
            return self.geofence.arm_refusal
        roll, throttle = self.params.int("RCMAP_ROLL"), self.params.int("RCMAP_THROTTLE")
        if not self._neutral(roll, t):
            return f"Roll (RC{roll}) is not neutral"
        if not self._neutral(throttle, t):
            return f"Throttle (RC{throttle}) is not neutral"
        return None

    def disarm(self) -> CommandResult:
        was = self.armed
        self.armed = False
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

    def _inputs(self, t: float) -> tuple[float, float]:
        """(steering -1..1, sail %): holding, the autopilot's own commands, else the sticks."""
        if self.autonomous_hold():
            return HOLD_INPUTS
        commanded = self.commanded(t)
        if commanded is not None:
            return commanded
        return self.steering_input(t), self.mainsail_input(t)

    def servo_outputs(self, t: float) -> list[int]:
        """SERVO1..SERVO16 PWM. Live while disarmed, as on ArduPilot's sailboat."""
        steering, sail = self._inputs(t)
        out = [self._servo_output(i, steering, sail) for i in range(1, SERVO_CHANNELS + 1)]
        self.actuator_outputs(out)
        return out

    def _servo_output(self, i: int, steering: float, sail: float) -> int:
        function = self.params.int(f"SERVO{i}_FUNCTION")
        low, high = self.params.int(f"SERVO{i}_MIN"), self.params.int(f"SERVO{i}_MAX")
        trim, rev = self.params.int(f"SERVO{i}_TRIM"), bool(self.params.int(f"SERVO{i}_REVERSED"))
        if function == FUNCTION_GROUND_STEERING:
            return angle_output(steering, trim, low, high, rev)
        if function == FUNCTION_MAINSAIL:
            return range_output(sail, low, high, rev)
        if function == FUNCTION_THROTTLE:
            return trim  # no motor: throttle held at zero
        return self._servo_direct.get(i, 0)

    def model_inputs(self, t: float) -> tuple[list[int], float, float]:
        """(servo outputs, u1 rudder [rad, + turns clockwise], u2 sail [rad])."""
        servos = self.servo_outputs(t)
        u1, u2 = model_inputs_from_servos(servos)
        return servos, u1, u2

    # ---- identity
    def heartbeat(self) -> mavlink.MAVLink_heartbeat_message:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.manual_input():
            base |= mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        else:
            base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.auto_flag():
            base |= mavlink.MAV_MODE_FLAG_AUTO_ENABLED
        if self.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        status = mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY
        if self.critical():
            status = mavlink.MAV_STATE_CRITICAL  # PX4: vehicle_status.failsafe
        return mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_SURFACE_BOAT, self.autopilot, base, self.custom_mode(), status, 3
        )
