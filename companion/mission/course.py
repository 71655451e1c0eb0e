"""Courses laid by buoys: gates at geographic positions and the path through them.

Every source of a course ends in the same steps. Buoys, (latitude, longitude) in degrees in the
order they are sailed, are placed in the mission frame (:func:`place_buoys`, the frame's origin
by default at the first buoy: :func:`origin_from_buoys`); the gates there become a
:class:`~companion.core.gate_path.GatePathField` through them (:func:`lay_course`). A mission
file lists the buoys (``latitude_deg``/``longitude_deg``) or names a ground station's plan file
(:func:`read_plan`); a gate list that arrives later, from the autopilot's stored mission, is
laid into a loaded mission by :func:`with_buoys`.

Problems are :class:`CourseError`: which gate (its index) and what is wrong, in one line; the
loader adds the file and the YAML line.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

from companion.core.frames import DEFAULT_X1_BEARING_DEG, compass_to_heading
from companion.core.gate_path import (
    SAME_PLACE_M,
    CoincidentGates,
    GatePathField,
    TurnTooTight,
    default_directions,
)
from companion.core.gates import Gate
from companion.core.geo import LocalFrame, Origin
from companion.mission.model import Mission, Start

__all__ = ["START_BEHIND_M", "TURN_MARGIN", "Buoy", "CourseError", "PlanWaypoint",
           "course_file", "default_turn_radius", "lay_course", "origin_from_buoys", "place_buoys",
           "read_plan", "start_behind", "with_buoys"]

# The path may turn at most 1/TURN_MARGIN as tight as the boat at full rudder (turn rate per
# metre sailed = the controller's rudder effectiveness), leaving the law room to correct.
TURN_MARGIN = 2.0
START_BEHIND_M = 15.0  # [m]: a start taken from the gates is this far behind the first one
NAV_WAYPOINT = 16  # MAV_CMD_NAV_WAYPOINT


class CourseError(ValueError):
    """One problem with a course: ``index`` is the gate it is about (None: the whole list)."""

    def __init__(self, index: int | None, message: str):
        self.index, self.message = index, message
        super().__init__(message)


@dataclass(frozen=True)
class Buoy:
    """One gate by geographic position."""

    latitude_deg: float
    longitude_deg: float
    width_m: float
    bearing_deg: float | None = None  # compass direction to cross it in; None: from the course


@dataclass(frozen=True)
class PlanWaypoint:
    latitude_deg: float
    longitude_deg: float
    item: int  # the item's number as the ground station shows it (1 = the first)


def default_turn_radius(rudder_effectiveness: float) -> float:
    """The tightest turn [m] a path may ask of a boat that turns ``rudder_effectiveness`` rad
    per metre sailed at full rudder.

    >>> default_turn_radius(0.2), default_turn_radius(1.0)  # the paper's boat; the realistic one
    (10.0, 2.0)
    """
    return TURN_MARGIN / rudder_effectiveness


def origin_from_buoys(buoys: Sequence[tuple[float, float]]) -> Origin:
    """The mission frame's origin when the mission gives none: at the first buoy, +x1 east."""
    lat, lon = buoys[0]
    return Origin(float(lat), float(lon), DEFAULT_X1_BEARING_DEG)


def place_buoys(buoys: Sequence[Buoy], origin: Origin
                ) -> list[tuple[tuple[float, float], float, float | None]]:
    """Each buoy in the mission frame: (centre [m], width [m], direction [rad] or None)."""
    frame = LocalFrame(origin)
    placed = []
    for b in buoys:
        direction = (None if b.bearing_deg is None else
                     float(compass_to_heading(math.radians(b.bearing_deg),
                                              origin.x1_bearing_deg)))
        placed.append((frame.to_local(b.latitude_deg, b.longitude_deg), b.width_m, direction))
    return placed


