"""Which items of a ground station's mission are the course's buoys, as the autopilot sails
them: the rule between the items a file holds (:mod:`companion.mission.plan_files` reads
them, complex items expanded) and the buoys a course is laid through.

Each item is numbered as the ground station that wrote the file shows it (:attr:`PlanItem.item`),
and every one of them is either a buoy (:class:`PlanWaypoint`) or listed with what it is and
why it is none (:class:`SkippedItem`): nothing is dropped unsaid.

The rule, item after item, in the file's order (ArduPilot's AP_Mission and PX4's mission
logic fly them so):

* **Buoys** are the NAV commands the autopilot sails to the position of:
  NAV_WAYPOINT (16); NAV_LOITER_TURNS (18) and NAV_LOITER_TIME (19), whose circle or wait at
  the position is no part of a slalom (the boat passes the position); NAV_SPLINE_WAYPOINT (82),
  whose curve between positions is the autopilot's (the course lays its own). A NAV command
  other than NAV_WAYPOINT at latitude and longitude 0 has no position of its own (ArduPilot
  takes it where the vehicle is): not a buoy.
* **NAV_LOITER_UNLIM** (17) at a position is the last buoy: the autopilot circles there for
  ever, so the course ends there; the items after it are listed as not sailed.
* **A buoy at the same place as the buoy before it** (closer than
  :data:`~companion.core.gate_path.SAME_PLACE_M`), with only other commands between (a
  sprayer, a camera, a gripper: ArduPilot missions repeat the waypoint after them), is one
  passage: the course has the first, the list says so.
* **DO_JUMP** (177, param1 the item jumped to, param2 its repeat count) back to the first
  buoy (or to an item before it), after the last buoy, with a repeat count of 1 or more, is
  laps: the course is sailed repeat + 1 times (ArduPilot and PX4 run the jump ``repeat``
  times). A repeat count of 0 is a jump never made (listed). Any other DO_JUMP (to another
  item, for ever, with buoys after it) and DO_JUMP_TAG (601) are refused in one line naming
  the item. A buoy after the jump at the same place as the lap's last is one passage with it.
* Every other item (DO_ commands, a takeoff, a landing, a return to launch) is not a buoy.

Where a DO_JUMP's param1 points: in a QGC WPL file, the seq of the item jumped to, which is
its place in the file (0 = the first item line, the home on ArduPilot); in a ``.plan``, the
``doJumpId`` of the item jumped to, as QGroundControl saves it (it turns it into the seq on
upload). Everything here is one pass over the items (linear in their number).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import NamedTuple, overload

from companion.core.gate_path import SAME_PLACE_M
from companion.core.metrics import number_runs
from companion.mission.errors import CourseError

__all__ = ["BUOY_COMMANDS", "COMMAND_NAMES", "DO_JUMP", "HOME", "NAV_LOITER_UNLIM",
           "NAV_WAYPOINT", "Group", "Plan", "PlanItem", "PlanWaypoint", "SkippedItem",
           "command_name", "course_of", "item_ranges"]

NAV_WAYPOINT = 16  # MAV_CMD_NAV_WAYPOINT
NAV_LOITER_UNLIM = 17
DO_JUMP = 177
DO_JUMP_TAG = 601
# the NAV commands whose position the autopilot sails to and goes on from: the buoys
BUOY_COMMANDS = frozenset({NAV_WAYPOINT, 18, 19, 82, NAV_LOITER_UNLIM})
# MAV_CMD names of the items a mission file often holds (for the lists)
COMMAND_NAMES = {16: "NAV_WAYPOINT", 17: "NAV_LOITER_UNLIM", 18: "NAV_LOITER_TURNS",
                 19: "NAV_LOITER_TIME", 20: "NAV_RETURN_TO_LAUNCH", 21: "NAV_LAND",
                 22: "NAV_TAKEOFF", 31: "NAV_LOITER_TO_ALT", 82: "NAV_SPLINE_WAYPOINT",
                 93: "NAV_DELAY", 115: "CONDITION_YAW", 177: "DO_JUMP",
                 178: "DO_CHANGE_SPEED", 183: "DO_SET_SERVO", 189: "DO_LAND_START",
                 203: "DO_DIGICAM_CONTROL", 205: "DO_MOUNT_CONTROL",
                 206: "DO_SET_CAM_TRIGG_DIST", 211: "DO_GRIPPER", 216: "DO_SPRAYER",
                 530: "SET_CAMERA_MODE", 600: "JUMP_TAG", 601: "DO_JUMP_TAG",
                 2000: "IMAGE_START_CAPTURE", 2001: "IMAGE_STOP_CAPTURE"}
HOME = "the home position"  # SkippedItem.why of a line taken as the home
_M_PER_DEG = math.pi * 6_371_008.8 / 180.0  # [m] a degree of latitude, the Earth's mean radius
_SAME = "one passage"  # in SkippedItem.why of a buoy merged with the one before


class PlanItem(NamedTuple):
    """One mission item as the file holds it, a complex item's already expanded."""

    item: int  # as the ground station shows it (0: a QGC WPL file's home line)
    line: int | None  # its line in a QGC WPL file (1 = the header); None in a .plan
    command: int | None  # None: no whole number in the file
    frame: object
    latitude: object  # as written (a number, or anything a .plan holds)
    longitude: object
    param1: object = 0.0
    param2: object = 0.0
    jump_id: int | None = None  # a .plan's doJumpId
    group: int | None = None  # the complex item it came from: an index into Plan.groups


