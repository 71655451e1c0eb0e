"""What a boat model makes under the companion's control, measured by simulation, and the
mission's feasibility report built from it (:mod:`companion.core.feasibility`).

* the polar: the steady speed sailing straight (rudder centred) at each angle off the wind
  with the law's sheet (:func:`companion.core.law.sail_opening` or, with the ``apparent`` sail
  law, :func:`companion.core.law.apparent_trim`), from 1 m/s, after a minute;
* the best-trim polar (:func:`best_polar`, a :class:`companion.core.polar.Polar`): the
  steady speed holding each heading off the wind (rudder centred) at every fixed sheet from
  0 to 90 deg, the fastest kept, and the pace bound of a mission's course from it
  (:func:`mission_pace_bound`, :mod:`companion.core.pace`);
* the beat: the no-go-aware guidance (:func:`companion.core.tacking.guided_step`, the
  simulator's) beats up a straight path dead into the wind in two corridors, 4 m and 16 m
  wide; each run's time per metre made good is ``1 / (v_cb cos zeta_b) + c n`` with n its own
  count of tacks per metre, so the two give the close-hauled speed v_cb and a tack's cost c.

Both in the mission's wind speed, on the mission's model and controller; a few tenths of a
second, cached.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from companion.core.feasibility import (
    NO_GO_DEG,
    BoatSpeeds,
    Leg,
    closest_to_wind,
    course_samples,
    legs,
)
from companion.core.fields import SineSlalomField
from companion.core.frames import DEFAULT_X1_BEARING_DEG, Wind
from companion.core.law import (
    APPARENT,
    SAIL_MAX,
    BoatState,
    ControlGains,
    apparent_trim,
    apparent_wind_angle,
    sail_opening,
)
from companion.core.marks import Mark
from companion.core.pace import pace, pace_bound
from companion.core.polar import Polar
from companion.core.tacking import (
    BEAT,
    Corridor,
    TackingParams,
    guided_step,
    initial_tack_state,
)
from companion.mission import SAILBOATS, Mission
from companion.sim.models import BoatModel, make_model, rk4_step
from companion.sim.simulate import corridor_for, tacking_for

__all__ = ["best_polar", "boat_speeds", "course_points", "feasibility_lines",
           "ideal_attack_table", "mission_legs", "mission_pace_bound", "mission_polar",
           "pace_line"]

_ANGLES = np.radians(np.arange(0.0, 181.0, 5.0))
_WIDTHS = (2.0, 8.0)  # [m] the two corridors' half-widths of the beat runs
_BEAT_S = 240.0  # [s] each beat run; the first _SETTLE_S not counted
_SETTLE_S = 30.0


def _polar(model: BoatModel, wind: Wind, gains: ControlGains) -> np.ndarray:
    """Steady speeds [m/s] at each of ``_ANGLES`` off the wind, sheet by the law (the
    ``paper`` one's on the true wind, fixed; the ``apparent`` one's on the boat's apparent
    wind, each step)."""
    theta = wind.toward + math.pi + _ANGLES
    x = tuple(np.array(c, dtype=float) for c in
              zip(*[model.initial_state(0.0, 0.0, float(t), 1.0) for t in theta], strict=True))
    rudder = np.zeros_like(theta)
    sheet = sail_opening(theta, wind.toward, gains.sail_exponent)
    for _ in range(600):  # 60 s
        if gains.sail_law == APPARENT:
            sheet = apparent_trim(apparent_wind_angle(theta, x[3], wind.speed, wind.toward),
                                  gains.sail_ideal)
        x = rk4_step(model, x, (rudder, sheet), wind, 0.1)
    return np.maximum(np.asarray(x[3], dtype=float), 0.0)


_POLAR_STEP_DEG = 1.0  # [deg] between the best polar's true wind angles
_SHEET_STEP_DEG = 1.0  # [deg] between the sheets it tries in its second pass
_COARSE_SHEETS = 5  # the first pass tries every fifth of them; the second, those around the best
_POLAR_S = 40.0  # [s] each heading held; the boats settle within a few seconds
_POLAR_DT = 0.2  # [s] (RK4; 0.1 changes no speed outside the no-go zone by 0.01 m/s)


@functools.lru_cache(maxsize=16)
def best_polar(model: BoatModel, wind_speed: float) -> Polar:
    """The steady best-trim polar of ``model`` in ``wind_speed`` [m/s]: each true wind angle
    every degree from 0 to 180 held (rudder centred: the models keep their heading), each
    fixed sheet from 0 to 90 deg from the wind's own speed (so that the fastest steady state
    is the one reached), after 40 s; the fastest sheet kept. The sheets are searched every
    5 deg, then every degree within 4 deg of the fastest of those: speed rises to one best
    sheet and falls past it, so this is the best of every degree: 5,068 boats in two batches,
    where one batch of 16,471 took three times as long; about half a second; cached.
    Inside the realistic boat's no-go zone the speeds left (a few tenths of a m/s) are the
    keel's stiction chattering, not headway, and not one-peaked: there the two passes may
    keep another sheet than trying every degree would (tested: nowhere else)."""
    twa = np.radians(np.arange(0.0, 180.0 + 1e-9, _POLAR_STEP_DEG))
    sheets = np.radians(np.arange(0.0, 90.0 + 1e-9, _SHEET_STEP_DEG))
    coarse = np.arange(0, len(sheets), _COARSE_SHEETS)
    first = _steady_speeds(model, wind_speed, twa, np.broadcast_to(coarse, (len(twa),
                                                                         len(coarse))))
    around = np.arange(1 - _COARSE_SHEETS, _COARSE_SHEETS)
    tried = np.clip(coarse[np.argmax(first, axis=1)][:, None] + around, 0, len(sheets) - 1)
    speed = _steady_speeds(model, wind_speed, twa, tried)
    pick = np.argmax(speed, axis=1)  # the tightest sheet among equals (argmax: the first)
    rows = np.arange(len(twa))
    v, best = speed[rows, pick], tried[rows, pick]
    # the apparent wind there, off the bow: velocity - wind in the boat frame
    ax = v + wind_speed * np.cos(twa)
    ay = wind_speed * np.sin(twa)
    awa = np.abs(np.arctan2(ay, ax))
    sheet = np.minimum(sheets[best], SAIL_MAX)
    return Polar(float(wind_speed), tuple(float(a) for a in twa), tuple(float(s) for s in v),
                 tuple(float(s) for s in sheet), tuple(float(a) for a in awa))


def _steady_speeds(model: BoatModel, wind_speed: float, twa: np.ndarray, sheet: np.ndarray
                   ) -> np.ndarray:
    """(len(twa), k) [m/s]: the speed after :data:`_POLAR_S` at each true wind angle
    ``twa[i]`` [rad] with each fixed sheet of row i (``sheet``: indices of whole degrees),
    from the wind's own speed, rudder centred. Each boat of the batch on its own: a boat's
    speed is the same whichever others share it."""
    a_grid = np.repeat(twa, sheet.shape[1])
    wind = Wind(float(wind_speed), math.pi)  # toward -x1: the eye is +x1, theta = TWA
    start = tuple(np.full(a_grid.shape, c) for c in
                  model.initial_state(0.0, 0.0, 0.0, float(wind_speed)))
    x = (start[0], start[1], a_grid.copy(), *start[3:])
    u = (np.zeros_like(a_grid), np.radians(sheet.ravel() * _SHEET_STEP_DEG))
    for _ in range(round(_POLAR_S / _POLAR_DT)):
        x = rk4_step(model, x, u, wind, _POLAR_DT)
    return np.maximum(np.asarray(x[3], dtype=float), 0.0).reshape(sheet.shape)


def ideal_attack_table(model: BoatModel, step_deg: float = 10.0) -> tuple[float, ...]:
    """The angle of attack [rad] at which ``model``'s sail drives hardest at each |AWA| every
    ``step_deg`` from 0 to 180: the apparent wind set (a boat all but at rest, so that the true
    wind is the apparent one), every sheet from 0 to 90 deg every half degree, the one of the
    largest thrust ``vdot`` kept (the tightest among equals), ``|AWA| - sheet``. The wind's
    speed cancels out (the built-in sail forces are ``W`` or ``W^2`` times a coefficient of
    the angles alone), and the steady best trim is the one of the largest thrust at the
    steady apparent wind, so this is the best trim of the polar too (tested)."""
    awa = np.radians(np.arange(0.0, 180.0 + 1e-9, step_deg))
    sheets = np.radians(np.arange(0.0, 90.0 + 1e-9, 0.5))
    a_grid, s_grid = np.meshgrid(awa, sheets, indexing="ij")
    x = tuple(np.full(a_grid.shape, c) for c in model.initial_state(0.0, 0.0, 0.0, 1e-6))
    thrust = np.asarray(model.derivative(x, (np.zeros_like(a_grid), s_grid),
                                         Wind(np.ones_like(a_grid), a_grid + math.pi))[3])
    best = sheets[np.argmax(thrust, axis=1)]
    return tuple(float(a) for a in np.maximum(awa - best, 0.0))


def mission_polar(mission: Mission, wind_speed: float | None = None) -> Polar | None:
    """The best polar of the mission's boat in its wind (or ``wind_speed``); None for a boat
    with no sail or a mission with no wind."""
    if wind_speed is None and mission.wind is not None:
        wind_speed = float(mission.wind.speed)
    if mission.boat.model not in SAILBOATS or wind_speed is None:
        return None
    return best_polar(make_model(mission.boat.model, dict(mission.boat.params)),
                      float(wind_speed))


def course_points(mission: Mission) -> list[tuple[float, float]]:
    """The items' positions [m] in sailing order (every lap): gate centres, mark positions."""
    race = mission.race
    if race is None:
        return [g.center for g in mission.gates]
    n = len(race.items)
    return [race.items[j % n].center for j in range(race.count)]


