"""Sailing where the field cannot be followed: beating upwind in a corridor, getting out of irons.

The field law (:mod:`companion.core.law`) steers toward the field wherever it points. A real
sailboat makes no headway within its no-go angle zeta of the wind: asked to, it slows, stops
head to wind ("in irons") and may stay there. :func:`guided_step` wraps the law with a small
explicit state (:class:`TackState`, passed in and returned: no hidden globals, so a live loop
can carry it), written once for one boat (floats) and a numpy batch (arrays) through
:func:`companion.core.numeric.xp`, like the rest of the core.

It is a state machine of small pure transitions, applied in this order each cycle to what the
boat sees (:class:`Situation`, :func:`situation`): :func:`recover` (out of irons, into
irons), :func:`back_on_path`, :func:`follow_or_beat`, :func:`follow_or_run`,
:func:`return_to_path`, :func:`tack_decision` (:func:`following_tack`, :func:`beating_tack` or
:func:`running_tack`); then
:func:`target_heading` and :func:`helm` give the command. Each transition takes a tack state
and gives the next one; the order matters (a boat back on the path may beat at once).

Angles (mission frame, radians): the wind's eye ``eye = psi_w + pi`` is where the wind comes
from; ``alpha = sawtooth(phi - eye)`` is the field's direction phi off the wind, ``bow`` the
heading's. The tack ``q`` is the side of the eye the heading is on: +1 counter-clockwise of it,
-1 clockwise. ``zeta_b`` is the close-hauled angle, the beating angle: the boat's best VMG
angle from its polar where the mission's boat has one (``TackingParams.beat_angle``,
:func:`companion.core.tacking.tacking_for`), else ``zeta + margin`` (a boat makes no speed
right at the edge of its no-go zone; ArduPilot pads its zone by the same 10 deg). ``e`` is
the signed distance to the path (+ to the left of the way along it,
:func:`companion.core.corridor.path_frame`), ``tau`` the way along it, ``w`` the corridor's
half-width there (:class:`companion.core.corridor.Corridor`). Modes (:class:`Mode`):

* ``FOLLOW``: the paper's law, untouched (the same omega_hat and rudder as
  :func:`companion.core.law.control_step`, and its sail with the ``paper`` sail law), but a
  slow boat's turn of more than 135 deg whose
  short way goes through the wind is made the other way (:func:`turns_through_the_wind`).
  Goes to ``BEAT`` when the field asks for a heading inside the no-go zone (|alpha| < zeta)
  or the path is straight and heads just outside it (``TackingParams.straight_beat``), to
  ``RETURN`` when the boat is outside the corridor.
* ``BEAT``: close-hauled on tack q, heading ``eye + q zeta_b``. The tack is kept (hysteresis)
  until the boat is past the corridor's edge on the side the tack takes it to (|e| > w and the
  tack takes it further out), as in Jaulin and Le Bars' line following and ArduPilot Rover:
  the boat tacks at the corridor's edges. Near a gate (inside its funnel) it holds a tack
  whose course crosses the gate, and tacks on the layline: when the other tack's course,
  from where a tack begun now would end (``tack_lead`` further on), crosses the gate within
  the corridor's width there; once the gate's centre bears outside the padded zone it steers
  straight for it. A gate whose way lies so far off the wind that only one tack goes through
  its line: below that tack's layline (its course passes the gate to leeward, meeting the
  gate's line outside the corridor's half-width where the boat is) the boat tacks away and
  climbs, past the corridor's edge if need be, until the layline rule tacks it back.
  Back to ``FOLLOW`` once the field is outside the padded zone,
  |alpha| >= zeta_b: the band zeta..zeta_b is the hysteresis. Within twice the corridor's
  half-width of a path that itself heads into the padded zone, ``alpha`` is the path's own
  direction (Jaulin and Le Bars' "or the line itself is upwind", :func:`situation`): the
  field's pull toward the path does not end the beat, the corridor's edges do. On a long-beat
  corridor (``Corridor.long_beat``) the layline and fetch rules hold all the way up to the
  gate (``GateView.laid``), not only inside its funnel.
* ``RETURN``: following, but outside the corridor (after a beat the boat may be metres off the
  path, and the paper's field pulls it back at only k = 0.1 1/s): head for the path at the
  ``intercept`` angle, tau - sign(e) intercept, until back inside half the corridor; beat if
  that heading is in the no-go zone.
* ``RECOVER`` (out of irons): entered from any mode when the speed collapses (v < v_stall)
  with the bow inside the padded zone, or within ``bear_away`` beside it once stopped there
  ``recover_timeout`` in its mode (a sail sheeted by the paper's law stalls there and the
  keel holds the boat; the wait lets a recovery that timed out in too light a wind follow
  before it tries again). Bear away on the tack toward the path (beside the zone: on the
  bow's side; beating: on the tack it was making, so a tack that stopped half-way is
  finished, not undone to be tried again) to ``eye + q (zeta_b + bear_away)``, the sail let
  fly while the bow is in the no-go zone so that the boat makes sternway, the rudder
  reversed while it does (:func:`companion.core.law.rudder_angle`); resume (``FOLLOW``,
  which goes on at once to ``BEAT`` or ``RETURN`` as needed) once the bow is out of the
  padded zone and the speed back to v_resume, or ``recover_timeout`` after that in a wind
  too light for it. A boat stopped past the eye on the side it is tacking to (beating: its
  tack; returning: its heading's) is not in irons: it falls onto the new tack, astern with
  the rudder reversed, under its own mode's command.

Beating, returning and recovering, the turn-rate request is ``-turn_gain sawtooth(theta -
target)`` (eq. 13 without the anticipation term: the target is a constant; the gain puts the
helm hard over for a tack) through eq. 29, and the sheet is trimmed on the apparent wind,
``|awa| - ideal(|awa|)`` (ArduPilot's auto trim; the controller knows the true wind and its
own velocity; ``ControlGains.sail_ideal``), let fly with the bow within ``no_go - margin`` of
the wind's eye (:attr:`TackingParams.let_fly`), where a sail cannot drive and a sheeted one
only heels the boat and stops it (between that and the no-go angle a turning boat's sail
still drives: into a tack, and out of it from where a stopped boat's sail starts it). With
the ``apparent`` sail law (``ControlGains.sail_law``, the realistic and ArduPilot-like boats'
default) the sheet is trimmed so in FOLLOW too, but not let fly there (a turn through the
wind round a mark is the law's, gentle: let fly, the boat stops in it); with the ``paper``
law FOLLOW keeps the paper's sail.

* ``RUN`` (only with a running angle ``zeta_r = TackingParams.run_angle``: where the boat's
  polar makes more good downwind at an angle off dead downwind than dead downwind,
  :func:`companion.core.tacking.run_angle_for`; without one the mode never comes and nothing
  here changes): entered from FOLLOW inside the corridor when the path heads deeper than
  zeta_r + band off the eye (its way tau: a straight leg's is the bearing to the next item)
  and the field too. Sails ``eye + q zeta_r`` and gybes as a beat tacks: at the corridor's
  edges (past |e| > w with the gybe taking it further out) and, inside a gate's funnel, on
  its layline (the other gybe's course crosses the gate within the corridor) unless this
  gybe's course goes through the gate; near a gate whose centre bears less deep than zeta_r,
  straight for it. Back to FOLLOW once the path heads less deep than zeta_r, or the boat is
  beyond twice the corridor's half-width. Its sheet is the guided modes' (the apparent-wind
  trim; a run is far from the no-go zone).

Dead downwind: following, the tack q takes the side of the heading only when the heading is
more than ``gybe_band`` from the wind's axis, so a run that wanders across dead downwind keeps
its tack (and the boom its side) instead of flipping every cycle; the field's heading itself is
untouched there (a run is not in the no-go zone) unless the boat has a running angle (RUN).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum
from functools import cached_property
from typing import NamedTuple

from companion.core.corridor import Corridor, GateIndex, GateView, path_frame, path_straight
from companion.core.fields import VectorField
from companion.core.frames import Wind, wrap_pi
from companion.core.law import (
    APPARENT,
    SAIL_MAX,
    BoatState,
    Command,
    ControlGains,
    apparent_trim,
    apparent_wind_angle,
    rudder_angle,
    sail_opening,
    turn_rate_request,
)
from companion.core.numeric import Mask, Namespace, Num, xp

__all__ = [
    "BEAT",
    "FOLLOW",
    "LONG_TACK",
    "MODES",
    "RECOVER",
    "RETURN",
    "RUN",
    "SLOW_FOR_A_TACK",
    "Mode",
    "Situation",
    "TackState",
    "TackingParams",
    "aims_at_gate",
    "back_on_path",
    "beating_tack",
    "follow_or_beat",
    "follow_or_run",
    "following_tack",
    "guided_step",
    "helm",
    "holds_progress",
    "initial_tack_state",
    "recover",
    "return_to_path",
    "running_tack",
    "sheet_trim",
    "situation",
    "tack_decision",
    "tack_toward_path",
    "target_heading",
    "turns_through_the_wind",
]


LONG_TACK = math.radians(135.0)  # [rad] a longer turn through the wind is made the other way
SLOW_FOR_A_TACK = 1.0  # [m/s] ... by a boat slower than this (faster, it carries its way through)


class Mode(IntEnum):
    """The guidance's modes; their numbers are the records' and the simulator's ``mode``."""

    FOLLOW = 0  # the paper's law
    BEAT = 1  # close-hauled, tacking in the corridor
    RECOVER = 2  # out of irons
    RETURN = 3  # back to the path at the intercept angle
    RUN = 4  # down a run at the best running angle, gybing in the corridor


