"""Plant models: the Dubins car (paper eq. 2) and the simplified sailboat (paper eq. 20).

Every model has one shape, so the offline simulator, the SITL and the tests treat them alike:

* state ``x``: a sequence of ``n_states`` rows, each a float (one boat) or an array (a batch),
  state-major so that ``x[0]`` is every boat's x1; a tuple of floats or an ndarray of shape
  ``(n_states, *batch)`` both serve. The first four rows are always (x1 [m], x2 [m],
  theta [rad, CCW from +x1], v [m/s]);
* input ``u``: two rows, (u1, u2) = (rudder [rad, positive turns clockwise], sail [rad, max
  sheet angle]) for sailboats, (turn rate [rad/s], unused) for the Dubins car;
* ``derivative(x, u, wind) -> xdot``, pure, rows like x's, written once for one boat and a
  batch through :func:`companion.core.numeric.xp`;
* ``inputs(command) -> u``: which part of the law's :class:`~companion.core.law.Command` drives it.

Source: Le Gallic, Tillet, Le Bars, Jaulin, "Tight Slalom Control for Sailboat Robots", IRSC
2018, eq. 2 and eq. 20 (rho1 = 0.003, rho2 = 0.2, rho3 = 3).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

from companion.core.frames import Wind
from companion.core.law import Command
from companion.core.numeric import Rows, rk4, xp

__all__ = ["BoatModel", "DubinsCar", "PaperSailboat", "make_model", "rk4_step"]


@runtime_checkable
class BoatModel(Protocol):
    """The contract every plant model meets (see the module docstring). Models are frozen
    dataclasses (hashable: the feasibility runs are cached per model), so the name and the
    number of state rows are read-only here."""

    @property
    def name(self) -> str: ...

    @property
    def n_states(self) -> int: ...

    def __hash__(self) -> int: ...

    def derivative(self, x: Rows, u: Rows, wind: Wind) -> Rows: ...

    def inputs(self, command: Command) -> Rows: ...

    def initial_state(self, x1: float, x2: float, theta: float, v: float) -> tuple[float, ...]:
        """The state rows of a boat at (x1, x2) heading theta at speed v."""
        ...


@dataclass(frozen=True)
class DubinsCar:
    """x1dot = v cos x3, x2dot = v sin x3, x3dot = u (eq. 2); v is constant, a state row of
    zero derivative so that every model shares the (x1, x2, theta, v) layout."""

    speed: float = 1.0  # [m/s]; the paper's car runs at 1
    name: str = "dubins"
    n_states: int = 4

    def derivative(self, x: Rows, u: Rows, wind: Wind) -> Rows:
        theta, v = x[2], x[3]
        m = xp(theta, v)
        return v * m.cos(theta), v * m.sin(theta), u[0] + 0.0 * v, 0.0 * v

    def inputs(self, command: Command) -> Rows:
        return command.omega_hat, 0.0 * command.omega_hat

    def initial_state(self, x1: float, x2: float, theta: float, v: float) -> tuple[float, ...]:
        return float(x1), float(x2), float(theta), float(self.speed)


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

    def derivative(self, x: Rows, u: Rows, wind: Wind) -> Rows:
        theta, v = x[2], x[3]
        u1, u2 = u[0], u[1]
        m = xp(theta, v, u1, u2)
        rel = wind.toward - theta
        wx = wind.speed * m.cos(rel) - v  # apparent wind w_ap, boat frame
        wy = wind.speed * m.sin(rel)
        psi_ap = m.arctan2(wy, wx)
        slack = m.cos(psi_ap) + m.cos(u2) <= 0.0  # sigma <= 0: the sail flaps
        delta_s = m.where(slack, math.pi + psi_ap, -m.sign(m.sin(psi_ap)) * u2)
        thrust = self.rho3 * m.hypot(wx, wy) * m.sin(delta_s - psi_ap) * m.sin(delta_s)
        return (
            v * m.cos(theta),  # x1dot = v cos theta
            v * m.sin(theta),  # x2dot = v sin theta
            -self.rho2 * v * m.sin(2.0 * u1),  # thetadot = -rho2 v sin 2 u1
            thrust - self.rho1 * v * v,  # vdot = rho3 |w_ap| sin(ds - psi_ap) sin ds - rho1 v^2
        )

    def inputs(self, command: Command) -> Rows:
        return command.rudder, command.sail

    def initial_state(self, x1: float, x2: float, theta: float, v: float) -> tuple[float, ...]:
        return float(x1), float(x2), float(theta), float(v)


def rk4_step(model: BoatModel, x: Rows, u: Rows, wind: Wind, dt: float) -> Any:
    """One classical Runge-Kutta step of ``dt`` seconds with u and the wind held constant
    (:func:`companion.core.numeric.rk4`).

    Row by row, so it serves a tuple of floats (one boat, fast) and arrays (a batch) alike;
    an ndarray state comes back as an ndarray, any other as a tuple.
    """
    return rk4(model.derivative, x, dt, u, wind)


def make_model(model: str, params: Mapping[str, float] | None = None) -> BoatModel:
    """The plant model a mission's ``boat`` section names, with its parameters."""
    kwargs: dict[str, Any] = dict(params or {})  # each model checks its own names
    if model == "paper":
        return PaperSailboat(**kwargs)
    if model == "dubins":
        return DubinsCar(**kwargs)
    if model == "realistic":
        from companion.sim.realistic import RealisticSailboat  # heavier: load it when asked

        return RealisticSailboat(**kwargs)
    if model == "ardupilot":
        from companion.sim.ardupilot_sailboat import ArduPilotSailboat

        return ArduPilotSailboat(**kwargs)
    raise ValueError(f"unknown boat model {model!r}")
