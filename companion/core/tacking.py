"""Sailing where the field cannot be followed: beating upwind in a corridor, getting out of irons.

The field law (:mod:`companion.core.law`) steers toward the field wherever it points. A real
sailboat makes no headway within its no-go angle zeta of the wind: asked to, it slows, stops
head to wind ("in irons") and may stay there. :func:`guided_step` wraps the law with a small
explicit state (:class:`TackState`, passed in and returned: no hidden globals, so a live loop
can carry it), written once for one boat (floats) and a numpy batch (arrays) through
:func:`companion.core.numeric.xp`, like the rest of the core.

Angles (mission frame, radians): the wind's eye ``eye = psi_w + pi`` is where the wind comes
from; ``alpha = sawtooth(phi - eye)`` is the field's direction phi off the wind, ``bow`` the
heading's. The tack ``q`` is the side of the eye the heading is on: +1 counter-clockwise of it,
-1 clockwise. ``zeta_b = zeta + margin`` is the close-hauled angle (a boat makes no speed right
at the edge of its no-go zone; ArduPilot pads its zone by the same 10 deg). ``e`` is the signed
distance to the path (+ to the left of the way along it, :func:`path_frame`), ``tau`` the way
along it, ``w`` the corridor's half-width there (:class:`Corridor`). Modes:

* ``FOLLOW``: the paper's law, untouched (the same omega_hat, rudder and sail as
  :func:`companion.core.law.control_step`). Goes to ``BEAT`` when the field asks for a heading
  inside the no-go zone (|alpha| < zeta), to ``RETURN`` when the boat is outside the corridor.
* ``BEAT``: close-hauled on tack q, heading ``eye + q zeta_b``. The tack is kept (hysteresis)
  until the boat is past the corridor's edge on the side the tack takes it to (|e| > w and the
  tack takes it further out), as in Jaulin and Le Bars' line following and ArduPilot Rover:
  the boat tacks at the corridor's edges. Near a gate (inside its funnel, below) it holds a
  tack whose course crosses the gate, and tacks on the layline: when the other tack's course,
  from where a tack begun now would end (``tack_lead`` further on), crosses the gate within
  the corridor's width there; once the gate's centre bears outside the padded zone it steers
  straight for it. Back to ``FOLLOW`` once the field is outside the padded zone,
  |alpha| >= zeta_b: the band zeta..zeta_b is the hysteresis.
* ``RETURN``: following, but outside the corridor (after a beat the boat may be metres off the
  path, and the paper's field pulls it back at only k = 0.1 1/s): head for the path at the
  ``intercept`` angle, tau - sign(e) intercept, until back inside half the corridor; beat if
  that heading is in the no-go zone.
* ``RECOVER`` (out of irons): entered from any mode when the speed collapses (v < v_stall)
  with the bow inside the padded zone (|bow| < zeta_b). Bear away on the tack toward the path
  to ``eye + q (zeta_b + bear_away)``, the sail let fly while the bow is in the no-go zone so
  that the boat makes sternway, the rudder reversed while it does
  (:func:`companion.core.law.rudder_angle`); resume (``FOLLOW``, which goes on at once to
  ``BEAT`` or ``RETURN`` as needed) once the bow is out of the padded zone and the speed back
  to v_resume, or ``recover_timeout`` after that in a wind too light for it.

Beating, returning and recovering, the turn-rate request is ``-turn_gain sawtooth(theta -
target)`` (eq. 13 without the anticipation term: the target is a constant; the gain puts the
helm hard over for a tack) through eq. 29, and the sheet is trimmed on the apparent wind,
``|awa| - sail_ideal`` (ArduPilot's auto trim; the controller knows the true wind and its own
velocity), let fly inside the no-go zone, where a sail cannot drive and a sheeted one only
heels the boat and stops it.

Dead downwind: following, the tack q takes the side of the heading only when the heading is
more than ``gybe_band`` from the wind's axis, so a run that wanders across dead downwind keeps
its tack (and the boom its side) instead of flipping every cycle; the field's heading itself is
untouched there (a run is not in the no-go zone).

The corridor (:class:`Corridor`): its half-width is ``corridor / 2`` at each gate (default a
quarter of the gate's width: the corridor is half as wide as the gate), opening by ``opening``
metres per metre before the gate up to ``widest`` (ArduPilot's SAIL_XTRACK_MAX, 10 m). A
corridor narrower than the gate over a whole upwind leg would have the boat tack every couple
of metres (a tack of the realistic boat costs about 6 s), so it narrows as the gate comes.

>>> from companion.core.fields import LineField
>>> from companion.core.law import BoatState, ControlGains
>>> line = LineField((0.0, 0.0), (100.0, 0.0))  # toward +x1, the wind from +x1: dead upwind
>>> st = BoatState(0.0, 0.0, math.radians(60.0), 1.0)
>>> wind = Wind(3.0, math.pi)
>>> ts = initial_tack_state(st, wind.toward)
>>> cmd, ts = guided_step(line, ControlGains(rudder_effectiveness=1.0), TackingParams(),
...                       st, wind, ts, Corridor.from_gates(()), 0, dt=0.1)
>>> int(ts.mode), int(ts.tack)  # beating, on the tack it was on
(1, 1)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike

from companion.core.fields import LineField, SineSlalomField, VectorField
from companion.core.frames import Wind, wrap_pi
from companion.core.gate_path import GatePathField
from companion.core.gates import Gate
from companion.core.law import (
    SAIL_MAX,
    BoatState,
    Command,
    ControlGains,
    rudder_angle,
    sail_opening,
    turn_rate_request,
)
from companion.core.numeric import xp

__all__ = [
    "BEAT",
    "FOLLOW",
    "MODES",
    "RECOVER",
    "RETURN",
    "Corridor",
    "TackState",
    "TackingParams",
    "corridor_for",
    "guided_step",
    "initial_tack_state",
    "path_frame",
    "sheet_trim",
    "tacking_for",
]

FOLLOW, BEAT, RECOVER, RETURN = 0, 1, 2, 3
MODES = {FOLLOW: "follow", BEAT: "beat", RECOVER: "recover", RETURN: "return"}


@dataclass(frozen=True)
class TackingParams:
    """The no-go-aware guidance's settings (angles in radians)."""

    no_go: float = math.radians(45.0)  # zeta: no heading closer than this to the wind
    margin: float = math.radians(10.0)  # close-hauled at zeta + margin (ArduPilot's no-go pad)
    gybe_band: float = math.radians(15.0)  # near the wind's axis the tack is kept
    intercept: float = math.radians(45.0)  # the angle to the path when returning to it
    turn_gain: float = 3.0  # [1/s]: omega_hat = -turn_gain sawtooth(theta - target)
    sail_ideal: float = math.radians(20.0)  # angle of attack of the apparent-wind trim
    stall_speed: float = 0.2  # [m/s]: slower with the bow in the padded zone: in irons
    resume_speed: float = 0.5  # [m/s]: out of irons once this fast with the bow out of it
    recover_timeout: float = 10.0  # [s] recovering: resume then even if still slow
    bear_away: float = math.radians(10.0)  # recovering: this beyond close-hauled
    tack_lead: float = 1.0  # [m] a tack ends about this far along the course it began on

    @property
    def close_hauled(self) -> float:
        """zeta_b = zeta + margin: the beating angle off the wind, and the padded zone."""
        return self.no_go + self.margin


