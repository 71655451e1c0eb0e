"""Ground stations' mission files, read as the tools that write them read them.

A file is read into its mission items, numbered as the ground station that wrote it shows
them, a QGroundControl complex item expanded into the items it uploads; which of them are the
course's buoys (NAV_WAYPOINTs, loiters, splines; a DO_JUMP's laps; a buoy repeated after DO_
commands) is :mod:`companion.mission.plan_items`'s rule. Two formats:

* ``QGC WPL 110`` text: Mission Planner's ``.waypoints``, MAVProxy's ``wp save``, ArduPilot's
  autotest missions. Read as pymavlink reads it (``mavwp.py``, ``MAVWPLoader.load`` and
  ``_read_waypoints_v110``): the header is exactly ``QGC WPL 110`` (pymavlink's loader also
  takes ``QGC WPL 100``, whose columns and command numbers differ, and a protobuf text; this
  reader refuses them by name); a line that starts with ``#`` is a comment (pymavlink skips it
  and its ``save`` writes an item's comment so, ``# text`` before the item) and a blank line
  is nothing; every other line has 12 columns split on any whitespace, tabs and spaces alike:
  seq, current, frame, command, param1-4, latitude, longitude, altitude, autocontinue. Items
  are numbered by their place in the file, as pymavlink numbers them (``add`` sets
  ``seq = count()``), not by the seq column.
* QGroundControl's ``.plan`` (JSON): ``mission.items``, SimpleItems with ``params[4]``,
  ``params[5]`` = latitude, longitude (or the older ``coordinate``), numbered from 1. The
  planned home is ``mission.plannedHomePosition``, never an item. A survey or a corridor scan
  (``"type": "ComplexItem"``, ``complexItemType`` ``survey`` or ``CorridorScan``) is
  uploaded as the items QGroundControl generated and saved in its
  ``TransectStyleComplexItem.Items`` (SimpleItems; QGroundControl's
  ``TransectStyleComplexItem::_load`` reads them back so, and MAVSDK's
  ``import_qgroundcontrol_mission`` uploads them so): they are read in order and numbered on
  from the items before, as QGroundControl shows them, so that the item after a survey of 12
  items at item 2 is item 14. A structure scan (``StructureScan``) keeps only its polygon and
  parameters, from which QGroundControl computes its items when it uploads: it is refused, as
  any complex item without its items, in one line naming it.

A waypoint must be at a latitude and longitude: in a global frame (:data:`GLOBAL_FRAMES`).
One in a local frame (x, y in metres) is refused, naming its line.

**The home line of a QGC WPL file.** ArduPilot keeps its home as mission item 0: AP_Mission's
``read_cmd_from_storage(0)`` answers a NAV_WAYPOINT at the AHRS home, and
``mission_cmd_to_mavlink_int`` sends it in MAV_FRAME_GLOBAL, its altitude being absolute.
MAVProxy's ``wp save`` asks the vehicle for its list and writes each item as it arrives
(``mission_item_protocol.py``: ``wploader.add`` of each MISSION_ITEM, then ``wploader.save``),
so a save from ArduPilot has the home on its first line; Mission Planner writes its home there
too (``0 1 0 16 0 0 0 0 lat lon alt 1``). PX4 has no home item: its mission index 0 is the
first real item (with the frame it was uploaded in: relative altitude, frame 3, as
QGroundControl plans it), so a ``wp save`` from PX4 begins with a buoy. The ``current``
column tells nothing (ArduPilot sets it from the running command, PX4 from its current item).

Hence the rule of ``first_is_home=None``: the first item line is the home when it reads as
ArduPilot's home does, seq column 0, frame 0 (MAV_FRAME_GLOBAL) and command 16 (NAV_WAYPOINT;
or 0, Mission Planner's old home, which pymavlink also reads as a waypoint); anything else
there (a relative or terrain altitude, another command, a seq of 1) is the first item of a
file with no home line. The one file this cannot tell is a PX4 save whose first item is a
NAV_WAYPOINT at an absolute altitude: it is taken as the home, and the line is in
:attr:`Plan.skipped` for ``slalom check`` to list, never dropped unsaid.

Every problem is a one-line :class:`~companion.mission.errors.CourseError` naming the file
(and the line, in a QGC WPL file).
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import NamedTuple

from companion.mission.errors import CourseError
from companion.mission.plan_items import (
    COMMAND_NAMES,
    HOME,
    NAV_WAYPOINT,
    Group,
    Plan,
    PlanItem,
    PlanWaypoint,
    SkippedItem,
    course_of,
)
from companion.mission.plan_items import (
    GLOBAL_FRAMES as GLOBAL_FRAMES,
)

__all__ = ["COMMAND_NAMES", "GLOBAL_FRAMES", "HOME", "NAV_WAYPOINT", "WPL_HEADER", "Plan",
           "PlanWaypoint", "SkippedItem", "read_plan"]

WPL_HEADER = "QGC WPL 110"
_HOME_COMMANDS = (NAV_WAYPOINT, 0)  # 0: Mission Planner's old home line (pymavlink reads it so)
_WPL_COLUMNS = ("seq, current, frame, command, param1-4, latitude, longitude, altitude, "
                "autocontinue")
# the complex items whose generated items the .plan keeps (TransectStyleComplexItem.Items)
TRANSECT_KINDS = ("survey", "CorridorScan")


def read_plan(path: Path | str, first_is_home: bool | None = None) -> Plan:
    """The buoys of a ground station's mission file, in order, and its other items: a
    QGroundControl ``.plan`` or a ``QGC WPL 110`` text file (see the module's text for how
    each is read, :mod:`companion.mission.plan_items` for which items are buoys).

    ``first_is_home`` is about a QGC WPL file's first item line: True, it is the home position
    (not a buoy), whatever it holds; False, it is a buoy (a PX4 save: PX4 has no home item);
    None, decided from the line: the home when its seq is 0, its frame 0 (MAV_FRAME_GLOBAL) and
    its command 16 (NAV_WAYPOINT) or 0, as ArduPilot and Mission Planner write the home; a
    buoy otherwise. A line taken as home is in the result's ``skipped`` and ``home_lines``.
    A ``.plan`` keeps its home outside its items: True is refused for one.

    Raises :class:`CourseError` with a one-line message naming the file (and the line).
    """
    name = Path(path).name
    text = _read_text(path)
    if text.lstrip().startswith("QGC WPL"):
        plan = _wpl_plan(text, name, first_is_home)
    else:
        plan = _json_plan(text, name, first_is_home)
    if not plan.waypoints:
        count = sum(1 for s in plan.skipped if s.why != HOME)
        raise CourseError(None, f"{name} has no waypoints (NAV_WAYPOINT items, command 16, "
                                f"or loiters and splines at a position) among its {count} "
                                f"mission items: plan the buoys as waypoints ({plan.held()})")
    return plan


def _read_text(path: Path | str) -> str:
    try:
        return Path(path).read_text(encoding="utf-8-sig")  # -sig: a byte-order mark is no text
    except FileNotFoundError:
        raise CourseError(None, f"{path}: no such file") from None
    except OSError as exc:
        raise CourseError(None, f"{path}: cannot read the file ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise CourseError(None, f"{path}: is not UTF-8 text") from None
    except ValueError as exc:  # a name no file can have (a NUL byte)
        raise CourseError(None, f"{path!r}: not a file name ({exc})") from None


# -- QGC WPL 110 ---------------------------------------------------------------------------

class _Row(NamedTuple):
    line: int  # in the file, 1 = its first
    seq: int  # the seq column, as written
    frame: int
    command: int
    param1: float
    param2: float
    latitude: float
    longitude: float


def _wpl_plan(text: str, name: str, first_is_home: bool | None) -> Plan:
    rows = list(_wpl_rows(text, name))
    home = bool(rows) and (_reads_as_home(rows[0]) if first_is_home is None else first_is_home)
    items = [PlanItem(index if home else index + 1, r.line, r.command, r.frame, r.latitude,
                      r.longitude, r.param1, r.param2)
             for index, r in enumerate(rows)]  # the home, when there is one, is item 0
    return course_of(name, items[1:] if home else items, items[0] if home else None)


def _reads_as_home(row: _Row) -> bool:
    """ArduPilot's home item as MAVProxy and Mission Planner save it (module text)."""
    return row.seq == 0 and row.frame == 0 and row.command in _HOME_COMMANDS


