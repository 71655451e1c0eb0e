"""Ground stations' mission files, read as the tools that write them read them.

The buoys of a course planned in a ground station are the file's NAV_WAYPOINT items, in order.
Two formats:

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
  planned home is ``mission.plannedHomePosition``, never an item.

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
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple, overload

from companion.mission.errors import CourseError

__all__ = ["GLOBAL_FRAMES", "HOME", "NAV_WAYPOINT", "WPL_HEADER", "Plan", "PlanWaypoint",
           "SkippedItem", "read_plan"]

NAV_WAYPOINT = 16  # MAV_CMD_NAV_WAYPOINT
WPL_HEADER = "QGC WPL 110"
# MAV_FRAME_GLOBAL, _RELATIVE_ALT, _INT, _RELATIVE_ALT_INT, _TERRAIN_ALT, _TERRAIN_ALT_INT: a
# mission item in one of these is at a latitude and longitude
GLOBAL_FRAMES = frozenset({0, 3, 5, 6, 10, 11})
FRAME_NAMES = {1: "MAV_FRAME_LOCAL_NED", 2: "MAV_FRAME_MISSION", 4: "MAV_FRAME_LOCAL_ENU",
               7: "MAV_FRAME_LOCAL_OFFSET_NED", 8: "MAV_FRAME_BODY_NED",
               9: "MAV_FRAME_BODY_OFFSET_NED", 12: "MAV_FRAME_BODY_FRD",
               20: "MAV_FRAME_LOCAL_FRD", 21: "MAV_FRAME_LOCAL_FLU"}
# MAV_CMD names of the items a mission file often holds besides waypoints (for the notes)
COMMAND_NAMES = {17: "NAV_LOITER_UNLIM", 18: "NAV_LOITER_TURNS", 19: "NAV_LOITER_TIME",
                 20: "NAV_RETURN_TO_LAUNCH", 21: "NAV_LAND", 22: "NAV_TAKEOFF",
                 31: "NAV_LOITER_TO_ALT", 82: "NAV_SPLINE_WAYPOINT", 177: "DO_JUMP",
                 178: "DO_CHANGE_SPEED", 183: "DO_SET_SERVO", 189: "DO_LAND_START",
                 205: "DO_MOUNT_CONTROL", 206: "DO_SET_CAM_TRIGG_DIST",
                 530: "SET_CAMERA_MODE", 2000: "IMAGE_START_CAPTURE",
                 2001: "IMAGE_STOP_CAPTURE"}
HOME = "the home position"  # SkippedItem.why of a line taken as the home
_HOME_COMMANDS = (NAV_WAYPOINT, 0)  # 0: Mission Planner's old home line (pymavlink reads it so)
_WPL_COLUMNS = ("seq, current, frame, command, param1-4, latitude, longitude, altitude, "
                "autocontinue")


@dataclass(frozen=True)
class PlanWaypoint:
    """One buoy of a plan file: a NAV_WAYPOINT item."""

    latitude_deg: float
    longitude_deg: float
    item: int  # the item's number as the ground station shows it (1 = the first)
    line: int | None = None  # its line in a QGC WPL file (1 = the header); None in a .plan
    command: int = NAV_WAYPOINT


@dataclass(frozen=True)
class SkippedItem:
    """An item of the file that is not a buoy, and why: kept so that none goes unsaid."""

    item: int  # as the ground station shows it (0: the home line)
    line: int | None  # as in PlanWaypoint
    command: int | None  # None: not a command (a QGroundControl complex item: a survey...)
    why: str  # HOME, or what the item is


@dataclass(frozen=True)
class Plan(Sequence[PlanWaypoint]):
    """The buoys of one plan file, in order (the sequence itself), and every other item of
    the file in :attr:`skipped`: ``len(plan) + len(plan.skipped)`` is the file's item count,
    the home line included."""

    name: str  # the file's name, as messages say it
    waypoints: tuple[PlanWaypoint, ...]
    skipped: tuple[SkippedItem, ...] = ()

    @property
    def home_lines(self) -> tuple[int, ...]:
        """The lines taken as the home position (in a QGC WPL file: none or one)."""
        return tuple(s.line for s in self.skipped if s.why == HOME and s.line is not None)

    def notes(self) -> tuple[str, ...]:
        """One line for a person per item that is not a buoy (what ``slalom check`` lists)."""
        out = []
        for s in self.skipped:
            where = f"{self.name}:{s.line}" if s.line is not None else self.name
            out.append(f"{where}: item {s.item} is {s.why}, not a buoy")
        return tuple(out)

    def __len__(self) -> int:
        return len(self.waypoints)

    @overload
    def __getitem__(self, index: int) -> PlanWaypoint: ...

    @overload
    def __getitem__(self, index: slice) -> tuple[PlanWaypoint, ...]: ...

    def __getitem__(self, index: int | slice) -> PlanWaypoint | tuple[PlanWaypoint, ...]:
        return self.waypoints[index]

    def __iter__(self) -> Iterator[PlanWaypoint]:
        return iter(self.waypoints)


def read_plan(path: Path | str, first_is_home: bool | None = None) -> Plan:
    """The waypoints (MAV_CMD_NAV_WAYPOINT items) of a ground station's mission file, in order,
    and its other items: a QGroundControl ``.plan`` or a ``QGC WPL 110`` text file (see the
    module's text for how each is read).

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
        raise CourseError(None, f"{name} has no waypoints (NAV_WAYPOINT items, command 16) "
                                f"among its {count} mission items: plan the buoys as waypoints")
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
    latitude: float
    longitude: float


def _wpl_plan(text: str, name: str, first_is_home: bool | None) -> Plan:
    rows = list(_wpl_rows(text, name))
    home = bool(rows) and (_reads_as_home(rows[0]) if first_is_home is None else first_is_home)
    waypoints, skipped = [], []
    for index, row in enumerate(rows):
        item = index if home else index + 1  # the home, when there is one, is item 0
        if home and index == 0:
            skipped.append(SkippedItem(0, row.line, row.command, HOME))
        elif row.command != NAV_WAYPOINT:
            skipped.append(SkippedItem(item, row.line, row.command, _command_words(row.command)))
        else:
            where = f"{name}:{row.line}: item {item}"
            _check_frame(row.frame, where)
            lat, lon = _position(row.latitude, row.longitude, where)
            waypoints.append(PlanWaypoint(lat, lon, item, row.line, row.command))
    return Plan(name, tuple(waypoints), tuple(skipped))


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
        return _Row(number, int(cols[0]), int(cols[2]), int(cols[3]), float(cols[8]),
                    float(cols[9]))
    except ValueError:
        raise CourseError(None, f"{name}:{number}: not a QGC WPL 110 mission line: seq, frame "
                                f"and command are whole numbers, latitude and longitude "
                                f"numbers") from None


# -- QGroundControl .plan --------------------------------------------------------------------

def _json_plan(text: str, name: str, first_is_home: bool | None) -> Plan:
    if first_is_home:
        raise CourseError(None, f"{name}: a .plan file keeps its home in "
                                f"mission.plannedHomePosition, not among its items: its first "
                                f"item cannot be the home")
    waypoints, skipped = [], []
    for number, item in enumerate(_plan_items(text, name), start=1):
        why = _not_a_waypoint(item) if isinstance(item, dict) else "not a JSON object"
        if not isinstance(item, dict) or why is not None:
            skipped.append(SkippedItem(number, None, _command(item), why or ""))
            continue
        where = f"{name}: mission item {number}"
        if "frame" in item:  # the older items (``coordinate``) may have none
            _check_frame(item["frame"], where)
        lat, lon = _position(*_plan_position(item, where), where)
        waypoints.append(PlanWaypoint(lat, lon, number))
    return Plan(name, tuple(waypoints), tuple(skipped))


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


def _not_a_waypoint(item: dict[str, object]) -> str | None:
    """None for a NAV_WAYPOINT SimpleItem; else what the item is, in a few words."""
    if item.get("type") == "ComplexItem" or "complexItemType" in item:
        return f"a {item.get('complexItemType', 'complex')} complex item"
    command = item.get("command")
    if command != NAV_WAYPOINT:
        return _command_words(command)
    return None


def _command(item: object) -> int | None:
    command = item.get("command") if isinstance(item, dict) else None
    return command if isinstance(command, int) and not isinstance(command, bool) else None


def _plan_position(item: dict[str, object], where: str) -> tuple[object, object]:
    params, coordinate = item.get("params"), item.get("coordinate")
    if isinstance(params, list) and len(params) >= 6 and params[4] is not None:
        return params[4], params[5]
    if isinstance(coordinate, list) and len(coordinate) >= 2:
        return coordinate[0], coordinate[1]
    raise CourseError(None, f"{where}: a waypoint without a position (params[4], params[5] "
                            f"or coordinate)")


# -- both ------------------------------------------------------------------------------------

def _command_words(command: object) -> str:
    name = COMMAND_NAMES.get(command) if isinstance(command, int) else None
    return f"command {command!r}" + (f" ({name})" if name else "")


def _check_frame(frame: object, where: str) -> None:
    if frame in GLOBAL_FRAMES and not isinstance(frame, bool):
        return
    kind = FRAME_NAMES.get(frame, "not a global frame") if isinstance(frame, int) else "?"
    raise CourseError(None, f"{where}: a waypoint in frame {frame!r} ({kind}) is not at a "
                            f"latitude and longitude: plan the buoys in a global frame "
                            f"(0, 3, 5, 6, 10 or 11)")


def _position(lat: object, lon: object, where: str) -> tuple[float, float]:
    la, lo = _number(lat), _number(lon)
    if la is None or lo is None or not (-90.0 <= la <= 90.0 and -180.0 <= lo <= 180.0):
        raise CourseError(None, f"{where}: not a position: latitude {lat!r}, longitude {lon!r}")
    if la == 0.0 and lo == 0.0:
        raise CourseError(None, f"{where}: a waypoint at 0, 0 (a position never set)")
    return la, lo


def _number(value: object) -> float | None:
    """``value`` as a float if it is a finite number (JSON's true and false are not)."""
    if isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value):
        return float(value)
    return None