@dataclass(frozen=True)
class TackState:
    """What the guidance carries from one cycle to the next (floats, or arrays of a batch)."""

    mode: ArrayLike  # FOLLOW, BEAT, RECOVER or RETURN
    tack: ArrayLike  # q: +1 heading counter-clockwise of the wind's eye, -1 clockwise
    timer: ArrayLike  # [s] since the mode began


def initial_tack_state(state: BoatState, wind_toward: ArrayLike) -> TackState:
    """FOLLOW, on the tack the heading is on (+1 when exactly head to wind or astern)."""
    m = xp(state.heading, wind_toward)
    bow = wrap_pi(state.heading - (wind_toward + math.pi))
    tack = m.where(bow < 0.0, m.like(bow, -1.0), m.like(bow, 1.0))
    zero = m.like(bow, 0.0)
    return TackState(mode=zero + FOLLOW, tack=tack, timer=zero)


def path_frame(field: VectorField, p1: ArrayLike, p2: ArrayLike) -> tuple:
    """(e, tau): the signed distance to the path [m], positive to the left of the direction of
    travel, and the direction of travel along the path there [rad].

    Sine: the vertical offset e(p) of eq. 21 scaled to the normal distance, the tangent at the
    same x1. Line: exact. A path through gates: exact, the field's own foot point (the one
    its ``value`` just found, so no second search). Any other field: the distance
    ``cross_track`` with its side from the distance's gradient (finite differences) and the
    tangent from the field's direction with the gradient's part removed.

    >>> f = SineSlalomField(5.0, 10.0, 0.1)
    >>> [round(float(c), 6) for c in path_frame(f, 0.0, 1.0)]  # above the path: to its left
    [0.894427, 0.463648]
    """
    m = xp(p1, p2)
    if isinstance(field, SineSlalomField):
        s = float(field.direction)
        slope = (field.amplitude / field.wavelength) * m.cos(p1 / field.wavelength)
        e = -s * field.error(p1, p2) / (1.0 + slope * slope) ** 0.5
        return e, m.arctan2(s * slope, m.like(slope, s))
    if isinstance(field, LineField):
        (a1, a2), (b1, b2) = field.start, field.end
        return field.offset(p1, p2), m.like(p1 + 0.0 * p2, math.atan2(b2 - a2, b1 - a1))
    if isinstance(field, GatePathField):
        _, _, t1, t2, _, e = field.foot(p1, p2)
        return e, m.arctan2(t2, t1)
    h = 0.05  # [m]
    d = field.cross_track(p1, p2)
    g1 = (field.cross_track(p1 + h, p2) - field.cross_track(p1 - h, p2)) / (2.0 * h)
    g2 = (field.cross_track(p1, p2 + h) - field.cross_track(p1, p2 - h)) / (2.0 * h)
    a, b = field.value(p1, p2)
    along = a * g1 + b * g2
    t1, t2 = a - along * g1, b - along * g2  # the field without its part toward the path
    off_path = d > 2.0 * h
    tau = m.where(off_path, m.arctan2(t2, t1), m.arctan2(b, a))
    left = -t2 * g1 + t1 * g2  # the gradient (away from the path) against the left normal
    return m.where(off_path & (left < 0.0), -d, d) * m.where(off_path, 1.0, 0.0), tau


