#!/usr/bin/env python3
"""The race-pace benchmark: how close to the pace bound the companion sails real courses.

Run: ``python scripts/bench_pace.py [--quick] [--course NAME] [--boat NAME] [--legs]``. Prints
figures, asserts nothing. ``--legs``: instead of the table, where each run's time goes, leg by
leg against the leg's bound, split by cause (irons, tacks, turns, gathering way, sailing off
the best-VMG angle, speed below the polar: see the comment above :func:`leg_losses`).

On the realistic and the ArduPilot-like boat (``boat: {model: ...}``, the model's own rudder
effectiveness and no-go angle), each course flown in 8 wind directions (every 45 deg from
north; ``--quick``: 4, every 90 deg), one boat per wind in one batch of the simulator:

* the shipped race courses ``windward-leeward``, ``loop``, ``figure-eight`` and the
  ``realistic-slalom``, in their own wind of 3 m/s;
* the 4.5 km course of issue 20: four 10 m gates (0, 0), (1500, 0), (1500, 1200), (0, 1500),
  in 4 m/s, with ``sailing: {corridor_max_m: 100}`` where the loader accepts that key ("n/a"
  is printed where it does not: the corridor is then the default).

Per course, boat and wind: the items passed; the time T from the first item to the last; the
pace bound (``companion.core.pace``: per leg between consecutive items, its straight length
over the best speed made good along it on the boat's steady best-trim polar); the pace
T / T_bound; the tacks (the bow crossing the wind's eye, in any mode) and the irons episodes
(entries into RECOVER), both up to the last item passed; the largest distance off the straight
legs (between consecutive items, outside 5 turn radii of either end, on legs longer than 10;
"-" where none is). Then a summary per course and boat (pace median / worst over the winds
where every item was passed) and over everything.
"""

from __future__ import annotations

import argparse
import itertools
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
import yaml  # noqa: E402

from companion.core.frames import DEFAULT_X1_BEARING_DEG, Wind  # noqa: E402
from companion.core.metrics import tacks  # noqa: E402
from companion.core.pace import pace_legs  # noqa: E402
from companion.core.polar import Polar  # noqa: E402
from companion.core.tacking import BEAT, FOLLOW, RECOVER, RETURN, RUN, tacking_for  # noqa: E402
from companion.mission import Mission, MissionError, parse_mission  # noqa: E402
from companion.sim.sailing import course_points, mission_pace_bound, mission_polar  # noqa: E402
from companion.sim.simulate import Trajectory, simulate, start_states  # noqa: E402

BOATS = ("realistic", "ardupilot")
SHIPPED = ("windward-leeward", "loop", "figure-eight", "realistic-slalom")
LONG = "long-4.5km"
LONG_YAML = """
name: long-4.5km
description: The 4.5 km course of issue 20, four 10 m gates.
path: {kind: through_gates}
gates:
  - {center: [0, 0], width_m: 10}
  - {center: [1500, 0], width_m: 10}
  - {center: [1500, 1200], width_m: 10}
  - {center: [0, 1500], width_m: 10}
wind: {speed_mps: 4, from_compass_deg: 0}
boat: {model: ardupilot}
controller: {rate_hz: 10}
end: {after_last_gate: true, linger_s: 5, duration_s: 9000}
"""
LONG_SAILING = {"corridor_max_m": 100}


@dataclass
class Row:
    """One boat's run in one wind."""

    wind_from: float  # [deg] compass
    passed: int
    items: int
    time: float  # [s] first item to last (NaN: not every item)
    bound: float  # [s]
    tacks: int
    irons: int
    off_leg: float  # [m] NaN: no leg long enough
    leg_tacks: list[int]  # tacks while each item was expected (0: the approach to the first)

    @property
    def pace(self) -> float:
        return self.time / self.bound if math.isfinite(self.time) else math.nan