@dataclass(frozen=True)
class Group:
    """A QGroundControl complex item (a survey, a corridor scan), uploaded as its items."""

    kind: str  # its complexItemType: "survey", "CorridorScan"
    entry: int  # its place among the .plan's mission.items (1 = the first)
    first: int  # the items it became, as QGroundControl numbers them
    last: int


@dataclass(frozen=True)
class PlanWaypoint:
    """One buoy of a plan file: an item the autopilot sails to the position of."""

    latitude_deg: float
    longitude_deg: float
    item: int  # the item's number as the ground station shows it (1 = the first)
    line: int | None = None  # its line in a QGC WPL file (1 = the header); None in a .plan
    command: int = NAV_WAYPOINT
    group: int | None = None  # the complex item it came from (Plan.groups)


@dataclass(frozen=True)
class SkippedItem:
    """An item of the file that is not a buoy, and why: kept so that none goes unsaid."""

    item: int  # as the ground station shows it (0: the home line)
    line: int | None  # as in PlanWaypoint
    command: int | None  # None: not a command
    why: str  # HOME, or what the item is
    group: int | None = None
    buoy: int | None = None  # a buoy merged with another: the item it is one passage with


class Entry(NamedTuple):
    """One line of :meth:`Plan.listing`: its depth (1 inside a complex item), the buoy's
    index in the plan (None for an item that is none, or a complex item's heading), text."""

    depth: int
    buoy: int | None
    text: str