@dataclass(frozen=True)
class GateView:
    """The corridor where a boat is, and the gate ahead of it (floats, or arrays)."""

    half_width: Any  # w [m]
    near: Any  # bool: inside the funnel of a gate ahead
    along: Any  # [m] to the gate's line, along the way through it (> 0 before it)
    across: Any  # [m] from the gate's centre along its left normal
    direction: Any  # [rad] the way through the gate
    inner: Any  # [m] the corridor's half-width at the gate
    half_gate: Any  # [m] the gate's half-width


@dataclass(frozen=True)
class Corridor:
    """The corridor's half-width around the path, narrower than each gate at the gate and
    opening toward the boat, and the gate ahead (see the module docstring).

    >>> from companion.core.gates import Gate
    >>> c = Corridor.from_gates((Gate((10.0, 0.0), 3.0, 0.0),))
    >>> [float(c.ahead(0, x, 0.0).half_width) for x in (10.0, 8.0, -40.0)]
    [0.75, 1.75, 10.0]
    >>> c.ahead(1, 0.0, 0.0).near  # no gate left
    False
    """

    centers: np.ndarray  # (gates, 2) [m]
    directions: np.ndarray  # (gates,) [rad]
    inner: np.ndarray  # (gates,) half-width at each gate [m]
    half_gates: np.ndarray  # (gates,) each gate's half-width [m]
    opening: float = 0.5  # [m of half-width per m before the gate]
    widest: float = 10.0  # [m], half-width far from the gates (and after the last one)

    @classmethod
    def from_gates(cls, gates: Sequence[Gate], width: float | None = None, *,
                   fraction: float = 0.5, opening: float = 0.5,
                   widest: float = 10.0) -> Corridor:
        """``width``: the corridor's full width at every gate [m]; default ``fraction`` of
        each gate's width."""
        inner = [0.5 * (width if width is not None else fraction * g.width) for g in gates]
        return cls(np.array([g.center for g in gates], dtype=float).reshape(-1, 2),
                   np.array([g.direction for g in gates], dtype=float),
                   np.array(inner, dtype=float), np.array([0.5 * g.width for g in gates]),
                   opening, widest)

    @cached_property
    def _floats(self) -> tuple[tuple[float, float, float, float, float], ...]:
        """(centre x1, centre x2, direction, inner, half gate) of each gate as Python floats:
        one boat's view reads them every cycle, and numpy scalars would turn everything
        computed from them into numpy arithmetic (several times slower)."""
        return tuple(zip(self.centers[:, 0].tolist(), self.centers[:, 1].tolist(),
                         self.directions.tolist(), self.inner.tolist(),
                         self.half_gates.tolist(), strict=True))

    def ahead(self, next_gate: ArrayLike, x1: ArrayLike, x2: ArrayLike) -> GateView:
        """The view from (x1, x2) of a boat whose next gate is ``next_gate`` (an index, or an
        array of them): a gate whose line the boat is already past is skipped."""
        n = len(self.inner)
        if not isinstance(x1, np.ndarray) and not isinstance(x2, np.ndarray):
            k = next_gate if type(next_gate) is int else int(np.asarray(next_gate).reshape(-1)[0])
            gates = self._floats
            while k < n:
                cx, cy, g, inner, half = gates[k]
                ux, uy = math.cos(g), math.sin(g)
                along = (cx - x1) * ux + (cy - x2) * uy
                if along >= 0.0:
                    across = -(x1 - cx) * uy + (x2 - cy) * ux
                    w = min(inner + self.opening * along, self.widest)
                    return GateView(w, w < self.widest, along, across, g, inner, half)
                k += 1
            return GateView(self.widest, False, 0.0, 0.0, 0.0, 0.0, 0.0)
        x1, x2 = np.broadcast_arrays(np.asarray(x1, dtype=float), np.asarray(x2, dtype=float))
        k = np.broadcast_to(np.asarray(next_gate, dtype=int), x1.shape).copy()
        for j in range(n):  # skip the gates already behind
            (cx, cy), g = self.centers[j], self.directions[j]
            behind = (cx - x1) * math.cos(g) + (cy - x2) * math.sin(g) < 0.0
            k = np.where((k == j) & behind, j + 1, k)
        has = k < n
        kk = np.minimum(k, max(n - 1, 0))
        if n == 0:
            zero = np.zeros_like(x1)
            return GateView(zero + self.widest, zero > 0.0, zero, zero, zero, zero, zero)
        c, g = self.centers[kk], self.directions[kk]
        ux, uy = np.cos(g), np.sin(g)
        along = (c[..., 0] - x1) * ux + (c[..., 1] - x2) * uy
        across = -(x1 - c[..., 0]) * uy + (x2 - c[..., 1]) * ux
        w = np.where(has, np.minimum(self.inner[kk] + self.opening * along, self.widest),
                     self.widest)
        return GateView(w, has & (w < self.widest), along, across, g, self.inner[kk],
                        self.half_gates[kk])