def _mission(name: str, boat: str) -> tuple[Mission, str]:
    """The course for ``boat`` (its model's own rudder effectiveness and no-go angle), and a
    note on the corridor key."""
    text = LONG_YAML if name == LONG else (ROOT / "missions" / f"{name}.yaml").read_text()
    doc = yaml.safe_load(text)
    doc["boat"] = {"model": boat}
    doc.get("controller", {}).pop("rudder_effectiveness", None)
    note = ""
    if name == LONG:
        try:
            return parse_mission(yaml.safe_dump({**doc, "sailing": LONG_SAILING}), name), \
                "corridor_max_m: 100"
        except MissionError:
            note = "corridor_max_m: n/a (the loader does not take the key yet)"
    return parse_mission(yaml.safe_dump(doc), name), note


def _winds(mission: Mission, directions: int) -> tuple[np.ndarray, Wind]:
    assert mission.wind is not None
    bearing = mission.origin.x1_bearing_deg if mission.origin else DEFAULT_X1_BEARING_DEG
    dirs = np.arange(directions) * 360.0 / directions
    winds = [Wind.from_compass(float(mission.wind.speed), float(d), bearing) for d in dirs]
    return dirs, Wind(np.array([w.speed for w in winds]), np.array([w.toward for w in winds]))


def _off_legs(points: list[tuple[float, float]], x1: np.ndarray, x2: np.ndarray,
              expected: np.ndarray, radius: float) -> float:
    """The largest distance [m] off the straight legs (see the module docstring)."""
    worst = math.nan
    for i, ((a1, a2), (b1, b2)) in enumerate(itertools.pairwise(points)):
        length = math.hypot(b1 - a1, b2 - a2)
        if length <= 10.0 * radius:
            continue
        t1, t2 = (b1 - a1) / length, (b2 - a2) / length
        on = expected == i + 1
        along = (x1[on] - a1) * t1 + (x2[on] - a2) * t2
        across = np.abs(-(x1[on] - a1) * t2 + (x2[on] - a2) * t1)
        inside = (along >= 5.0 * radius) & (along <= length - 5.0 * radius)
        if inside.any():
            worst = float(np.nanmax([worst, float(across[inside].max())]))
    return worst


def fly(name: str, boat: str, directions: int) -> tuple[list[Row], str]:
    mission, note = _mission(name, boat)
    dirs, wind = _winds(mission, directions)
    bounds = [mission_pace_bound(mission, Wind(float(s), float(t)))
              for s, t in zip(wind.speed, wind.toward, strict=True)]
    starts = np.repeat(start_states(mission), directions, axis=0)
    traj = simulate(mission, starts, wind=wind)
    points = course_points(mission)
    race = traj.race
    radius = (race.min_turn_radius if race is not None
              else 2.0 / mission.gains.rudder_effectiveness)
    rows = []
    for b in range(directions):
        pt = traj.pass_time[b]
        passed = int(np.isfinite(pt).sum())
        done = passed == len(pt)
        t_end = float(np.nanmax(pt)) if passed else float(traj.t[-1])
        upto = traj.t <= t_end
        # a tack as everywhere else (records, sweep, plots): the bow through the eye, latched
        crossed = tacks(traj.state[upto, 2, b], float(wind.toward[b]))[1:]
        expected = traj.next_gate[upto, b]
        leg_tacks = [int((crossed & (expected[1:] == k)).sum()) for k in range(len(pt) + 1)]
        irons = 0
        if traj.mode is not None:
            mode = traj.mode[upto, b]
            irons = int(((mode[1:] == RECOVER) & (mode[:-1] != RECOVER)).sum())
        rows.append(Row(float(dirs[b]), passed, len(pt),
                        float(pt[-1] - pt[0]) if done else math.nan, float(bounds[b] or math.nan),
                        int(crossed.sum()), irons,
                        _off_legs(points, traj.state[upto, 0, b], traj.state[upto, 1, b],
                                  expected, radius), leg_tacks))
    return rows, note


