"""The course of a ``through_gates`` path, from wherever its items come: gates and marks listed
in the mission frame (``center``) or by position (``latitude_deg``/``longitude_deg``), the
waypoints of a ground station's plan file (``gates: {source: plan, file}``), or the
autopilot's stored mission (``source: autopilot``, laid by 'slalom run' once downloaded).

Every refusal of the course names the item as the user gave it: its key path in the YAML
(``gates[2]``) or the plan file, and the item's number as the ground station shows it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

from companion.core.gate_path import DEFAULT_GAIN
from companion.core.law import ControlGains
from companion.core.marks import SIDES, Mark
from companion.core.race import GateSpec, RaceCourse
from companion.mission.course import (
    MAX_CLEARANCE_M,
    TURN_RADIUS_RANGE_M,
    Buoy,
    CourseError,
    clearance_for,
    default_turn_radius,
    lay_course,
    origin_from_buoys,
    place_buoys,
    read_plan,
)
from companion.mission.document import Located, MissionError, kind_of
from companion.mission.model import (
    CourseSpec,
    Origin,
)
from companion.mission.plan_course import numbered, plan_course


def through_options(doc: Located) -> tuple[float, float | None, int]:
    """(gain, min_turn_radius_m or None for the default, laps) of a through_gates path."""
    return (doc.number("gain", DEFAULT_GAIN, positive=True),
            doc.number("min_turn_radius_m", None, low=TURN_RADIUS_RANGE_M[0],
                       high=TURN_RADIUS_RANGE_M[1]),
            doc.integer("laps", 1, low=1))


def course(doc: Located, options: tuple[float, float | None, int],
            origin: Origin | None, gains: ControlGains
            ) -> tuple[RaceCourse | None, Origin | None, CourseSpec]:
    """The course of a through_gates path, its gates and marks listed in the mission frame
    (``center``) or by position (``latitude_deg``, ``longitude_deg``), or the waypoints of a
    ground station's plan file, or to come from the autopilot (None). Returns (the course,
    the origin, how it is laid); the origin, when the mission gives none, is the first
    item's position."""
    gain, radius, laps = options
    if radius is None:
        radius = default_turn_radius(gains.rudder_effectiveness)
        radius_key = ("path.min_turn_radius_m, by default 2 / controller.rudder_effectiveness "
                      f"= {radius:g} m")
    else:
        radius_key = "path.min_turn_radius_m"
    spec = CourseSpec(min_turn_radius=radius, gain=gain, laps=laps)
    if not doc.has("gates"):
        raise doc.error("gates", "is required: a through_gates path is laid through them")
    raw = doc.data["gates"]
    if isinstance(raw, dict):
        section = doc.section("gates")
        assert section is not None
        return _course_from_source(doc, section, spec, origin, radius_key)
    if not isinstance(raw, list):
        raise doc.error("gates", f"must be a list of gates or a mapping with source: plan "
                                 f"or autopilot, got {kind_of(raw)}")
    items = doc.items("gates")
    listed, geo = [_course_item(item, spec, radius_key) for item in items], False
    for item, (_, is_geo) in zip(items, listed, strict=True):
        geo = geo or is_geo
        if is_geo != listed[0][1]:
            first = "geographic" if listed[0][1] else "local"
            kind = "geographic" if is_geo else "local"
            key = "latitude_deg" if is_geo else "center"
            raise item.error(key, f"a {kind} gate among {first} ones (gates[0] is {first}): "
                                  f"give every gate by latitude_deg/longitude_deg or every "
                                  f"one by center, not a mix")
    keys = [(item, "") for item in items]
    if not listed:
        raise doc.error("gates", "a through_gates path needs at least 2 gates, got none")
    sides = [it.side if isinstance(it, Buoy | Mark) else None for it, _ in listed]
    label = numbered(lambda i: f"gates[{i}]", sides)
    spec = replace(spec, labels=tuple(f"gates[{i}]" for i in range(len(listed))))
    if geo:
        buoys = [b for b, _ in listed if isinstance(b, Buoy)]
        return _lay_buoys(doc, buoys, origin, spec, radius_key, keys, label)
    local = [it for it, _ in listed if not isinstance(it, Buoy)]
    return _laid(doc, local, spec, radius_key, keys, label), origin, spec


def _course_item(item: Located, spec: CourseSpec, radius_key: str
                 ) -> tuple[GateSpec | Mark | Buoy, bool]:
    """One listed item: (a gate or mark in the mission frame, or a Buoy by position; whether
    it is by position)."""
    geo = item.has("latitude_deg") or item.has("longitude_deg")
    if geo and item.has("center"):
        raise item.error("center", "a gate is given either in the mission frame (center) or "
                                   "by position (latitude_deg, longitude_deg), not both")
    side = _side(item)
    clearance = _clearance(item, spec, radius_key) if side is not None else None
    if side is not None:
        for key in ("width_m", "direction_deg", "bearing_deg"):
            if item.has(key):
                raise item.error(key, f"a mark (round: {item.data['round']}) is rounded, "
                                      f"not passed through: it takes no {key}")
    result: GateSpec | Mark | Buoy
    if geo:
        lat = item.number("latitude_deg", low=-90.0, high=90.0)
        lon = item.number("longitude_deg", low=-180.0, high=180.0)
        result = (Buoy(lat, lon, None, side=side, clearance_m=clearance) if side is not None
                  else Buoy(lat, lon, item.number("width_m", positive=True),
                            item.number("bearing_deg", None, low=-360.0, high=360.0)))
    elif side is not None:
        assert clearance is not None
        result = Mark(item.point("center"), side, clearance)
    else:
        center = item.point("center")
        width = item.number("width_m", positive=True)
        direction = (math.radians(item.number("direction_deg"))
                     if item.has("direction_deg") else None)
        result = GateSpec(center, width, direction)
    item.finish()
    return result, geo