class _Sailing(Protocol):
    no_go: float | None  # [rad]
    corridor: float | None  # [m]


class _Sailed(Protocol):
    """What the guidance takes from a mission (:class:`companion.mission.Mission` is one)."""

    @property
    def sailing(self) -> _Sailing: ...
    @property
    def wind(self) -> Wind | None: ...
    @property
    def gates(self) -> Sequence[Gate]: ...


def tacking_for(mission: _Sailed) -> TackingParams | None:
    """The guidance settings of the mission's ``sailing`` section; None: the boat does not
    tack (no no-go angle, or no wind)."""
    if mission.sailing.no_go is None or mission.wind is None:
        return None
    return TackingParams(no_go=mission.sailing.no_go)


def corridor_for(mission: _Sailed) -> Corridor:
    """The corridor around the mission's path, narrowing to each of its gates."""
    return Corridor.from_gates(mission.gates, mission.sailing.corridor)


def _crossing(view: GateView, heading: Any, m: Any) -> tuple[Any, Any]:
    """(whether a course on ``heading`` goes forward through the gate's line, where it meets
    the line [m from the centre along the gate's left normal])."""
    rel = heading - view.direction
    c, s = m.cos(rel), m.sin(rel)
    forward = c > 0.1
    return forward, view.across + view.along * s / m.where(forward, c, 1.0)