# --legs: where each leg's time goes. Each sample's loss against the leg's bound is
# dt (1 - v cos(theta - leg) / G), G the best speed made good along the leg (the bound's); the
# sum over the leg is T - D / G, D the way made along it, and the rest of T - T_bound,
# (L - D) / G, is the "geometry" (the items passed off their centres, a mark at its
# clearance). Each sample's loss goes to one cause, in this order:
# irons: recovering (RECOVER);
# tack: the turn through the wind round each tack (the bow crossing the eye), the samples
#   about it turning faster than TURN_RATE or with the bow inside the beating angle less 5 deg;
# turn: turning faster than TURN_RATE otherwise (at the items, the law's turns);
# acc: sailing straight but gathering way (dv/dt > ACCELERATING), after a tack ("tack-acc")
#   or anything else ("acc");
# sailing straight and steady, split in two: angle, 1 - V(h) cos(theta - leg) / G, the polar's
#   speed at the heading's true wind angle h made good along the leg against the best (beating,
#   "ang-beat", following and returning, "ang-fol", or running at the best downwind angle,
#   "ang-run"), and slow, (V(h) - v) cos / G, the
#   speed below the polar's at that angle (the trim, or the rudder's drag).
TURN_RATE = math.radians(4.0)  # [rad/s]
ACCELERATING = 0.05  # [m/s^2]
CAUSES = ("irons", "tack", "tack-acc", "turn", "acc", "ang-beat", "ang-fol", "ang-run",
          "slow", "geometry")


@dataclass
class LegLoss:
    """One leg of one run: its time against its bound, and the excess by cause [s]."""

    leg: int  # from item leg - 1 to item leg (1-based: the first leg is 1)
    off_wind: float  # [deg] the leg's direction off the wind's eye
    kind: str  # "beat", "run" (two tacks or gybes are the bound's) or "reach"
    length: float  # [m]
    time: float  # [s]
    bound: float  # [s]
    causes: dict[str, float]
    tacks: int
    irons: int
    slow_ratio: float  # v / V(h) sailing straight and steady (1: at the polar's speed)


def _windows(seed: np.ndarray, wide: np.ndarray) -> np.ndarray:
    """The samples of the runs of ``wide`` (True) that contain a ``seed`` sample."""
    out = np.zeros_like(wide)
    edges = np.flatnonzero(np.diff(np.concatenate(([0], wide.astype(int), [0]))))
    for lo, hi in zip(edges[::2], edges[1::2], strict=True):
        if seed[lo:hi].any():
            out[lo:hi] = True
    return out


