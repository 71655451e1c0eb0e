"""The sections of a mission file that stand alone: the boat, the origin, the wind and the
current, the controller, the path, the gates placed on a sine path, the start and the end, the
simulation, the companion's link settings and the sailing guidance.

Each reader takes its :class:`~companion.mission.document.Located` section and returns the
frozen value the :class:`~companion.mission.model.Mission` holds, in SI units and radians:
degrees are converted here, at the edge. A course laid through gates is read by
:mod:`companion.mission.course_section`, the fence by :mod:`companion.mission.fence_section`.
"""

from __future__ import annotations

import math
from dataclasses import replace

from companion.core.corridor import XTRACK_MAX
from companion.core.fields import LineField, SineSlalomField, VanDerPolField, VectorField
from companion.core.frames import DEFAULT_X1_BEARING_DEG, Current, Wind
from companion.core.gate_path import GatePathField
from companion.core.gates import GATE_PLACES, Gate, sine_gates
from companion.core.law import APPARENT, PAPER, SAIL_LAWS, ControlGains
from companion.mission.course import (
    RUDDER_EFFECTIVENESS_RANGE,
    start_behind,
)
from companion.mission.document import REQUIRED, Located, kind_of
from companion.mission.model import (
    BoatSpec,
    Channel,
    CompanionSpec,
    CourseSpec,
    EndSpec,
    Origin,
    SailingSpec,
    Start,
)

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


def boat(doc: Located) -> BoatSpec:
    """The ``boat`` section: the model and the parameters the file gives (the others keep the
    model's defaults). The caller finishes it."""
    model = doc.choice("model", tuple(BOAT_MODELS))
    params = {k: doc.number(k, positive=True) for k in BOAT_MODELS[model] if doc.has(k)}
    for k in BOAT_MODELS[model]:
        doc.raw(k, None)  # known, even when absent
    return BoatSpec(model, params)


def origin(doc: Located | None) -> Origin | None:
    """The ``origin`` section: the mission frame's origin and the compass bearing of its +x1."""
    if doc is None:
        return None
    origin = Origin(doc.number("latitude_deg", low=-90.0, high=90.0),
                    doc.number("longitude_deg", low=-180.0, high=180.0),
                    doc.number("x1_bearing_deg", DEFAULT_X1_BEARING_DEG, low=-360.0, high=360.0))
    doc.finish()
    return origin


def wind(doc: Located | None, origin: Origin | None) -> Wind | None:
    """The ``wind`` section: the compass direction it comes from, in the mission frame."""
    if doc is None:
        return None
    bearing = origin.x1_bearing_deg if origin else DEFAULT_X1_BEARING_DEG
    speed = doc.number("speed_mps", positive=True)
    wind = Wind.from_compass(speed, doc.number("from_compass_deg", low=-360, high=360), bearing)
    doc.finish()
    return wind


def current(doc: Located | None, origin: Origin | None) -> Current | None:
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


def controller(doc: Located, boat: BoatSpec, rudder_effectiveness: float | None
                ) -> tuple[float, ControlGains]:
    """The ``controller`` section: (the control rate [Hz], the law's gains); a rudder
    effectiveness given (the command line's) replaces the file's."""
    ctl = doc.section("controller", required=False) or Located(doc.source, {}, "controller",
                                                                 doc.lines)
    rate = ctl.number("rate_hz", 10.0, low=RATE_RANGE_HZ[0], high=RATE_RANGE_HZ[1])
    effectiveness = ctl.number("rudder_effectiveness", _model_effectiveness(boat),
                               low=RUDDER_EFFECTIVENESS_RANGE[0],
                               high=RUDDER_EFFECTIVENESS_RANGE[1])
    low, high = RUDDER_EFFECTIVENESS_RANGE
    if not low <= effectiveness <= high:  # (not given: the boat model's own, unchecked)
        raise ctl.error("rudder_effectiveness",
                        f"the {boat.model} boat's own from its parameters is "
                        f"{effectiveness:g} rad/m; give one between {low:g} and {high:g}, "
                        "or boat parameters of a real boat")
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


def _sail_ideal(ctl: Located, default: tuple[float, ...]) -> tuple[float, ...]:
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


def path(doc: Located) -> tuple[str, VectorField | None]:
    """The path's kind and field; a ``through_gates`` field is laid later, by
    :func:`companion.mission.course_section.course`."""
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


def gates(doc: Located, field_: VectorField | None, kind: str) -> tuple[Gate, ...]:
    """The gates of a sine, line or Van der Pol path: listed on it (``center``, ``width_m``,
    ``direction_deg`` or the field's own direction there), or placed on a sine path
    (``place``, ``count``); none without a ``gates`` key."""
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
                                 f"got {kind_of(raw)}")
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


def start(doc: Located, course: CourseSpec | None, field_: VectorField | None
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


def end(doc: Located | None, gates: bool, pending: bool) -> EndSpec:
    """The ``end`` section (required)."""
    assert doc is not None
    after = doc.boolean("after_last_gate", gates or pending)
    if after and not gates and not pending:
        raise doc.error("after_last_gate", "needs gates, and this mission has none")
    duration = doc.number("duration_s", REQUIRED if not after else 3600.0, positive=True)
    end = EndSpec(duration, after, doc.number("linger_s", 0.0, low=0.0, high=600.0))
    doc.finish()
    return end


def simulation(doc: Located, rate: float) -> tuple[float, int]:
    """The ``simulation`` section: (the physics step [s], the seed)."""
    sim = doc.section("simulation", required=False) or Located(doc.source, {}, "simulation",
                                                                doc.lines)
    step = sim.number("step_s", min(0.05, 1.0 / rate), positive=True)
    if step > 1.0 / rate + 1e-12:
        raise sim.error("step_s", f"must not exceed the control period 1/rate_hz = {1 / rate:g} s")
    seed = sim.integer("seed", 0)
    sim.finish()
    return step, seed


def companion(doc: Located | None) -> CompanionSpec:
    """The ``companion`` section: the link's settings on a board (its GCS system id, the mode
    it ends in, the staleness and release times, the RC channels, the plausibility limits)."""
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


def _channel(doc: Located | None) -> Channel | None:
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


def sailing(doc: Located | None, boat: BoatSpec, gates: tuple[Gate, ...],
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
