#!/usr/bin/env python3
"""One boat's guidance step (:func:`companion.core.tacking.guided_step`) in this thread's CPU
time, per mode: prints figures, asserts nothing. The live loop runs it at up to 50 Hz in plain
Python floats.

    python scripts/bench_guidance.py [ROOT]

``ROOT``: the checkout to measure (default this one), e.g. an export of an older commit
(``git archive REV | tar -x -C /tmp/old``), to compare two versions side by side.
"""

from __future__ import annotations

import math
import sys
import time
import timeit
from pathlib import Path

ROOT = Path(sys.argv[1]).resolve() if len(sys.argv) > 1 else Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from companion.core import tacking  # noqa: E402
from companion.core.frames import Wind  # noqa: E402
from companion.core.law import BoatState  # noqa: E402
from companion.mission import load_mission  # noqa: E402

CASES = {  # mission, boat, wind: a reach (follow), dead upwind (beat), in irons (recover)
    "follow": ("realistic-slalom", BoatState(3.0, 1.0, 0.3, 1.5), Wind(3.0, -math.pi / 2)),
    "beat": ("realistic-slalom", BoatState(3.0, 1.0, math.radians(50), 1.5), Wind(3.0, math.pi)),
    "recover": ("realistic-slalom", BoatState(3.0, 1.0, math.radians(170), 0.1), Wind(3.0, 0.0)),
    "beat through buoys": ("buoys", BoatState(3.0, 1.0, math.radians(50), 1.5),
                           Wind(3.0, math.pi)),
}


def _per_call(mission_name: str, state: BoatState, wind: Wind) -> tuple[str, float]:
    """(the mode the boat is in, the best CPU seconds per call)."""
    mission = load_mission(mission_name)
    params, corridor = tacking.TackingParams(), tacking.Corridor.from_gates(mission.gates)
    ts = tacking.initial_tack_state(state, wind.toward)
    _, ts = tacking.guided_step(mission.field, mission.gains, params, state, wind, ts,
                                corridor, 0, 0.1)

    def step() -> None:
        tacking.guided_step(mission.field, mission.gains, params, state, wind, ts, corridor, 0,
                            0.1)

    n = 20000
    best = min(timeit.Timer(step, timer=time.thread_time).repeat(number=n, repeat=7))
    return tacking.MODES[int(ts.mode)], best / n


def main() -> None:
    assert tacking.__file__ is not None and tacking.__file__.startswith(str(ROOT))
    figures = []
    for name, case in CASES.items():
        mode, seconds = _per_call(*case)
        figures.append(f"{name} ({mode}) {seconds * 1e6:.2f} us")
    print(f"guided_step, one boat, thread CPU per call ({ROOT}): " + "; ".join(figures))


if __name__ == "__main__":
    main()
