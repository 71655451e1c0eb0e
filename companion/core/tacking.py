"""Sailing where the field cannot be followed: the no-go-aware guidance, for a mission.

The guidance is in two modules, gathered here under one name (the simulator, the live loop
and the tools import them from :mod:`companion.core.tacking`):

* :mod:`companion.core.guidance`: the state machine (:class:`Mode`, :class:`TackState`,
  :func:`guided_step` and its transitions), beating upwind in a corridor and getting out of
  irons (the module's docstring tells the modes);
* :mod:`companion.core.corridor`: where the boat is against its course, the path's frame
  (:func:`path_frame`) and the corridor to the gate ahead (:class:`Corridor`).

This module adds what a mission gives them: :func:`tacking_for` and :func:`corridor_for`.

>>> from companion.core.fields import LineField
>>> from companion.core.law import BoatState, ControlGains
>>> line = LineField((0.0, 0.0), (100.0, 0.0))  # toward +x1, the wind from +x1: dead upwind
>>> st = BoatState(0.0, 0.0, math.radians(60.0), 1.0)
>>> wind = Wind(3.0, math.pi)
>>> ts = initial_tack_state(st, wind.toward)
>>> cmd, ts = guided_step(line, ControlGains(rudder_effectiveness=1.0), TackingParams(),
...                       st, wind, ts, Corridor.from_gates(()), 0, dt=0.1)
>>> int(ts.mode), int(ts.tack)  # beating, on the tack it was on
(1, 1)
>>> MODES[ts.mode], ts.mode == BEAT
('beat', True)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Protocol

from companion.core.corridor import Corridor, GateView, path_frame
from companion.core.frames import Wind
from companion.core.gates import Gate
from companion.core.guidance import (
    BEAT,
    FOLLOW,
    MODES,
    RECOVER,
    RETURN,
    Mode,
    TackingParams,
    TackState,
    guided_step,
    initial_tack_state,
    sheet_trim,
)
from companion.core.race import RaceCourse

__all__ = [
    "BEAT",
    "FOLLOW",
    "MODES",
    "RECOVER",
    "RETURN",
    "Corridor",
    "GateView",
    "Mode",
    "TackState",
    "TackingParams",
    "corridor_for",
    "guided_step",
    "initial_tack_state",
    "path_frame",
    "sheet_trim",
    "tacking_for",
]

assert math  # the doctests' namespace


class _Sailing(Protocol):
    @property
    def no_go(self) -> float | None: ...  # [rad]
    @property
    def corridor(self) -> float | None: ...  # [m]
    @property
    def corridor_max(self) -> float: ...  # [m]


class _Sailed(Protocol):
    """What the guidance takes from a mission (:class:`companion.mission.Mission` is one)."""

    @property
    def sailing(self) -> _Sailing: ...
    @property
    def wind(self) -> Wind | None: ...
    @property
    def gates(self) -> Sequence[Gate]: ...


def tacking_for(mission: _Sailed) -> TackingParams | None:
    """The guidance settings of the mission's ``sailing`` section; None: the boat does not
    tack (no no-go angle, or no wind)."""
    if mission.sailing.no_go is None or mission.wind is None:
        return None
    return TackingParams(no_go=mission.sailing.no_go)


def corridor_for(mission: _Sailed, race: RaceCourse | None = None) -> Corridor:
    """The corridor around the mission's path, narrowing to each of its gates; on a race
    course (``race``: the one flown, its approach laid), to what each item aims at. Far from
    a gate it is ArduPilot's 10 m each side, or on a long beat up to the mission's
    ``sailing.corridor_max_m``, opening parallel to the laylines (at the tangent of the
    beating angle, :attr:`TackingParams.close_hauled`)."""
    gates = mission.gates if race is None else race.corridor_gates
    params = tacking_for(mission)
    slope = math.tan(params.close_hauled) if params is not None else 0.0
    return Corridor.from_gates(gates, mission.sailing.corridor,
                               long_beat=mission.sailing.corridor_max, layline_slope=slope)
