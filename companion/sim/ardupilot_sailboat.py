"""A sailboat whose turning, speeds and sternway follow ArduPilot's own sailboat simulator
(``libraries/SITL/SIM_Sailboat.cpp`` and ``SIM_Sailboat.h``), the boat ArduPilot's users fly
first. Same contract as :mod:`companion.sim.models`: state (x1, x2, theta, v), inputs (rudder
u1 [rad, positive turns clockwise], sail u2 [rad, max sheet angle]).

The equations, read from the source (``Sailboat::update``; constants from the constructor and
the header: sail_area 1, steering_angle_max 35 deg, turning_circle 1.8 m, mass 2 kg), with the
wind and the waves as the SITL leaves them by default (no waves, no motor; its tide,
``SIM_TIDE_SPEED`` and ``SIM_TIDE_DIR``, is :class:`companion.sim.models.InCurrent` over this
model, as ``SIM_Sailboat.cpp`` adds it to the velocity through the water):

* Apparent wind: ``velocity - wind`` (where the air comes from relative to the boat), speed W
  and angle awa off the bow.
* Sail: the boom is let out to the sheet angle (servo 4, 0..90 deg); the angle of attack is
  ``aoa = max(|awa| - sheet, 0)`` (a slack sheet cannot give a negative one), lift and drag
  ``CL(aoa) W``, ``CD(aoa) W`` from the same 10-deg tables as the realistic boat, **linear in
  W** (``lift *= wind_speed * sail_area``); forward force
  ``F = CL W sin|awa| - CD W cos|awa|`` (lift and the sine change sign together on either
  tack). No side force, no keel: the no-go zone comes only from the tables (head to wind the
  sail gives the drag ``-0.1 W``, which pushes the boat backwards).
* Speed: ``vdot = (F - 0.5 v|v|) / mass``, the hull drag ``0.5 v^2`` opposing the motion
  either way: v < 0 is **sternway**, and nothing holds the speed at 0.
* Turning: ``yaw_rate = 360 / t`` deg/s with ``t = pi d / v`` and the turning circle
  ``d = 1.8 sin(35 deg) / sin(s 35 deg)`` for the steering s in -1..1, i.e.
  ``yaw_rate = 2 v sin(35 s deg) / (1.8 sin 35 deg)`` rad/s clockwise, at once (no lag), and
  **reversed when v < 0** (the rudder works backwards in sternway). The velocity turns with
  the hull (``accel_body.y += yaw_rate * speed``): no leeway, so x1dot = v cos theta through
  the water.
* Steering: the companion's rudder u1 reaches the board as ``s = u1 / (pi/4)`` (the
  normalised RC output of :mod:`companion.link.actuators`), the sheet as the sail angle u2.

How it differs from :class:`companion.sim.realistic.RealisticSailboat` (same sail tables):

================  ===============================  ===========================================
                  this model (ArduPilot's SITL)     realistic
================  ===============================  ===========================================
sail force        linear in W, sail area 1, /2 kg  quadratic in W (``sail_gain W^2``)
no-go zone        from the tables only: it points  the keel loses ``keel_loss |C_side|``: no
                  to about 30-35 deg of the wind   headway inside about 45 deg (55 with the law)
turning           instant yaw rate, 1.11 rad/m at  first-order lag (0.4 s) toward 1.0 rad/m
                  full rudder, shape sin(35 s deg)  at full rudder, shape sin(2 u1)
drag              hull 0.25 v|v| only              hull 0.25 v|v| and rudder 0.1 v|v| sin^2 u1
sternway          yes, symmetric hull drag          yes (since issue 7), same drag law
================  ===============================  ===========================================

>>> boat = ArduPilotSailboat()
>>> round(-boat.derivative((0.0, 0.0, 0.0, 1.0), (math.pi / 4, 0.0), Wind(0.0, 0.0))[2], 3)
1.111
>>> round(boat.derivative((0.0, 0.0, 0.0, 0.0), (0.0, 0.0), Wind(3.0, math.pi))[3], 9)
-0.15
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.core.frames import Wind
from companion.core.law import RUDDER_MAX, Command
from companion.core.numeric import Rows, xp
from companion.sim.realistic import sail_coefficients

__all__ = ["ArduPilotSailboat"]


@dataclass(frozen=True)
class ArduPilotSailboat:
    """ArduPilot's ``SITL::Sailboat``, mainsail frame (see the module docstring)."""

    turning_circle: float = 1.8  # [m], diameter at full steering (SIM_Sailboat.cpp constructor)
    steering_angle_max_deg: float = 35.0  # [deg] (constructor)
    sail_area: float = 1.0  # lift and drag scale (constructor)
    mass: float = 2.0  # [kg] (SIM_Sailboat.h)
    hull_drag: float = 0.5  # [N/(m/s)^2]: hull drag = 0.5 v^2, against the motion
    name: str = "ardupilot"
    n_states: int = 4

    def derivative(self, x: Rows, u: Rows, wind: Wind) -> Rows:
        theta, v = x[2], x[3]
        u1, u2 = u[0], u[1]
        m = xp(theta, v, u1, u2)
        rel = wind.toward - theta
        ax = v - wind.speed * m.cos(rel)  # velocity - wind, boat frame: where the air comes from
        ay = -wind.speed * m.sin(rel)
        w = m.hypot(ax, ay)
        awa_abs = m.abs(m.arctan2(ay, ax))  # 0 = head to wind .. pi = dead astern
        sheet = m.minimum(m.maximum(u2, 0.0 * u2), 0.0 * u2 + math.pi / 2)
        c_fwd, _ = sail_coefficients(awa_abs, sheet)
        force = self.sail_area * w * c_fwd
        vdot = (force - self.hull_drag * v * m.abs(v)) / self.mass
        steering = m.minimum(m.maximum(u1 / RUDDER_MAX, 0.0 * u1 - 1.0), 0.0 * u1 + 1.0)
        smax = math.radians(self.steering_angle_max_deg)
        yaw_rate_cw = 2.0 * v * m.sin(steering * smax) / (self.turning_circle * math.sin(smax))
        return (
            v * m.cos(theta),  # x1dot = v cos theta (the velocity turns with the hull)
            v * m.sin(theta),  # x2dot = v sin theta
            -yaw_rate_cw,  # thetadot: NED yaw rate is clockwise, the mission frame CCW
            vdot,  # vdot = (W (CL sin|awa| - CD cos|awa|) - 0.5 v|v|) / mass
        )

    def inputs(self, command: Command) -> Rows:
        return command.rudder, command.sail

    def initial_state(self, x1: float, x2: float, theta: float, v: float) -> tuple[float, ...]:
        return float(x1), float(x2), float(theta), float(v)
