"""PWM on both sides of the board: an RC channel's pulse -> steering and mainsail inputs
(``libraries/RC_Channel``, ``libraries/AR_Motors``), servo functions -> output pulses, and what
the boat's hardware does with the outputs (``libraries/SITL/SIM_Sailboat.cpp``: servo 1 =
rudder, servo 4 = mainsail, 1000-2000 us = 0-90 deg of boom).

>>> round(steering_from_pwm(1900, trim=1500, low=1000, high=2000, dead_zone=30), 3)
0.787
"""

from __future__ import annotations

import math

__all__ = ["RUDDER_MAX_RAD", "SAIL_MAX_RAD", "SERVO_MAINSAIL", "SERVO_STEERING",
           "angle_output", "mainsail_percent_from_pwm", "model_inputs_from_servos",
           "range_output", "steering_from_pwm"]

SERVO_STEERING = 1  # the boat's rudder servo is wired to output 1 (SIM_Sailboat.cpp)
SERVO_MAINSAIL = 4  # the mainsail winch to output 4
RUDDER_MAX_RAD = math.pi / 4  # full steering = the model's |u1| limit
SAIL_MAX_RAD = math.pi / 2  # boom fully eased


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


def angle_output(s: float, trim: int, low: int, high: int, reversed_: bool) -> int:
    """A -1..1 servo function (steering) -> PWM about the servo's trim."""
    if reversed_:
        s = -s
    return round(trim + s * (high - trim) if s >= 0 else trim + s * (trim - low))


def range_output(percent: float, low: int, high: int, reversed_: bool) -> int:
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