def lay_course(
    gates: Sequence[tuple[tuple[float, float], float, float | None]],
    min_turn_radius: float,
    gain: float,
    label: Callable[[int], str] = lambda i: f"gates[{i}]",
    radius_key: str = "path.min_turn_radius_m",
) -> tuple[tuple[Gate, ...], GatePathField]:
    """The gates (centre, width, direction or None: crossed along the course there) and the
    path through them. ``label`` names a gate in messages, ``radius_key`` the setting of the
    boat's turn."""
    if len(gates) < 2:
        raise CourseError(None, f"a path through gates needs at least 2 gates, got {len(gates)}")
    centres = [c for c, _, _ in gates]
    for j in range(len(centres)):
        for i in range(j):
            d = math.dist(centres[i], centres[j])
            if d < SAME_PLACE_M:
                raise CourseError(j, f"{label(j)} is at the same place as {label(i)} ({d:.2f} m "
                                     f"apart, less than {SAME_PLACE_M:g} m)")
    defaults = default_directions(centres)
    made = tuple(Gate(c, w, defaults[i] if d is None else d)
                 for i, (c, w, d) in enumerate(gates))
    try:
        field = GatePathField.through(made, min_turn_radius, gain)
    except CoincidentGates as exc:  # pragma: no cover - caught above, whatever SAME_PLACE_M is
        raise CourseError(exc.second, f"{label(exc.second)} is at the same place as "
                                      f"{label(exc.first)}") from None
    except TurnTooTight as exc:
        raise CourseError(exc.first, f"the turn from {label(exc.first)} to {label(exc.second)} "
                                     f"needs a radius of {exc.needed:.2f} m, tighter than the "
                                     f"boat's {exc.allowed:g} m ({radius_key}): move the buoys "
                                     f"apart or give their bearing_deg") from None
    return made, field


def start_behind(field: GatePathField, distance: float = START_BEHIND_M) -> Start:
    """A start on the lead-in, ``distance`` behind the first gate, heading through it, at rest.
    """
    gate = field.gates[0]
    (c1, c2), (t1, t2) = gate.center, gate.unit
    return Start(c1 - distance * t1, c2 - distance * t2, gate.direction, 0.0)


def with_buoys(mission: Mission, buoys: Sequence[tuple[float, float]],
               label: Callable[[int], str] = lambda i: f"waypoint {i + 1}") -> Mission:
    """``mission`` with its gates laid at ``buoys`` ((latitude, longitude) in degrees, in
    sailing order), each as wide as the mission's ``course.width``: the way a gate list from
    another source (the autopilot's stored mission) joins a loaded mission. The origin and
    the start follow the buoys when the mission took them from its gates. Raises
    :class:`CourseError`."""
    course = mission.course
    if course is None or course.width is None:
        raise CourseError(None, "the mission's path is not through_gates with a width_m for "
                                "its gates")
    if not buoys:
        raise CourseError(None, "no buoys: the mission has no waypoints")
    origin = origin_from_buoys(buoys) if course.origin_from_gates else mission.origin
    if origin is None:
        raise CourseError(None, "buoys by latitude/longitude need the mission's origin")
    placed = place_buoys([Buoy(lat, lon, course.width) for lat, lon in buoys], origin)
    gates, field = lay_course(placed, course.min_turn_radius, course.gain, label)
    start = start_behind(field) if course.start_from_gates else mission.start
    return replace(mission, gates=gates, field=field, origin=origin, start=start)