def sheet_trim(params: TackingParams, heading: ArrayLike, speed: ArrayLike, wind: Wind) -> Any:
    """The sheet of the guided modes [rad]: on the apparent wind, ``|awa| - sail_ideal``
    (ArduPilot's auto trim), let fly (SAIL_MAX) with the bow inside the no-go zone."""
    m = xp(heading, speed)
    zero = 0.0 * (heading + speed)
    # the apparent wind (air over the boat, boat frame: a_w e^(i rel) - v)
    rel = wind.toward - heading
    awa = m.abs(m.arctan2(-wind.speed * m.sin(rel), speed - wind.speed * m.cos(rel)))
    trim = m.minimum(m.maximum(awa - params.sail_ideal, zero), zero + SAIL_MAX)
    bow = wrap_pi(heading - (wind.toward + math.pi))
    return m.where(m.abs(bow) < params.no_go, zero + SAIL_MAX, trim)


def guided_step(
    field: VectorField,
    gains: ControlGains,
    params: TackingParams,
    state: BoatState,
    wind: Wind,
    tack_state: TackState,
    corridor: Corridor,
    next_gate: ArrayLike,
    dt: float,
) -> tuple[Command, TackState]:
    """One cycle of the no-go-aware law: (command, the next tack state). ``next_gate``: the
    index of the gate each boat expects next (past the last: ``len(gates)``); ``dt``: the
    control period [s]. See the module docstring; in FOLLOW the command is
    :func:`companion.core.law.control_step`'s."""
    x1, x2, theta, v = state.x1, state.x2, state.heading, state.speed
    mode, q, timer = tack_state.mode, tack_state.tack, tack_state.timer
    m = xp(x1, x2, theta, v, mode, q)
    zeta, zb = params.no_go, params.close_hauled
    eye = wind.toward + math.pi
    a, b = field.value(x1, x2)
    alpha = wrap_pi(m.arctan2(b, a) - eye)  # the field off the wind
    bow = wrap_pi(theta - eye)  # the bow off the wind
    e, tau = path_frame(field, x1, x2)
    view = corridor.ahead(next_gate, x1, x2)
    w = view.half_width
    timer = timer + dt
    zero = 0.0 * timer

    # the tack toward the path: the one whose close-hauled course closes on it (on the path:
    # the side the bow is already on, the shorter turn)
    bow_side = m.where(bow < 0.0, -1.0, 1.0)
    closes_plus = m.sin(eye + zb - tau) * e < 0.0
    toward = m.where(e == 0.0, bow_side, m.where(closes_plus, 1.0, -1.0))

    # out of irons: resume once the bow is out of the padded zone and the speed is back
    in_zone = m.abs(bow) < zb
    done = ((mode == RECOVER) & (m.abs(bow) >= zb)
            & ((v >= params.resume_speed) | (timer >= params.recover_timeout)))
    mode = m.where(done, zero + FOLLOW, mode)
    timer = m.where(done, zero, timer)
    # into irons: the speed collapses with the bow in the padded zone
    stall = (mode != RECOVER) & (v < params.stall_speed) & in_zone
    mode = m.where(stall, zero + RECOVER, mode)
    q = m.where(stall, toward, q)
    timer = m.where(stall, zero, timer)
    # back inside half the corridor: follow the field again
    back = (mode == RETURN) & (m.abs(e) <= 0.5 * w)
    mode = m.where(back, zero + FOLLOW, mode)
    # follow <-> beat, with the band zeta..zeta_b between them
    enter = (mode == FOLLOW) & (m.abs(alpha) < zeta)
    leave = (mode == BEAT) & (m.abs(alpha) >= zb)
    mode = m.where(enter, zero + BEAT, m.where(leave, zero + FOLLOW, mode))
    timer = m.where(enter | leave, zero, timer)
    # following outside the corridor: back to the path at the intercept angle, or beat
    # back if that heading is in the no-go zone
    out = (mode == FOLLOW) & (m.abs(e) > w)
    mode = m.where(out, zero + RETURN, mode)
    timer = m.where(out, zero, timer)
    ret_heading = tau - m.where(e > 0.0, params.intercept, -params.intercept)
    blocked = (mode == RETURN) & (m.abs(wrap_pi(ret_heading - eye)) < zeta)
    mode = m.where(blocked, zero + BEAT, mode)
    # following or returning: the tack is the heading's side, kept near the wind's axis
    clear = m.abs(m.sin(bow)) > math.sin(params.gybe_band)
    q = m.where(((mode == FOLLOW) | (mode == RETURN)) & clear, bow_side, q)

    # beating: tack at the corridor's edges (only toward the path) and on a gate's layline
    beat = mode == BEAT
    lateral = m.sin(eye + q * zb - tau)  # the sign of the tack's de/dt
    outward = ((e > w) & (lateral > 0.0)) | ((e < -w) & (lateral < 0.0))
    fwd_q, at_q = _crossing(view, eye + q * zb, m)
    # the other tack's course from where a tack begun now would end: tack_lead further on
    ahead_1 = x1 + params.tack_lead * m.cos(eye + q * zb)
    ahead_2 = x2 + params.tack_lead * m.sin(eye + q * zb)
    view_o = corridor.ahead(next_gate, ahead_1, ahead_2)
    fwd_o, at_o = _crossing(view_o, eye - q * zb, m)
    fetches = view.near & fwd_q & (m.abs(at_q) <= view.half_gate)
    layline = view.near & fwd_o & (m.abs(at_o) <= view.inner)
    tack_now = beat & m.where(fetches, False, outward | layline)
    q = m.where(tack_now, -q, q)
    # ... and steer for the gate once its centre bears outside the padded zone
    bearing = m.arctan2(-view.across * m.cos(view.direction) + view.along
                        * m.sin(view.direction), view.along * m.cos(view.direction)
                        + view.across * m.sin(view.direction))
    to_gate = wrap_pi(bearing - eye)
    aim = beat & view.near & (m.abs(to_gate) >= zb) & (m.abs(to_gate) <= 0.5 * math.pi)
    q = m.where(aim, m.where(to_gate < 0.0, -1.0, 1.0), q)

    rec, ret = mode == RECOVER, mode == RETURN
    target = eye + q * m.where(rec, zb + params.bear_away + zero, zb + zero)
    target = m.where(ret, ret_heading, m.where(aim, bearing, target))
    guided = beat | rec | ret
    omega_hat = m.where(guided, -params.turn_gain * wrap_pi(theta - target),
                        turn_rate_request(field, state, gains.anticipation))
    rudder = rudder_angle(omega_hat, v, gains.rudder_effectiveness, gains.speed_floor)
    trim = sheet_trim(params, theta, v, wind)
    sail = m.where(guided, trim, sail_opening(theta, wind.toward, gains.sail_exponent))
    return (Command(omega_hat=omega_hat, rudder=rudder, sail=sail),
            TackState(mode=mode, tack=q, timer=timer))
