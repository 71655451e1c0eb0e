"""The PX4 board: PX4's modes (:class:`Px4Mode`, HEARTBEAT custom_mode ``main << 16 | sub <<
24``, the numbers from :mod:`companion.link.px4_modes`), Offboard with its setpoints and PX4's
offboard-loss failsafe, and ``MAV_CMD_DO_SET_ACTUATOR``. The rest of the board (arming, RC
override, outputs) is the common :class:`~sitl.vehicle.board.Vehicle`.

As PX4's commander does it, on simulated time: PX4-Autopilot ``src/modules/commander``
(``commander_params.yaml``: COM_OF_LOSS_T 1 s, COM_OBL_RC_ACT; ``HealthAndArmingChecks/checks/
offboardCheck.cpp``: the signal is lost when the last setpoint is older than COM_OF_LOSS_T;
``failsafe/failsafe.cpp`` ``checkModeFallback``: the COM_OBL_RC_ACT action, at once, cleared
when the signal returns; ``UserModeIntention.cpp`` and ``Commander.cpp``: armed, a mode that
cannot run is refused with TEMPORARILY_REJECTED, "Switching to Offboard is currently not
available"), ``src/modules/mavlink/mavlink_receiver.cpp`` of v1.13 (SET_ACTUATOR_CONTROL_TARGET:
proof of life always, the controls applied only in Offboard).

>>> from sitl.vehicle.profile import Profile
>>> v = Px4Board(ParamTable(profile=Profile.PX4))
>>> v.mode is Px4Mode.OFFBOARD, v.armed, (v.mode.main, v.mode.sub)
(True, False, (6, 0))
>>> Px4Mode.from_main_sub(4, 0) is Px4Mode.AUTO_LOITER
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.link.px4_modes import (
    MAIN_ACRO,
    MAIN_ALTCTL,
    MAIN_AUTO,
    MAIN_MANUAL,
    MAIN_OFFBOARD,
    MAIN_POSCTL,
    MAIN_STABILIZED,
    SUB_AUTO_LAND,
    SUB_AUTO_LOITER,
    SUB_AUTO_MISSION,
    SUB_AUTO_RTL,
    custom_mode,
    split_custom_mode,
)
from sitl.vehicle.board import ACCEPTED, CommandResult, Notice, Vehicle
from sitl.vehicle.params import ParamTable
from sitl.vehicle.pwm import SERVO_MAINSAIL, SERVO_STEERING

__all__ = ["OFFBOARD_LOSS_ACTIONS", "OFFBOARD_RUDDER", "OFFBOARD_SAIL", "SELECTABLE",
           "Px4Board", "Px4Mode"]


class Px4Mode(IntEnum):
    """PX4's modes, valued as HEARTBEAT.custom_mode (px4_custom_mode.h)."""

    MANUAL = custom_mode(MAIN_MANUAL)
    ALTCTL = custom_mode(MAIN_ALTCTL)
    POSCTL = custom_mode(MAIN_POSCTL)
    ACRO = custom_mode(MAIN_ACRO)
    OFFBOARD = custom_mode(MAIN_OFFBOARD)
    STABILIZED = custom_mode(MAIN_STABILIZED)
    AUTO_LOITER = custom_mode(MAIN_AUTO, SUB_AUTO_LOITER)
    AUTO_MISSION = custom_mode(MAIN_AUTO, SUB_AUTO_MISSION)
    AUTO_RTL = custom_mode(MAIN_AUTO, SUB_AUTO_RTL)
    AUTO_LAND = custom_mode(MAIN_AUTO, SUB_AUTO_LAND)

    @property
    def main(self) -> int:
        return split_custom_mode(self.value)[0]

    @property
    def sub(self) -> int:
        return split_custom_mode(self.value)[1]

    @classmethod
    def from_main_sub(cls, main: int, sub: int) -> Px4Mode | None:
        """The mode a pilot may choose by main and sub mode (DO_SET_MODE param2 and param3),
        or None; AUTO with no sub mode is AUTO.LOITER, another main mode takes no sub mode."""
        if main == MAIN_AUTO and sub == 0:
            return cls.AUTO_LOITER
        mode = next((m for m in SELECTABLE if (m.main, m.sub) == (main, sub)), None)
        return mode if mode is not None and (main == MAIN_AUTO or sub == 0) else None


# The modes the SITL's PX4 board lets a pilot choose; the others it reports only as a
# failsafe's action
SELECTABLE = (Px4Mode.MANUAL, Px4Mode.ACRO, Px4Mode.AUTO_LOITER, Px4Mode.AUTO_MISSION,
              Px4Mode.AUTO_RTL, Px4Mode.OFFBOARD)
# INITIAL_MODE and MODEn are the SITL's ArduPilot-named parameters, in Rover's numbers in both
# profiles (``--param INITIAL_MODE=4`` boots a PX4 board in AUTO.LOITER): Rover's number -> the
# PX4 mode that does what that Rover mode does on the SITL's boat
FROM_ROVER_NUMBER = {0: Px4Mode.MANUAL, 1: Px4Mode.ACRO, 4: Px4Mode.AUTO_LOITER,
                     10: Px4Mode.AUTO_MISSION, 11: Px4Mode.AUTO_RTL, 15: Px4Mode.OFFBOARD}

