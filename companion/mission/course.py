"""Courses laid by buoys: gates and marks at geographic positions and the path through them.

Every source of a course ends in the same steps. Buoys, (latitude, longitude) in degrees in the
order they are sailed, are placed in the mission frame (:func:`place_buoys`, the frame's origin
by default at the first buoy: :func:`origin_from_buoys`) as the course's items, gates or marks;
the course through them, lap after lap, is laid by :func:`lay_course`
(:class:`~companion.core.race.RaceCourse`: its path, a
:class:`~companion.core.gate_path.GatePathField`, and the line that counts each item). A
mission file lists the buoys (``latitude_deg``/``longitude_deg``) or names a ground station's
plan file (:func:`read_plan`); a list that arrives later, from the autopilot's stored mission,
is laid into a loaded mission by :func:`with_buoys`.

Problems are :class:`CourseError`: which item (its index) and what is wrong, in one line; the
loader adds the file and the YAML line.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace

from companion.core.frames import DEFAULT_X1_BEARING_DEG, compass_to_heading
from companion.core.gate_path import GatePathField
from companion.core.geo import LocalFrame, Origin
from companion.core.marks import SIDES, Mark
from companion.core.race import CourseItemError, GateSpec, RaceCourse, lay_race, turned_at
from companion.mission.errors import CourseError
from companion.mission.model import Mission, Start
from companion.mission.plan_files import PlanWaypoint, read_plan

__all__ = [
    "DEFAULT_CLEARANCE_M",
    "MAX_CLEARANCE_M",
    "RUDDER_EFFECTIVENESS_RANGE",
    "START_BEHIND_M",
    "TURN_MARGIN",
    "TURN_RADIUS_RANGE_M",
    "Buoy",
    "CourseError",
    "PlanWaypoint",
    "clearance_for",
    "course_file",
    "course_lines",
    "default_turn_radius",
    "lay_course",
    "origin_from_buoys",
    "place_buoys",
    "read_plan",
    "start_behind",
    "wide_lines",
    "with_buoys",
]

# The path may turn at most 1/TURN_MARGIN as tight as the boat at full rudder (turn rate per
# metre sailed = the controller's rudder effectiveness), leaving the law room to correct.
TURN_MARGIN = 2.0
# [m] a course's turn radius: below it a turn's straight knots (two radii off a gate) are at
# one place with it; above it, a loop laid larger overflows. Out of it is a typing mistake
TURN_RADIUS_RANGE_M = (0.5, 1000.0)
# [rad/m] the rudder effectiveness whose default turn radius (TURN_MARGIN / it) is in range
RUDDER_EFFECTIVENESS_RANGE = (TURN_MARGIN / TURN_RADIUS_RANGE_M[1],
                              TURN_MARGIN / TURN_RADIUS_RANGE_M[0])
START_BEHIND_M = 15.0  # [m]: a start taken from the gates is this far behind the first one
DEFAULT_CLEARANCE_M = 5.0  # [m]: a mark's clearance when none is given (or the boat's turn)
MAX_CLEARANCE_M = 100.0  # [m]: a clearance larger than this is a mistake (a mark is a buoy)


@dataclass(frozen=True)
class Buoy:
    """One course item by geographic position: a gate (``width_m``) or, with ``side``, a
    mark (+1 port, -1 starboard: :mod:`companion.core.marks`) kept ``clearance_m`` off."""

    latitude_deg: float
    longitude_deg: float
    width_m: float | None
    bearing_deg: float | None = None  # compass direction to cross it in; None: from the course
    side: int | None = None  # a mark: the side it is left on
    clearance_m: float | None = None  # a mark: None, the default (clearance_for)


def default_turn_radius(rudder_effectiveness: float) -> float:
    """The tightest turn [m] a path may ask of a boat that turns ``rudder_effectiveness`` rad
    per metre sailed at full rudder.

    >>> default_turn_radius(0.2), default_turn_radius(1.0)  # the paper's boat; the realistic one
    (10.0, 2.0)
    """
    return TURN_MARGIN / rudder_effectiveness


def clearance_for(min_turn_radius: float, given: float | None = None) -> float:
    """A mark's clearance [m]: the one given, else :data:`DEFAULT_CLEARANCE_M` or the boat's
    turn radius if that is wider (the arc round the mark is one the boat can sail).

    >>> clearance_for(2.0), clearance_for(10.0), clearance_for(2.0, 8.0)
    (5.0, 10.0, 8.0)
    """
    return max(DEFAULT_CLEARANCE_M, min_turn_radius) if given is None else given


def origin_from_buoys(buoys: Sequence[tuple[float, float]]) -> Origin:
    """The mission frame's origin when the mission gives none: at the first buoy, +x1 east."""
    lat, lon = buoys[0]
    return Origin(float(lat), float(lon), DEFAULT_X1_BEARING_DEG)