FOLLOW, BEAT, RECOVER, RETURN, RUN = Mode.FOLLOW, Mode.BEAT, Mode.RECOVER, Mode.RETURN, Mode.RUN
MODES: dict[int, str] = {mode: mode.name.lower() for mode in Mode}  # "follow", "beat", ...
# The modes' numbers as the tack state holds them, floats: one boat's cycle compares its mode
# a dozen times, and a float compares with a float about twice as fast as with an IntEnum.
_FOLLOW, _BEAT, _RECOVER, _RETURN, _RUN = (float(mode) for mode in Mode)


@dataclass(frozen=True)
class TackingParams:
    """The no-go-aware guidance's settings (angles in radians)."""

    no_go: float = math.radians(45.0)  # zeta: no heading closer than this to the wind
    margin: float = math.radians(10.0)  # close-hauled at zeta + margin (ArduPilot's no-go pad)
    # [rad] the beating angle off the wind: the polar's best VMG angle for the boat and the
    # wind speed (companion.core.tacking.tacking_for); None: zeta + margin. Never closer than
    # zeta + band, the hysteresis of FOLLOW <-> BEAT
    beat_angle: float | None = None
    band: float = math.radians(5.0)
    # [rad] the best running angle off the wind's eye (below pi): a run whose path heads
    # deeper than it is sailed at it on both gybes (RUN), where the boat's polar says that
    # makes more good downwind than dead downwind (companion.core.tacking.run_angle_for);
    # None: dead downwind is best, the field's heading is followed (no RUN)
    run_angle: float | None = None
    gybe_band: float = math.radians(15.0)  # near the wind's axis the tack is kept
    intercept: float = math.radians(45.0)  # the angle to the path when returning to it
    turn_gain: float = 3.0  # [1/s]: omega_hat = -turn_gain sawtooth(theta - target)
    stall_speed: float = 0.2  # [m/s]: slower with the bow near the padded zone: in irons
    resume_speed: float = 0.5  # [m/s]: out of irons once this fast with the bow out of it
    recover_timeout: float = 10.0  # [s] recovering: resume then even if still slow
    bear_away: float = math.radians(10.0)  # recovering: this beyond close-hauled
    tack_lead: float = 1.0  # [m] a tack ends about this far along the course it began on

    @cached_property  # read several times each cycle
    def close_hauled(self) -> float:
        """zeta_b: the beating angle off the wind, and the padded zone: ``beat_angle`` (not
        closer than zeta + band), or zeta + margin without one."""
        if self.beat_angle is None:
            return self.no_go + self.margin
        return max(self.beat_angle, self.no_go + self.band)

    @cached_property
    def straight_beat(self) -> float:
        """[rad] a straight path heading outside the no-go zone but closer than this to the
        wind is beaten, whatever the field's pull: half the band outside the zone, where the
        boat beats wider than that (its polar's best VMG angle, ``beat_angle``), else the
        no-go angle (no such band: the ArduPilot-like boat beats at 42 deg). A straight leg
        exactly at the no-go angle was followed along the zone's edge, the field 1e-15
        outside it: the realistic boat made 0.91 m/s there for 520 s, where beating at its
        58 deg makes good 1.84. Only straight: a curved path sweeps through the band as it
        turns, and beating there tacked it in and out (a figure-eight 9 % slower)."""
        edge = self.no_go + 0.5 * self.band
        return edge if self.beat_angle is not None and self.beat_angle > edge else self.no_go

    @property
    def let_fly(self) -> float:
        """[rad] the guided modes let the sheet fly with the bow closer than this to the
        wind's eye: ``no_go - margin``. A turning boat's sail still drives inside the no-go
        zone's edge: on the way into a tack until the apparent wind is too far forward, and
        on the way out from where a stopped boat's sheeted sail starts it (the realistic
        model about 40 deg off the true wind) rather than drifting astern until the bow is
        past the zone; closer to the wind it only heels and stops the boat, and a boat
        stopped head to wind must make sternway for its reversed rudder to turn it."""
        return self.no_go - self.margin