@dataclass(frozen=True)
class Plan(Sequence[PlanWaypoint]):
    """The buoys of one plan file, in order (the sequence itself), every other item of the
    file in :attr:`skipped` (``len(plan) + len(plan.skipped)`` is the file's item count, the
    home line included), the laps a DO_JUMP makes and the complex items expanded."""

    name: str  # the file's name, as messages say it
    waypoints: tuple[PlanWaypoint, ...]
    skipped: tuple[SkippedItem, ...] = ()
    laps: int = 1
    groups: tuple[Group, ...] = ()

    @property
    def home_lines(self) -> tuple[int, ...]:
        """The lines taken as the home position (in a QGC WPL file: none or one)."""
        return tuple(s.line for s in self.skipped if s.why == HOME and s.line is not None)

    def note(self, s: SkippedItem) -> str:
        """One line for a person on an item that is not a buoy."""
        where = f"{self.name}:{s.line}" if s.line is not None else self.name
        if s.buoy is not None or s.command == DO_JUMP:
            return f"{where}: item {s.item} is {s.why}"
        return f"{where}: item {s.item} is {s.why}, not a buoy"

    def notes(self) -> tuple[str, ...]:
        """One line per item that is not a buoy, in the file's order."""
        return tuple(self.note(s) for s in self.skipped)

    def label(self, index: int) -> str:
        """How messages name buoy ``index``: its file and number, and its command if it is
        not a NAV_WAYPOINT ('course.plan item 74', 'rover.txt item 3 (NAV_LOITER_TURNS)')."""
        w = self.waypoints[index]
        command = "" if w.command == NAV_WAYPOINT else f" ({command_name(w.command)})"
        return f"{self.name} item {w.item}{command}"

    def listing(self) -> tuple[Entry, ...]:
        """Every item in the file's order, each buoy by its index, the items of a complex
        item under a heading naming it (what ``slalom check`` lists)."""
        out: list[Entry] = []
        buoys = iter(enumerate(self.waypoints))
        others = iter(self.skipped)
        b, s = next(buoys, None), next(others, None)
        group: int | None = None
        while b is not None or s is not None:
            take_buoy = s is None or (b is not None and b[1].item < s.item)
            g = b[1].group if take_buoy and b is not None else (s.group if s else None)
            if g is not None and g != group:
                out.append(Entry(0, None, self._heading(self.groups[g])))
            group = g
            depth = 0 if g is None else 1
            if take_buoy and b is not None:
                out.append(Entry(depth, b[0], self.label(b[0])))
                b = next(buoys, None)
            elif s is not None:
                out.append(Entry(depth, None, self.note(s)))
                s = next(others, None)
        return tuple(out)

    def _heading(self, g: Group) -> str:
        kind = {"survey": "a survey", "CorridorScan": "a corridor scan"}.get(g.kind, g.kind)
        return (f"{self.name}: items {g.first}-{g.last} are its mission item {g.entry}, "
                f"{kind}, as QGroundControl uploads it:")

    def held(self) -> str:
        """What the file holds, in one line: its buoys and its other items by kind (what a
        refusal adds, so that nothing is dropped unseen)."""
        kinds: dict[str, list[int]] = {}
        for s in self.skipped:
            what = ("the home" if s.why == HOME else "one passage with the buoy before"
                    if s.buoy is not None else command_name(s.command) if s.command is not None
                    else s.why)
            kinds.setdefault(what, []).append(s.item)
        count = len(self.waypoints) + sum(s.why != HOME for s in self.skipped)
        others = "; ".join(f"{item_ranges(items)}: {what}" for what, items in kinds.items())
        n = len(self.waypoints)
        buoys = (f"{n} buoy{'s' * (n != 1)} ({item_ranges(w.item for w in self.waypoints)})"
                 if n else "no buoys")
        return (f"{self.name} holds {count} item{'s' * (count != 1)}: {buoys}"
                + (f", and {others}" if others else ""))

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


def command_name(command: int | None) -> str:
    """'NAV_LOITER_TURNS', or 'command 999' for one this list has no name for."""
    return COMMAND_NAMES.get(command, f"command {command}") if command is not None else "?"


def item_ranges(items: Iterable[int], most: int = 12) -> str:
    """'item 3', 'items 2, 4, 6-9': increasing numbers as runs, the first ``most`` runs.

    >>> item_ranges([2, 4, 6, 7, 8, 9]), item_ranges([5]), item_ranges(range(1, 40, 2), 3)
    ('items 2, 4, 6-9', 'item 5', 'items 1, 3, 5 and 17 more')
    """
    numbers = list(items)
    single = len(numbers) == 1
    return f"item{'' if single else 's'} {number_runs(numbers, most)}"


def course_of(name: str, items: Sequence[PlanItem], home: PlanItem | None = None,
              groups: Sequence[Group] = (), where: str = "") -> Plan:
    """The :class:`Plan` of a file's items (the module's rule), ``home`` being its home
    line if it has one. Raises :class:`CourseError` (one line naming the file and the item)
    for a DO_JUMP it cannot sail, a buoy not at a latitude and longitude."""
    rule = _Rule(name, items, groups)
    if home is not None:
        rule.skipped.append(SkippedItem(home.item, home.line, home.command, HOME))
    for k, it in enumerate(items):
        try:
            rule.take(it)
        except CourseError as exc:  # said with what the file holds: nothing dropped unseen
            rule.skipped += [SkippedItem(i.item, i.line, i.command, _what(i)) for i in items[k:]]
            held = Plan(name, tuple(rule.buoys), tuple(rule.skipped)).held()
            raise CourseError(exc.index, f"{exc.message} ({held})") from None
    return Plan(name, tuple(rule.buoys), tuple(rule.skipped), rule.laps, tuple(groups))