def _wpl_rows(text: str, name: str) -> Iterator[_Row]:
    lines = text.splitlines()
    first = next(i for i, line in enumerate(lines) if line.strip())  # the caller saw "QGC WPL"
    header = lines[first].strip()
    if header != WPL_HEADER:
        raise CourseError(None, f"{name}:{first + 1}: {_header_problem(header)}")
    for number, line in enumerate(lines[first + 1:], start=first + 2):
        text_ = line.strip()
        if text_ and not text_.startswith("#"):  # blank lines and comments, as pymavlink
            yield _wpl_row(text_, name, number)


def _header_problem(header: str) -> str:
    if header == "QGC WPL 100":
        why = ("the older waypoint format (other columns and command numbers), not read "
               "here: open it in the ground station and save it again as QGC WPL 110")
    elif header.startswith("QGC WPL PB"):
        why = "pymavlink's protobuf text, not read here: save the mission as QGC WPL 110"
    else:
        why = "not a version read here: save the mission as QGC WPL 110"
    return f"the header {header!r} is {why}"


def _wpl_row(line: str, name: str, number: int) -> _Row:
    cols = line.split()  # any whitespace, as pymavlink: files mix tabs and spaces
    if len(cols) != 12:
        raise CourseError(None, f"{name}:{number}: a QGC WPL 110 line has 12 columns "
                                f"({_WPL_COLUMNS}), got {len(cols)}")
    try:
        return _Row(number, int(cols[0]), int(cols[2]), int(cols[3]), float(cols[4]),
                    float(cols[5]), float(cols[8]), float(cols[9]))
    except ValueError:
        raise CourseError(None, f"{name}:{number}: not a QGC WPL 110 mission line: seq, frame "
                                f"and command are whole numbers, params, latitude and "
                                f"longitude numbers") from None


