"""The field-following control law: pure functions, one boat or a batch.

Source: Le Gallic, Tillet, Le Bars, Jaulin, "Tight Slalom Control for Sailboat Robots", IRSC
2018, §2.2 eq. 13 and §3 eq. 28-29. The paper leaves the sail open; two sail laws
(``ControlGains.sail_law``, ``docs/control-law.md`` §5):

* ``paper``: the one the same authors use for line following, on the true wind,
  u2 = (pi/2) ((cos(psi_w - theta) + 1) / 2)^q with q = 1 the simplest case
  (:func:`sail_opening`);
* ``apparent``: trimmed to the apparent wind, u2 = |AWA| - alpha_ideal(|AWA|), clamped to the
  sheet's range (:func:`apparent_trim`; ArduPilot Rover's automatic mainsail,
  ``Sailboat::set_auto_mainsail``, with one ideal angle of attack; Marchaj,
  *Aero-Hydrodynamics of Sailing*: a soft sail drives best at a small angle of attack to the
  apparent wind). The ideal angle may be one angle or a table over |AWA|.

Erratum applied:
the field's derivative uses the boat's real velocity pdot = v (cos theta, sin theta), not the
unit vector of eq. 27 (``docs/control-law.md``).

All angles are radians in the mission frame (counter-clockwise from +x1); the rudder angle u1
is positive when it turns the boat clockwise (to starboard), as in eq. 20
(thetadot = -rho2 v sin 2 u1).

>>> from companion.core.fields import SineSlalomField
>>> f = SineSlalomField(amplitude=10.0, wavelength=10.0, gain=0.1)
>>> state = BoatState(x1=0.0, x2=0.0, heading=math.pi / 4, speed=3.0)
>>> cmd = control_step(f, ControlGains(), state, wind_toward=-math.pi / 2)
>>> abs(float(cmd.rudder)) <= math.pi / 4
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from companion.core.fields import VectorField
from companion.core.frames import wrap_pi
from companion.core.numeric import Num, xp

__all__ = [
    "APPARENT",
    "PAPER",
    "SAFE_RUDDER",
    "SAFE_SAIL",
    "SAIL_LAWS",
    "BoatState",
    "Command",
    "ControlGains",
    "apparent_trim",
    "apparent_wind_angle",
    "control_step",
    "heading_error",
    "ideal_attack",
    "rudder_angle",
    "sail_opening",
    "turn_rate_request",
]

RUDDER_MAX = math.pi / 4  # [rad]: |u1| <= pi/4 follows from eq. 29
SAIL_MAX = math.pi / 2  # [rad]: sheet fully eased
# [rad] the safe command: rudder centred, sail fully eased (stale telemetry, a hand-back)
SAFE_RUDDER, SAFE_SAIL = 0.0, SAIL_MAX
PAPER, APPARENT = "paper", "apparent"  # the sail laws (ControlGains.sail_law)
SAIL_LAWS = (PAPER, APPARENT)


@dataclass(frozen=True)
class ControlGains:
    """Tuning of the law. The defaults are the paper's."""

    anticipation: bool = True  # the curvature term of eq. 13; off = the classical baseline
    rudder_effectiveness: float = 0.2  # rho2 [rad/m]: turn rate per unit speed at sin(2 u1) = 1
    speed_floor: float = 0.5  # [m/s]: eq. 29 divides by v; below this the law assumes this speed
    sail_exponent: float = 1.0  # q of the paper's sail law
    sail_law: str = PAPER  # PAPER: sail_opening on the true wind; APPARENT: apparent_trim
    # [rad] the ideal angle of attack of the apparent-wind trim: one angle, or one per
    # 180 / (n - 1) deg of |AWA| from 0 to 180 (ideal_attack); the guided modes (beating,
    # recovering, returning) trim on it whatever the law while following
    sail_ideal: tuple[float, ...] = (math.radians(20.0),)


class BoatState(NamedTuple):
    """What the law needs to know of the boat; fields are floats or same-shape numpy arrays
    (one boat or a batch, see :mod:`companion.core.numeric`). Immutable; a NamedTuple rather
    than a frozen dataclass, as :class:`Command`: the live loop makes one every cycle."""

    x1: Num  # [m], mission frame
    x2: Num  # [m]
    heading: Num  # theta [rad], CCW from +x1: the direction of the velocity
    speed: Num  # v [m/s] along the bow; negative: sternway (the boat drifts backwards)


class Command(NamedTuple):
    """The law's output for one cycle (immutable; a NamedTuple rather than a frozen dataclass:
    built every cycle, in half the time)."""

    omega_hat: Num  # required turn rate [rad/s], CCW positive
    rudder: Num  # u1 [rad], positive turns clockwise
    sail: Num  # u2 [rad], max sheet angle, 0 = sheet tight, pi/2 = fully eased


def heading_error(heading: Num, a: Num, b: Num) -> Num:
    """y = sawtooth(theta - atan2(b, a)) (paper §2.2, Figure 2)."""
    return wrap_pi(heading - xp(a, b).arctan2(b, a))


