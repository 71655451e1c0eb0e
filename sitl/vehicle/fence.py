"""The board's geofence, as ArduPilot Rover keeps one (``libraries/AC_Fence/AC_Fence.cpp``,
``AC_PolyFence_loader.cpp``, ``Rover/fence.cpp``): no sockets, no clock of its own.

Parameters, with ArduPilot Rover's defaults (:data:`FENCE_PARAMS`): ``FENCE_ENABLE`` 0,
``FENCE_TYPE`` 6 (bit 1 the circle round home, bit 2 the uploaded polygons and circles),
``FENCE_ACTION`` 1 (RTL, or Hold where it cannot), ``FENCE_RADIUS`` 300 m, ``FENCE_MARGIN``
2 m. ``MAV_CMD_DO_FENCE_ENABLE`` enables or disables the configured fences without changing
``FENCE_ENABLE`` (not persisted, as ArduPilot's).

The uploaded fence (``MAV_MISSION_TYPE_FENCE``): inclusion and exclusion polygons (consecutive
``MAV_CMD_NAV_FENCE_POLYGON_VERTEX_*`` items, param1 their vertex count) and circles
(``MAV_CMD_NAV_FENCE_CIRCLE_*``, param1 the radius); the return point is kept by ArduPilot for
Plane only and ignored here. The boat breaches the polygon fence outside any inclusion zone or
inside any exclusion zone (the intersection of the inclusion zones, ``FENCE_OPTIONS`` 0).

A breach (:meth:`Fence.check`, 10 Hz as Rover's ``fence_checks_async``) is new when the fence was
not breached already, or, for the circle, when the boat gets past a backup circle 20 m beyond
where it last breached (``AC_FENCE_CIRCLE_RADIUS_BACKUP_DISTANCE``). The board's action on a
new breach while armed is :func:`action_modes`; the text said is AC_Fence's
``print_fence_message("breached", ...)``: "Circle fence breached", "Polygon fence breached",
"Circle and Polygon fences breached" (MAV_SEVERITY_NOTICE). Arming is refused while enabled
and breached (:meth:`Fence.pre_arm_failure`: "Vehicle breaching Circle fence").

>>> fence = Fence(FenceSettings(enable=True, types=CIRCLE, action=1, radius=50.0, margin=2.0))
>>> fence.check(0.0, 49.0), fence.check(0.0, 51.0), fence.check(0.0, 60.0), fence.breaches
(0, 2, 0, 2)
>>> breach_text(fence.breaches)
'Circle fence breached'
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink

__all__ = ["CIRCLE", "FENCE_PARAMS", "GIVE_UP_DISTANCE", "POLYGON", "Fence", "FenceSettings",
           "Zone", "action_modes", "breach_text", "fence_names", "zones_from_items"]

m = mavlink
CIRCLE, POLYGON = 2, 4  # AC_FENCE_TYPE_CIRCLE, AC_FENCE_TYPE_POLYGON (FENCE_TYPE bits)
_NAMES = ((1, "Max Alt"), (CIRCLE, "Circle"), (POLYGON, "Polygon"), (8, "Min Alt"))
BACKUP_DISTANCE = 20.0  # [m] AC_FENCE_CIRCLE_RADIUS_BACKUP_DISTANCE (Rover, Copter)
GIVE_UP_DISTANCE = 100.0  # [m] AC_FENCE_GIVE_UP_DISTANCE: further out, Rover just holds
CHECK_PERIOD_S = 0.1  # Rover checks at 10 Hz

# name -> (ArduPilot Rover's default, MAV_PARAM_TYPE)
FENCE_PARAMS: dict[str, tuple[float, int]] = {
    "FENCE_ENABLE": (0, m.MAV_PARAM_TYPE_INT8),
    "FENCE_TYPE": (CIRCLE | POLYGON, m.MAV_PARAM_TYPE_INT8),  # Rover: circle | polygon
    "FENCE_ACTION": (1, m.MAV_PARAM_TYPE_INT8),  # 1: RTL or Hold
    "FENCE_RADIUS": (300.0, m.MAV_PARAM_TYPE_REAL32),  # [m] AC_FENCE_CIRCLE_RADIUS_DEFAULT
    "FENCE_MARGIN": (2.0, m.MAV_PARAM_TYPE_REAL32),  # [m] AC_FENCE_MARGIN_DEFAULT
}

# FENCE_ACTION (Rover's values) -> the modes tried in turn (Rover/fence.cpp); "DISARM" for
# Terminate. SmartRTL needs a path the board has kept, which this SITL keeps none of
ACTION_MODES: dict[int, tuple[str, ...]] = {
    0: (),  # Report Only
    1: ("RTL", "HOLD"),
    2: ("HOLD",),
    3: ("SMART_RTL", "RTL", "HOLD"),
    4: ("SMART_RTL", "HOLD"),
    5: ("DISARM",),
    6: ("LOITER", "HOLD"),
}


@dataclass(frozen=True)
class FenceSettings:
    """The FENCE_* parameters as the board reads them."""

    enable: bool = False
    types: int = CIRCLE | POLYGON
    action: int = 1
    radius: float = 300.0  # [m]
    margin: float = 2.0  # [m]


@dataclass(frozen=True)
class Zone:
    """One uploaded zone in metres (north, east) from home: a polygon (``vertices``) or a
    circle (``center`` and ``radius``); ``inclusion`` the boat must stay in, else out."""

    inclusion: bool
    vertices: tuple[tuple[float, float], ...] = ()
    center: tuple[float, float] = (0.0, 0.0)
    radius: float = 0.0

    def outside_by(self, north: float, east: float) -> float:
        """[m] how far the boat is outside the zone (negative: inside, by that much)."""
        if not self.vertices:
            return math.hypot(north - self.center[0], east - self.center[1]) - self.radius
        edge = min(_segment_distance(north, east, a, b)
                   for a, b in zip(self.vertices, self.vertices[1:] + self.vertices[:1],
                                   strict=True))
        return -edge if _inside(north, east, self.vertices) else edge

    def breach_distance(self, north: float, east: float) -> float:
        """[m] how far past this zone's line the boat is (negative: short of it)."""
        out = self.outside_by(north, east)
        return out if self.inclusion else -out