# -- QGroundControl .plan --------------------------------------------------------------------

def _json_plan(text: str, name: str, first_is_home: bool | None) -> Plan:
    if first_is_home:
        raise CourseError(None, f"{name}: a .plan file keeps its home in "
                                f"mission.plannedHomePosition, not among its items: its first "
                                f"item cannot be the home")
    items: list[PlanItem] = []
    groups: list[Group] = []
    for entry, raw in enumerate(_plan_items(text, name), start=1):
        if isinstance(raw, dict) and (raw.get("type") == "ComplexItem"
                                      or "complexItemType" in raw):
            inner = _complex_items(raw, name, entry, len(items) + 1)
            groups.append(Group(str(raw.get("complexItemType")), entry, len(items) + 1,
                                len(items) + len(inner)))
            items += [_simple(it, name, len(items) + k, len(groups) - 1)
                      for k, it in enumerate(inner, start=1)]
        else:
            items.append(_simple(raw, name, len(items) + 1, None))
    return course_of(name, items, None, groups)


def _plan_items(text: str, name: str) -> list[object]:
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise CourseError(None, f"{name}: not a .plan file: invalid JSON at line {exc.lineno} "
                                f"({exc.msg})") from None
    mission = data.get("mission") if isinstance(data, dict) else None
    items = mission.get("items") if isinstance(mission, dict) else None
    if not isinstance(items, list):
        raise CourseError(None, f"{name}: not a .plan file: no mission.items list")
    return items


def _complex_items(raw: dict[str, object], name: str, entry: int, first: int) -> list[object]:
    """The items a survey or corridor scan uploads (the module's text); a one-line refusal
    for a complex item that keeps none (a structure scan)."""
    kind = raw.get("complexItemType")
    where = f"{name}: mission item {entry} (item {first} as QGroundControl numbers it)"
    if kind not in TRANSECT_KINDS:
        what = "a structure scan (StructureScan)" if kind == "StructureScan" else \
            f"a complex item of type {kind!r}"
        raise CourseError(None, f"{where} is {what}, which the file keeps as a shape and "
                                f"parameters, not as the waypoints QGroundControl computes "
                                f"when it uploads it: not read here; upload the mission and "
                                f"save it from the vehicle (a QGC WPL file), or plan the "
                                f"buoys as waypoints")
    transect = raw.get("TransectStyleComplexItem")
    inner = transect.get("Items") if isinstance(transect, dict) else None
    if not isinstance(inner, list) or not inner:
        raise CourseError(None, f"{where} is a {kind} without its items "
                                f"(TransectStyleComplexItem.Items, the waypoints "
                                f"QGroundControl uploads): open the plan in QGroundControl "
                                f"and save it again")
    return inner


def _simple(raw: object, name: str, number: int, group: int | None) -> PlanItem:
    """A SimpleItem as a :class:`PlanItem` (its position not yet checked: only a buoy's is)."""
    if not isinstance(raw, dict):
        return PlanItem(number, None, None, None, None, None)
    command = raw.get("command")
    command = command if isinstance(command, int) and not isinstance(command, bool) else None
    params, coordinate = raw.get("params"), raw.get("coordinate")
    p = params if isinstance(params, list) else []
    lat: object = None
    lon: object = None
    if len(p) >= 6 and p[4] is not None:
        lat, lon = p[4], p[5]
    elif isinstance(coordinate, list) and len(coordinate) >= 2:
        lat, lon = coordinate[0], coordinate[1]
    jump_id = raw.get("doJumpId")
    return PlanItem(number, None, command, raw.get("frame"), lat, lon,
                    p[0] if p else None, p[1] if len(p) > 1 else None,
                    jump_id if isinstance(jump_id, int) else None, group)