class TackState(NamedTuple):
    """What the guidance carries from one cycle to the next (floats, or arrays of a batch).

    Immutable; a NamedTuple rather than a frozen dataclass because each transition builds
    one, several per cycle, and a NamedTuple is built in half the time."""

    mode: Num  # a Mode's number (a float: FOLLOW, BEAT, RECOVER or RETURN)
    tack: Num  # q: +1 heading counter-clockwise of the wind's eye, -1 clockwise
    timer: Num  # [s] since the mode began


class Situation(NamedTuple):
    """What the boat sees this cycle, computed once (:func:`situation`) for the transitions.

    A NamedTuple, not a dataclass: one boat builds one every cycle of a 50 Hz loop."""

    m: Namespace  # the namespace of these values (:func:`companion.core.numeric.xp`)
    x1: Num  # [m]
    x2: Num  # [m]
    speed: Num  # v [m/s]
    eye: Num  # [rad] where the wind comes from
    alpha: Num  # [rad] the field's direction off the wind
    bow: Num  # [rad] the heading off the wind
    e: Num  # [m] the signed distance to the path, + to its left
    tau: Num  # [rad] the way along the path
    view: GateView  # the corridor here and the gate ahead
    zero: Num  # 0 in the batch's shape
    bow_side: Num  # +1 / -1: the side of the eye the bow is on
    return_heading: Num  # [rad] to the path at the intercept angle
    bearing: Num  # [rad] of the gate ahead's centre
    to_gate: Num  # [rad] that bearing off the wind
    gate_clear: Mask  # near a gate whose centre bears outside the padded zone, ahead of abeam
    straight: Mask  # the path straight where the boat is (a line, a straight leg)


