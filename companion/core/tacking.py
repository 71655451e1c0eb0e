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

import itertools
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
    "BEAT_ANGLE_DEG",
    "FOLLOW",
    "MODES",
    "RECOVER",
    "RETURN",
    "Corridor",
    "GateView",
    "Mode",
    "TackState",
    "TackingParams",
    "beat_angle_for",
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


class _Boat(Protocol):
    @property
    def model(self) -> str: ...


class _Sailed(Protocol):
    """What the guidance takes from a mission (:class:`companion.mission.Mission` is one)."""

    @property
    def boat(self) -> _Boat: ...
    @property
    def sailing(self) -> _Sailing: ...
    @property
    def wind(self) -> Wind | None: ...
    @property
    def gates(self) -> Sequence[Gate]: ...


# The built-in boats' best VMG angle upwind [deg] by true wind speed [m/s], from their steady
# best-trim polars (companion.sim.sailing.best_polar(...).best_beat(), tested to agree within
# 2.5 deg, and to make good within 1.5 % of the best, from 1 to 6 m/s), interpolated, held
# beyond the ends. The realistic boat's forces are quadratic in the wind and its drags in the
# speed, so its polar scales with the wind and the angle does not move: its best is 60 deg, but
# at 59-60 a windward-leeward's second beat to its start line (the wind from 345 deg) tacked
# on for the whole 1,500 s, at 58 it passes in all 72 winds of the sweep test; the VMG there is
# 1.2 % below the best. The ArduPilot-like boat's sail force is linear in the wind, and the
# angle closes a little as the wind rises.
BEAT_ANGLE_DEG: dict[str, tuple[tuple[float, float], ...]] = {
    "realistic": ((1.0, 58.0), (8.0, 58.0)),
    "ardupilot": ((1.0, 45.0), (2.0, 42.0), (5.0, 42.0), (8.0, 41.0)),
}


def beat_angle_for(model: str, wind_speed: float) -> float | None:
    """[rad] the best VMG angle upwind of the built-in boat ``model`` in ``wind_speed`` [m/s]
    (:data:`BEAT_ANGLE_DEG`); None for another boat.

    >>> round(math.degrees(beat_angle_for("ardupilot", 1.5)), 1), beat_angle_for("paper", 3.0)
    (43.5, None)
    """
    table = BEAT_ANGLE_DEG.get(model)
    if table is None:
        return None
    speeds, angles = zip(*table, strict=True)
    if wind_speed <= speeds[0]:
        return math.radians(angles[0])
    for (s0, a0), (s1, a1) in itertools.pairwise(table):
        if wind_speed <= s1:
            return math.radians(a0 + (wind_speed - s0) / (s1 - s0) * (a1 - a0))
    return math.radians(angles[-1])


def tacking_for(mission: _Sailed) -> TackingParams | None:
    """The guidance settings of the mission's ``sailing`` section, beating at the boat's best
    VMG angle in the mission's wind speed (:func:`beat_angle_for`; another boat at no-go +
    margin); None: the boat does not tack (no no-go angle, or no wind)."""
    if mission.sailing.no_go is None or mission.wind is None:
        return None
    return TackingParams(no_go=mission.sailing.no_go,
                         beat_angle=beat_angle_for(mission.boat.model, float(mission.wind.speed)))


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