# PX4 Offboard: SET_ACTUATOR_CONTROL_TARGET group 0, as PX4 v1.13's ground-vehicle mixer reads
# it: control 2 (yaw) steers, control 3 (throttle) is here the sail, -1 sheet tight .. +1 eased
OFFBOARD_RUDDER, OFFBOARD_SAIL = 2, 3
# COM_OBL_RC_ACT -> (PX4's name of the action, the mode PX4 then reports).
# Failsafe::fromOffboardLossActParam; Terminate shows as MANUAL, as PX4 encodes termination
OFFBOARD_LOSS_ACTIONS: dict[int, tuple[str, Px4Mode]] = {
    0: ("Position", Px4Mode.POSCTL),
    1: ("Altitude", Px4Mode.ALTCTL),
    2: ("Stabilized", Px4Mode.STABILIZED),
    3: ("Return", Px4Mode.AUTO_RTL),
    4: ("Land", Px4Mode.AUTO_LAND),
    5: ("Hold", Px4Mode.AUTO_LOITER),
    6: ("Terminate", Px4Mode.MANUAL),
    7: ("Disarm", Px4Mode.OFFBOARD),
}
ACTUATORS = 6  # DO_SET_ACTUATOR param1..param6; param7 is the actuator set index


@dataclass(frozen=True)
class Failsafe:
    """The COM_OBL_RC_ACT action PX4 took, and the mode it reports meanwhile."""

    name: str
    mode: Px4Mode


