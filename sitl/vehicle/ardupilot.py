"""The ArduPilot Rover sailboat board, as ArduPilot Rover 4.6/master shows it on its own sailboat
SITL: Rover's modes (:class:`RoverMode`, HEARTBEAT custom_mode) and how they are chosen
(DO_SET_MODE and SET_MODE with the custom-mode flag, the mode switch, ``INITIAL_MODE``). The
rest of the board (arming, RC override, outputs) is the common :class:`~sitl.vehicle.board.
Vehicle`.

Sources: ArduPilot ``Rover/mode.h`` (the numbers), ``Rover/GCS_Mavlink.cpp``.

>>> v = ArduPilotBoard(ParamTable())
>>> v.mode is RoverMode.MANUAL, v.armed
(True, False)
"""

from __future__ import annotations

from enum import IntEnum

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.vehicle.board import ACCEPTED, CommandResult, Vehicle
from sitl.vehicle.messages import ekf_status_report
from sitl.vehicle.params import ParamTable
from sitl.vehicle.profile import Profile

# ArduPilotBoard and RoverMode are this module's; the other names are kept importable from here
# for the callers of the one-module vehicle it replaces (tests/test_loop_trust.py,
# tests/test_link_px4.py)
__all__ = ["ArduPilotBoard", "ParamTable", "Profile", "RoverMode", "Vehicle",
           "ekf_status_report"]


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


class ArduPilotBoard(Vehicle):
    """An ArduPilot Rover sailboat: MANUAL and ACRO pass the sticks through (ACRO runs no rate
    controller here); HOLD, and AUTO/RTL/GUIDED with nothing to navigate to, hold."""

    autopilot = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    keeps_home_item = True  # AP_Mission: item 0 is the home

    def __init__(self, params: ParamTable, ekf_settle_s: float = 3.0) -> None:
        super().__init__(params, ekf_settle_s)
        self.mode = RoverMode(params.int("INITIAL_MODE"))

    def set_mode(self, mode: int) -> CommandResult:
        try:
            self.mode = RoverMode(mode)
        except ValueError:
            return CommandResult(mavlink.MAV_RESULT_FAILED, f"Mode change to {mode} failed")
        return ACCEPTED

    def select_mode_number(self, number: int) -> CommandResult:
        return self.set_mode(number)

    def do_set_mode(self, p: list[float]) -> CommandResult:
        """param1 the base mode (the custom-mode flag required), param2 Rover's mode."""
        if not round(p[0]) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return CommandResult(mavlink.MAV_RESULT_DENIED)
        return self.set_mode(round(p[1]))

    def set_mode_message(self, custom_mode: int) -> CommandResult:
        return self.set_mode(custom_mode)

    def custom_mode(self) -> int:
        return int(self.mode)

    def manual_input(self) -> bool:
        return self.mode in (RoverMode.MANUAL, RoverMode.ACRO)

    def auto_flag(self) -> bool:
        return self.mode is RoverMode.AUTO

    def autonomous_hold(self) -> bool:
        return not self.manual_input()