def place_buoys(buoys: Sequence[Buoy], origin: Origin, min_turn_radius: float = 2.0
                ) -> list[GateSpec | Mark]:
    """Each buoy in the mission frame, as the course item it is."""
    frame = LocalFrame(origin)
    placed: list[GateSpec | Mark] = []
    for b in buoys:
        center = frame.to_local(b.latitude_deg, b.longitude_deg)
        if b.side is not None:
            placed.append(Mark(center, b.side, clearance_for(min_turn_radius, b.clearance_m)))
            continue
        direction = (None if b.bearing_deg is None else
                     float(compass_to_heading(math.radians(b.bearing_deg),
                                              origin.x1_bearing_deg)))
        placed.append(GateSpec(center, float(b.width_m or 0.0), direction))
    return list(turned_at(placed))  # a buoy is turned at: on the bisector of its legs


def lay_course(
    items: Sequence[GateSpec | Mark],
    min_turn_radius: float,
    gain: float,
    label: Callable[[int], str] = lambda i: f"gates[{i}]",
    radius_key: str = "path.min_turn_radius_m",
    laps: int = 1,
) -> RaceCourse:
    """The course through ``items`` (one lap, in sailing order), ``laps`` times. ``label``
    names an item in messages, ``radius_key`` the setting of the boat's turn. Raises
    :class:`CourseError` naming the items."""
    if len(items) < 2:
        raise CourseError(None, f"a path through gates needs at least 2 gates, got {len(items)}")
    try:
        return lay_race(items, laps, min_turn_radius, gain, label=label)
    except CourseItemError as exc:
        index = exc.items[0] if exc.items else None  # the turn's first, the place's second
        if exc.kind == "turn":
            hint = ("give the mark a larger clearance_m, or move the items apart"
                    if any(isinstance(items[i], Mark) for i in exc.items)
                    else "move the buoys apart, or a smaller radius if the boat turns "
                         "tighter")  # a fix any source allows (a plan file has no bearings)
            raise CourseError(index, f"{exc.message} ({radius_key}): {hint}") from None
        raise CourseError(index, exc.message) from None


def start_behind(field: GatePathField, distance: float = START_BEHIND_M) -> Start:
    """A start on the lead-in, ``distance`` behind the first gate, heading through it, at rest.
    """
    gate = field.gates[0]
    (c1, c2), (t1, t2) = gate.center, gate.unit
    return Start(c1 - distance * t1, c2 - distance * t2, gate.direction, 0.0)