def situation(field: VectorField, params: TackingParams, state: BoatState, wind: Wind,
              corridor: Corridor, next_gate: GateIndex, zero: Num) -> Situation:
    """The boat against the wind, the path and the gate ahead (``zero``: 0 in the shape of
    the tack state)."""
    x1, x2, theta, v = state.x1, state.x2, state.heading, state.speed
    m = xp(x1, x2, theta, v, zero)
    eye = wind.toward + math.pi
    a, b = field.value(x1, x2)
    bow = wrap_pi(theta - eye)
    e, tau = path_frame(field, x1, x2)
    view = corridor.ahead(next_gate, x1, x2)
    ret_heading = tau - m.where(e > 0.0, params.intercept, -params.intercept)
    # Jaulin and Le Bars' rule: inside the corridor, a path that itself heads into the padded
    # zone is beaten whatever the field's pull toward it says (a pull of atan(gain e) would
    # otherwise end the beat metres from the path and tack there, whatever the corridor); out
    # to twice the corridor's half-width, so that the beat's own rule tacks at the edge (and a
    # tack's overshoot past it stays a beat), not the field
    alpha = wrap_pi(m.arctan2(b, a) - eye)
    along_path = wrap_pi(tau - eye)
    on_beat = ((m.abs(e) < 2.0 * view.half_width) & (m.abs(along_path) < params.close_hauled)
               & (m.abs(along_path) < m.abs(alpha)))
    alpha = m.where(on_beat, along_path, alpha)
    cg, sg = view.cos_direction, view.sin_direction  # the gate's direction
    bearing = m.arctan2(-view.across * cg + view.along * sg, view.along * cg + view.across * sg)
    to_gate = wrap_pi(bearing - eye)
    gate_clear = (view.near & (m.abs(to_gate) >= params.close_hauled)
                  & (m.abs(to_gate) <= 0.5 * math.pi))
    return Situation(m, x1, x2, v, eye, alpha, bow, e, tau, view,
                     zero, m.where(bow < 0.0, -1.0, 1.0), ret_heading, bearing, to_gate,
                     gate_clear, path_straight(field, x1, x2))


def tack_toward_path(params: TackingParams, s: Situation) -> Num:
    """The tack toward the path: the one whose close-hauled course closes on it (near the
    path, within half the corridor, where either tack does: the side the bow is already on,
    the shorter turn; bearing away on the other side would tack a stopped boat through the
    wind)."""
    m = s.m
    closes_plus = m.sin(s.eye + params.close_hauled - s.tau) * s.e < 0.0
    near = m.abs(s.e) <= 0.5 * s.view.half_width
    return m.where(near, s.bow_side, m.where(closes_plus, 1.0, -1.0))


def recover(params: TackingParams, s: Situation, ts: TackState) -> TackState:
    """Out of irons: back to FOLLOW once the bow is out of the padded zone and the speed back
    to ``resume_speed`` (or ``recover_timeout`` after it began). Into irons, from any other
    mode: RECOVER when the speed collapses (< ``stall_speed``) with the bow inside the padded
    zone (or within ``bear_away`` beside it, ``recover_timeout`` in the mode), on the tack
    toward the path (:func:`tack_toward_path`; beside the zone the bow's side), or beating on
    the tack it had: stopped in a tack, it bears away onto the new one. Turned
    back instead, the next cycle's beat asks for the same tack again, and the boat stops in it
    again (the realistic boat did, for minutes, below a gate's layline)."""
    m, zero, zb = s.m, s.zero, params.close_hauled
    mode, q, timer = ts.mode, ts.tack, ts.timer
    done = ((mode == _RECOVER) & (m.abs(s.bow) >= zb)
            & ((s.speed >= params.resume_speed) | (timer >= params.recover_timeout)))
    mode = m.where(done, zero + _FOLLOW, mode)
    timer = m.where(done, zero, timer)
    in_zone = m.abs(s.bow) < zb
    # beside the zone, only once stopped there recover_timeout in the mode: a boat that just
    # timed out of a recovery in too light a wind follows for as long before trying again
    beside = ((m.abs(s.bow) >= zb) & (m.abs(s.bow) < zb + params.bear_away)
              & (timer >= params.recover_timeout))
    # stopped past the eye on the side it is tacking to (beating: its tack q; returning: its
    # heading's), the boat is not in irons but falling onto its new tack: the wind on its
    # let-fly sail pushes it astern and the rudder, reversed in sternway (eq. 29), turns the
    # bow on (the realistic boat loses its way in every tack from close-hauled, ends them so)
    bound = m.where(mode == _BEAT, q, m.where(
        mode == _RETURN, m.where(wrap_pi(s.return_heading - s.eye) < 0.0, -1.0, 1.0), 0.0))
    stall = ((mode != _RECOVER) & (s.speed < params.stall_speed)
             & ((in_zone & (bound * s.bow <= 0.0)) | beside))
    return TackState(m.where(stall, zero + _RECOVER, mode),
                     m.branch(stall & (mode != _BEAT),
                              lambda: m.where(in_zone, tack_toward_path(params, s), s.bow_side),
                              lambda: q),
                     m.where(stall, zero, timer))