def _side(item: Located) -> int | None:
    """A mark's side (``round``), or None for a gate."""
    if not item.has("round"):
        item.raw("round", None)
        if item.has("clearance_m"):
            raise item.error("clearance_m", "needs round: port or starboard (a gate has no "
                                            "clearance; a mark is given by its round side)")
        return None
    return SIDES[item.choice("round", tuple(SIDES))]


def _clearance(doc: Located, spec: CourseSpec, radius_key: str) -> float:
    """A mark's clearance [m]: given (positive, at most MAX_CLEARANCE_M, no tighter than the
    boat turns), else the default."""
    given = doc.number("clearance_m", None, positive=True)
    if given is None:
        return clearance_for(spec.min_turn_radius)
    if given > MAX_CLEARANCE_M:
        raise doc.error("clearance_m", f"must be at most {MAX_CLEARANCE_M:g} m (the path's "
                                       f"distance from a buoy), got {given:g}")
    if given < spec.min_turn_radius:
        raise doc.error("clearance_m", f"must be at least the boat's turn radius "
                                       f"{spec.min_turn_radius:g} m ({radius_key}): the path "
                                       f"rounds the mark at it, got {given:g}")
    return given


def _course_from_source(doc: Located, section: Located, spec: CourseSpec,
                        origin: Origin | None, radius_key: str
                        ) -> tuple[RaceCourse | None, Origin | None, CourseSpec]:
    """``gates: {source: plan | autopilot, width_m, marks, clearance_m}``."""
    if section.has("place"):
        raise section.error("place", "placing gates on the path needs a sine path; a "
                                     "through_gates path is laid through listed gates")
    source = section.choice("source", ("plan", "autopilot"))
    name = section.text("file") if source == "plan" else ""
    width = section.number("width_m", positive=True)
    marks = _marks(section)
    clearance = _clearance(section, spec, radius_key) if marks else None
    spec = replace(spec, width=width, marks=marks, clearance=clearance)
    home = (section.boolean("first_item_is_home") if section.has("first_item_is_home")
            else section.raw("first_item_is_home", None))  # None: the file tells
    section.finish()
    if source == "autopilot":  # the autopilot's stored mission: 'slalom run' lays it
        return None, origin, spec
    try:
        plan = read_plan(Path(doc.source).parent / name, first_is_home=home)
    except CourseError as exc:
        raise section.error("file", exc.message) from None
    spec, sides = plan_course(plan, spec, marks, section.error)
    buoys = [Buoy(w.latitude_deg, w.longitude_deg, width, side=side, clearance_m=clearance)
             for w, side in zip(plan, sides, strict=True)]
    return _lay_buoys(doc, buoys, origin, spec, radius_key, [(section, "file")] * len(buoys),
                      numbered(plan.label, sides), plan.held())


def _marks(section: Located) -> dict[int, int]:
    """``marks: {ITEM: port | starboard, ...}``: which waypoints are marks, by number."""
    raw = section.raw("marks", None)
    if raw is None:
        return {}
    if not isinstance(raw, dict):
        raise section.error("marks", f"must be a mapping of item numbers to port or "
                                     f"starboard (marks: {{3: port}}), got {kind_of(raw)}")
    marks = {}
    for number, side in raw.items():
        if isinstance(number, bool) or not isinstance(number, int) or number < 1:
            raise section.error("marks", f"keys are the items' numbers as the ground station "
                                         f"shows them (1, 2, ...), got {number!r}")
        if side not in SIDES:
            raise section.error("marks", f"item {number}: round must be one of "
                                         f"{', '.join(SIDES)}, got {side!r}")
        marks[number] = SIDES[side]
    return marks


def _lay_buoys(doc: Located, buoys: list[Buoy], origin: Origin | None, spec: CourseSpec,
               radius_key: str, keys: list[tuple[Located, str]],
               label: Callable[[int], str], held: str = ""
               ) -> tuple[RaceCourse, Origin | None, CourseSpec]:
    """``held``: what the plan file the buoys come from holds, said with any refusal."""
    if not buoys:
        raise doc.error("gates", "a through_gates path needs at least 2 gates, got none")
    if origin is None:
        origin = origin_from_buoys([(b.latitude_deg, b.longitude_deg) for b in buoys])
    items = place_buoys(buoys, origin, spec.min_turn_radius)
    return _laid(doc, items, spec, radius_key, keys, label, held), origin, spec


def _laid(doc: Located, items: list[GateSpec | Mark], spec: CourseSpec, radius_key: str,
          keys: list[tuple[Located, str]], label: Callable[[int], str],
          held: str = "") -> RaceCourse:
    try:
        return lay_course(items, spec.min_turn_radius, spec.gain, label, radius_key, spec.laps)
    except CourseError as exc:
        raise _course_error(doc, keys, exc, held) from None


def _course_error(doc: Located, keys: list[tuple[Located, str]],
                  exc: CourseError, held: str = "") -> MissionError:
    message = f"{exc.message} ({held})" if held else exc.message
    if exc.index is None or not keys:
        return doc.error("gates", message)
    where, key = keys[exc.index]
    return where.error(key, message)
