"""The fence rule of the live loop and the simulator (issue 22, item 5): pure, one boat.

Sometimes the boat comes within the margin of a fence line it knows anyway: a wind shift
heads it there, it drifts in irons or makes sternway, a current sets it sideways. Each cycle,
before the course's guidance steers, :func:`guard_step` judges where the boat is:

* **within the margin** (clearance < ``fence.margin``), or **closing on the line** (the
  position :data:`LOOKAHEAD` seconds ahead along the bow lies past it): steer away
  (``"away"``) on :func:`away_heading`, the way the fence's line opens from the boat (the
  gradient of the clearance, :meth:`companion.core.fence.Fence.clearance`), or, when that
  heading is in the no-go zone, the close-hauled heading on the side nearer it;
* clear again (not closing, and ``CLEAR_BY`` beyond the margin: the hysteresis keeps the
  rule from flickering at the margin's edge): back to the course (``"course"``);
* within the margin ``fence.hand_back_after`` seconds on end, or within a quarter of the
  margin and still nearing the line, along the bow or by drift (:data:`DRIFT_M` closer than
  it was up to :data:`DRIFT_WINDOW` before) (the last resort: it never crosses a fence it
  knows while it steers): hand back (``"hand_back"``), as the other safety rules do.

Steering away is :func:`away_command`: the guidance's own helm for a constant target
(``-turn_gain sawtooth(theta - target)`` through eq. 29 of Le Gallic et al. 2018) and its
apparent-wind sheet trim; the paper's boat (no no-go zone) keeps the paper's sail law.
"""

from __future__ import annotations

import math
from typing import Literal, NamedTuple

from companion.core.fence import Fence, Zone
from companion.core.frames import Wind, wrap_pi
from companion.core.guidance import Mode, TackingParams, TackState, sheet_trim
from companion.core.law import BoatState, Command, ControlGains, rudder_angle, sail_opening

__all__ = ["CLEAR_BY", "LOOKAHEAD", "QUIET", "TACK_ROOM", "Change", "Guard", "Verdict",
           "away_command", "away_heading", "guard_step", "opening", "rule_step", "tack_off"]

LOOKAHEAD = 2.0  # [s] the position this far ahead along the bow past the line: closing on it
CLEAR_BY = 1.0  # [m] beyond the margin by this much (and not closing): clear again
# [m] beyond the margin: a beat closing on a fence line tacks this far from it, the room a
# tack takes (the boat carries on toward the line while it turns through the wind)
TACK_ROOM = 4.0
_H = 0.05  # [m] the step of the clearance's gradient (central differences)
# drift onto the line: the clearance this much less than when last measured, at most
# DRIFT_WINDOW before (a position's jitter from cycle to cycle is not drift)
DRIFT_M = 0.05  # [m]
DRIFT_WINDOW = 0.5  # [s]
_PADDLE = TackingParams(no_go=0.0, margin=0.0)  # the paper's boat: any heading, the helm gain


class Guard(NamedTuple):
    """What the rule carries from cycle to cycle: steering away or not, since when the
    boat has been within the margin [s, mission time; NaN: it is not], and a clearance [m]
    measured at ``measured`` [s, mission time] within :data:`DRIFT_WINDOW` before: drift
    onto the line, sideways or astern, that the bow's look-ahead cannot see."""

    away: bool = False
    since: float = math.nan
    clearance: float = math.inf
    measured: float = math.nan


QUIET = Guard()


class Verdict(NamedTuple):
    """One cycle's judgement: what to do, the guard to carry, the heading to steer away on
    [rad, mission frame; NaN unless away], the clearance [m] and the nearest zone."""

    action: Literal["course", "away", "hand_back"]
    guard: Guard
    target: float
    clearance: float
    zone: Zone | None


def opening(fence: Fence, x1: float, x2: float) -> float:
    """[rad] the direction in which the clearance grows fastest from (x1, x2): away from the
    nearest line, along its normal (the gradient of a distance, by central differences)."""
    g1 = float(fence.clearance(x1 + _H, x2)) - float(fence.clearance(x1 - _H, x2))
    g2 = float(fence.clearance(x1, x2 + _H)) - float(fence.clearance(x1, x2 - _H))
    return math.atan2(g2, g1)


def away_heading(fence: Fence, x1: float, x2: float, heading: float, wind_toward: float,
                 close_hauled: float | None) -> float:
    """[rad] the heading away from the fence: :func:`opening`, or, inside the padded no-go
    zone (``close_hauled`` off the wind's eye; None: the boat points anywhere), the
    close-hauled heading on its side of the eye (on the bow's side when it lies dead upwind).

    >>> from companion.core.fence import Zone
    >>> shore = Fence((Zone.polygon([(0, 0), (100, 0), (100, 60), (0, 60)], True),))
    >>> round(math.degrees(away_heading(shore, 50.0, 59.0, 0.0, 0.0, None)))  # south, off it
    -90
    >>> round(math.degrees(away_heading(shore, 50.0, 59.0, 0.0, math.pi / 2, math.pi / 3)))
    -30
    """
    away = opening(fence, x1, x2)
    if close_hauled is None:
        return away
    eye = wind_toward + math.pi
    off = float(wrap_pi(away - eye))
    if abs(off) >= close_hauled:
        return away
    side = math.copysign(1.0, off) if off != 0.0 else math.copysign(
        1.0, float(wrap_pi(heading - eye)) or 1.0)
    return float(wrap_pi(eye + side * close_hauled))