def holds_progress(ts: TackState | None) -> Mask | None:
    """Where a course's foot point is held from going back along the path next cycle
    (:meth:`companion.core.gate_path.GatePathField.within`'s ``hold``): beating or
    recovering, the boat sails its own tacks off the path and its progress along the course
    does not go backwards. Beating across the inside of a loop (a wide turn whose way back
    heads upwind), the nearest point slid back to the loop's way out, the field pointed out
    of the no-go zone there, the boat followed it round the loop again, and round again (the
    3 m hairpin in winds from 225 to 255 deg, for 900 s). None without a tack state."""
    if ts is None:
        return None
    return (ts.mode == _BEAT) | (ts.mode == _RECOVER)


def back_on_path(s: Situation, ts: TackState) -> TackState:
    """Returning, back inside half the corridor: FOLLOW the field again (the timer runs on)."""
    m = s.m
    back = (ts.mode == _RETURN) & (m.abs(s.e) <= 0.5 * s.view.half_width)
    return TackState(m.where(back, s.zero + _FOLLOW, ts.mode), ts.tack, ts.timer)


def follow_or_beat(params: TackingParams, s: Situation, ts: TackState) -> TackState:
    """FOLLOW -> BEAT when the field points inside the no-go zone (|alpha| < zeta), or a
    straight path heads just outside it (:attr:`TackingParams.straight_beat`); BEAT ->
    FOLLOW once it points outside the padded zone (|alpha| >= zeta_b), the band between the
    hysteresis, and the path itself heads outside it too (its way tau, not only the field's
    pull toward it: beating at the best VMG angle, a few metres off the path the field points
    beyond it, and following there would tack by the law's gentle turn with the sheet let fly
    in the no-go zone, slowly, into irons on the ArduPilot-like boat; the beat's own tacks are
    at the corridor's edges and on the laylines, hard over and trimmed)."""
    m, zero, mode = s.m, s.zero, ts.mode
    way = m.abs(wrap_pi(s.tau - s.eye))
    enter = (mode == _FOLLOW) & ((m.abs(s.alpha) < params.no_go) | (
        s.straight & (way >= params.no_go) & (way < params.straight_beat)))
    leave = ((mode == _BEAT) & (m.abs(s.alpha) >= params.close_hauled)
             & (way >= params.close_hauled))
    return TackState(m.where(enter, zero + _BEAT, m.where(leave, zero + _FOLLOW, mode)), ts.tack,
                     m.where(enter | leave, zero, ts.timer))


def _runs_deep(params: TackingParams, s: Situation, extra: float) -> Mask:
    """Whether the path here heads deeper downwind than the running angle plus ``extra``
    [rad] (its way tau, off the wind's eye: a straight leg's is the bearing to the next
    item), the boat inside the corridor."""
    assert params.run_angle is not None
    m = s.m
    return ((m.abs(wrap_pi(s.tau - s.eye)) > params.run_angle + extra)
            & (m.abs(s.e) <= s.view.half_width))


def follow_or_run(params: TackingParams, s: Situation, ts: TackState) -> TackState:
    """FOLLOW -> RUN when the path heads deeper downwind than the running angle by more than
    ``band`` (and the field too: a boat pulled back to the path keeps following); RUN ->
    FOLLOW once it heads less deep than the running angle, or the boat is outside twice the
    corridor's half-width (a run that overshot its edge by that much is brought back by the
    field's law). Only with a running angle (``TackingParams.run_angle``): without one the
    state is returned as it is."""
    if params.run_angle is None:
        return ts
    m, zero, mode = s.m, s.zero, ts.mode
    enter = ((mode == _FOLLOW) & _runs_deep(params, s, params.band)
             & (m.abs(s.alpha) > params.run_angle))
    leave = (mode == _RUN) & ((m.abs(wrap_pi(s.tau - s.eye)) < params.run_angle)
                              | (m.abs(s.e) > 2.0 * s.view.half_width))
    return TackState(m.where(enter, zero + _RUN, m.where(leave, zero + _FOLLOW, mode)), ts.tack,
                     m.where(enter | leave, zero, ts.timer))


def return_to_path(params: TackingParams, s: Situation, ts: TackState) -> TackState:
    """Following outside the corridor (|e| > w): RETURN to the path at the intercept angle;
    returning on a heading inside the padded zone (a boat makes no speed at the no-go
    zone's edge): BEAT back instead."""
    m, zero = s.m, s.zero
    out = (ts.mode == _FOLLOW) & (m.abs(s.e) > s.view.half_width)
    mode = m.where(out, zero + _RETURN, ts.mode)
    blocked = ((mode == _RETURN)
               & (m.abs(wrap_pi(s.return_heading - s.eye)) < params.close_hauled))
    return TackState(m.where(blocked, zero + _BEAT, mode), ts.tack, m.where(out, zero, ts.timer))


def aims_at_gate(s: Situation, mode: Num) -> Mask:
    """Beating near a gate whose centre bears outside the padded zone (and ahead of abeam):
    steer straight for it."""
    return (mode == _BEAT) & s.gate_clear


