"""``slalom run``'s fence, before it sails: the autopilot's stored fence downloaded where the
mission says ``fence: {source: autopilot}``, the board's own circle fence read from its
FENCE_* parameters (ArduPilot), and the course refused, exit 2, when a fence refuses it.

ArduPilot keeps a circle of FENCE_RADIUS round home when its fence is enabled (FENCE_ENABLE 1,
or MAV_CMD_DO_FENCE_ENABLE, which FENCE_ENABLE does not keep: then the board's FENCE_STATUS,
which it streams only while a fence is enabled, says so; the run waits 1.5 s for one) and
FENCE_TYPE has
its circle bit (2), and acts (FENCE_ACTION) on a breach of it: the course must keep inside it
by the margin (the file's ``fence.margin_m``, else the board's FENCE_MARGIN), or the board takes
the boat in the middle of it. So the run refuses, before it commands anything, a course whose
path comes within the margin of that circle, as it refuses a buoy past any fence's line
(:func:`companion.mission.fence_file.fence_refusal`). A refusal is bad input (the course or the
board's fence must change), exit 2, like a stored mission no course can be laid through.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

from companion.app.console import say
from companion.argtypes import InputError
from companion.core.fence import Fence, Zone, polyline_clearance
from companion.core.race import CourseItemError
from companion.link.base import Link
from companion.mission import Mission
from companion.mission.errors import CourseError
from companion.mission.fence_file import (
    board_circle,
    course_points,
    fence_lines,
    fence_refusal,
    mission_fence,
    routed_mission,
    zone_problem,
    zones_from_items,
)
from companion.mission.model import FenceSpec, GeoZone

__all__ = ["BOARD_FENCE_PARAMS", "STATUS_PATIENCE_S", "fence_for_run"]

BOARD_FENCE_PARAMS = ("FENCE_ENABLE", "FENCE_TYPE", "FENCE_RADIUS", "FENCE_MARGIN")
# [s] FENCE_STATUS rides ArduPilot's extended-status stream (1 Hz or more): a board whose fence
# is enabled by command, not FENCE_ENABLE, has sent one within this
STATUS_PATIENCE_S = 1.5


def fence_for_run(link: Link, mission: Mission, timeout: float,
                  patience: float = STATUS_PATIENCE_S) -> tuple[Mission, Fence]:
    """The mission with the autopilot's fence and the board's circle among its zones, and
    that fence laid in its frame (its origin known by now); InputError (exit 2) for a course
    the fence refuses or a stored fence that is no fence, LinkError if the board does not
    send it. ``patience`` [s]: how long to wait for a FENCE_STATUS where FENCE_ENABLE is 0."""
    spec = mission.fence
    if spec is not None and spec.pending:
        mission = replace(mission, fence=_downloaded(link, spec, timeout))
    circle, board_margin = _board_circle(link, timeout, patience)
    extra = (circle,) if circle is not None else ()
    fence = mission_fence(mission, extra, board_margin)
    if fence.zones and mission.fence is None:  # the board's circle only: kept with the mission
        mission = replace(mission, fence=FenceSpec(geographic=extra, margin=fence.margin))
    elif mission.fence is not None and extra:
        mission = replace(mission, fence=replace(mission.fence,
                                                 geographic=(*mission.fence.geographic, *extra),
                                                 margin=fence.margin))
    try:  # the autopilot's zones too: the legs routed round every exclusion zone now known
        mission = routed_mission(mission, fence)
    except CourseItemError as exc:
        raise InputError(f"the course routed round the fence: {exc.message}") from None
    for line in fence_lines(mission, fence):
        say(line.strip())
    refused = fence_refusal(mission, fence)
    if refused is not None:
        raise InputError(f"the course does not fit the fence: {refused[1]}")
    if circle is not None:  # mission_fence lays the extra zones last
        _fits_board(mission, fence, fence.zones[-1])
    return mission, fence


def _downloaded(link: Link, spec: FenceSpec, timeout: float) -> FenceSpec:
    say("downloading the autopilot's stored fence")
    items = link.download_fence(timeout)
    try:
        zones = zones_from_items(items)
    except CourseError as exc:
        raise InputError(exc.message) from None
    for zone in zones:
        if (problem := zone_problem(zone)) is not None:
            raise InputError(f"{zone.label}: {problem}")
    if not zones:
        say("the autopilot stores no fence (no MAV_CMD_NAV_FENCE_* item): none from it")
    else:
        say(f"{len(zones)} zone{'s' * (len(zones) != 1)} from the autopilot's fence "
            f"({len(items)} items)")
    return replace(spec, geographic=(*spec.geographic, *zones), downloaded=True)


def _fence_streamed(link: Link, patience: float) -> bool:
    """Whether a FENCE_STATUS has come from the board, waited for ``patience`` seconds."""
    deadline = time.monotonic() + patience
    while link.telemetry().fence_status_at == -math.inf:
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.05)
    return True


def _board_circle(link: Link, timeout: float, patience: float
                  ) -> tuple[GeoZone | None, float | None]:
    """ArduPilot's circle fence round home, and its FENCE_MARGIN; (None, None) where it keeps
    none (FENCE_ENABLE 0, no circle bit) or has no such parameters (PX4)."""
    if link.autopilot != "ardupilot":
        return None, None
    enable = link.read_param("FENCE_ENABLE")
    if enable is None:
        return None, None
    if int(enable) != 1 and _fence_streamed(link, patience):
        # MAV_CMD_DO_FENCE_ENABLE (MAVProxy's 'fence enable') enables the fence without
        # FENCE_ENABLE; ArduPilot streams FENCE_STATUS only while a fence is enabled
        say("the board's fence is enabled (it sends FENCE_STATUS), though FENCE_ENABLE is 0")
        enable = 1.0
    if int(enable) != 1:
        return None, None
    types, radius, margin = (link.read_param(name) for name in BOARD_FENCE_PARAMS[1:])
    home = link.download_home(timeout) if types is not None and int(types) & 2 else None
    circle = board_circle(enable, types, radius, home)
    if circle is not None and home is not None:
        say(f"the board's circle fence: FENCE_RADIUS {circle.radius:g} m round home "
            f"{home[0]:.7f}, {home[1]:.7f}, FENCE_MARGIN {margin if margin is not None else 2:g} m")
    return circle, margin


def _fits_board(mission: Mission, fence: Fence, circle: Zone) -> None:
    """Refuse a course whose path comes within the margin of the board's circle: the board
    acts on its breach, so the boat must keep inside it."""
    points = course_points(mission)
    near = polyline_clearance(circle, points) if points else float("inf")
    if near < fence.margin:
        where = (f"goes {-near:.1f} m past it" if near < 0.0
                 else f"comes within {near:.1f} m of it")
        raise InputError(f"the course does not fit the fence: its path {where}, within the "
                         f"{fence.margin:g} m margin of {circle.label}: move the course nearer "
                         f"home or raise FENCE_RADIUS")
