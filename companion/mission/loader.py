"""Mission files: YAML in, a validated frozen :class:`Mission` out.

Every problem is reported as one :class:`MissionError` line naming the file, the YAML line
where it is known, the key path (``gates[3].width_m``) and what is expected. Degrees appear
only here, at the edge: the Mission holds SI units and radians. The file format is described
in ``docs/missions.md``; the shipped missions under ``missions/`` are examples of it.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Callable, Mapping
from dataclasses import replace
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Any, Literal, cast, overload

import yaml

from companion.core.corridor import XTRACK_MAX
from companion.core.fence import Zone
from companion.core.fields import LineField, SineSlalomField, VanDerPolField, VectorField
from companion.core.frames import DEFAULT_X1_BEARING_DEG, Current, Wind
from companion.core.gate_path import DEFAULT_GAIN, GatePathField
from companion.core.gates import GATE_PLACES, Gate, sine_gates
from companion.core.law import APPARENT, PAPER, SAIL_LAWS, ControlGains
from companion.core.marks import SIDES, Mark
from companion.core.race import CourseItemError, GateSpec, RaceCourse
from companion.mission.course import (
    MAX_CLEARANCE_M,
    Buoy,
    CourseError,
    clearance_for,
    default_turn_radius,
    lay_course,
    origin_from_buoys,
    place_buoys,
    read_plan,
    start_behind,
)
from companion.mission.fence_file import (
    fence_refusal,
    mission_fence,
    read_plan_fence,
    routed_mission,
    zone_problem,
)
from companion.mission.model import (
    BoatSpec,
    Channel,
    CompanionSpec,
    CourseSpec,
    EndSpec,
    FenceSpec,
    GeoZone,
    Mission,
    Origin,
    SailingSpec,
    Start,
)
from companion.mission.plan_course import numbered, plan_course
from companion.mission.shipped import find_shipped

__all__ = ["BOAT_MODELS", "END_MODES", "SAILBOATS", "MissionError", "load_mission",
           "parse_mission", "placed"]

# Each boat model's parameters (see sitl/models.py, sitl/realistic.py); those a file leaves
# out keep the model's own defaults.
BOAT_MODELS: dict[str, tuple[str, ...]] = {
    "paper": ("rho1", "rho2", "rho3"),
    "dubins": ("speed",),
    "realistic": ("turn_rate_per_speed", "yaw_lag", "sail_gain", "keel_loss", "hull_drag",
                  "rudder_drag"),
    "ardupilot": ("turning_circle", "steering_angle_max_deg", "sail_area", "mass", "hull_drag"),
}
SAILBOATS = ("paper", "realistic", "ardupilot")
# The no-go angle a boat model gets when the mission's ``sailing`` section gives none: the
# models with a no-go zone tack by default; the paper's boat (eq. 20) points anywhere.
# The ArduPilot-like boat points higher (its polar makes 1.2 m/s at 30 deg off a 3 m/s wind,
# and its best VMG is at 42 deg, companion.core.tacking.BEAT_ANGLE_DEG): 35 deg.
NO_GO_DEFAULT_DEG: dict[str, float] = {"realistic": 45.0, "ardupilot": 35.0}
# The sail law and its ideal angle of attack when the ``controller`` section gives none. The
# realistic and ArduPilot-like boats trim to the apparent wind on a table over |AWA| (every
# 10 deg from 0 to 180): the angle of attack at which the model's own sail (ArduPilot's lift
# and drag tables, with the realistic boat's keel) drives hardest there, from
# companion.sim.sailing.ideal_attack_table (tested to agree). One angle would not do: 20 deg
# is right from close-hauled to a beam reach, but on a broad reach the sail drives by its
# drag too and wants 30-80 deg (20 deg loses 4-6 % of the speed at 150 deg off the wind).
# The paper's boat keeps the paper's law; its guided modes trim on 20 deg.
SAIL_IDEAL_DEFAULT_DEG: dict[str, tuple[float, ...]] = {
    "realistic": (0, 0, 0, 10, 20, 20, 20, 20, 20, 30, 30, 30, 35, 40, 50, 60, 80, 80, 90),
    "ardupilot": (0, 10, 20, 20, 20, 20, 20, 30, 30, 30, 30, 30, 60, 60, 80, 80, 80, 90, 90),
}
SAIL_IDEAL_DEG = 20.0  # the paper's boat's, and the guidance's before the table
END_MODES = ("HOLD", "MANUAL", "ACRO", "LOITER", "RTL", "SMART_RTL", "AUTO", "GUIDED")
RATE_RANGE_HZ = (10.0, 50.0)


class MissionError(ValueError):
    """One problem in a mission file, printable as one line."""

    def __init__(self, source: str, key: str, message: str, line: int | None = None):
        message = " ".join(message.split())  # one line, whatever the parser said
        self.source, self.key, self.message, self.line = source, key, message, line
        where = f"{source}:{line}" if line else source
        super().__init__(f"{where}: {key}: {message}" if key else f"{where}: {message}")


_REQUIRED = object()


class _Located:
    """A mapping of the document with its key path and the YAML line of each key."""

    def __init__(self, source: str, data: Any, path: str, lines: Mapping[str, int]):
        self.source, self.path, self.lines = source, path, lines
        if not isinstance(data, dict):
            raise self.error("", f"must be a mapping of keys, got {_kind(data)}")
        self.data: dict[str, Any] = data
        self.used: set[str] = set()

    def key_path(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def error(self, key: str, message: str) -> MissionError:
        path = self.key_path(key) if key else self.path
        line = self.lines.get(path, self.lines.get(self.path))  # a missing key: its section
        return MissionError(self.source, path, message, line)

    def has(self, key: str) -> bool:
        return key in self.data

    def _absent(self, key: str) -> bool:
        return key not in self.data or self.data[key] is None

    def raw(self, key: str, default: Any = _REQUIRED) -> Any:
        self.used.add(key)
        if self._absent(key):
            if default is _REQUIRED:
                typo = difflib.get_close_matches(key, [str(k) for k in self.data], n=1)
                if not typo:
                    raise self.error(key, "is required")
                err = self.error(key, f"is required (is '{typo[0]}' a typo for it?)")
                err.line = self.lines.get(self.key_path(typo[0]), err.line)
                raise MissionError(err.source, err.key, err.message, err.line)
            return default
        return self.data[key]

    def number(self, key: str, default: Any = _REQUIRED, *, low: float | None = None,
               high: float | None = None, positive: bool = False) -> float:
        if self._absent(key) and default is not _REQUIRED:
            self.used.add(key)
            return default
        value = self.raw(key)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.error(key, f"must be a number, got {_kind(value)}")
        value = float(value)
        if not math.isfinite(value):
            raise self.error(key, f"must be a finite number, got {value}")
        if positive and value <= 0.0:
            raise self.error(key, f"must be greater than 0, got {value:g}")
        if (low is not None and value < low) or (high is not None and value > high):
            raise self.error(key, f"must be between {low:g} and {high:g}, got {value:g}")
        return value

    def integer(self, key: str, default: Any = _REQUIRED, *, low: int = 0) -> int:
        value = self.raw(key, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f"must be a whole number, got {_kind(value)}")
        if value < low:
            raise self.error(key, f"must be at least {low}, got {value}")
        return value

    def boolean(self, key: str, default: Any = _REQUIRED) -> bool:
        value = self.raw(key, default)
        if not isinstance(value, bool):
            raise self.error(key, f"must be true or false, got {_kind(value)}")
        return value

    def choice(self, key: str, options: tuple[str, ...], default: Any = _REQUIRED) -> str:
        value = self.raw(key, default)
        if value not in options:
            raise self.error(key, f"must be one of {', '.join(options)}, got {value!r}")
        return value

    def text(self, key: str, default: Any = _REQUIRED) -> str:
        value = self.raw(key, default)
        if not isinstance(value, str):
            raise self.error(key, f"must be text, got {_kind(value)}")
        return value

    def point(self, key: str) -> tuple[float, float]:
        value = self.raw(key)
        ok = isinstance(value, list) and len(value) == 2
        if ok and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value):
            x1, x2 = float(value[0]), float(value[1])
            if math.isfinite(x1) and math.isfinite(x2):
                return x1, x2
        raise self.error(key, f"must be a point [x1_m, x2_m] of two finite numbers, got {value!r}")

    @overload
    def section(self, key: str, required: Literal[True] = True) -> _Located: ...
    @overload
    def section(self, key: str, required: bool) -> _Located | None: ...

    def section(self, key: str, required: bool = True) -> _Located | None:
        value = self.raw(key, _REQUIRED if required else None)
        return None if value is None else _Located(self.source, value, self.key_path(key),
                                                   self.lines)

    def items(self, key: str) -> list[_Located]:
        value = self.raw(key)
        return [_Located(self.source, v, f"{self.key_path(key)}[{i}]", self.lines)
                for i, v in enumerate(value)]

    def finish(self) -> None:
        """Reject keys nobody read: a typo must not be silently ignored."""
        for key in self.data:
            if key not in self.used:
                known = ", ".join(sorted(self.used)) or "none"
                raise self.error(str(key), f"unknown key (known here: {known})")


def _kind(value: Any) -> str:
    if value is None:
        return "nothing"
    if isinstance(value, bool):
        return f"a boolean ({str(value).lower()})"
    if isinstance(value, str):
        return f"text {value!r}"
    if isinstance(value, list):
        return "a list"
    if isinstance(value, dict):
        return "a mapping"
    return f"{type(value).__name__} {value!r}"


def _key_lines(node: yaml.Node, path: str, lines: dict[str, int]) -> None:
    """Map every key path of a composed YAML document to its 1-based line."""
    if isinstance(node, yaml.MappingNode):
        for key_node, value_node in node.value:
            sub = f"{path}.{key_node.value}" if path else str(key_node.value)
            lines.setdefault(sub, key_node.start_mark.line + 1)
            _key_lines(value_node, sub, lines)
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            sub = f"{path}[{i}]"
            lines.setdefault(sub, item.start_mark.line + 1)
            _key_lines(item, sub, lines)


def placed(mission: Mission, origin: Origin) -> Mission:
    """The mission laid at ``origin``. The path lives in the mission frame, so it moves with
    the frame; the file's wind is a compass direction (``from_compass_deg``), so it is
    re-expressed in the new frame. Gates still to come from the autopilot are laid in this
    frame, each at its own position."""
    old = mission.origin.x1_bearing_deg if mission.origin else DEFAULT_X1_BEARING_DEG
    wind = mission.wind
    if wind is not None:
        wind = Wind.from_compass(wind.speed, wind.from_compass_deg(old), origin.x1_bearing_deg)
    current = mission.current
    if current is not None:  # a compass direction too
        current = Current.from_compass(current.speed, current.toward_compass_deg(old),
                                       origin.x1_bearing_deg)
    course = mission.course
    if mission.gates_pending and course is not None:  # the buoys, once known, are laid in
        course = replace(course, origin_from_gates=False)  # this frame, where they are
    return replace(mission, origin=origin, wind=wind, course=course, current=current)


def load_mission(path: str | Path | Traversable,
                 rudder_effectiveness: float | None = None) -> Mission:
    """Read and validate a mission file, or the shipped mission of that name when no such
    file exists (``slalom missions`` lists them); raises :class:`MissionError`.
    ``rudder_effectiveness`` [rad/m], given, replaces the file's everywhere it is used (the
    course's default turn radius included), as ``--rudder-effectiveness`` does."""
    source = str(path)
    file: Path | Traversable = path if isinstance(path, Traversable) else Path(path)
    if isinstance(file, Path) and not file.exists() and (
            shipped := find_shipped(source)) is not None:
        file, source = shipped, str(shipped)
    try:
        text = file.read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        if Path(source).name == source:  # a bare name: it may have meant a shipped mission
            raise MissionError(source, "", "no such file, and no shipped mission of that name "
                                           "('slalom missions' lists them)") from None
        raise MissionError(source, "", f"cannot read the file ({exc.strerror})") from None
    except OSError as exc:
        raise MissionError(source, "", f"cannot read the file ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise MissionError(source, "", "is not UTF-8 text") from None
    return parse_mission(text, source, rudder_effectiveness)


def parse_mission(text: str, source: str = "<mission>",
                  rudder_effectiveness: float | None = None) -> Mission:
    """Validate a mission given as YAML text; raises :class:`MissionError`."""
    try:
        data = yaml.safe_load(text)
        node = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark else None
        raise MissionError(source, "", f"not valid YAML: {exc.problem}", line) from None
    except yaml.YAMLError as exc:
        raise MissionError(source, "", f"not valid YAML: {exc}") from None
    lines: dict[str, int] = {}
    if node is not None:
        _key_lines(node, "", lines)
    return _build(_Located(source, data, "", lines), rudder_effectiveness)


def _model_effectiveness(boat: BoatSpec) -> float:
    """[rad/m] the turn per metre sailed at full rudder of the mission's boat model, the
    controller's rudder effectiveness when the file gives none: the paper's rho2, the
    realistic boat's k_r, the ArduPilot-like boat's 2 / turning_circle (its defaults are the
    models' own, companion/sim: tested to agree)."""
    params = boat.params
    if boat.model == "realistic":
        return params.get("turn_rate_per_speed", 1.0)
    if boat.model == "ardupilot":
        return 2.0 / params.get("turning_circle", 1.8)
    return params.get("rho2", 0.2)


def _build(doc: _Located, rudder_effectiveness: float | None = None) -> Mission:
    name = doc.text("name", Path(doc.source).stem)
    description = doc.text("description", "")
    path = doc.section("path")
    kind, field_ = _path(path)
    through = _through_options(path) if kind == "through_gates" else None
    path.finish()

    boat_doc = doc.section("boat")
    boat = _boat(boat_doc)
    boat_doc.finish()
    origin = _origin(doc.section("origin", required=False))
    wind = _wind(doc.section("wind", required=boat.model in SAILBOATS), origin)
    current = _current(doc.section("current", required=False), origin)
    rate, gains = _controller(doc, boat, rudder_effectiveness)

    course, race = None, None
    if through is None:
        gates = _gates(doc, field_, kind)
    else:  # the path is laid through the gates: they come first, and may place the frame
        race, laid_origin, course = _course(doc, through, origin, gains)
        if race is None:  # from the autopilot's stored mission, laid once downloaded
            gates = ()
            course = replace(course, origin_from_gates=origin is None, source="autopilot")
        else:
            gates, field_ = race.judges, race.field
            course = replace(course, origin_from_gates=origin is None
                             and laid_origin is not None)  # geographic gates placed it
        origin = laid_origin
    start, course = _start(doc, course, field_)
    sailing = _sailing(doc.section("sailing", required=False), boat, gates,
                       course.width if course is not None else None)
    end = _end(doc.section("end"), bool(gates),
               course is not None and course.source == "autopilot")
    step, seed = _simulation(doc, rate)
    companion = _companion(doc.section("companion", required=False))
    fence_doc = doc.section("fence", required=False)
    fence = _fence(fence_doc)
    doc.finish()
    # the field is None only while the gates are pending (Mission.gates_pending)
    mission = Mission(name=name, source=doc.source, path_kind=kind,
                      field=cast(VectorField, field_), gates=gates,
                      wind=wind, boat=boat, gains=gains, rate_hz=rate, start=start, end=end,
                      step=step, seed=seed, origin=origin, companion=companion,
                      sailing=sailing, description=description, course=course, race=race,
                      current=current, fence=fence)
    if fence_doc is not None:
        _fence_fits(fence_doc, mission)
        mission = _routed(fence_doc, mission)
    return mission


def _routed(doc: _Located, mission: Mission) -> Mission:
    """The course with its legs routed round the fence's exclusion zones and their margin
    (:func:`companion.mission.fence_file.routed_mission`); as it is without any."""
    if mission.fence is None or mission.gates_pending:
        return mission
    try:
        return routed_mission(mission, mission_fence(mission))
    except CourseItemError as exc:
        raise doc.error("", f"the course routed round the fence: {exc.message}") from None


def _wind(doc: _Located | None, origin: Origin | None) -> Wind | None:
    """The ``wind`` section: the compass direction it comes from, in the mission frame."""
    if doc is None:
        return None
    bearing = origin.x1_bearing_deg if origin else DEFAULT_X1_BEARING_DEG
    speed = doc.number("speed_mps", positive=True)
    wind = Wind.from_compass(speed, doc.number("from_compass_deg", low=-360, high=360), bearing)
    doc.finish()
    return wind


def _current(doc: _Located | None, origin: Origin | None) -> Current | None:
    """The ``current`` section: the water's speed and the compass direction it sets TOWARD
    (a chart's set and drift), in the mission frame; a speed of 0 is still water."""
    if doc is None:
        return None
    bearing = origin.x1_bearing_deg if origin else DEFAULT_X1_BEARING_DEG
    speed = doc.number("speed_mps", low=0.0, high=10.0)
    current = Current.from_compass(speed, doc.number("toward_compass_deg", low=-360, high=360),
                                   bearing)
    doc.finish()
    return current


def _controller(doc: _Located, boat: BoatSpec, rudder_effectiveness: float | None
                ) -> tuple[float, ControlGains]:
    """The ``controller`` section: (the control rate [Hz], the law's gains); a rudder
    effectiveness given (the command line's) replaces the file's."""
    ctl = doc.section("controller", required=False) or _Located(doc.source, {}, "controller",
                                                                 doc.lines)
    rate = ctl.number("rate_hz", 10.0, low=RATE_RANGE_HZ[0], high=RATE_RANGE_HZ[1])
    effectiveness = ctl.number("rudder_effectiveness", _model_effectiveness(boat),
                               positive=True)
    table = SAIL_IDEAL_DEFAULT_DEG.get(boat.model)
    law = ctl.choice("sail_law", SAIL_LAWS, PAPER if table is None else APPARENT)
    if law == APPARENT and table is None:
        raise ctl.error("sail_law", f"apparent is for the {' and '.join(SAIL_IDEAL_DEFAULT_DEG)}"
                                    f" boats (they tack); the {boat.model} boat keeps the "
                                    "paper's law")
    gains = ControlGains(
        anticipation=ctl.boolean("anticipation", True),
        rudder_effectiveness=rudder_effectiveness or effectiveness,
        speed_floor=ctl.number("speed_floor_mps", 0.5, positive=True),
        sail_exponent=ctl.number("sail_exponent", 1.0, positive=True),
        sail_law=law,
        sail_ideal=_sail_ideal(ctl, table or (SAIL_IDEAL_DEG,)),
    )
    ctl.finish()
    return rate, gains


def _sail_ideal(ctl: _Located, default: tuple[float, ...]) -> tuple[float, ...]:
    """``controller.sail_ideal_deg``: one angle of attack [deg], or a list of them over |AWA|
    evenly from 0 to 180 deg (at least 2); radians."""
    key = "sail_ideal_deg"
    value = ctl.raw(key, None)
    if value is None:
        return tuple(math.radians(a) for a in default)
    angles = value if isinstance(value, list) else [value]
    what = ("an angle of attack in degrees from 0 to 90, or a list of them over the apparent "
            "wind angle from 0 to 180 deg (at least 2, evenly spaced)")
    if isinstance(value, list) and len(value) < 2:
        raise ctl.error(key, f"must be {what}, got a list of {len(value)}")
    for a in angles:
        if isinstance(a, bool) or not isinstance(a, int | float) or not 0.0 <= a <= 90.0:
            raise ctl.error(key, f"must be {what}, got {a!r}")
    return tuple(math.radians(float(a)) for a in angles)


def _start(doc: _Located, course: CourseSpec | None, field_: VectorField | None
           ) -> tuple[Start, CourseSpec | None]:
    """The ``start`` section (optional on a course through gates: then on the lead-in)."""
    st = doc.section("start", required=course is None)
    if st is None and course is not None and field_ is None:  # placed with the gates, later
        return Start(0.0, 0.0, 0.0, 0.0), replace(course, start_from_gates=True)
    if st is None and course is not None:  # on the lead-in, behind the first gate
        assert isinstance(field_, GatePathField)
        return start_behind(field_), replace(course, start_from_gates=True)
    assert st is not None
    start = Start(st.number("x1_m"), st.number("x2_m"), math.radians(st.number("heading_deg")),
                  st.number("speed_mps", 0.0, low=0.0, high=50.0))
    st.finish()
    return start, course


def _end(doc: _Located | None, gates: bool, pending: bool) -> EndSpec:
    """The ``end`` section (required)."""
    assert doc is not None
    after = doc.boolean("after_last_gate", gates or pending)
    if after and not gates and not pending:
        raise doc.error("after_last_gate", "needs gates, and this mission has none")
    duration = doc.number("duration_s", _REQUIRED if not after else 3600.0, positive=True)
    end = EndSpec(duration, after, doc.number("linger_s", 0.0, low=0.0, high=600.0))
    doc.finish()
    return end


def _simulation(doc: _Located, rate: float) -> tuple[float, int]:
    """The ``simulation`` section: (the physics step [s], the seed)."""
    sim = doc.section("simulation", required=False) or _Located(doc.source, {}, "simulation",
                                                                doc.lines)
    step = sim.number("step_s", min(0.05, 1.0 / rate), positive=True)
    if step > 1.0 / rate + 1e-12:
        raise sim.error("step_s", f"must not exceed the control period 1/rate_hz = {1 / rate:g} s")
    seed = sim.integer("seed", 0)
    sim.finish()
    return step, seed


def _companion(doc: _Located | None) -> CompanionSpec:
    if doc is None:
        return CompanionSpec()
    spec = CompanionSpec(
        gcs_sysid=doc.integer("gcs_sysid", 255, low=1),
        end_mode=doc.choice("end_mode", END_MODES, "HOLD"),
        stale_after=doc.number("stale_after_s", 1.0, positive=True),
        release_after=doc.number("release_after_s", 2.0, positive=True),
        rudder=_channel(doc.section("rudder", required=False)),
        sail=_channel(doc.section("sail", required=False)),
        deadzone_us=doc.integer("deadzone_us", 30, low=0),
        max_speed=doc.number("max_speed_mps", CompanionSpec.max_speed, positive=True),
        max_turn_rate=math.radians(doc.number("max_turn_rate_deg_s",
                                              math.degrees(CompanionSpec.max_turn_rate),
                                              positive=True)),
        health_grace=doc.number("health_grace_s", CompanionSpec.health_grace, low=0.0,
                                high=10.0),
    )
    if spec.gcs_sysid > 255:
        raise doc.error("gcs_sysid", f"must be a system id 1..255, got {spec.gcs_sysid}")
    if spec.rudder is not None and spec.sail is not None and \
            spec.rudder.number == spec.sail.number:
        raise doc.error("sail", f"channel {spec.sail.number} is the rudder's too: the rudder "
                                "and the sail need two channels")
    doc.finish()
    return spec


def _channel(doc: _Located | None) -> Channel | None:
    if doc is None:
        return None
    ch = Channel(number=doc.integer("channel", low=1),
                 min=doc.integer("min_us", 1000, low=800),
                 trim=doc.integer("trim_us", 1500, low=800),
                 max=doc.integer("max_us", 2000, low=800),
                 reversed=doc.boolean("reversed", False))
    if ch.number > 8:
        raise doc.error("channel", f"must be 1..8 (RC override channels), got {ch.number}")
    if not ch.min < ch.trim < ch.max or ch.max > 2200:
        raise doc.error("trim_us", f"needs min_us < trim_us < max_us <= 2200, got "
                                   f"{ch.min} < {ch.trim} < {ch.max}")
    doc.finish()
    return ch


def _path(doc: _Located) -> tuple[str, VectorField | None]:
    """The path's kind and field; a ``through_gates`` field is laid later, by :func:`_course`."""
    kind = doc.choice("kind", ("sine", "line", "van_der_pol", "through_gates"))
    if kind == "through_gates":
        return kind, None
    if kind == "sine":
        direction = doc.choice("direction", ("+x1", "-x1"), "+x1")
        return kind, SineSlalomField(
            amplitude=doc.number("amplitude_m", positive=True),
            wavelength=doc.number("wavelength_m", positive=True),
            gain=doc.number("gain", positive=True),
            direction=1 if direction == "+x1" else -1,
        )
    if kind == "line":
        start, end = doc.point("from"), doc.point("to")
        if math.dist(start, end) < 1e-6:
            raise doc.error("to", "must differ from 'from': a line needs two distinct points")
        return kind, LineField(start, end, doc.number("sliding_m", 0.0, low=0.0, high=100.0))
    return kind, VanDerPolField(mu=doc.number("mu", 0.01, positive=True))


def _through_options(doc: _Located) -> tuple[float, float | None, int]:
    """(gain, min_turn_radius_m or None for the default, laps) of a through_gates path."""
    return (doc.number("gain", DEFAULT_GAIN, positive=True),
            doc.number("min_turn_radius_m", None, positive=True),
            doc.integer("laps", 1, low=1))


def _course(doc: _Located, options: tuple[float, float | None, int],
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
                                 f"or autopilot, got {_kind(raw)}")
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


def _course_item(item: _Located, spec: CourseSpec, radius_key: str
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


def _side(item: _Located) -> int | None:
    """A mark's side (``round``), or None for a gate."""
    if not item.has("round"):
        item.raw("round", None)
        if item.has("clearance_m"):
            raise item.error("clearance_m", "needs round: port or starboard (a gate has no "
                                            "clearance; a mark is given by its round side)")
        return None
    return SIDES[item.choice("round", tuple(SIDES))]


def _clearance(doc: _Located, spec: CourseSpec, radius_key: str) -> float:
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


def _course_from_source(doc: _Located, section: _Located, spec: CourseSpec,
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


def _marks(section: _Located) -> dict[int, int]:
    """``marks: {ITEM: port | starboard, ...}``: which waypoints are marks, by number."""
    raw = section.raw("marks", None)
    if raw is None:
        return {}
    if not isinstance(raw, dict):
        raise section.error("marks", f"must be a mapping of item numbers to port or "
                                     f"starboard (marks: {{3: port}}), got {_kind(raw)}")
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


def _lay_buoys(doc: _Located, buoys: list[Buoy], origin: Origin | None, spec: CourseSpec,
               radius_key: str, keys: list[tuple[_Located, str]],
               label: Callable[[int], str], held: str = ""
               ) -> tuple[RaceCourse, Origin | None, CourseSpec]:
    """``held``: what the plan file the buoys come from holds, said with any refusal."""
    if not buoys:
        raise doc.error("gates", "a through_gates path needs at least 2 gates, got none")
    if origin is None:
        origin = origin_from_buoys([(b.latitude_deg, b.longitude_deg) for b in buoys])
    items = place_buoys(buoys, origin, spec.min_turn_radius)
    return _laid(doc, items, spec, radius_key, keys, label, held), origin, spec


def _laid(doc: _Located, items: list[GateSpec | Mark], spec: CourseSpec, radius_key: str,
          keys: list[tuple[_Located, str]], label: Callable[[int], str],
          held: str = "") -> RaceCourse:
    try:
        return lay_course(items, spec.min_turn_radius, spec.gain, label, radius_key, spec.laps)
    except CourseError as exc:
        raise _course_error(doc, keys, exc, held) from None


def _course_error(doc: _Located, keys: list[tuple[_Located, str]],
                  exc: CourseError, held: str = "") -> MissionError:
    message = f"{exc.message} ({held})" if held else exc.message
    if exc.index is None or not keys:
        return doc.error("gates", message)
    where, key = keys[exc.index]
    return where.error(key, message)


def _sailing(doc: _Located | None, boat: BoatSpec, gates: tuple[Gate, ...],
             width: float | None = None) -> SailingSpec:
    """The ``sailing`` section: the no-go angle and the corridor of the tacking guidance;
    ``width``: every gate's, for gates that come later (from the autopilot)."""
    default = NO_GO_DEFAULT_DEG.get(boat.model)
    if doc is None:
        return SailingSpec(no_go=None if default is None else math.radians(default))
    if boat.model not in SAILBOATS:
        raise doc.error("", f"needs a sailboat ({', '.join(SAILBOATS)}), "
                            f"and this mission's boat is {boat.model!r}")
    no_go = doc.number("no_go_deg", default)
    if no_go is not None and not 0.0 < no_go < 90.0:
        raise doc.error("no_go_deg", f"must be an angle off the wind strictly between 0 and "
                                     f"90 deg, got {no_go:g}")
    corridor = doc.number("corridor_m", None, positive=True)
    widths = [g.width for g in gates] or ([width] if width is not None else [])
    if corridor is not None and widths:
        narrowest = min(widths)
        if corridor >= narrowest:
            raise doc.error("corridor_m", f"must be narrower than the gates (the narrowest is "
                                          f"{narrowest:g} m wide), got {corridor:g}")
    if no_go is None and corridor is not None:
        raise doc.error("corridor_m", "needs no_go_deg: this boat model does not tack "
                                      "unless the mission gives its no-go angle")
    widest = doc.number("corridor_max_m", XTRACK_MAX)
    if widest < XTRACK_MAX:
        raise doc.error("corridor_max_m", f"must be at least ArduPilot's SAIL_XTRACK_MAX, "
                                          f"{XTRACK_MAX:g} m (the corridor's half-width far "
                                          f"from the gates), got {widest:g}")
    if no_go is None and widest != XTRACK_MAX:
        raise doc.error("corridor_max_m", "needs no_go_deg: this boat model does not tack "
                                          "unless the mission gives its no-go angle")
    doc.finish()
    return SailingSpec(no_go=None if no_go is None else math.radians(no_go), corridor=corridor,
                       corridor_max=widest)


def _boat(doc: _Located) -> BoatSpec:
    model = doc.choice("model", tuple(BOAT_MODELS))
    params = {k: doc.number(k, positive=True) for k in BOAT_MODELS[model] if doc.has(k)}
    for k in BOAT_MODELS[model]:
        doc.raw(k, None)  # known, even when absent
    return BoatSpec(model, params)


def _origin(doc: _Located | None) -> Origin | None:
    if doc is None:
        return None
    origin = Origin(doc.number("latitude_deg", low=-90.0, high=90.0),
                    doc.number("longitude_deg", low=-180.0, high=180.0),
                    doc.number("x1_bearing_deg", DEFAULT_X1_BEARING_DEG, low=-360.0, high=360.0))
    doc.finish()
    return origin


def _gates(doc: _Located, field_: VectorField | None, kind: str) -> tuple[Gate, ...]:
    if not doc.has("gates"):
        doc.raw("gates", None)
        return ()
    raw = doc.data["gates"]
    geographic = (isinstance(raw, dict) and "source" in raw) or (isinstance(raw, list) and any(
        isinstance(g, dict) and ("latitude_deg" in g or "longitude_deg" in g) for g in raw))
    if geographic:
        raise doc.error("gates", "gates by latitude/longitude, from a plan file or from "
                                 "the autopilot need path.kind: through_gates")
    if isinstance(raw, dict):
        spec = doc.section("gates")
        if not isinstance(field_, SineSlalomField):
            raise spec.error("place", "placing gates on the path needs a sine path; "
                                      "list them instead")
        gates = sine_gates(field_, spec.choice("place", GATE_PLACES),
                           spec.number("width_m", positive=True),
                           spec.integer("count", low=1),
                           spec.number("first_x1_m", 0.0))
        spec.finish()
        return gates
    if not isinstance(raw, list):
        raise doc.error("gates", f"must be a list of gates or a placement mapping, "
                                 f"got {_kind(raw)}")
    assert field_ is not None  # only a through_gates path has none yet
    listed: list[Gate] = []
    for item in doc.items("gates"):
        center = item.point("center")
        width = item.number("width_m", positive=True)
        a, b = (float(c) for c in field_.value(*center))
        direction = (math.radians(item.number("direction_deg")) if item.has("direction_deg")
                     else math.atan2(b, a))
        gap = float(field_.cross_track(*center))
        if gap > 0.5 * width:
            raise item.error("center", f"the gate does not cross the path: its centre is "
                                       f"{gap:.2f} m from it and its half-width {0.5 * width:g} m")
        item.finish()
        listed.append(Gate(center, width, direction))
    return tuple(listed)


def _fence(doc: _Located | None) -> FenceSpec | None:
    """The ``fence`` section: zones from a ``.plan``'s geoFence (``source: plan, file``), the
    autopilot's stored fence (``source: autopilot``, downloaded by 'slalom run'), and
    ``polygons`` and ``circles`` listed in the mission frame or by position; ``margin_m``
    (default ArduPilot's FENCE_MARGIN, 2 m) and ``hand_back_after_s`` (default 5 s)."""
    if doc is None:
        return None
    source = doc.choice("source", ("file", "plan", "autopilot"), "file")
    name = doc.text("file") if source == "plan" else doc.raw("file", None)
    if name is not None and source != "plan":
        raise doc.error("file", "needs source: plan (a .plan file's geoFence)")
    geographic: list[GeoZone] = []
    if source == "plan":
        try:
            geographic += read_plan_fence(Path(doc.source).parent / name)
        except CourseError as exc:
            raise doc.error("file", exc.message) from None
        for zone in geographic:
            if (problem := zone_problem(zone)) is not None:
                raise doc.error("file", f"{zone.label}: {problem}")
    local: list[Zone] = []
    for key in ("polygons", "circles"):
        raw = doc.raw(key, None)
        if raw is None:
            continue
        if not isinstance(raw, list):
            raise doc.error(key, f"must be a list of zones, got {_kind(raw)}")
        for item in doc.items(key):
            listed = _fence_polygon(item) if key == "polygons" else _fence_circle(item)
            if isinstance(listed, Zone):
                local.append(listed)
            else:
                geographic.append(listed)
            item.finish()
    if source == "file" and not local and not geographic:
        raise doc.error("", "needs zones: polygons or circles, or source: plan or autopilot")
    spec = FenceSpec(local=tuple(local), geographic=tuple(geographic),
                     margin=doc.number("margin_m", None, low=0.0, high=100.0),
                     hand_back_after=doc.number("hand_back_after_s", 5.0, positive=True),
                     source=source, file=name or "")
    doc.finish()
    return spec


def _fence_polygon(item: _Located) -> Zone | GeoZone:
    """One of ``fence.polygons``: ``inclusion`` and ``vertices_m`` ([x1, x2] pairs in the
    mission frame) or ``vertices_deg`` ([latitude, longitude] pairs, as a .plan lists them)."""
    inclusion = item.boolean("inclusion")
    if item.has("vertices_m") == item.has("vertices_deg"):
        raise item.error("vertices_m", "give the vertices either in the mission frame "
                                       "(vertices_m: [[x1, x2], ...]) or by position "
                                       "(vertices_deg: [[latitude, longitude], ...])")
    key = "vertices_m" if item.has("vertices_m") else "vertices_deg"
    raw = item.raw(key)
    if not isinstance(raw, list):
        raise item.error(key, f"must be a list of points, got {_kind(raw)}")
    holder = _Located(item.source, {str(i): v for i, v in enumerate(raw)}, item.key_path(key),
                      item.lines)
    points = [holder.point(str(i)) for i in range(len(raw))]
    label = item.path
    if key == "vertices_deg":
        for lat, lon in points:
            if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
                raise item.error(key, f"must be [latitude, longitude] in degrees, got "
                                      f"[{lat:g}, {lon:g}]")
        geo = GeoZone(inclusion, tuple(points), label=label)
        if (problem := zone_problem(geo)) is not None:
            raise item.error(key, problem)
        return geo
    zone = Zone.polygon(points, inclusion, label)
    if (problem := zone.problem()) is not None:
        raise item.error(key, problem)
    return zone


def _fence_circle(item: _Located) -> Zone | GeoZone:
    """One of ``fence.circles``: ``inclusion``, ``radius_m`` and ``center`` ([x1, x2] in the
    mission frame) or ``latitude_deg`` and ``longitude_deg``."""
    inclusion = item.boolean("inclusion")
    radius = item.number("radius_m", positive=True)
    if item.has("latitude_deg") or item.has("longitude_deg"):
        if item.has("center"):
            raise item.error("center", "a circle is given either in the mission frame (center) "
                                       "or by position (latitude_deg, longitude_deg), not both")
        center = (item.number("latitude_deg", low=-90.0, high=90.0),
                  item.number("longitude_deg", low=-180.0, high=180.0))
        return GeoZone(inclusion, center=center, radius=radius, label=item.path)
    return Zone.circle(item.point("center"), radius, inclusion, item.path)


def _fence_fits(doc: _Located, mission: Mission) -> None:
    """Refuse a course a fence it knows now refuses (a buoy inside an exclusion zone, outside
    an inclusion zone); zones by position need the mission's origin. A course or fence still
    to come from the autopilot is checked by 'slalom run' once downloaded."""
    spec = mission.fence
    if spec is None or mission.gates_pending:
        return
    if spec.geographic and mission.origin is None:
        raise doc.error("", f"{spec.geographic[0].label} is given by position, which needs the "
                            f"mission's origin: add origin: {{latitude_deg, longitude_deg}} "
                            f"or list the gates by position")
    refused = fence_refusal(mission, mission_fence(mission))
    if refused is not None:
        raise doc.error("", refused[1])