def _crossing(view: GateView, heading: Num, m: Namespace) -> tuple[Mask, Num]:
    """(whether a course on ``heading`` goes forward through the gate's line, where it meets
    the line [m from the centre along the gate's left normal])."""
    rel = heading - view.direction
    c, s = m.cos(rel), m.sin(rel)
    forward = c > 0.1
    return forward, view.across + view.along * s / m.where(forward, c, 1.0)


def following_tack(params: TackingParams, s: Situation, ts: TackState) -> Num:
    """The tack following or returning: the side the bow is on, kept within ``gybe_band`` of
    the wind's axis (a run across dead downwind does not flip it every cycle)."""
    m = s.m
    clear = m.abs(m.sin(s.bow)) > math.sin(params.gybe_band)
    sailing = ((ts.mode == _FOLLOW) | (ts.mode == _RETURN)) & clear
    return m.where(sailing, s.bow_side, ts.tack)


def _from_tack_end(params: TackingParams, s: Situation, q: Num, corridor: Corridor,
                   next_gate: GateIndex) -> tuple[Mask, Num]:
    """The other tack's course from where a tack begun now on tack ``q`` would end
    (``tack_lead`` further on ``q``'s course): :func:`_crossing`'s (forward, where it meets
    the gate's line). Tack ``q``'s layline is where it meets it within the corridor."""
    m, eye, zb = s.m, s.eye, params.close_hauled
    end_1 = s.x1 + params.tack_lead * m.cos(eye + q * zb)
    end_2 = s.x2 + params.tack_lead * m.sin(eye + q * zb)
    return _crossing(corridor.ahead(next_gate, end_1, end_2), eye - q * zb, m)


def _ends_before_line(params: TackingParams, view: GateView, heading: Num,
                      m: Namespace) -> Mask:
    """Whether a tack begun now onto ``heading`` ends (``tack_lead`` on) before the gate's
    line: past it, the corridor's view from there is of the next gate, not this one."""
    return view.along - params.tack_lead * m.cos(heading - view.direction) > 0.0


def beating_tack(params: TackingParams, s: Situation, ts: TackState, corridor: Corridor,
                 next_gate: GateIndex) -> Num:
    """The tack beating: tack at the corridor's edges (only toward the path: past |e| > w
    with the tack taking the boat further out) and on a gate's layline (the other tack's
    course, from where a tack begun now would end, crosses the gate within the corridor
    there), but not while this tack's course fetches the gate; toward a gate that bears
    outside the padded zone (:func:`aims_at_gate`). A gate only one tack goes through, within
    45 deg of its way: below that tack's layline by more than the corridor's half-width
    here (so that, as the edge rule, the funnel times it), tack to climb; climbing, hold the
    tack (the corridor's edge too) until the layline. With the bow inside the no-go zone
    (mid-tack) the tack is kept whatever the rules say: a tack begun is carried through."""
    m, q, eye, zb, view, e = s.m, ts.tack, s.eye, params.close_hauled, s.view, s.e
    w = view.half_width
    lateral = m.sin(eye + q * zb - s.tau)  # the sign of the tack's de/dt
    outward = ((e > w) & (lateral > 0.0)) | ((e < -w) & (lateral < 0.0))
    fwd_q, at_q = _crossing(view, eye + q * zb, m)
    fwd_o, at_o = _from_tack_end(params, s, q, corridor, next_gate)
    fetches = view.laid & fwd_q & (m.abs(at_q) <= view.half_gate)
    layline = (view.laid & fwd_o & (m.abs(at_o) <= view.inner)
               & _ends_before_line(params, view, eye + q * zb, m))
    # A gate only one tack goes through (its way is off the wind's axis): that tack, below its
    # layline, passes the gate to leeward, and no other rule moves the boat up. Climb on the
    # other tack until the layline rule tacks back; the corridor's edge waits meanwhile.
    one_way_q = m.cos(eye - q * zb - view.direction) <= 0.1  # the other tack: not through
    one_way_o = m.where(fwd_q, False, True)  # this tack: not through
    # ... ahead within 45 deg of its way: a mark's line runs on beside the whole leg
    cone = view.near & (m.abs(view.across) <= view.along + view.half_gate)
    below_q = cone & fwd_q & one_way_q & (m.abs(at_q) > w) & (
        q * m.sin(s.bearing - eye - q * zb) < 0.0)
    # ... and not where the climbing tack's layline rule would tack straight back: from where
    # a tack begun now ends (tack_lead on), this course already meets the gate's line within
    # the corridor there (close to a gate crossed steeply the two tests overlap)
    _, at_back = _from_tack_end(params, s, -q, corridor, next_gate)
    below_q = (below_q & _ends_before_line(params, view, eye - q * zb, m)
               & (m.abs(at_back) > view.inner))
    climbing = cone & fwd_o & one_way_o & (m.abs(at_o) > view.inner) & (
        q * m.sin(s.bearing - eye + q * zb) > 0.0)
    tack = m.where(climbing, layline, outward | layline | below_q)
    q = m.where(m.where(fetches, False, tack), -q, q)
    chosen = m.where(aims_at_gate(s, ts.mode), m.where(s.to_gate < 0.0, -1.0, 1.0), q)
    # with the bow inside the no-go zone the boat is in a tack (or entering the beat there):
    # the tack it is on is kept. Turned back half-way, it loses what way it had left and
    # stops head to wind (on the 3 m hairpin from 90 deg the beat reversed a tack 14 deg
    # past the eye, 0.3 m before a gate, and the boat fell into irons beside it)
    return m.where(m.abs(s.bow) < params.no_go, ts.tack, chosen)


