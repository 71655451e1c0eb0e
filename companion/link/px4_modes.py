"""PX4's flight modes as MAVLink carries them, shared by the PX4 link and the SITL's PX4 board.

PX4 puts its mode in HEARTBEAT.custom_mode as ``main_mode << 16 | sub_mode << 24``
(``src/modules/commander/px4_custom_mode.h``); MAV_CMD_DO_SET_MODE takes the main and sub mode
as param2 and param3.

>>> custom_mode(MAIN_AUTO, SUB_AUTO_LOITER), split_custom_mode(custom_mode(MAIN_OFFBOARD))
(50593792, (6, 0))
"""

from __future__ import annotations

__all__ = ["MAIN_ACRO", "MAIN_ALTCTL", "MAIN_AUTO", "MAIN_MANUAL", "MAIN_OFFBOARD", "MAIN_POSCTL",
           "MAIN_STABILIZED", "SUB_AUTO_LAND", "SUB_AUTO_LOITER", "SUB_AUTO_MISSION",
           "SUB_AUTO_RTL", "custom_mode", "split_custom_mode"]

# main modes (PX4_CUSTOM_MAIN_MODE_*)
MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO = 1, 2, 3, 4
MAIN_ACRO, MAIN_OFFBOARD, MAIN_STABILIZED = 5, 6, 7
# sub modes of AUTO (PX4_CUSTOM_SUB_MODE_AUTO_*)
SUB_AUTO_LOITER, SUB_AUTO_MISSION, SUB_AUTO_RTL, SUB_AUTO_LAND = 3, 4, 5, 6


def custom_mode(main: int, sub: int = 0) -> int:
    """HEARTBEAT.custom_mode of a main and sub mode."""
    return (main << 16) | (sub << 24)


def split_custom_mode(custom: int) -> tuple[int, int]:
    """(main mode, sub mode) of a HEARTBEAT.custom_mode."""
    return (custom >> 16) & 0xFF, (custom >> 24) & 0xFF