def with_buoys(mission: Mission, buoys: Sequence[tuple[float, float]],
               label: Callable[[int], str] = lambda i: f"waypoint {i + 1}",
               items: Sequence[int] | None = None,
               sides: Sequence[int | None] | None = None) -> Mission:
    """``mission`` with its course laid at ``buoys`` ((latitude, longitude) in degrees, in
    sailing order), each a gate as wide as the mission's ``course.width`` or a mark: where
    ``sides`` gives it a side, or else where the mission's ``course.marks`` names its item
    number (``items``: each buoy's number as the ground station shows it; default 1, 2, ...).
    The way a list from another source (the autopilot's stored mission) joins a loaded
    mission. The origin and the start follow the buoys when the mission took them from its
    gates. Raises :class:`CourseError`."""
    course = mission.course
    if course is None or course.width is None:
        raise CourseError(None, "the mission's path is not through_gates with a width_m for "
                                "its gates")
    if not buoys:
        raise CourseError(None, "no buoys: the mission has no waypoints")
    if sides is None:
        numbers = list(items) if items is not None else list(range(1, len(buoys) + 1))
        unknown = sorted(set(course.marks) - set(numbers))
        if unknown:
            raise CourseError(None, f"marks names item {unknown[0]}, which is not among the "
                                    f"waypoints (items {', '.join(map(str, numbers))})")
        sides = [course.marks.get(n) for n in numbers]
    origin = origin_from_buoys(buoys) if course.origin_from_gates else mission.origin
    if origin is None:
        raise CourseError(None, "buoys by latitude/longitude need the mission's origin")
    listed = [Buoy(lat, lon, course.width, side=side, clearance_m=course.clearance)
              for (lat, lon), side in zip(buoys, sides, strict=True)]
    race = lay_course(place_buoys(listed, origin, course.min_turn_radius),
                      course.min_turn_radius, course.gain, label, laps=course.laps)
    start = start_behind(race.field) if course.start_from_gates else mission.start
    return replace(mission, gates=race.judges, field=race.field, race=race, origin=origin,
                   start=start)


def course_lines(mission: Mission) -> list[str]:
    r"""What ``slalom check`` says of a course through gates and marks: each item of the list,
    named where it came from, as the gate or mark it became (numbered on the course from 1);
    the laps and the course's length; a plan file's items in its order, those that are not
    buoys said so, a complex item's under a heading naming it. Empty for the paper's fields.

    >>> from companion.mission import load_mission
    >>> print("\n".join(course_lines(load_mission("windward-leeward"))))  # doctest: +ELLIPSIS
    course: 3 items (2 gates, 1 mark), 2 laps: 6 to pass in all, ... m of path
      gates[0]: gate 1, 6 m wide
      gates[1]: mark 2, left to port, 6 m clear
      gates[2]: gate 3, 6 m wide
    """
    race, course = mission.race, mission.course
    if race is None or course is None:
        return []
    marks = sum(isinstance(it, Mark) for it in race.items)
    kinds = f"{len(race.items) - marks} gate{'s' * (len(race.items) - marks != 1)}" + (
        f", {marks} mark{'s' * (marks != 1)}" if marks else "")
    laps = f"{race.laps} laps: {race.count} to pass in all" if race.laps > 1 else "1 lap"
    lines = [f"course: {len(race.items)} items ({kinds}), {laps}, {race.length():.0f} m of path"]
    def what(i: int) -> str:
        item = race.items[i]
        return (f"mark {i + 1}, left to {item.side_name}, {item.clearance:g} m clear"
                if isinstance(item, Mark) else f"gate {i + 1}, {item.width:g} m wide")

    if course.listing:  # a plan file: every item in its order, buoys as what they became
        lines += [f"  {'  ' * depth}{text}" + ("" if i is None else f": {what(i)}")
                  for depth, i, text in course.listing]
        return lines
    labels = course.labels or tuple(f"item {i + 1}" for i in range(len(race.items)))
    lines += [f"  {label}: {what(i)}" for i, label in enumerate(labels[:len(race.items)])]
    lines += [f"  {note}" for note in course.notes]
    return lines


