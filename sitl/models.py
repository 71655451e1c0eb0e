"""Plant models: the Dubins car (paper eq. 2) and the simplified sailboat (paper eq. 20).

Every model has one shape, so the offline simulator, the SITL and the tests treat them alike:

* state ``x`` of shape ``(n_states, *batch)``, state-major so that ``x[0]`` is every boat's
  x1; the first four rows are always (x1 [m], x2 [m], theta [rad, CCW from +x1], v [m/s]);
* input ``u`` of shape ``(2, *batch)``: (u1, u2) = (rudder [rad, positive turns clockwise],
  sail [rad, max sheet angle]) for sailboats, (turn rate [rad/s], unused) for the Dubins car;
* ``derivative(x, u, wind) -> xdot``, pure, vectorised over the batch;
* ``inputs(command) -> u``: which part of the law's :class:`~companion.law.Command` drives it.

Source: Le Gallic, Tillet, Le Bars, Jaulin, "Tight Slalom Control for Sailboat Robots", IRSC
2018, eq. 2 and eq. 20 (rho1 = 0.003, rho2 = 0.2, rho3 = 3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from companion.frames import Wind
from companion.law import Command

__all__ = ["BoatModel", "DubinsCar", "PaperSailboat", "rk4_step"]


@runtime_checkable
class BoatModel(Protocol):
    """The contract every plant model meets (see the module docstring)."""

    name: str
    n_states: int

    def derivative(self, x: np.ndarray, u: np.ndarray, wind: Wind) -> np.ndarray: ...

    def inputs(self, command: Command) -> np.ndarray: ...

    def initial_state(self, x1: float, x2: float, theta: float, v: float) -> np.ndarray: ...


@dataclass(frozen=True)
class DubinsCar:
    """x1dot = v cos x3, x2dot = v sin x3, x3dot = u (eq. 2); v is constant, a state row of
    zero derivative so that every model shares the (x1, x2, theta, v) layout."""

    speed: float = 1.0  # [m/s]; the paper's car runs at 1
    name: str = "dubins"
    n_states: int = 4

    def derivative(self, x: np.ndarray, u: np.ndarray, wind: Wind) -> np.ndarray:
        theta, v = x[2], x[3]
        return np.array([v * np.cos(theta), v * np.sin(theta), u[0], np.zeros_like(v)])

    def inputs(self, command: Command) -> np.ndarray:
        omega = np.asarray(command.omega_hat, dtype=float)
        return np.array([omega, np.zeros_like(omega)])

    def initial_state(self, x1: float, x2: float, theta: float, v: float) -> np.ndarray:
        return np.array([x1, x2, theta, self.speed], dtype=float)


@dataclass(frozen=True)
class PaperSailboat:
    """The simplified sailboat of paper eq. 20.

    State (x1, x2, theta, v); inputs u1 = rudder angle, u2 = sail opening (max sheet angle).

        x1dot    = v cos theta
        x2dot    = v sin theta
        thetadot = -rho2 v sin(2 u1)
        vdot     = rho3 |w_ap| sin(delta_s - psi_ap) sin(delta_s) - rho1 v^2

    with the apparent wind w_ap = (a_w cos(psi_w - theta) - v, a_w sin(psi_w - theta)) in the
    boat frame and the sail angle delta_s = pi + psi_ap when the sheet is slack
    (cos psi_ap + cos u2 <= 0), else -sign(sin psi_ap) u2.
    """

    rho1: float = 0.003  # drag [1/m]
    rho2: float = 0.2  # rudder effectiveness: turn rate per unit speed [rad/m]
    rho3: float = 3.0  # sail thrust [1/s]
    name: str = "paper"
    n_states: int = 4

    def derivative(self, x: np.ndarray, u: np.ndarray, wind: Wind) -> np.ndarray:
        theta, v = x[2], x[3]
        u1, u2 = u[0], u[1]
        rel = wind.toward - theta
        wx = wind.speed * np.cos(rel) - v  # apparent wind, boat frame
        wy = wind.speed * np.sin(rel)
        psi_ap = np.arctan2(wy, wx)
        slack = np.cos(psi_ap) + np.cos(u2) <= 0.0
        delta_s = np.where(slack, math.pi + psi_ap, -np.sign(np.sin(psi_ap)) * u2)
        thrust = self.rho3 * np.hypot(wx, wy) * np.sin(delta_s - psi_ap) * np.sin(delta_s)
        return np.array(
            [
                v * np.cos(theta),
                v * np.sin(theta),
                -self.rho2 * v * np.sin(2.0 * u1),
                thrust - self.rho1 * v * v,
            ]
        )

    def inputs(self, command: Command) -> np.ndarray:
        return np.array([np.asarray(command.rudder, float), np.asarray(command.sail, float)])

    def initial_state(self, x1: float, x2: float, theta: float, v: float) -> np.ndarray:
        return np.array([x1, x2, theta, v], dtype=float)


def rk4_step(model: BoatModel, x: np.ndarray, u: np.ndarray, wind: Wind, dt: float) -> np.ndarray:
    """One classical Runge-Kutta step of ``dt`` seconds with u and the wind held constant."""
    k1 = model.derivative(x, u, wind)
    k2 = model.derivative(x + (0.5 * dt) * k1, u, wind)
    k3 = model.derivative(x + (0.5 * dt) * k2, u, wind)
    k4 = model.derivative(x + dt * k3, u, wind)
    return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