def _inside(north: float, east: float, poly: Sequence[tuple[float, float]]) -> bool:
    """Even-odd rule (a ray along +east)."""
    inside = False
    for (n1, e1), (n2, e2) in zip(poly, [*poly[1:], poly[0]], strict=True):
        if (n1 > north) != (n2 > north):
            e_cross = e1 + (north - n1) * (e2 - e1) / (n2 - n1)
            if east < e_cross:
                inside = not inside
    return inside


def _segment_distance(n: float, e: float, a: tuple[float, float],
                      b: tuple[float, float]) -> float:
    dn, de = b[0] - a[0], b[1] - a[1]
    span = dn * dn + de * de
    s = 0.0 if span == 0.0 else min(max(((n - a[0]) * dn + (e - a[1]) * de) / span, 0.0), 1.0)
    return math.hypot(n - (a[0] + s * dn), e - (a[1] + s * de))


_VERTEX = {m.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION: True,
           m.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION: False}
_CIRCLE = {m.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION: True,
           m.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION: False}


def zones_from_items(items: Sequence[tuple[int, float, float, float]]) -> tuple[Zone, ...]:
    """The zones of a fence upload, each item (command, param1, north [m], east [m]): a
    polygon is param1 consecutive vertices of one kind (AC_PolyFence_loader); items it cannot
    read (a polygon cut short, a return point) are left out, as the loader does."""
    zones: list[Zone] = []
    i = 0
    while i < len(items):
        command, p1, north, east = items[i]
        if command in _CIRCLE:
            zones.append(Zone(_CIRCLE[command], center=(north, east), radius=p1))
            i += 1
            continue
        count = round(p1)
        if command in _VERTEX and count >= 3:
            run = items[i:i + count]
            if len(run) == count and all(it[0] == command for it in run):
                zones.append(Zone(_VERTEX[command], vertices=tuple((n, e) for _, _, n, e in run)))
                i += count
                continue
        i += 1
    return tuple(zones)


def fence_names(fences: int) -> str:
    """AC_Fence::get_fence_names: "Circle fence", "Circle and Polygon fences"."""
    names = [name for bit, name in _NAMES if fences & bit]
    if not names:
        return ""
    listed = names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]
    return f"{listed} fence{'s' if len(names) > 1 else ''}"


def breach_text(fences: int) -> str:
    """AC_Fence's ``print_fence_message("breached", fences)``."""
    names = fence_names(fences)
    return f"{names} breached" if names else ""


