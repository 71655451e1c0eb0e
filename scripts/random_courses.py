#!/usr/bin/env python3
"""Random courses of local gates laid (and, with ``--sail``, sailed): how many are laid along
the chords, how many turned at on the bisectors, how many refused (issue 20, item 5: a
course is refused only when it cannot be sailed at all).

Each course: 3-8 gates 2 m wide, each 2.5-15 m from the last in a random direction, a turn
radius of 1.5, 2, 3, 4 or 6 m, from ``random.Random(seed)``: the same courses every run.

Run: ``python scripts/random_courses.py [--count N] [--seed S] [--sail] [--list]``. Prints
the counts, the refusals (one line each), the wide turns, the paths' total length and a
digest of the laid paths (to tell two versions of the code apart); with ``--sail``, each
course laid with a wide turn is sailed by the realistic boat in winds from 0, 120 and 240
deg (3 m/s): the runs that passed every gate, and their time. Asserts nothing.
"""

from __future__ import annotations

import argparse
import hashlib
import math
import random
import sys
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from companion.core.race import CourseItemError, GateSpec, lay_race  # noqa: E402
from companion.mission.loader import parse_mission  # noqa: E402
from companion.sim.simulate import simulate  # noqa: E402

RADII = (1.5, 2.0, 3.0, 4.0, 6.0)  # [m]
WINDS = (0.0, 120.0, 240.0)  # [compass deg, from]


def courses(count: int, seed: int) -> list[tuple[list[tuple[float, float]], float]]:
    """``count`` courses: (the gates' centres [m], the turn radius [m])."""
    rng = random.Random(seed)
    out = []
    for _ in range(count):
        n = rng.randint(3, 8)
        points = [(0.0, 0.0)]
        for _ in range(n - 1):
            way, gap = rng.uniform(-math.pi, math.pi), rng.uniform(2.5, 15.0)
            points.append((points[-1][0] + gap * math.cos(way),
                           points[-1][1] + gap * math.sin(way)))
        out.append((points, rng.choice(RADII)))
    return out


def sailed(points: list[tuple[float, float]], radius: float, wind: float
           ) -> tuple[bool, float | None]:
    """(every gate passed, the time to the last gate [s]) of the realistic boat's run."""
    doc = {"name": "random", "path": {"kind": "through_gates", "min_turn_radius_m": radius},
           "gates": [{"center": [round(x, 3), round(y, 3)], "width_m": 2} for x, y in points],
           "wind": {"speed_mps": 3, "from_compass_deg": wind}, "boat": {"model": "realistic"},
           "controller": {"rudder_effectiveness": 2.0 / radius},
           "end": {"after_last_gate": True, "duration_s": 3000}}
    s = simulate(parse_mission(yaml.safe_dump(doc), "random.yaml")).summary()
    return s.all_gates, s.time_to_last_gate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=300, help="courses (default 300)")
    ap.add_argument("--seed", type=int, default=1, help="of the random courses (default 1)")
    ap.add_argument("--sail", action="store_true",
                    help="sail each course laid with a wide turn in 3 winds (~5 s a course)")
    ap.add_argument("--list", action="store_true", help="a line per course laid")
    args = ap.parse_args()
    start = time.perf_counter()
    digest = hashlib.sha256()
    counts = {"along the chords": 0, "turned at": 0, "refused": 0}
    wide = length = 0.0
    runs = passed = 0
    passed_time = 0.0
    for i, (points, radius) in enumerate(courses(args.count, args.seed)):
        try:
            course = lay_race([GateSpec(p, 2.0) for p in points], min_turn_radius=radius)
        except CourseItemError as exc:
            counts["refused"] += 1
            print(f"course {i} ({len(points)} gates, {radius:g} m): refused: {exc}")
            continue
        counts["turned at" if course.turned else "along the chords"] += 1
        wide += len(course.wide)
        length += course.length()
        digest.update(np.asarray(course.field.controls).tobytes())
        if args.list:
            print(f"course {i} ({len(points)} gates, {radius:g} m): {len(course.wide)} wide, "
                  f"turned at {list(course.turned)}, {course.length():.1f} m")
        if args.sail and course.wide:
            for wind in WINDS:
                every, t = sailed(points, radius, wind)
                runs += 1
                if every and t is not None:
                    passed += 1
                    passed_time += t
            print(f"  sailed {i + 1}/{args.count}: {passed} of {runs} runs every gate",
                  file=sys.stderr, flush=True)
    print(f"{args.count} random courses (seed {args.seed}): "
          + ", ".join(f"{k} {v}" for k, v in counts.items()))
    print(f"  wide turns {wide:.0f}, paths {length:,.0f} m in all, digest "
          f"{digest.hexdigest()[:16]}")
    if args.sail:
        print(f"  sailed (courses with a wide turn, winds from {', '.join(f'{w:g}' for w in WINDS)}"
              f" deg): {passed} of {runs} runs passed every gate, in {passed_time:,.0f} s")
    print(f"({time.perf_counter() - start:.0f} s of wall time)")


if __name__ == "__main__":
    main()
