"""Which RC channels steer and sheet an ArduPilot boat, read from the board's parameters.

The RC override the ArduPilot link sends goes through the board's input calibration, so the
companion needs each channel's number and its RCn_MIN/TRIM/MAX/REVERSED/DZ, as the board has
them. A mission's ``companion.rudder`` / ``companion.sail`` replace what the board says.
"""

from __future__ import annotations

from typing import Protocol

from companion.link.actuators import Channel, PwmMap
from companion.link.base import LinkError
from companion.mission import CompanionSpec

__all__ = ["MAINSAIL_OPTION", "MAX_RC_CHANNELS", "OVERRIDE_CHANNELS", "HasCompanion",
           "board_pwm_map", "mainsail_channel"]

MAINSAIL_OPTION = 207  # RCn_OPTION of a dedicated mainsail channel
OVERRIDE_CHANNELS = 8  # the RC override the ArduPilot link sends carries channels 1..8
MAX_RC_CHANNELS = 16  # ArduPilot's RC1..RC16


class ParamSource(Protocol):
    """What is read of the board: one parameter, None if it does not give it."""

    def read_param(self, name: str, timeout: float = 0.3, tries: int = 10) -> float | None: ...


class HasCompanion(Protocol):
    """A mission, or anything with the companion's part of one (calibrate has no mission)."""

    @property
    def companion(self) -> CompanionSpec: ...


def board_pwm_map(link: ParamSource, mission: HasCompanion) -> PwmMap:
    """The steering and mainsail channels: the mission's, else read from the board.

    Channels: RCMAP_ROLL for steering; the one with RCn_OPTION 207 (MainSail), else
    RCMAP_THROTTLE, for the sail; a MainSail past channel 8 and one channel for both are
    refused. Ranges: RCn_MIN/TRIM/MAX/REVERSED/DZ of each channel, the input calibration an
    override goes through (SERVOn_* shape the outputs to the servos, after it). A value the
    board does not give is a refusal, never a guess: a reversed rudder flown un-reversed
    steers the wrong way.
    """
    spec = mission.companion
    rudder = spec.rudder or _channel(link, _mapped(link, "RCMAP_ROLL", "rudder", "steering"),
                                     "rudder")
    sail = spec.sail or _channel(link, _sail_number(link), "sail")
    if rudder.number == sail.number:
        raise LinkError(f"the rudder and the mainsail are both on channel {rudder.number}: "
                        "map them to two channels (RCMAP_ROLL, RCn_OPTION 207 or "
                        "RCMAP_THROTTLE; or companion.rudder and companion.sail)")
    # each channel steps over its own dead zone: the mission's when it gives the channel
    rudder_dz = spec.deadzone_us if spec.rudder else int(
        _param(link, f"RC{rudder.number}_DZ", "rudder"))
    sail_dz = spec.deadzone_us if spec.sail else int(_param(link, f"RC{sail.number}_DZ", "sail"))
    return PwmMap(rudder=rudder, sail=sail, rudder_deadzone=rudder_dz, sail_deadzone=sail_dz)


def mainsail_channel(link: ParamSource) -> int | None:
    """The first channel with RCn_OPTION 207 (MainSail), looked for on every channel the
    board has (ArduPilot: 16), not only the 8 an override reaches: one past them is refused,
    not passed over. The first channel past 8 whose option the board does not give ends the
    scan (a board with fewer channels)."""
    for n in range(1, MAX_RC_CHANNELS + 1):
        option = link.read_param(f"RC{n}_OPTION")
        if option == MAINSAIL_OPTION:
            return n
        if option is None and n > OVERRIDE_CHANNELS:
            return None
    return None


def _param(link: ParamSource, name: str, what: str) -> float:
    value = link.read_param(name)
    if value is None:
        raise LinkError(f"could not read {name} from the board (the {what}); check the "
                        f"link, or give companion.{what} in the mission")
    return value


def _mapped(link: ParamSource, name: str, what: str, role: str) -> int:
    number = int(_param(link, name, what))
    if not 1 <= number <= OVERRIDE_CHANNELS:  # the override would miss it, or worse
        raise LinkError(f"{name} = {number}: an RC override reaches channels "
                        f"1..{OVERRIDE_CHANNELS} only; map {role} to 1..{OVERRIDE_CHANNELS}")
    return number


def _channel(link: ParamSource, number: int, what: str) -> Channel:
    low, trim, high = (int(_param(link, f"RC{number}_{k}", what)) for k in ("MIN", "TRIM", "MAX"))
    return Channel(number, low, trim, high,
                   reversed=bool(_param(link, f"RC{number}_REVERSED", what)))


def _sail_number(link: ParamSource) -> int:
    """The MainSail channel (RCn_OPTION 207), else RCMAP_THROTTLE's."""
    mainsail = mainsail_channel(link)
    if mainsail is not None and mainsail > OVERRIDE_CHANNELS:
        raise LinkError(f"RC{mainsail}_OPTION = {MAINSAIL_OPTION} (MainSail): an RC override "
                        f"reaches channels 1..{OVERRIDE_CHANNELS} only; move the mainsail "
                        f"to 1..{OVERRIDE_CHANNELS}, or give companion.sail in the mission")
    return mainsail or _mapped(link, "RCMAP_THROTTLE", "sail", "the mainsail")
