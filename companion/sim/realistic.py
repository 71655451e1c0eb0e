"""A second, more realistic sailboat, so that the controller meets a boat it was not derived
from. Same contract as :mod:`companion.sim.models` (state rows first (x1, x2, theta, v), inputs
(rudder u1 [rad, positive turns clockwise], sail u2 [rad, max sheet angle])), plus a fifth
state row, the yaw rate r [rad/s, CCW].

    x1dot = v cos theta
    x2dot = v sin theta
    thetadot = r
    rdot  = (-k_r v sin(2 u1) - r) / tau                     first-order yaw lag
    vdot  = k_s W^2 (C_fwd - sign(v) k_keel |C_side|) - (c_h + c_rud sin^2(u1)) v|v|

v < 0 is sternway, as in ArduPilot's ``SIM_Sailboat.cpp``: head to wind the sail's drag pushes
the boat backwards, the hull drag opposes the motion either way, and the yaw rate, -k_r v
sin(2 u1), changes sign with v (the rudder works backwards). The keel's loss is a drag: it
opposes the motion, and at rest it holds the boat (like friction) unless the sail's force
alone overcomes it ahead or astern: a boat stopped across the wind with its sheet in stays
stopped (it would drift sideways, which this model does not have: no leeway), one head to
wind drifts back. Its velocity is through the water; a current is added over it by
:class:`companion.sim.models.InCurrent`.

The sail: W and awa are the apparent wind speed and its angle off the bow (0 = head to wind).
The sheet lets the boom out to at most u2; the sail weathervanes (angle of attack 0) while
|awa| <= u2, else it sits at u2 with angle of attack aoa = |awa| - u2 (as ArduPilot's
``SIM_Sailboat.cpp``). Lift CL(aoa) and drag CD(aoa) come from ArduPilot's tables (every 10 deg,
0..170), and in the boat frame

    C_fwd  = CL sin|awa| - CD cos|awa|          drive
    C_side = CL cos|awa| + CD sin|awa|          heeling force, resisted by the keel

The keel turns a share k_keel of the side force into drag (a keel of lift/drag 1/k_keel): this
is what makes a no-go zone. With the defaults a boat at rest cannot start closer than about
40 deg to the true wind, and it makes no headway closer than about 45 deg.

Differences from the paper's boat (eq. 20), on purpose: turn rate per unit speed at full rudder
k_r = 1.0 rad/m (five times rho2 = 0.2; ArduPilot's sim: a 1.8 m turning circle, 1.1 rad/m),
a yaw-rate lag tau, forces quadratic in the apparent wind, a no-go zone.

>>> boat = RealisticSailboat()
>>> x = boat.initial_state(0.0, 0.0, 0.0, 0.0)
>>> len(x), x[4]
(5, 0.0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.core.frames import Wind
from companion.core.law import Command
from companion.core.numeric import Rows, xp

__all__ = ["DRAG_CURVE", "LIFT_CURVE", "RealisticSailboat", "sail_coefficients"]

# ArduPilot libraries/SITL/SIM_Sailboat.h: index = angle of attack / 10 deg, 0..170
LIFT_CURVE = (0.00, 0.50, 1.00, 1.10, 0.95, 0.75, 0.60, 0.40, 0.20, 0.00,
              -0.20, -0.40, -0.60, -0.75, -0.95, -1.10, -1.00, -0.50)  # fmt: skip
DRAG_CURVE = (0.10, 0.10, 0.20, 0.40, 0.80, 1.20, 1.50, 1.70, 1.90, 1.95,
              1.90, 1.70, 1.50, 1.20, 0.80, 0.40, 0.20, 0.10)  # fmt: skip
_AOA_DEG = np.arange(len(LIFT_CURVE)) * 10.0
_STEP_DEG = 10.0


def _table(aoa_deg, curve: tuple[float, ...]):
    """Linear interpolation in a 10-deg table, clamped at its ends; floats or arrays."""
    if isinstance(aoa_deg, np.ndarray):
        return np.interp(aoa_deg, _AOA_DEG, curve)
    last = len(curve) - 1
    pos = min(max(aoa_deg / _STEP_DEG, 0.0), float(last))
    i = min(int(pos), last - 1)
    frac = pos - i
    return curve[i] + frac * (curve[i + 1] - curve[i])


def sail_coefficients(awa_abs, sheet):
    """(C_fwd, C_side) for the apparent wind |awa| [rad, 0..pi] and the sheet u2 [rad].

    >>> fwd, side = sail_coefficients(math.radians(90), math.radians(45))
    >>> round(fwd, 3), round(side, 3)
    (0.85, 1.0)
    """
    m = xp(awa_abs, sheet)
    aoa_deg = m.maximum(awa_abs - sheet, 0.0 * awa_abs) * (180.0 / math.pi)
    cl, cd = _table(aoa_deg, LIFT_CURVE), _table(aoa_deg, DRAG_CURVE)
    s, c = m.sin(awa_abs), m.cos(awa_abs)
    return cl * s - cd * c, cl * c + cd * s


@dataclass(frozen=True)
class RealisticSailboat:
    """Lift/drag tables, a keel, a no-go zone, a fast rudder and a little yaw inertia."""

    turn_rate_per_speed: float = 1.0  # k_r [rad/m] at full rudder (paper: rho2 = 0.2)
    yaw_lag: float = 0.4  # tau [s]
    sail_gain: float = 0.35  # k_s [1/m]: sail force per unit mass per (m/s)^2 of wind
    keel_loss: float = 0.45  # k_keel: share of the side force lost as drag
    hull_drag: float = 0.25  # c_h [1/m]
    rudder_drag: float = 0.1  # c_rud [1/m]
    name: str = "realistic"
    n_states: int = 5

    def derivative(self, x: Rows, u: Rows, wind: Wind) -> Rows:
        theta, v, r = x[2], x[3], x[4]
        u1, u2 = u[0], u[1]
        m = xp(theta, v, r, u1, u2)
        rel = wind.toward - theta
        wx = wind.speed * m.cos(rel) - v  # air velocity relative to the boat, boat frame
        wy = wind.speed * m.sin(rel)
        w2 = wx * wx + wy * wy
        awa_abs = m.abs(m.arctan2(-wy, -wx))  # where it comes from, off the bow: 0..pi
        c_fwd, c_side = sail_coefficients(awa_abs, u2)
        su = m.sin(u1)
        base = (self.sail_gain * w2 * c_fwd
                - (self.hull_drag + self.rudder_drag * su * su) * v * m.abs(v))
        loss = self.sail_gain * w2 * self.keel_loss * m.abs(c_side)  # opposes the motion
        ahead, astern = base - loss, base + loss
        at_rest = m.where(ahead > 0.0, ahead, m.where(astern < 0.0, astern, 0.0 * v))
        vdot = m.where(v > 0.0, ahead, m.where(v < 0.0, astern, at_rest))
        r_target = -self.turn_rate_per_speed * v * m.sin(2.0 * u1)
        return (
            v * m.cos(theta),  # x1dot = v cos theta
            v * m.sin(theta),  # x2dot = v sin theta
            r,  # thetadot = r
            vdot,  # vdot = k_s W^2 (C_fwd - sign(v) k_keel |C_side|) - (c_h + c_rud sin^2 u1) v|v|
            (r_target - r) / self.yaw_lag,  # rdot = (-k_r v sin 2u1 - r) / tau
        )

    def inputs(self, command: Command) -> Rows:
        return command.rudder, command.sail

    def initial_state(self, x1: float, x2: float, theta: float, v: float) -> tuple[float, ...]:
        return float(x1), float(x2), float(theta), float(v), 0.0