def _aims_downwind(params: TackingParams, s: Situation, mode: Num) -> Mask:
    """Running near a gate whose centre bears less deep than the running angle (and ahead of
    abeam): steer straight for it, as a beat does for one outside the padded zone."""
    assert params.run_angle is not None
    m = s.m
    return ((mode == _RUN) & s.view.near & (m.abs(s.to_gate) <= params.run_angle)
            & (m.cos(s.bearing - s.view.direction) > 0.0))


def running_tack(params: TackingParams, s: Situation, ts: TackState) -> Num:
    """The gybe running (``TackingParams.run_angle`` off the wind's eye on gybe q): gybe at
    the corridor's edges (past |e| > w with the gybe taking the boat further out, as a beat
    tacks) and, inside a gate's funnel, on its layline (the other gybe's course crosses the
    gate within the corridor there) unless this gybe's course goes through the gate; toward
    a gate that bears less deep than the running angle, its side."""
    assert params.run_angle is not None
    m, q, eye, ra, view, e = s.m, ts.tack, s.eye, params.run_angle, s.view, s.e
    w = view.half_width
    lateral = m.sin(eye + q * ra - s.tau)  # the sign of the gybe's de/dt
    outward = ((e > w) & (lateral > 0.0)) | ((e < -w) & (lateral < 0.0))
    fwd_q, at_q = _crossing(view, eye + q * ra, m)
    fwd_o, at_o = _crossing(view, eye - q * ra, m)
    fetches = view.near & fwd_q & (m.abs(at_q) <= view.half_gate)
    layline = view.near & fwd_o & (m.abs(at_o) <= view.inner)
    q = m.where(m.where(fetches, False, outward | layline), -q, q)
    return m.where(_aims_downwind(params, s, ts.mode), m.where(s.to_gate < 0.0, -1.0, 1.0), q)


def tack_decision(params: TackingParams, s: Situation, ts: TackState, corridor: Corridor,
                  next_gate: GateIndex) -> TackState:
    """The tack, once the mode is known: :func:`beating_tack` beating, :func:`running_tack`
    running, else :func:`following_tack` (which keeps a recovering boat's)."""
    m = s.m

    def otherwise() -> Num:
        if params.run_angle is None:
            return following_tack(params, s, ts)
        return m.branch(ts.mode == _RUN, lambda: running_tack(params, s, ts),
                        lambda: following_tack(params, s, ts))

    return TackState(ts.mode, m.branch(
        ts.mode == _BEAT, lambda: beating_tack(params, s, ts, corridor, next_gate),
        otherwise), ts.timer)


def target_heading(params: TackingParams, s: Situation, ts: TackState) -> Num:
    """The heading the guided modes steer for [rad]: close-hauled on the tack (beating),
    ``bear_away`` further off (recovering), the intercept (returning), the running angle on
    the gybe (running), the gate's centre (:func:`aims_at_gate`, and running toward a gate
    that bears less deep than the running angle)."""
    m, zero, zb = s.m, s.zero, params.close_hauled
    rec = ts.mode == _RECOVER
    target = s.eye + ts.tack * m.where(rec, zb + params.bear_away + zero, zb + zero)
    aim = aims_at_gate(s, ts.mode)
    if params.run_angle is not None:
        target = m.where(ts.mode == _RUN, s.eye + ts.tack * params.run_angle, target)
        aim = aim | _aims_downwind(params, s, ts.mode)
    return m.where(ts.mode == _RETURN, s.return_heading, m.where(aim, s.bearing, target))


def sheet_trim(params: TackingParams, gains: ControlGains, heading: Num, speed: Num,
               wind: Wind) -> Num:
    """The sheet [rad] of the guided modes: on the apparent wind, ``|awa| - ideal(|awa|)``
    (:func:`companion.core.law.apparent_trim`, ArduPilot's auto trim, ``gains.sail_ideal``),
    let fly (SAIL_MAX) with the bow within ``params.let_fly`` of the wind's eye (inside the
    no-go zone by the margin). With the ``apparent`` sail law
    FOLLOW trims so too, but is not let fly (:func:`helm`)."""
    return _trim(params, gains, xp(heading, speed), heading, speed, wind,
                 wrap_pi(heading - (wind.toward + math.pi)))


def _trim(params: TackingParams, gains: ControlGains, m: Namespace, heading: Num, speed: Num,
          wind: Wind, bow: Num) -> Num:
    """:func:`sheet_trim` with the bow off the wind already known (``bow``)."""
    zero = 0.0 * (heading + speed)
    trim = apparent_trim(apparent_wind_angle(heading, speed, wind.speed, wind.toward),
                         gains.sail_ideal)
    return m.where(m.abs(bow) < params.let_fly, zero + SAIL_MAX, trim)