def course_file(mission_text: str, buoys: Sequence[tuple[float, float]], width: float,
                note: str) -> str:
    r"""The mission file ``mission_text`` with its gates listed at ``buoys`` ((latitude,
    longitude) in degrees, in sailing order, each ``width`` metres wide) in place of where it
    said they come from: what a run from the autopilot's stored mission flew, as a mission
    file that plots, checks and flies offline alike. ``note`` heads it as a comment.
    ValueError if ``mission_text`` is not a mission file's YAML.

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
    data["gates"] = [{"latitude_deg": lat, "longitude_deg": lon, "width_m": width}
                     for lat, lon in buoys]
    header = "".join(f"# {line}\n" for line in note.splitlines())
    return header + yaml.safe_dump(data, sort_keys=False)


def read_plan(path: Path | str) -> list[PlanWaypoint]:
    """The waypoints (MAV_CMD_NAV_WAYPOINT items) of a ground station's mission file, in order:
    a QGroundControl ``.plan`` (JSON; ``mission.items``, SimpleItems with ``params`` [4], [5] =
    latitude, longitude, or the older ``coordinate``), or a ``QGC WPL 110`` text file (Mission
    Planner's ``.waypoints``; its line 0, the home position, is not a buoy). The planned home
    position is not a buoy either. Raises :class:`CourseError` with a one-line message.
    """
    name = Path(path).name
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise CourseError(None, f"{path}: no such file") from None
    except OSError as exc:
        raise CourseError(None, f"{path}: cannot read the file ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise CourseError(None, f"{path}: is not UTF-8 text") from None
    except ValueError as exc:  # a name no file can have (a NUL byte)
        raise CourseError(None, f"{path!r}: not a file name ({exc})") from None
    if text.lstrip().startswith("QGC WPL"):
        found, count = _wpl_waypoints(text, name)
    else:
        found, count = _plan_waypoints(text, name)
    if not found:
        raise CourseError(None, f"{name} has no waypoints (NAV_WAYPOINT items, command 16) "
                                f"among its {count} mission items: plan the buoys as waypoints")
    return found


def _plan_waypoints(text: str, name: str) -> tuple[list[PlanWaypoint], int]:
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise CourseError(None, f"{name}: not a .plan file: invalid JSON at line {exc.lineno} "
                                f"({exc.msg})") from None
    mission = data.get("mission") if isinstance(data, dict) else None
    items = mission.get("items") if isinstance(mission, dict) else None
    if not isinstance(items, list):
        raise CourseError(None, f"{name}: not a .plan file: no mission.items list")
    found = []
    for number, item in enumerate(items, start=1):
        if not isinstance(item, dict) or item.get("command") != NAV_WAYPOINT:
            continue  # other commands, and complex items (surveys), are not buoys
        params, coordinate = item.get("params"), item.get("coordinate")
        if isinstance(params, list) and len(params) >= 6 and params[4] is not None:
            lat, lon = params[4], params[5]
        elif isinstance(coordinate, list) and len(coordinate) >= 2:
            lat, lon = coordinate[0], coordinate[1]
        else:
            raise CourseError(None, f"{name}: mission item {number}: a waypoint without a "
                                    f"position (params[4], params[5] or coordinate)")
        found.append(_waypoint(lat, lon, number, name))
    return found, len(items)


def _wpl_waypoints(text: str, name: str) -> tuple[list[PlanWaypoint], int]:
    found, count = [], 0
    for line_no, line in enumerate(text.splitlines()[1:], start=2):
        cols = line.split("\t") if "\t" in line else line.split()
        if not cols or not line.strip():
            continue
        if len(cols) < 12:
            raise CourseError(None, f"{name}:{line_no}: a QGC WPL line has 12 columns, "
                                    f"got {len(cols)}")
        try:
            seq, command = int(cols[0]), int(cols[3])
            lat, lon = float(cols[8]), float(cols[9])
        except ValueError:
            raise CourseError(None, f"{name}:{line_no}: not a QGC WPL mission line") from None
        if seq == 0:
            continue  # the home position
        count += 1
        if command == NAV_WAYPOINT:
            found.append(_waypoint(lat, lon, seq, name))
    return found, count


def _waypoint(lat: object, lon: object, number: int, name: str) -> PlanWaypoint:
    ok = all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
             for v in (lat, lon))
    if not ok or not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):  # type: ignore[operator]
        raise CourseError(None, f"{name}: mission item {number}: not a position: latitude "
                                f"{lat!r}, longitude {lon!r}")
    if lat == 0.0 and lon == 0.0:
        raise CourseError(None, f"{name}: mission item {number}: a waypoint at 0, 0 (a "
                                f"position never set)")
    return PlanWaypoint(float(lat), float(lon), number)  # type: ignore[arg-type]
