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

Water that moves (a river, a tide: :class:`~companion.core.frames.Current`, (c1, c2) over the
ground) is one wrapper over any model, :class:`InCurrent`, with the same contract: each
model's equations are through the water, and

    x1dot = v cos theta + c1,   x2dot = v sin theta + c2        over the ground

while the sail is given the wind over the water, ``wind - current`` (as a vector): the air
the sail meets relative to the boat is the wind over the ground less the boat's velocity over
the ground, ``w - (v_water + c) = (w - c) - v_water``, which is what every model computes from
its wind and its speed through the water. ArduPilot's ``SIM_Sailboat.cpp`` does the same with
its tide (``velocity_ef = velocity_ef_water + tide_velocity_ef``, the apparent wind from
``velocity_ef``). Heading, turning and speed through the water are the current's to leave
alone: a uniform current carries the water and the boat in it together.

Source: Le Gallic, Tillet, Le Bars, Jaulin, "Tight Slalom Control for Sailboat Robots", IRSC
2018, eq. 2 and eq. 20 (rho1 = 0.003, rho2 = 0.2, rho3 = 3).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

from companion.core.frames import Current, Wind
from companion.core.law import Command
from companion.core.numeric import Rows, rk4, xp

__all__ = ["BoatModel", "DubinsCar", "InCurrent", "PaperSailboat", "make_model", "rk4_step",
           "wind_over_water", "with_current"]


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


def wind_over_water(wind: Wind, current: Current) -> Wind:
    """The wind as the water (and a boat at rest in it) feels it: the wind over the ground
    less the current, as vectors; floats or a wind per boat.

    >>> w = wind_over_water(Wind(2.0, 0.0), Current(0.5, math.pi))  # current against the wind
    >>> round(w.speed, 9), abs(round(w.toward, 9))
    (2.5, 0.0)
    """
    m = xp(wind.speed, wind.toward)
    c1, c2 = current.components
    w1 = wind.speed * m.cos(wind.toward) - c1
    w2 = wind.speed * m.sin(wind.toward) - c2
    return Wind(m.hypot(w1, w2), m.arctan2(w2, w1))


@dataclass(frozen=True)
class InCurrent:
    """``boat`` in water that moves at ``current`` over the ground (the module docstring): the
    boat's equations through the water, its velocity over the ground that plus the current,
    its sail in the wind over the water. Same contract as every model.

    >>> boat = InCurrent(DubinsCar(), Current(0.5, math.pi / 2))  # a current setting along +x2
    >>> [round(float(d), 9) for d in boat.derivative((0.0, 0.0, 0.0, 1.0), (0.0, 0.0),
    ...                                                 Wind(0.0, 0.0))]
    [1.0, 0.5, 0.0, 0.0]
    """

    boat: BoatModel
    current: Current

    @property
    def name(self) -> str:
        return self.boat.name

    @property
    def n_states(self) -> int:
        return self.boat.n_states

    def derivative(self, x: Rows, u: Rows, wind: Wind) -> Rows:
        c1, c2 = self.current.components
        d = self.boat.derivative(x, u, wind_over_water(wind, self.current))
        return (d[0] + c1, d[1] + c2, *d[2:])  # x1dot = v cos theta + c1, x2dot = v sin theta + c2

    def inputs(self, command: Command) -> Rows:
        return self.boat.inputs(command)

    def initial_state(self, x1: float, x2: float, theta: float, v: float) -> tuple[float, ...]:
        return self.boat.initial_state(x1, x2, theta, v)


def with_current(boat: BoatModel, current: Current | None) -> BoatModel:
    """``boat`` in ``current``; the boat itself (the very same equations, bit for bit) when
    there is none or it is still."""
    if current is None or current.still:
        return boat
    return InCurrent(boat, current)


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