def mission_pace_bound(mission: Mission, wind: Wind | None = None) -> float | None:
    """T_bound [s] of the mission's course (first item to last) in its wind (or ``wind``,
    floats), from its boat's best polar (:mod:`companion.core.pace`); None without one."""
    wind = wind or mission.wind
    if wind is None or len(mission.gates) < 2:
        return None
    polar = mission_polar(mission, float(wind.speed))
    if polar is None:
        return None
    return pace_bound(course_points(mission), float(wind.toward), polar)


def pace_line(mission: Mission, pass_time: np.ndarray, wind: Wind | None = None) -> str | None:
    """What ``slalom sim`` says of a run's pace: its time from the first item to the last
    against the course's pace bound (:func:`mission_pace_bound`); None without a bound, or
    when not every item was passed."""
    bound = mission_pace_bound(mission, wind)
    if bound is None or not len(pass_time) or not np.isfinite(pass_time).all():
        return None
    time = float(pass_time[-1] - pass_time[0])
    return (f"pace {pace(time, bound):.2f}   ({time:.1f} s from the first {mission.noun[:-1]} "
            f"to the last, the bound {bound:.1f} s)")


def _bound_line(mission: Mission, found: list[Leg]) -> str | None:
    """The pace bound beside the report's predicted time, both from the first item to the
    last (the first leg, from the start, left out of both)."""
    bound = mission_pace_bound(mission)
    if bound is None or len(found) < 2:
        return None
    predicted = sum(leg.time for leg in found[1:])
    return (f"  pace bound {bound:.0f} s from the first {mission.noun[:-1]} to the last (the "
            f"steady best-trim polar, straight legs): the ~{predicted:.0f} s predicted there "
            f"is {pace(predicted, bound):.2f} times it")


