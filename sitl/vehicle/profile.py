"""Which autopilot the SITL claims to be: the one choice that picks the board class
(:class:`sitl.vehicle.ardupilot.ArduPilotBoard` or :class:`sitl.vehicle.px4.Px4Board`) and its
parameter table."""

from __future__ import annotations

from enum import Enum

__all__ = ["Profile"]


class Profile(Enum):
    """Which autopilot the SITL claims to be in its HEARTBEAT."""

    ARDUPILOT = "ardupilot"
    PX4 = "px4"