def turn_rate_request(
    field: VectorField, state: BoatState, anticipation: bool = True
) -> Num:
    """omega_hat = -y + (a bdot - b adot) / (a^2 + b^2) (eq. 13, eq. 28), with (adot, bdot) =
    J(p) pdot and pdot the real velocity v (cos theta, sin theta) (erratum to eq. 27).

    Without anticipation the second term is dropped: omega_hat = -y.
    """
    a, b = field.value(state.x1, state.x2)
    omega = -heading_error(state.heading, a, b)
    if not anticipation:
        return omega
    (a1, a2), (b1, b2) = field.jacobian(state.x1, state.x2)
    m = xp(state.heading, state.speed)
    x1dot = state.speed * m.cos(state.heading)  # the real velocity (erratum to eq. 27)
    x2dot = state.speed * m.sin(state.heading)
    adot = a1 * x1dot + a2 * x2dot
    bdot = b1 * x1dot + b2 * x2dot
    return omega + (a * bdot - b * adot) / (a * a + b * b)


def rudder_angle(
    omega_hat: Num, speed: Num, effectiveness: float, speed_floor: float
) -> Num:
    """u1 = -1/2 asin(tanh(omega_hat / (rho2 v))) (eq. 29).

    tanh saturates a request the boat cannot meet: the rudder then does its best, and
    |u1| <= pi/4. v is floored so that a boat at rest gets a bounded, sensible command. In
    sternway (v < 0) the water meets the rudder from behind and it turns the boat the other
    way (thetadot = -rho2 v sin 2 u1 changes sign with v), so the rudder is reversed: v is
    then floored at -speed_floor. At v >= 0 this is eq. 29 as printed.

    >>> rudder_angle(0.3, -1.0, 0.2, 0.5) == -rudder_angle(0.3, 1.0, 0.2, 0.5)
    True
    """
    m = xp(omega_hat, speed)
    v = m.where(speed < 0.0, m.minimum(speed, -speed_floor), m.maximum(speed, speed_floor))
    return -0.5 * m.arcsin(m.tanh(omega_hat / (effectiveness * v)))


def sail_opening(heading: Num, wind_toward: Num, exponent: float = 1.0) -> Num:
    """u2 = (pi/2) ((cos(psi_w - theta) + 1) / 2)^q (the sail law: docs/control-law.md §5).

    The sheet is eased fully with the wind astern (psi_w = theta) and pulled tight when
    heading into it: the sail then sits near the apparent wind, the usual trim.
    """
    c = xp(heading, wind_toward).cos(wind_toward - heading)
    return SAIL_MAX * ((c + 1.0) / 2.0) ** exponent


def apparent_wind_angle(heading: Num, speed: Num, wind_speed: Num, wind_toward: Num) -> Num:
    """|AWA| [rad, 0 = head to wind .. pi = dead astern]: where the apparent wind, the air over
    the boat ``w - v``, comes from off the bow (the controller knows the true wind and its own
    velocity; on a boat a vane measures it).

    >>> round(math.degrees(apparent_wind_angle(0.0, 2.0, 3.0, -math.pi / 2)))  # a beam reach
    56
    """
    m = xp(heading, speed, wind_speed, wind_toward)
    rel = wind_toward - heading  # boat frame, the air's velocity a_w e^(i rel) - v
    return m.abs(m.arctan2(-wind_speed * m.sin(rel), speed - wind_speed * m.cos(rel)))


def ideal_attack(awa: Num, table: tuple[float, ...]) -> Num:
    """alpha_ideal [rad] at the apparent wind angle |AWA| ``awa``: the one angle of ``table``,
    or its entries (every 180 / (n - 1) deg of |AWA| from 0) linearly interpolated.

    >>> ideal_attack(1.0, (0.3,)), round(ideal_attack(math.pi / 4, (0.0, 0.2, 0.4)), 6)
    (0.3, 0.1)
    """
    if len(table) == 1:
        return table[0] + 0.0 * awa
    step = math.pi / (len(table) - 1)
    if isinstance(awa, float):  # one boat: no numpy on the live loop's path
        pos = min(max(awa / step, 0.0), len(table) - 1.0)
        i = min(int(pos), len(table) - 2)
        return table[i] + (pos - i) * (table[i + 1] - table[i])
    return np.interp(awa, np.arange(len(table)) * step, table)


def apparent_trim(awa: Num, table: tuple[float, ...]) -> Num:
    """u2 = |AWA| - alpha_ideal(|AWA|), clamped to the sheet's range 0..pi/2 (the apparent-wind
    trim, ArduPilot's ``mainsail = constrain(|AWA| - SAIL_ANGLE_IDEAL, 0, 90)``)."""
    m = xp(awa)
    zero = 0.0 * awa
    return m.minimum(m.maximum(awa - ideal_attack(awa, table), zero), zero + SAIL_MAX)


def control_step(
    field: VectorField, gains: ControlGains, state: BoatState, wind_toward: Num
) -> Command:
    """One cycle of the law: turn-rate request, rudder (eq. 29) and sail."""
    omega_hat = turn_rate_request(field, state, gains.anticipation)
    rudder = rudder_angle(omega_hat, state.speed, gains.rudder_effectiveness, gains.speed_floor)
    sail = sail_opening(state.heading, wind_toward, gains.sail_exponent)
    return Command(omega_hat=omega_hat, rudder=rudder, sail=sail)