def _beat(model: BoatModel, wind_speed: float, gains: ControlGains, params: TackingParams,
          half_width: float) -> tuple[float, float]:
    """(seconds per metre made good, tacks per metre) beating dead upwind in a corridor."""
    # a path of no pull to speak of (the field stays in the no-go zone) along +x1, the wind
    # from +x1
    field = SineSlalomField(1e-6, 1e4, 0.1)
    wind_along = Wind(wind_speed, math.pi)
    corridor = Corridor.from_gates((), widest=half_width)
    x = model.initial_state(0.0, 0.0, params.close_hauled, 1.0)
    ts = initial_tack_state(BoatState(*x[:4]), wind_along.toward)
    period, sub = 0.1, 2
    x0 = t0 = None
    tacks, last_q = 0, ts.tack
    t = 0.0
    while t < _BEAT_S:
        cmd, ts = guided_step(field, gains, params, BoatState(*x[:4]), wind_along, ts,
                              corridor, 0, period)
        u = model.inputs(cmd)
        for _ in range(sub):
            x = rk4_step(model, x, u, wind_along, period / sub)
        t += period
        if x0 is None and t >= _SETTLE_S:
            x0, t0, tacks = float(x[0]), t, 0
        if ts.mode == BEAT and ts.tack != last_q and x0 is not None:
            tacks += 1
        last_q = ts.tack
    made = max(float(x[0]) - (x0 or 0.0), 1e-3)
    return (t - (t0 or 0.0)) / made, tacks / made


@functools.lru_cache(maxsize=32)
def boat_speeds(model: BoatModel, wind_speed: float, gains: ControlGains,
                params: TackingParams) -> BoatSpeeds:
    """The polar, the close-hauled speed and a tack's cost of ``model`` in ``wind_speed``."""
    wind = Wind(wind_speed, math.pi)
    polar = _polar(model, wind, gains)
    (t1, n1), (t2, n2) = (_beat(model, wind_speed, gains, params, w) for w in _WIDTHS)
    cost = max((t1 - t2) / (n1 - n2), 0.0) if abs(n1 - n2) > 1e-6 else 0.0
    base = max(t2 - cost * n2, 1e-3)  # seconds per metre made good without tacks
    close_hauled = 1.0 / (base * math.cos(params.close_hauled))
    return BoatSpeeds(_ANGLES, polar, close_hauled, cost)