def action_modes(action: int, breach_distance: float) -> tuple[str, ...]:
    """The modes Rover tries in turn on a new breach (``Rover::fence_check``): FENCE_ACTION's,
    or HOLD alone more than :data:`GIVE_UP_DISTANCE` outside the fence."""
    modes = ACTION_MODES.get(action, ())
    if modes and breach_distance > GIVE_UP_DISTANCE:
        return ("HOLD",)
    return modes


@dataclass
class Fence:
    """Which fences are enabled and breached, and the breaches counted (FENCE_STATUS)."""

    settings: FenceSettings
    zones: tuple[Zone, ...] = ()
    enabled: int = field(init=False)  # FENCE_TYPE bits enabled (FENCE_ENABLE, DO_FENCE_ENABLE)
    breaches: int = 0  # bits breached now
    breach_count: int = 0
    breach_time_ms: int = 0  # [ms since boot] of the newest breach
    _backup: float = 0.0  # [m] the circle's backup radius while breached
    _distance: dict[int, float] = field(default_factory=dict)  # bit -> breach distance [m]

    def __post_init__(self) -> None:
        self.enabled = self.settings.types if self.settings.enable else 0

    def configure(self, settings: FenceSettings) -> None:
        """The FENCE_* parameters changed: a change of FENCE_ENABLE re-enables (or disables)
        every configured fence, as AC_Fence::update."""
        if settings.enable != self.settings.enable:
            self.enabled = settings.types if settings.enable else 0
        self.settings = settings

    def enable(self, on: bool) -> None:
        """MAV_CMD_DO_FENCE_ENABLE: every configured fence on, or off (breaches cleared)."""
        if on:
            self.enabled = self.settings.types
        else:
            self.enabled, self.breaches, self._backup = 0, 0, 0.0

    @property
    def present(self) -> int:
        """AC_Fence::present: the circle, and the polygon fence once zones are uploaded."""
        return self.settings.types & (CIRCLE | (POLYGON if self.zones else 0))

    @property
    def active(self) -> int:
        """AC_Fence::get_enabled_fences."""
        return self.enabled & self.present

    def pre_arm_failure(self) -> str | None:
        """AC_Fence::pre_arm_check's refusal, if any (only with a fence enabled)."""
        s = self.settings
        if not (s.enable or self.enabled):
            return None
        if not self.present:
            return "Fences enabled, but none selected"
        if s.types & CIRCLE and s.radius < s.margin:
            return "Circle FENCE_MARGIN is greater than FENCE_RADIUS"
        if self.breaches:
            return f"Vehicle breaching {fence_names(self.breaches)}"
        return None

    def breach_distance(self, fences: int) -> float:
        """[m] the furthest the boat is past the lines of ``fences`` (negative: inside)."""
        values = [d for bit, d in self._distance.items() if fences & bit]
        return max(values) if values else -math.inf

    def check(self, north: float, east: float, t_ms: int = 0) -> int:
        """The boat at (north, east) [m] from home: the new breaches (FENCE_TYPE bits)."""
        self.breaches &= self.active  # a fence disabled is no longer breached
        new = 0
        if self.active & CIRCLE and self._check_circle(math.hypot(north, east)):
            new |= CIRCLE
        if self.active & POLYGON and self._check_polygon(north, east):
            new |= POLYGON
        if new:
            if not self.breaches & ~new:
                self.breach_time_ms = t_ms
            self.breach_count += 1
            self.breaches |= new
        return new

    def _check_circle(self, home_distance: float) -> bool:
        radius = self.settings.radius
        self._distance[CIRCLE] = home_distance - radius
        if home_distance >= radius:
            fresh = not self.breaches & CIRCLE or (self._backup > 0.0
                                                    and home_distance >= self._backup)
            if fresh:
                self._backup = home_distance + BACKUP_DISTANCE
            return fresh
        self.breaches &= ~CIRCLE
        self._backup = 0.0
        return False

    def _check_polygon(self, north: float, east: float) -> bool:
        distance = max(z.breach_distance(north, east) for z in self.zones)
        self._distance[POLYGON] = distance
        if distance > 0.0:  # outside an inclusion zone or inside an exclusion zone
            return not self.breaches & POLYGON
        self.breaches &= ~POLYGON
        return False
