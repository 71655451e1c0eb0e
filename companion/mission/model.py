"""What a mission is, once read: frozen dataclasses in SI units and radians.

The file format and its validation live in :mod:`companion.mission.loader`; this module holds
only the result, so the simulator, the links and the loop can share it without YAML.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

from companion.core.corridor import XTRACK_MAX
from companion.core.fence import DEFAULT_HAND_BACK_AFTER_S, DEFAULT_MARGIN_M, Zone
from companion.core.fields import VectorField
from companion.core.frames import Current, Wind
from companion.core.gates import Gate
from companion.core.geo import Origin
from companion.core.law import ControlGains
from companion.core.race import RaceCourse

__all__ = ["BoatSpec", "Channel", "CompanionSpec", "CourseSpec", "EndSpec", "FenceSpec", "GeoZone",
           "Mission", "Origin", "Start"]


@dataclass(frozen=True)
class Channel:
    """One RC input channel as the autopilot reads it (RCn_MIN/TRIM/MAX, reversed)."""

    number: int  # 1..18 on the board; an override reaches 1..8
    min: int = 1000  # [us]
    trim: int = 1500
    max: int = 2000
    reversed: bool = False


@dataclass(frozen=True)
class BoatSpec:
    """The mission's boat model and the parameters the file gives it."""
    model: str  # a key of BOAT_MODELS
    params: Mapping[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Start:
    """Where the simulator places the boat (a live run starts wherever the boat is)."""
    x1: float  # [m]
    x2: float  # [m]
    heading: float  # [rad], CCW from +x1
    speed: float  # [m/s]


@dataclass(frozen=True)
class EndSpec:
    """When a run ends: its duration, and after the last gate (plus ``linger``)."""
    duration: float  # [s]: the run stops at this time at the latest
    after_last_gate: bool  # stop once the last gate is passed (plus ``linger``)
    linger: float = 0.0  # [s]


@dataclass(frozen=True)
class CompanionSpec:
    """How the companion drives a real (or SITL) autopilot; all optional in the file."""

    gcs_sysid: int = 255  # the system id the board obeys overrides from (MAV_GCS_SYSID)
    end_mode: str = "HOLD"  # the mode to hand back in at the end
    stale_after: float = 1.0  # [s] telemetry older than this: rudder centred, sail eased
    release_after: float = 2.0  # [s] more: release the overrides and hand back
    rudder: Channel | None = None  # None: read RCMAP_ROLL and its RCn_* from the board
    sail: Channel | None = None  # None: the throttle channel or the RCn_OPTION 207 one
    deadzone_us: int = 30
    # plausibility of telemetry (companion.link.plausibility): what the boat can do
    max_speed: float = 5.0  # [m/s] over ground: a position further than this allows is refused
    max_turn_rate: float = math.radians(120.0)  # [rad/s]: a heading turning faster is refused
    health_grace: float = 0.5  # [s] the autopilot's position not good this long -> stale


@dataclass(frozen=True)
class CourseSpec:
    """How a ``through_gates`` path is laid, kept so that a gate list from another source (a
    ``.plan`` file, the autopilot's stored mission) is laid the same way: see
    :func:`companion.mission.course.with_buoys`."""

    min_turn_radius: float  # [m]: the tightest turn the curve may ask for
    gain: float  # g [1/m] of the field psi = T - g e N
    width: float | None = None  # [m]: every gate's width, for buoys given by position only
    origin_from_gates: bool = False  # the mission frame's origin is the first gate
    start_from_gates: bool = False  # the start is on the lead-in, behind the first gate
    source: str = "file"  # where the gates come from: "file" (listed, a plan file) or
    #                       "autopilot" (its stored mission, downloaded by 'slalom run')
    laps: int = 1  # the list is sailed this many times
    # the items of a plan file or the autopilot's mission that are marks: their number as the
    # ground station shows it -> the side (+1 port, -1 starboard), and their clearance [m]
    marks: Mapping[int, int] = field(default_factory=dict)
    clearance: float | None = None
    # what 'slalom check' says of the list: each item's name where it came from ("gates[2]",
    # "course.plan item 5"), and the items of a plan file that are not buoys
    labels: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()
    # a plan file's items in its order, as 'slalom check' lists them: (depth: 1 inside a
    # complex item, the course item's index or None for an item that is no buoy, the text)
    listing: tuple[tuple[int, int | None, str], ...] = ()


@dataclass(frozen=True)
class SailingSpec:
    """How the boat sails where the path heads into the wind (``sailing:`` in the file). The
    guidance itself is :mod:`companion.core.tacking`."""

    no_go: float | None = None  # [rad] the no-go angle; None: no tacking (the paper's boat)
    corridor: float | None = None  # [m] the corridor's full width at the gates; None: half
    #                                each gate's width
    corridor_max: float = XTRACK_MAX  # [m] the corridor's widest half-width, on a long beat


@dataclass(frozen=True)
class GeoZone:
    """A fence zone by position (WGS84 degrees), laid in the mission frame once its origin is
    known (:func:`companion.mission.fence_file.mission_fence`): a polygon (``vertices``,
    (latitude, longitude) each) or a circle (``center`` and ``radius`` [m])."""

    inclusion: bool
    vertices: tuple[tuple[float, float], ...] = ()
    center: tuple[float, float] | None = None
    radius: float = 0.0
    label: str = ""


@dataclass(frozen=True)
class FenceSpec:
    """The mission's ``fence:`` section: its zones, listed in the mission frame (``local``) or
    by position (``geographic``, from the file, a ``.plan``'s ``geoFence`` or the autopilot),
    the margin to keep from their lines and the live rule's patience. ``source`` "autopilot":
    the board's stored fence, downloaded by 'slalom run' (added to ``geographic`` then)."""

    local: tuple[Zone, ...] = ()
    geographic: tuple[GeoZone, ...] = ()
    margin: float | None = None  # [m]; None: not given (the board's FENCE_MARGIN, else 2 m)
    hand_back_after: float = DEFAULT_HAND_BACK_AFTER_S  # [s]
    source: str = "file"  # "file" (listed), "plan" (a .plan's geoFence), "autopilot"
    file: str = ""  # the .plan of source "plan"
    downloaded: bool = False  # source "autopilot": its zones are in ``geographic`` now

    @property
    def margin_m(self) -> float:
        """[m] the margin given, else ArduPilot's FENCE_MARGIN default."""
        return DEFAULT_MARGIN_M if self.margin is None else self.margin

    @property
    def pending(self) -> bool:
        """The zones come later, from the autopilot (downloaded by 'slalom run')."""
        return self.source == "autopilot" and not self.downloaded


@dataclass(frozen=True)
class Mission:
    """A validated mission: the path's field, the gates, the wind, the boat, the law's settings."""
    name: str
    source: str
    path_kind: str
    field: VectorField  # None only while the gates are pending (see gates_pending)
    gates: tuple[Gate, ...]
    wind: Wind | None  # None only for the Dubins car
    boat: BoatSpec
    gains: ControlGains
    rate_hz: float
    start: Start
    end: EndSpec
    step: float  # physics step of the offline simulator [s]
    seed: int
    origin: Origin | None
    companion: CompanionSpec = dataclasses.field(default_factory=CompanionSpec)
    description: str = ""
    sailing: SailingSpec = dataclasses.field(default_factory=SailingSpec)
    course: CourseSpec | None = None  # set for a ``through_gates`` path
    # the course of gates and marks, laps and progress, for a ``through_gates`` path (its
    # ``field`` is ``field``, its ``judges`` are ``gates``); None for the paper's fields
    race: RaceCourse | None = None
    # the water's own motion (``current:``, the simulators only: on real water it is what it
    # is); None: still water
    current: Current | None = None
    # the geofence (``fence:``): None, no fence
    fence: FenceSpec | None = None

    @property
    def noun(self) -> str:
        """What a person calls the course's items: "gates", or "items" when some are marks."""
        return "gates" if self.race is None else self.race.noun

    @property
    def gates_pending(self) -> bool:
        """The gates come later, from the autopilot's stored mission: until
        :func:`companion.mission.course.with_buoys` lays them there are none, ``field`` is
        None and ``start`` a placeholder."""
        return self.course is not None and self.course.source == "autopilot" and not self.gates