def mission_legs(mission: Mission) -> tuple[list[Leg], TackingParams | None]:
    """The feasibility legs of the mission in its wind (empty for a path with no course to
    sample), and the guidance settings (None: the boat does not tack; then the legs are for a
    real boat's ``NO_GO_DEG`` and carry no times)."""
    race = mission.race
    course = course_samples(mission.field, (mission.start.x1, mission.start.x2),
                            mission.gates, keys=None if race is None else race.keys)
    if course is None or mission.wind is None:
        return [], None
    params = tacking_for(mission)
    if params is None:
        zeta = math.radians(NO_GO_DEG)
        return legs(course, mission.wind, zeta + 1e-9, zeta), None
    return legs(course, mission.wind, params.no_go, params.close_hauled,
                _mission_speeds(mission, params), corridor_for(mission, race)), params


def _mission_speeds(mission: Mission, params: TackingParams) -> BoatSpeeds:
    """:func:`boat_speeds` of the mission's boat in its wind (cached)."""
    assert mission.wind is not None
    model = make_model(mission.boat.model, dict(mission.boat.params))
    return boat_speeds(model, float(mission.wind.speed), mission.gains, params)


def _item_name(mission: Mission) -> Callable[[int], str]:
    """The course's k-th item (from 1) as the legs name it: 'gate 3', 'mark 4', with its lap
    past the first ('gate 1 (lap 2)')."""
    race = mission.race
    if race is None or (race.noun == "gates" and race.laps == 1):
        return lambda k: f"gate {k}"
    items = race.items
    n = len(items)

    def name(k: int) -> str:
        kind = "mark" if isinstance(items[(k - 1) % n], Mark) else "gate"
        return f"{kind} {(k - 1) % n + 1}" + (f" (lap {(k - 1) // n + 1})" if k > n else "")

    return name


def feasibility_lines(mission: Mission) -> list[str]:
    """The report ``slalom check``, ``sim`` and ``run`` print: leg by leg, where the course
    needs tacks in the mission's wind and the expected extra time; a warning when the run's
    duration (``end.duration_s``) ends it before the time expected to the last gate."""
    if mission.wind is None or mission.boat.model not in SAILBOATS:
        return []
    wind = mission.wind
    bearing = mission.origin.x1_bearing_deg if mission.origin else DEFAULT_X1_BEARING_DEG
    where = (f"in the mission's wind ({wind.speed:g} m/s from "
             f"{wind.from_compass_deg(bearing):.0f} deg)")
    tacking = tacking_for(mission)
    if tacking is not None:  # first: its beat runs are the interpreter's, one step at a time
        _mission_speeds(mission, tacking)
    with ThreadPoolExecutor(max_workers=1) as pool:
        # the pace bound's polar (2 s of simulation, whatever the course's size) on the other
        # core while this one costs the legs (most of a long course's time): two numpy jobs
        # that leave the interpreter free most of the time; then best_polar's cache has it
        polar = (pool.submit(mission_polar, mission)
                 if tacking is not None and len(mission.gates) >= 2 else None)
        found, params = mission_legs(mission)
    if polar is not None:
        polar.result()  # its error, if any, raised here
    if params is None:  # the paper's boat: it points anywhere, a real boat cannot
        angle, x1 = closest_to_wind(mission.field, wind)
        if math.degrees(angle) > NO_GO_DEG:
            return []
        upwind = [leg for leg in found if round(math.degrees(leg.closest)) <= NO_GO_DEG]
        legs_said = (f" (legs {', '.join(str(leg.index + 1) for leg in upwind)})"
                     if upwind else "")
        return [f"warning: the path heads {math.degrees(angle):.0f} deg off the wind near "
                f"x1 = {x1:.1f} m{legs_said}, at or inside a real boat's no-go zone "
                f"(~{NO_GO_DEG:.0f} deg): the paper's model sails it, a real boat would "
                "have to tack there"]
    head = (f"feasibility {where}, no-go {math.degrees(params.no_go):.0f} deg, close-hauled "
            f"{math.degrees(params.close_hauled):.0f} deg:")
    if not found:
        return [head, "  no course to sample on this path"]
    lines = [head] + [f"  {leg.line(_item_name(mission))}" for leg in found]
    beating = [leg for leg in found if leg.beat > 0.0]
    total = sum(leg.time for leg in found)
    if beating:
        lines.append(f"  tacks needed on {len(beating)} of {len(found)} legs, "
                     f"~{sum(leg.tacks for leg in found):.0f} tacks, "
                     f"+{sum(leg.extra for leg in found):.0f} s: "
                     f"~{total:.0f} s to the last gate")
    else:
        lines.append(f"  no leg needs a tack: ~{total:.0f} s to the last gate")
    bound = _bound_line(mission, found)
    if bound is not None:
        lines.append(bound)
    if total > mission.end.duration:
        lines.append(f"warning: the run ends at end.duration_s = {mission.end.duration:g} s, "
                     f"before the ~{total:.0f} s this course is expected to take: its last "
                     f"items would not be reached; give end.duration_s of more than "
                     f"{math.ceil(1.2 * total):d} s")
    return lines