class _Rule:
    """The module's rule as one pass over the items."""

    def __init__(self, name: str, items: Sequence[PlanItem], groups: Sequence[Group]):
        self.name, self.items, self.groups = name, items, groups
        self.buoys: list[PlanWaypoint] = []
        self.skipped: list[SkippedItem] = []
        self.laps = 1
        self.jump: PlanItem | None = None  # the DO_JUMP read as laps
        self.ended: PlanItem | None = None  # the NAV_LOITER_UNLIM that ends the course
        self.origin: tuple[float, float, float] | None = None  # the first buoy: lat, lon, cos
        self.last: tuple[float, float] | None = None  # the last buoy [m] from the first
        self._jump_ids: dict[int, int] | None = None

    def where(self, it: PlanItem) -> str:
        return f"{self.name}:{it.line}: item {it.item}" if it.line is not None else \
            f"{self.name}: item {it.item}"

    def skip(self, it: PlanItem, why: str, buoy: int | None = None) -> None:
        self.skipped.append(SkippedItem(it.item, it.line, it.command, why, it.group, buoy))

    def take(self, it: PlanItem) -> None:
        if self.ended is not None:
            return self.skip(it, f"{_what(it)} after the NAV_LOITER_UNLIM of item "
                                 f"{self.ended.item}, where the course ends: not sailed")
        if it.command == DO_JUMP:
            return self._jump_to(it)
        if it.command == DO_JUMP_TAG:
            raise CourseError(None, f"{self.where(it)} is a DO_JUMP_TAG (a jump to a "
                                    f"JUMP_TAG): only a DO_JUMP back to the first buoy with a "
                                    f"repeat count is read, as laps")
        if it.command not in BUOY_COMMANDS:
            return self.skip(it, _what(it))
        if it.command != NAV_WAYPOINT and it.latitude == 0 and it.longitude == 0:
            return self.skip(it, f"{_what(it)} at no position of its own (latitude and "
                                 f"longitude 0: where the vehicle is)")
        if not (it.frame is None or (type(it.frame) is int and it.frame in GLOBAL_FRAMES)):
            check_frame(it.frame, self.where(it))
        lat, lon = _position_of(it.latitude, it.longitude)
        if lat is None or lon is None:
            lat, lon = position(it.latitude, it.longitude, self.where(it))  # says why not
        here = self._metres(lat, lon)
        apart = math.dist(here, self.last) if self.last is not None else math.inf
        if apart < SAME_PLACE_M:
            before = self.buoys[-1]
            how = "with only other items between" if it.item - before.item > 1 else \
                "right after it"
            self.skip(it, f"{_what(it)} at the same place as item {before.item} "
                          f"({apart:.2f} m apart), {how}: {_SAME} with it", before.item)
        elif self.jump is not None:
            raise CourseError(None, f"{self.where(self.jump)} is a DO_JUMP back to the first "
                                    f"buoy, and buoys follow it ({self.where(it)}): only a "
                                    f"DO_JUMP after the last buoy is read, as laps of the "
                                    f"whole course")
        else:
            self.buoys.append(PlanWaypoint(lat, lon, it.item, it.line, int(it.command or 0),
                                           it.group))
            self.last = here
        if it.command == NAV_LOITER_UNLIM:
            self.ended = it

    def _metres(self, lat: float, lon: float) -> tuple[float, float]:
        """(north, east) [m] from the first buoy, on the sphere: only the distance between
        consecutive buoys is read, where this is the local frame's to a millimetre."""
        if self.origin is None:
            self.origin = (lat, lon, math.cos(math.radians(lat)))
        lat0, lon0, c = self.origin
        return (_M_PER_DEG * (lat - lat0), _M_PER_DEG * c * (lon - lon0))

    def _jump_to(self, it: PlanItem) -> None:
        target, repeat = _number(it.param1), _number(it.param2)
        target_item = self._target(target)
        first = self.buoys[0].item if self.buoys else None
        what = f"DO_JUMP to {'item ' + str(target_item) if target_item is not None else target}"
        if repeat is not None and repeat == 0:
            return self.skip(it, f"a {what} repeated 0 times (a jump never made)")
        why = None
        if self.jump is not None:
            why = f"a second DO_JUMP (item {self.jump.item} already makes the laps)"
        elif repeat is None or repeat < 0 or repeat != int(repeat):
            why = f"repeat count {it.param2!r}: for ever or not a count"
        elif first is None or target_item is None or target_item > first:
            why = (f"not back to the first buoy (item {first})" if first is not None
                   else "no buoy before it")
        if why is not None:
            raise CourseError(None, f"{self.where(it)} is a {what}, {why}: only a DO_JUMP "
                                    f"back to the first buoy with a repeat count is read, as "
                                    f"laps (or give path.laps and remove the DO_JUMP)")
        assert repeat is not None
        self.jump, self.laps = it, int(repeat) + 1
        self.skip(it, f"a {what} repeated {int(repeat)} time{'s' * (repeat != 1)}: the "
                      f"course is sailed {self.laps} laps")

    def _target(self, param1: float | None) -> int | None:
        """The item number a DO_JUMP's param1 names (see the module's text)."""
        if param1 is None or param1 != int(param1):
            return None
        n = int(param1)
        if self.items and self.items[0].line is None:  # a .plan: doJumpId
            if self._jump_ids is None:
                self._jump_ids = {i.jump_id: i.item for i in self.items
                                  if i.jump_id is not None}
            return self._jump_ids.get(n, n)
        # QGC WPL: the seq, the item's place among the item lines (0 = the first line),
        # which is the item's number when the first line is the home (item 0)
        return n if self.skipped and self.skipped[0].why == HOME else n + 1