def wide_lines(mission: Mission, speed_mps: float | None = None) -> list[str]:
    r"""Where the course goes wide (issue 20): each turn tighter than the boat can make, now
    sailed past the item, round and back, with the radius it would need and what it costs,
    the path it adds [m] and, at ``speed_mps`` (default: half the wind's speed, a reach's
    pace), the time; the tightest first; first, the gates turned at on the bisector of their
    legs (:attr:`RaceCourse.turned`). Empty when no turn goes wide and none is turned at.

    >>> from companion.mission import load_mission
    >>> wide_lines(load_mission("buoys"))
    []
    """
    race, course = mission.race, mission.course
    if race is None or course is None or not (race.wide or race.turned):
        return []
    n = len(race.items)
    labels = course.labels or tuple(f"item {i + 1}" for i in range(n))

    def name(judge: int) -> str:
        if judge < 0:
            return "the approach"
        lap = f" (lap {judge // n + 1})" if race.laps > 1 else ""
        return f"{labels[judge % n]}{lap}"

    turned = ([f"turned at on the bisector of their legs (along the chord of their neighbours "
               f"the turns were too tight for the boat): "
               f"{', '.join(labels[i] for i in race.turned)}"]  # (the same in every lap)
              if race.turned else [])
    if not race.wide:
        return turned

    speed = speed_mps if speed_mps is not None else (
        0.5 * mission.wind.speed if mission.wind is not None else None)
    extra = sum(w.extra_m for w in race.wide)
    cost = f"{extra:.0f} m" + (f", ~{extra / speed:.0f} s" if speed else "")
    lines = [*turned,
             f"goes wide at {len(race.wide)} turn{'s' * (len(race.wide) != 1)} tighter than "
             f"the boat's {race.min_turn_radius:g} m ({cost} more), the tightest first:"]
    for w in sorted(race.wide, key=lambda w: w.needed_m):
        where = (f"round {name(w.after)}" if w.after == w.before
                 else f"from {name(w.after)} to {name(w.before)}")
        secs = f", ~{w.extra_m / speed:.0f} s" if speed else ""
        way = (f"; looped the other way ({'counter-clockwise' if w.sense > 0 else 'clockwise'}"
               f"): the default loop left the margin of {w.kept_from}" if w.kept_from else "")
        lines.append(f"  {where}: needs {w.needed_m:.2f} m, sailed wide: +{w.extra_m:.0f} m"
                     f"{secs}{way}")
    return lines


def course_file(mission_text: str, buoys: Sequence[tuple[float, float]], width: float,
                note: str, marks: Mapping[int, int] | None = None,
                clearance: float | None = None, laps: int = 1) -> str:
    r"""The mission file ``mission_text`` with its gates listed at ``buoys`` ((latitude,
    longitude) in degrees, in sailing order, each ``width`` metres wide) in place of where it
    said they come from: what a run from the autopilot's stored mission flew, as a mission
    file that plots, checks and flies offline alike. ``note`` heads it as a comment; ``laps``
    (a DO_JUMP's, more than 1) goes in ``path.laps``. ValueError if ``mission_text`` is not a
    mission file's YAML.

    >>> text = "name: c\npath: {kind: through_gates}\ngates: {source: autopilot, width_m: 4}\n"
    >>> print(course_file(text, [(48.39, -4.48)], 4.0, "flown"))
    # flown
    name: c
    path:
      kind: through_gates
    gates:
    - latitude_deg: 48.39
      longitude_deg: -4.48
      width_m: 4.0
    <BLANKLINE>
    """
    import yaml

    try:
        data = yaml.safe_load(mission_text)
    except yaml.YAMLError as exc:
        raise ValueError(f"not YAML: {exc}") from None
    if not isinstance(data, dict):
        raise ValueError("not a mission file (no mapping at the top)")
    marks = marks or {}
    if laps > 1 and isinstance(data.get("path"), dict):
        data["path"]["laps"] = laps
    sides = {v: k for k, v in SIDES.items()}
    data["gates"] = [{"latitude_deg": lat, "longitude_deg": lon, "width_m": width}
                     if i + 1 not in marks else
                     {"latitude_deg": lat, "longitude_deg": lon, "round": sides[marks[i + 1]],
                      **({"clearance_m": clearance} if clearance is not None else {})}
                     for i, (lat, lon) in enumerate(buoys)]
    header = "".join(f"# {line}\n" for line in note.splitlines())
    return header + yaml.safe_dump(data, sort_keys=False)