class Px4Board(Vehicle):
    """A PX4 rover board driving the sailboat: boots in Offboard, disarmed (INITIAL_MODE)."""

    autopilot = mavlink.MAV_AUTOPILOT_PX4
    keeps_home_item = False  # PX4 has no home item: an empty mission is count 0

    def __init__(self, params: ParamTable, ekf_settle_s: float = 3.0) -> None:
        super().__init__(params, ekf_settle_s)
        initial = FROM_ROVER_NUMBER.get(params.int("INITIAL_MODE"))
        if initial is None:
            raise ValueError(f"INITIAL_MODE {params.int('INITIAL_MODE')} is not a mode of the "
                             "PX4 board")
        self.mode = initial
        self._t = 0.0  # [s] the latest sim time the board was told
        self._actuators: dict[int, float] = {}  # DO_SET_ACTUATOR: actuator -> -1..1
        # Offboard: the last setpoint's sim time (any mode: proof of life), its time_usec, and
        # the (rudder, sail) it set while armed in Offboard; the offboard-loss failsafe
        self.offboard_at: float | None = None
        self._offboard_stamp: int | None = None
        self._offboard: tuple[float, float] | None = None
        self._failsafe: Failsafe | None = None

    @property
    def failsafe(self) -> str | None:
        """The COM_OBL_RC_ACT action in force (its PX4 name), if any."""
        return self._failsafe.name if self._failsafe is not None else None

    # ---- modes
    def set_mode(self, mode: Px4Mode) -> CommandResult:
        """The pilot's choice. Armed, PX4 refuses a mode that cannot run: Offboard needs the
        stream first. The choice ends the offboard-loss failsafe."""
        if mode is Px4Mode.OFFBOARD and self.armed and not self.offboard_signal(self._t):
            return CommandResult(mavlink.MAV_RESULT_TEMPORARILY_REJECTED,
                                 "Switching to Offboard is currently not available")
        self._failsafe = None
        self._offboard = None  # Offboard applies only setpoints that come in it
        self.mode = mode
        return ACCEPTED

    def set_main_sub(self, main: int, sub: int) -> CommandResult:
        mode = Px4Mode.from_main_sub(main, sub)
        if mode is None:
            return CommandResult(mavlink.MAV_RESULT_FAILED, f"Mode {main}/{sub} not supported")
        return self.set_mode(mode)

    def select_mode_number(self, number: int) -> CommandResult:
        mode = FROM_ROVER_NUMBER.get(number)
        if mode is None:
            return CommandResult(mavlink.MAV_RESULT_FAILED, f"Mode change to {number} failed")
        return self.set_mode(mode)

    def do_set_mode(self, p: list[float]) -> CommandResult:
        """param2 the main mode, param3 the sub mode (param1's flags are not read)."""
        return self.set_main_sub(round(p[1]), round(p[2]))

    def set_mode_message(self, custom_mode: int) -> CommandResult:
        return self.set_main_sub(*split_custom_mode(custom_mode))

    def custom_mode(self) -> int:
        return int(self._failsafe.mode if self._failsafe is not None else self.mode)

    def manual_input(self) -> bool:
        return self.mode in (Px4Mode.MANUAL, Px4Mode.ACRO)

    def auto_flag(self) -> bool:
        return self.mode is Px4Mode.AUTO_MISSION

    def autonomous_hold(self) -> bool:
        """Every offboard-loss action holds (PX4's Hold stops a rover: steering neutral, zero
        throttle; Position with the sticks neutral likewise); Offboard itself does not."""
        if self._failsafe is not None:
            return True
        return self.mode is not Px4Mode.OFFBOARD and not self.manual_input()

    def critical(self) -> bool:
        return self._failsafe is not None

    # ---- Offboard
    def offboard_setpoint(self, group: int, controls: list[float], stamp: int,
                          t: float) -> bool:
        """SET_ACTUATOR_CONTROL_TARGET: proof of life in any mode; armed in Offboard, group 0's
        control 2 steers (-1..1) and control 3 sets the sail (-1 tight .. 1 eased). Returns
        whether it is a new setpoint (its time_usec changed: a repeat of the same setpoint does
        not advance lockstep time)."""
        self._t = t
        self.offboard_at = t
        new = stamp != self._offboard_stamp
        self._offboard_stamp = stamp
        if group == 0 and self.mode is Px4Mode.OFFBOARD and self.armed:
            rudder, sail = controls[OFFBOARD_RUDDER], controls[OFFBOARD_SAIL]
            if math.isfinite(rudder) and math.isfinite(sail):
                self._offboard = (min(max(rudder, -1.0), 1.0), min(max(sail, -1.0), 1.0))
        return new

    def offboard_signal(self, t: float) -> bool:
        """PX4's offboard check: a setpoint within the last COM_OF_LOSS_T seconds."""
        return self.offboard_at is not None and t - self.offboard_at <= self.params[
            "COM_OF_LOSS_T"]

    def tick(self, t: float) -> Notice | None:
        """PX4's offboard-loss failsafe, run as time passes: armed, the pilot's mode Offboard
        and no setpoint for COM_OF_LOSS_T -> the COM_OBL_RC_ACT action at once (a mode
        fallback: no COM_FAIL_ACT_T hold first), the outputs safe; the action ends when
        setpoints come again (back to Offboard) or the pilot picks a mode. Terminate never
        ends, Disarm disarms. Returns what to say when it engages."""
        self._t = t
        lost = self.armed and self.mode is Px4Mode.OFFBOARD and not self.offboard_signal(t)
        if lost and self._failsafe is None:
            return self._engage(t)
        if not lost and self._failsafe is not None and self._failsafe.name != "Terminate":
            self._failsafe = None
        return None

    def _engage(self, t: float) -> Notice:
        action = self.params.int("COM_OBL_RC_ACT")
        name, mode = OFFBOARD_LOSS_ACTIONS.get(action, OFFBOARD_LOSS_ACTIONS[5])
        self._offboard = None
        if name == "Disarm":
            self.armed = False
            what = "failsafe Disarm, disarmed"
        else:
            self._failsafe = Failsafe(name, mode)
            what = f"failsafe {name}, rudder centred, sail eased"
        last = f"{self.offboard_at:.2f} s" if self.offboard_at is not None else "never"
        log = (f"offboard signal lost at t={t:.2f} s (last setpoint: {last}, COM_OF_LOSS_T "
               f"{self.params['COM_OF_LOSS_T']:g} s): {what}")
        return Notice("Failsafe activated", log)

    def mode_arming_failure(self, t: float) -> str | None:
        if self.mode is Px4Mode.OFFBOARD and not self.offboard_signal(t):
            return "no offboard signal (stream setpoints before arming in Offboard)"
        return None

    def disarm(self) -> CommandResult:
        self._offboard = None
        return super().disarm()

    def commanded(self, t: float) -> tuple[float, float] | None:
        """The last Offboard setpoint's rudder and sail %, the radio's before any."""
        if self._offboard is None:
            return None
        return self._offboard[0], 50.0 * (self._offboard[1] + 1.0)

    # ---- the actuator set ("Peripheral via Actuator Set")
    def do_set_actuator(self, p: list[float]) -> CommandResult:
        """MAV_CMD_DO_SET_ACTUATOR: param1 -> rudder (-1..1), param2 -> sail (-1..1 -> boom
        0..90 deg); NaN leaves an actuator as it is; only set 0 (param7) exists."""
        if len(p) > ACTUATORS and round(p[ACTUATORS]) != 0:
            return CommandResult(mavlink.MAV_RESULT_DENIED)  # only actuators 1-6 exist
        for i, value in enumerate(p[:2], start=1):
            if math.isfinite(value):
                if not -1.0 <= value <= 1.0:
                    return CommandResult(mavlink.MAV_RESULT_DENIED)
                self._actuators[i] = float(value)
        return ACCEPTED

    def actuator_outputs(self, out: list[int]) -> None:
        """Once set, the actuator values take precedence over everything, in every mode."""
        if 1 in self._actuators:
            out[SERVO_STEERING - 1] = round(1500 + 500 * self._actuators[1])
        if 2 in self._actuators:
            out[SERVO_MAINSAIL - 1] = round(1000 + 500 * (self._actuators[2] + 1.0))