def turns_through_the_wind(s: Situation, mode: Num) -> Mask:
    """Following, whether the field asks for a turn of more than :data:`LONG_TACK` whose short
    way goes through the wind's eye, from a reach on one side to a broad reach on the other: a
    boat turned that way stops head to wind (and, recovering, bears away on the wrong side to
    stop again). Such a turn is made the other way, away from the wind, as a sailor gybes round
    (:func:`helm`); a tack from close-hauled to close-hauled (about 110 deg) is the law's."""
    m = s.m
    err = wrap_pi(s.bow - s.alpha)  # theta - phi, the short way
    crosses_eye = (s.bow * s.alpha < 0.0) & (m.abs(s.bow) + m.abs(s.alpha) < math.pi)
    return ((mode == _FOLLOW) & crosses_eye & (m.abs(err) > LONG_TACK)
            & (s.speed < SLOW_FOR_A_TACK))


def helm(field: VectorField, gains: ControlGains, params: TackingParams, state: BoatState,
         wind: Wind, s: Situation, ts: TackState) -> Command:
    """The command: in FOLLOW the paper's law (:func:`companion.core.law.control_step`'s
    turn rate and sail), but a turn through the wind of more than a right angle is made the
    other way (:func:`turns_through_the_wind`: ``-turn_gain`` times the long way round); in the
    guided modes ``-turn_gain sawtooth(theta - target)``; the apparent-wind trim
    (:func:`sheet_trim`) in every mode with the ``apparent`` sail law, in all but the paper's
    law's FOLLOW with the ``paper`` one; the rudder by eq. 29 either way."""
    m, theta = s.m, state.heading
    mode = ts.mode
    away = turns_through_the_wind(s, mode)
    guided = (mode == _BEAT) | (mode == _RECOVER) | (mode == _RETURN) | (mode == _RUN)

    def the_law() -> Num:
        err = wrap_pi(s.bow - s.alpha)
        long_way = err - m.where(err > 0.0, 2.0 * math.pi, -2.0 * math.pi)
        return m.branch(away, lambda: -params.turn_gain * long_way,
                        lambda: turn_rate_request(field, state, gains.anticipation))

    omega_hat = m.branch(
        guided, lambda: -params.turn_gain * wrap_pi(theta - target_heading(params, s, ts)),
        the_law)
    guided = guided | away
    rudder = rudder_angle(omega_hat, s.speed, gains.rudder_effectiveness, gains.speed_floor)
    if gains.sail_law == APPARENT:  # trimmed to the apparent wind in every mode ...
        # ... let fly inside the no-go zone in the guided modes only: following, a turn
        # through the wind (round a mark) is the law's, gentle, and a sail let fly there
        # stops the boat in it (the ArduPilot-like boat did, six times a lap at a windward
        # mark); the model's table sheets in there only where the sail still drives
        sail = m.branch(guided, lambda: _trim(params, gains, m, theta, s.speed, wind, s.bow),
                        lambda: apparent_trim(apparent_wind_angle(theta, s.speed, wind.speed,
                                                                  wind.toward),
                                              gains.sail_ideal))
        return Command(omega_hat, rudder, sail)
    sail = m.branch(guided, lambda: _trim(params, gains, m, theta, s.speed, wind, s.bow),
                    lambda: sail_opening(theta, wind.toward, gains.sail_exponent))
    return Command(omega_hat=omega_hat, rudder=rudder, sail=sail)


def initial_tack_state(state: BoatState, wind_toward: Num) -> TackState:
    """FOLLOW, on the tack the heading is on (+1 when exactly head to wind or astern)."""
    m = xp(state.heading, wind_toward)
    bow = wrap_pi(state.heading - (wind_toward + math.pi))
    tack = m.where(bow < 0.0, m.like(bow, -1.0), m.like(bow, 1.0))
    zero = m.like(bow, 0.0)
    return TackState(mode=zero + _FOLLOW, tack=tack, timer=zero)


def guided_step(
    field: VectorField,
    gains: ControlGains,
    params: TackingParams,
    state: BoatState,
    wind: Wind,
    tack_state: TackState,
    corridor: Corridor,
    next_gate: GateIndex,
    dt: float,
) -> tuple[Command, TackState]:
    """One cycle of the no-go-aware law: (command, the next tack state). ``next_gate``: the
    index of the gate each boat expects next (past the last: ``len(gates)``); ``dt``: the
    control period [s]. See the module docstring; in FOLLOW the command is
    :func:`companion.core.law.control_step`'s."""
    ts = TackState(tack_state.mode, tack_state.tack, tack_state.timer + dt)
    s = situation(field, params, state, wind, corridor, next_gate, 0.0 * ts.timer)
    ts = recover(params, s, ts)
    ts = back_on_path(s, ts)
    ts = follow_or_beat(params, s, ts)
    ts = follow_or_run(params, s, ts)
    ts = return_to_path(params, s, ts)
    ts = tack_decision(params, s, ts, corridor, next_gate)
    return helm(field, gains, params, state, wind, s, ts), ts
