"""Rudder and sail angles -> what the autopilot takes: RC PWM for ArduPilot, -1..1 for PX4.

ArduPilot Rover sailboat (4.6), as its own SITL measures:

* steering channel (RCMAP_ROLL, default 1): a dead zone of +-30 us around trim, then linear to
  min/max; above trim turns right (clockwise), which is the law's positive rudder u1;
* mainsail channel (throttle, RCMAP_THROTTLE, or the one with RCn_OPTION 207): sail % =
  100 (pwm - (trim + dead zone)) / (max - trim - dead zone), boom angle = sail % * 90 deg,
  so trim + dead zone and below is the sheet tight, max fully eased.

The full rudder angle is the law's bound pi/4 (eq. 29); the boat's own rudder effectiveness
lives in the controller gains, not here. PX4, either output (an Offboard setpoint's controls 2
and 3, or DO_SET_ACTUATOR's param1 and param2): rudder -1..1 = -pi/4..pi/4, sail -1..1 =
0..pi/2.

>>> import math
>>> m = PwmMap()
>>> rudder_pwm(0.0, m), rudder_pwm(math.pi / 4, m), rudder_pwm(-math.pi / 8, m)
(1500, 2000, 1235)
>>> sail_pwm(0.0, m), sail_pwm(1e-9, m), sail_pwm(math.pi / 2, m)
(1500, 1530, 2000)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.core.law import RUDDER_MAX, SAIL_MAX
from companion.mission.model import Channel

__all__ = ["Channel", "PwmMap", "normalized_rudder", "normalized_sail", "pwm_of", "rudder_pwm",
           "sail_pwm"]


@dataclass(frozen=True, init=False)
class PwmMap:
    """The two channels and each one's dead zone [us] around trim (its RCn_DZ), stepped over
    so small commands still act.

    ``deadzone`` is the older single value, for both channels where one is not given.

    >>> m, old = PwmMap(rudder_deadzone=30, sail_deadzone=0), PwmMap(deadzone=25)
    >>> m.sail_deadzone, (old.rudder_deadzone, old.sail_deadzone), m.deadzone
    (0, (25, 25), 30)
    """

    rudder: Channel
    sail: Channel
    rudder_deadzone: int
    sail_deadzone: int

    def __init__(self, rudder: Channel | None = None, sail: Channel | None = None,
                 rudder_deadzone: int | None = None, sail_deadzone: int | None = None, *,
                 deadzone: int = 30):
        for name, value in (("rudder", rudder or Channel(1)), ("sail", sail or Channel(3)),
                            ("rudder_deadzone", deadzone if rudder_deadzone is None
                             else rudder_deadzone),
                            ("sail_deadzone", deadzone if sail_deadzone is None
                             else sail_deadzone)):
            object.__setattr__(self, name, value)

    @property
    def deadzone(self) -> int:
        """The rudder's dead zone (the older single value)."""
        return self.rudder_deadzone


def _clamp(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else hi if v > hi else v


def normalized_rudder(rudder: float) -> float:
    """u1 [rad, positive turns clockwise] -> -1..1, positive = right; NaN -> 0 (centred, the
    safe value, never whatever a NaN would fall through to)."""
    rudder = float(rudder)
    if math.isnan(rudder):
        return 0.0
    return _clamp(rudder / RUDDER_MAX, -1.0, 1.0)


def normalized_sail(sail: float) -> float:
    """u2 [rad, 0 tight .. pi/2 eased] -> 0..1; NaN -> 1 (fully eased, the safe value: a NaN
    would otherwise become trim, the sheet tight)."""
    sail = float(sail)
    if math.isnan(sail):
        return 1.0
    return _clamp(sail / SAIL_MAX, 0.0, 1.0)


def pwm_of(fraction: float, ch: Channel, deadzone: int) -> int:
    """-1..1 (a normalized rudder, or sail) -> PWM [us] with the dead zone stepped over: 0 is
    trim, +-epsilon just outside it."""
    if ch.reversed:
        fraction = -fraction
    if fraction > 0.0:
        return round(ch.trim + deadzone + fraction * (ch.max - ch.trim - deadzone))
    if fraction < 0.0:
        return round(ch.trim - deadzone + fraction * (ch.trim - deadzone - ch.min))
    return ch.trim


def rudder_pwm(rudder: float, pwm: PwmMap) -> int:
    """The RC override [us] of a rudder angle [rad] through the board's channel map."""
    return pwm_of(normalized_rudder(rudder), pwm.rudder, pwm.rudder_deadzone)


def sail_pwm(sail: float, pwm: PwmMap) -> int:
    """Sheet tight (u2 = 0) is trim, inside the dead zone; fully eased (pi/2) is max."""
    return pwm_of(normalized_sail(sail), pwm.sail, pwm.sail_deadzone)