def _what(it: PlanItem) -> str:
    if it.command is None:
        return "an item with no command"
    return f"command {it.command} ({command_name(it.command)})" \
        if it.command in COMMAND_NAMES else f"command {it.command}"


GLOBAL_FRAMES = frozenset({0, 3, 5, 6, 10, 11})
FRAME_NAMES = {1: "MAV_FRAME_LOCAL_NED", 2: "MAV_FRAME_MISSION", 4: "MAV_FRAME_LOCAL_ENU",
               7: "MAV_FRAME_LOCAL_OFFSET_NED", 8: "MAV_FRAME_BODY_NED",
               9: "MAV_FRAME_BODY_OFFSET_NED", 12: "MAV_FRAME_BODY_FRD",
               20: "MAV_FRAME_LOCAL_FRD", 21: "MAV_FRAME_LOCAL_FLU"}


def check_frame(frame: object, where: str) -> None:
    """A buoy's frame must be global (MAV_FRAME_GLOBAL, _RELATIVE_ALT, _INT, ..., _TERRAIN_ALT:
    :data:`GLOBAL_FRAMES`); a .plan's older items may have none (None)."""
    if frame is None or (frame in GLOBAL_FRAMES and not isinstance(frame, bool)):
        return
    kind = FRAME_NAMES.get(frame, "not a global frame") if isinstance(frame, int) else "?"
    raise CourseError(None, f"{where}: a waypoint in frame {frame!r} ({kind}) is not at a "
                            f"latitude and longitude: plan the buoys in a global frame "
                            f"(0, 3, 5, 6, 10 or 11)")


def _position_of(lat: object, lon: object) -> tuple[float | None, float | None]:
    """(latitude, longitude) [deg] if they are a position, else (None, None): the fast path
    of :func:`position`, which says why not."""
    if type(lat) is float and type(lon) is float and -90.0 <= lat <= 90.0 \
            and -180.0 <= lon <= 180.0 and (lat != 0.0 or lon != 0.0):
        return lat, lon
    return None, None


def position(lat: object, lon: object, where: str) -> tuple[float, float]:
    """A buoy's latitude and longitude [deg], or a one-line CourseError."""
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