def leg_losses(traj: Trajectory, boat: int, wind: Wind, polar: Polar,
               points: list[tuple[float, float]], beat: float) -> list[LegLoss]:
    """The legs of run ``boat`` (every item passed) with their excess by cause (the comment
    above); ``beat``: the guidance's beating angle off the wind [rad]."""
    pt = traj.pass_time[boat]
    t, dt = traj.t, float(traj.t[1] - traj.t[0])
    theta, v = traj.state[:, 2, boat], traj.state[:, 3, boat]
    eye = float(wind.toward) + math.pi
    bow = np.angle(np.exp(1j * (theta - eye)))
    rate = np.gradient(np.unwrap(theta), dt)
    dvdt = np.gradient(v, dt)
    k = max(1, round(0.5 / dt))  # over half a second: the plant's steps are noisy
    dvdt = np.convolve(dvdt, np.ones(k) / k, mode="same")
    mode = traj.mode[:, boat] if traj.mode is not None else np.zeros_like(t)
    crossed = np.zeros_like(t, dtype=bool)
    crossed[1:] = tacks(theta, float(wind.toward))[1:]
    turning = np.abs(rate) > TURN_RATE
    tack = _windows(crossed, turning | (np.abs(bow) < beat - math.radians(5.0)))
    irons = mode == RECOVER
    tack &= ~irons
    turn = turning & ~tack & ~irons
    straight = ~(irons | tack | turn)
    acc = straight & (dvdt > ACCELERATING)
    steady = straight & ~acc
    # after a tack: the last event before the sample was a tack's
    event = np.where(tack, 1, np.where(turn | irons, 2, 0))
    idx = np.maximum.accumulate(np.where(event > 0, np.arange(len(t)), 0))
    after_tack = acc & (event[idx] == 1)
    v_polar = np.interp(np.abs(bow), polar.angles, polar.speeds)
    out = []
    for leg in pace_legs(points, float(wind.toward), polar)[: len(pt) - 1]:
        on = (t >= pt[leg.leg]) & (t < pt[leg.leg + 1])
        (a1, a2), (b1, b2) = points[leg.leg], points[leg.leg + 1]
        direction = math.atan2(b2 - a2, b1 - a1)
        c = np.cos(theta - direction)
        good = leg.made_good
        loss = dt * (1.0 - v * c / good)
        angle = dt * (1.0 - v_polar * c / good)
        slow = dt * (v_polar - v) * c / good
        beating = mode == BEAT
        fol = (mode == FOLLOW) | (mode == RETURN)
        causes = {
            "irons": float(loss[on & irons].sum()),
            "tack": float(loss[on & tack].sum()),
            "tack-acc": float(loss[on & after_tack].sum()),
            "turn": float(loss[on & turn].sum()),
            "acc": float(loss[on & acc & ~after_tack].sum()),
            "ang-beat": float(angle[on & steady & beating].sum()),
            "ang-fol": float(angle[on & steady & fol].sum()),
            "ang-run": float(angle[on & steady & (mode == RUN)].sum()),
            "slow": float(slow[on & steady].sum()),
        }
        time = float(pt[leg.leg + 1] - pt[leg.leg])
        causes["geometry"] = time - leg.time - sum(causes.values())
        kind = "reach" if leg.direct else ("beat" if abs(leg.heading) > abs(leg.off_wind)
                                           else "run")
        sv = on & steady & (v_polar > 0.1)
        mode_on = mode[on]
        out.append(LegLoss(
            leg.leg + 1, math.degrees(leg.off_wind), kind, leg.length, time, leg.time, causes,
            int(crossed[on].sum()),
            int(((mode_on[1:] == RECOVER) & (mode_on[:-1] != RECOVER)).sum()),
            float(np.sum(v[sv]) / np.sum(v_polar[sv])) if sv.any() else math.nan))
    return out


def print_legs(name: str, boat: str, directions: int) -> None:
    """``--legs``: the leg-by-leg breakdown of one course and boat in each wind, and the
    totals by cause."""
    mission, _ = _mission(name, boat)
    dirs, wind = _winds(mission, directions)
    starts = np.repeat(start_states(mission), directions, axis=0)
    traj = simulate(mission, starts, wind=wind)
    points = course_points(mission)
    polar = mission_polar(mission)
    params = tacking_for(mission)
    assert polar is not None and params is not None
    beat = params.close_hauled
    total = dict.fromkeys(CAUSES, 0.0)
    n_tacks, tack_s, t_all, b_all = 0, 0.0, 0.0, 0.0
    print(f"\n{name}, {boat} boat: each leg's time against its bound, the excess by cause [s]"
          f" (beating at {math.degrees(beat):.0f} deg; the polar's best "
          f"{math.degrees(polar.best_beat()[0]):.0f})")
    head = "".join(f"{c:>9s}" for c in CAUSES)
    for b in range(directions):
        if not np.isfinite(traj.pass_time[b]).all():
            print(f"  from {dirs[b]:.0f}: not every item passed")
            continue
        w = Wind(float(wind.speed[b]), float(wind.toward[b]))
        rows = leg_losses(traj, b, w, polar, points, beat)
        print(f"  from {dirs[b]:3.0f}  leg  off  kind   L [m]  T [s]  B [s] tacks irons  v/V"
              f"{head}")
        for r in rows:
            print(f"            {r.leg:3d} {r.off_wind:4.0f} {r.kind:5s} {r.length:6.0f} "
                  f"{r.time:6.0f} {r.bound:6.0f} {r.tacks:5d} {r.irons:5d} "
                  f"{_f(r.slow_ratio, '4.2f'):>4}"
                  + "".join(f"{r.causes[c]:9.1f}" for c in CAUSES))
            for c in CAUSES:
                total[c] += r.causes[c]
            n_tacks += r.tacks
            tack_s += r.causes["tack"] + r.causes["tack-acc"]
            t_all += r.time
            b_all += r.bound
    print(f"  all winds: T {t_all:.0f} s, bound {b_all:.0f} s, excess {t_all - b_all:.0f} s:")
    print("   " + "  ".join(f"{c} {total[c]:.0f}" for c in CAUSES))
    if n_tacks:
        print(f"   {n_tacks} tacks, {tack_s / n_tacks:.1f} s each (the turn and the way "
              "gathered after it)")


