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

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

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
from companion.mission.errors import CourseError
from companion.mission.model import Mission, Start
from companion.mission.plan_files import PlanWaypoint, read_plan

__all__ = ["START_BEHIND_M", "TURN_MARGIN", "Buoy", "CourseError", "PlanWaypoint",
           "course_file", "default_turn_radius", "lay_course", "origin_from_buoys", "place_buoys",
           "read_plan", "start_behind", "with_buoys"]

# The path may turn at most 1/TURN_MARGIN as tight as the boat at full rudder (turn rate per
# metre sailed = the controller's rudder effectiveness), leaving the law room to correct.
TURN_MARGIN = 2.0
START_BEHIND_M = 15.0  # [m]: a start taken from the gates is this far behind the first one


@dataclass(frozen=True)
class Buoy:
    """One gate by geographic position."""

    latitude_deg: float
    longitude_deg: float
    width_m: float
    bearing_deg: float | None = None  # compass direction to cross it in; None: from the course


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