def guard_step(fence: Fence, state: BoatState, wind: Wind, close_hauled: float | None,
               guard: Guard, now: float) -> Verdict:
    """The rule for one cycle at mission time ``now`` (see the module docstring)."""
    x1, x2, theta, v = (float(state.x1), float(state.x2), float(state.heading),
                        float(state.speed))
    nearest = fence.nearest(x1, x2)
    if nearest is None:
        return Verdict("course", QUIET, math.nan, math.inf, None)
    zone, clearance = nearest
    reach = v * LOOKAHEAD
    ahead = float(fence.clearance(x1 + reach * math.cos(theta), x2 + reach * math.sin(theta)))
    closing = ahead < 0.0
    within = clearance < fence.margin
    since = (guard.since if not math.isnan(guard.since) else now) if within else math.nan
    drifting = math.isfinite(guard.clearance) and clearance < guard.clearance - DRIFT_M
    nearing = ahead < clearance or drifting
    ref = ((clearance, now) if math.isnan(guard.measured) or now - guard.measured >= DRIFT_WINDOW
           else (guard.clearance, guard.measured))
    if within and (now - since >= fence.hand_back_after
                   or (clearance < 0.25 * fence.margin and nearing)):
        return Verdict("hand_back", Guard(True, since, *ref), math.nan, clearance, zone)
    away = within or closing or (guard.away and clearance < fence.margin + CLEAR_BY)
    if not away:
        return Verdict("course", Guard(False, since, *ref), math.nan, clearance, zone)
    target = away_heading(fence, x1, x2, theta, wind.toward, close_hauled)
    return Verdict("away", Guard(True, since, *ref), target, clearance, zone)


Change = Literal["", "turned", "back", "hand_back"]


def rule_step(fence: Fence, params: TackingParams | None, state: BoatState, wind: Wind,
              guard: Guard, now: float) -> tuple[Verdict, Change]:
    """:func:`guard_step` for a boat of ``params`` (None: the paper's, which points
    anywhere), and what it changes that the rule says, the live loop's and the simulator's
    alike: ``"turned"`` (it turns away from a line now), ``"back"`` (clear again: back to
    the course), ``"hand_back"``, or ``""`` (nothing new: on the course, or still away)."""
    close_hauled = None if params is None else params.close_hauled
    verdict = guard_step(fence, state, wind, close_hauled, guard, now)
    if verdict.action == "hand_back":
        return verdict, "hand_back"
    if verdict.action == "course":
        return verdict, "back" if guard.away else ""
    return verdict, "" if guard.away else "turned"


def tack_off(fence: Fence, state: BoatState, wind: Wind, ts: TackState,
             close_hauled: float, run_angle: float | None = None) -> TackState:
    """The beating corridor clipped to the fence (issue 22, item 4): a boat beating on a tack
    whose course closes on a fence line tacks once it is within the margin and
    :data:`TACK_ROOM` of it, however wide its corridor (``corridor_max_m``) would let it go;
    the guidance (:func:`companion.core.guidance.guided_step`) then carries on from the new
    tack. A boat running at the best downwind angle (``run_angle`` off the eye, the mode
    RUN) gybes off the line the same way. Any other state is returned as it is."""
    mode = float(ts.mode)
    if mode == float(Mode.BEAT):
        angle = close_hauled
    elif mode == float(Mode.RUN) and run_angle is not None:
        angle = run_angle
    else:
        return ts
    if not fence:
        return ts
    x1, x2 = float(state.x1), float(state.x2)
    if float(fence.clearance(x1, x2)) >= fence.margin + TACK_ROOM:
        return ts
    course = wind.toward + math.pi + float(ts.tack) * angle
    if math.cos(course - opening(fence, x1, x2)) >= 0.0:
        return ts  # this tack opens from the line already
    return ts._replace(tack=-ts.tack)


def away_command(gains: ControlGains, params: TackingParams | None, state: BoatState,
                 wind: Wind, target: float) -> Command:
    """Steer for ``target`` [rad]: the guidance's helm for a constant target and its sheet
    trim (:func:`companion.core.guidance.helm` in its guided modes); the paper's boat, which
    has no no-go zone, keeps the paper's sail law."""
    helm = params or _PADDLE
    omega_hat = -helm.turn_gain * wrap_pi(float(state.heading) - target)
    rudder = rudder_angle(omega_hat, state.speed, gains.rudder_effectiveness, gains.speed_floor)
    sail = (sail_opening(state.heading, wind.toward, gains.sail_exponent) if params is None
            else sheet_trim(params, gains, state.heading, state.speed, wind))
    return Command(omega_hat=omega_hat, rudder=rudder, sail=sail)