def _f(x: float, fmt: str) -> str:
    return format(x, fmt) if math.isfinite(x) else "-"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="4 wind directions instead of 8")
    ap.add_argument("--course", action="append", choices=(*SHIPPED, LONG),
                    help="only this course (repeatable)")
    ap.add_argument("--boat", action="append", choices=BOATS, help="only this boat")
    ap.add_argument("--legs", action="store_true",
                    help="where the time goes: each leg against its bound, by cause")
    args = ap.parse_args(argv)
    directions = 4 if args.quick else 8
    courses = args.course or [*SHIPPED, LONG]
    boats = args.boat or list(BOATS)
    if args.legs:
        for name in courses:
            for boat in boats:
                print_legs(name, boat, directions)
        return 0
    summary: list[tuple[str, str, list[Row]]] = []
    t0 = time.perf_counter()
    for name in courses:
        for boat in boats:
            t1 = time.perf_counter()
            rows, note = fly(name, boat, directions)
            summary.append((name, boat, rows))
            print(f"\n{name}, {boat} boat{', ' + note if note else ''} "
                  f"({time.perf_counter() - t1:.0f} s of wall time)")
            print("  from  items  time [s]  bound [s]  pace  tacks  irons  off-leg [m]")
            for r in rows:
                print(f"  {r.wind_from:4.0f}  {r.passed:2d}/{r.items:<2d} {_f(r.time, '9.0f')} "
                      f"{r.bound:10.0f} {_f(r.pace, '5.2f'):>5} {r.tacks:6d} {r.irons:6d} "
                      f"{_f(r.off_leg, '12.1f'):>12}")
            if name == LONG:
                r = rows[0]
                print(f"  from {r.wind_from:.0f} deg, tacks while each gate was expected "
                      f"(the approach first): {r.leg_tacks}")
    print("\nsummary (pace = time / bound over the winds with every item passed)")
    print("  course            boat       pace median  worst  tacks  irons  off-leg [m]  items")
    paces: list[float] = []
    all_items = True
    for name, boat, rows in summary:
        p = [r.pace for r in rows if math.isfinite(r.pace)]
        paces += p
        every = sum(r.passed == r.items for r in rows)
        all_items &= every == len(rows)
        off = max((r.off_leg for r in rows if math.isfinite(r.off_leg)), default=math.nan)
        print(f"  {name:17s} {boat:10s} {_f(float(np.median(p)) if p else math.nan, '11.2f'):>11}"
              f" {_f(max(p) if p else math.nan, '6.2f'):>6} {sum(r.tacks for r in rows):6d}"
              f" {sum(r.irons for r in rows):6d} {_f(off, '12.1f'):>12}"
              f"  {every}/{len(rows)} winds")
    if paces:
        print(f"  all: pace median {float(np.median(paces)):.2f}, worst {max(paces):.2f}; "
              f"every item passed in every wind: {'yes' if all_items else 'no'}")
    print(f"({time.perf_counter() - t0:.0f} s of wall time)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
