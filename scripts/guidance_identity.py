#!/usr/bin/env python3
"""The guidance's bit-identity check: record what the simulator and the guidance compute, then
compare a later run with ``np.array_equal``. Prints what it compared; exit 1 on any difference.

    python scripts/guidance_identity.py record /tmp/tacking-ref
    python scripts/guidance_identity.py compare /tmp/tacking-ref

Recorded, each array as its own ``.npy`` file:

* every shipped mission in ``missions/``, through :func:`companion.sim.simulate.simulate`,
  one boat and a batch of 6 (jittered starts): state, omega_hat, rudder, sail, mode, tack,
  next gate, pass times;
* the same with the guidance forced on (``TackingParams()``) for the sailboats' missions and
  with the paper's boat (sine, line and gate-path fields through the guided modes);
* the wind sweep ``slalom sweep realistic-slalom --directions 24 --speeds 2,3,4``: the batch
  trajectory the sweep flies, and its table;
* :func:`companion.core.tacking.guided_step` itself on random states, modes, tacks and gates
  (every field kind, the generic path frame included), batch and boat by boat;
* the feasibility runs of :mod:`companion.sim.sailing` (the beat of the realistic boat).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from companion.core.fields import LineField, SineSlalomField, VanDerPolField  # noqa: E402
from companion.core.frames import Wind  # noqa: E402
from companion.core.gates import Gate  # noqa: E402
from companion.core.law import BoatState, ControlGains  # noqa: E402
from companion.core.tacking import (  # noqa: E402
    Corridor,
    TackingParams,
    TackState,
    guided_step,
    initial_tack_state,
)
from companion.mission import load_mission  # noqa: E402
from companion.sim import sweep as sweep_module  # noqa: E402
from companion.sim.simulate import Trajectory, simulate, start_states  # noqa: E402

MISSIONS = sorted((ROOT / "missions").glob("*.yaml"))
FIELDS = ("state", "omega_hat", "rudder", "sail", "mode", "tack", "next_gate", "pass_time")


def _traj(traj: Trajectory) -> dict[str, Any]:
    return {f: getattr(traj, f) for f in FIELDS}


def _missions() -> Iterator[tuple[str, dict[str, Any]]]:
    for path in MISSIONS:
        mission = load_mission(path)
        if mission.field is None:  # its course is the autopilot's: nothing to fly offline
            continue
        yield f"{path.stem}-one", _traj(simulate(mission))
        yield f"{path.stem}-batch", _traj(simulate(mission, start_states(mission, 6, 2.0)))
        if mission.wind is not None and mission.boat.model != "dubins":
            forced = simulate(mission, tacking=TackingParams())
            yield f"{path.stem}-forced-one", _traj(forced)
            batch = simulate(mission, start_states(mission, 6, 2.0), tacking=TackingParams())
            yield f"{path.stem}-forced-batch", _traj(batch)


def _sweep() -> Iterator[tuple[str, dict[str, Any]]]:
    seen: list[Trajectory] = []
    real = sweep_module.simulate

    def capture(*args: Any, **kwargs: Any) -> Trajectory:
        traj = real(*args, **kwargs)
        seen.append(traj)
        return traj

    sweep_module.simulate = capture  # a recording wrapper
    try:
        mission = load_mission(ROOT / "missions" / "realistic-slalom.yaml")
        result = sweep_module.sweep(mission, 24, [2.0, 3.0, 4.0])
    finally:
        sweep_module.simulate = real
    out = _traj(seen[0])
    out.update(passed=result.passed, time=result.time, tacks=result.tacks,
               recoveries=result.recoveries)
    yield "sweep-realistic-24x3", out


def _random_steps() -> Iterator[tuple[str, dict[str, Any]]]:
    buoys = load_mission(ROOT / "missions" / "buoys.yaml")

    class Wrapped:  # a field of no known kind: the generic path frame
        def __init__(self, inner: Any) -> None:
            self.inner = inner

        def value(self, x1: Any, x2: Any) -> Any:
            return self.inner.value(x1, x2)

        def cross_track(self, x1: Any, x2: Any) -> Any:
            return self.inner.cross_track(x1, x2)

        def jacobian(self, x1: Any, x2: Any) -> Any:
            return self.inner.jacobian(x1, x2)

    fields: list[tuple[str, Any, tuple[Gate, ...]]] = [
        ("sine", SineSlalomField(5.0, 10.0, 0.1), (Gate((15.7, 5.0), 3.0, 0.0),
                                                   Gate((31.4, -5.0), 3.0, 0.0))),
        ("line", LineField((0.0, 0.0), (100.0, 0.0)), (Gate((20.0, 0.0), 4.0, 0.0),)),
        ("gatepath", buoys.field, tuple(buoys.gates)),
        ("vdp", Wrapped(VanDerPolField()), ()),
        ("wrapped-sine", Wrapped(SineSlalomField(5.0, 10.0, 0.1)), ()),
    ]
    gains = ControlGains(rudder_effectiveness=1.0)
    params = TackingParams()
    rng = np.random.default_rng(16)
    n = 400
    for name, field, gates in fields:
        for wind_deg in (-150.0, -30.0, 0.0, 90.0, 180.0):
            wind = Wind(3.0, math.radians(wind_deg))
            corridor = Corridor.from_gates(gates)
            x1, x2 = rng.uniform(-10, 40, n), rng.uniform(-12, 12, n)
            theta, v = rng.uniform(-math.pi, math.pi, n), rng.uniform(-0.5, 2.5, n)
            v[::9] = 0.1  # stalls
            mode, tack, timer = (rng.integers(0, 4, n).astype(float), rng.choice([-1.0, 1.0], n),
                                 rng.uniform(0, 12, n))
            ts = TackState(mode=mode, tack=tack, timer=timer)
            nxt_gate = rng.integers(0, len(gates) + 1, n)
            cmd, nxt = guided_step(field, gains, params, BoatState(x1, x2, theta, v), wind,
                                   ts, corridor, nxt_gate, 0.1)
            ones: list[list[float]] = []
            for i in range(n):
                one = TackState(float(mode[i]), float(tack[i]), float(timer[i]))
                c1, n1 = guided_step(field, gains, params,
                                     BoatState(float(x1[i]), float(x2[i]), float(theta[i]),
                                               float(v[i])),
                                     Wind(3.0, math.radians(wind_deg)), one, corridor,
                                     int(nxt_gate[i]), 0.1)
                ones.append([float(c1.omega_hat), float(c1.rudder), float(c1.sail),
                             float(n1.mode), float(n1.tack), float(n1.timer)])
            init = initial_tack_state(BoatState(x1, x2, theta, v), wind.toward)
            yield f"step-{name}-{wind_deg:g}", {
                "omega_hat": cmd.omega_hat, "rudder": cmd.rudder, "sail": cmd.sail,
                "mode": nxt.mode, "tack": nxt.tack, "timer": nxt.timer,
                "one": np.array(ones), "init_mode": init.mode, "init_tack": init.tack}


def _feasibility() -> Iterator[tuple[str, dict[str, Any]]]:
    from companion.sim.models import make_model
    from companion.sim.sailing import boat_speeds

    for model_name in ("realistic", "ardupilot"):
        mission = load_mission(ROOT / "missions" / "realistic-slalom.yaml")
        s = boat_speeds(make_model(model_name), 3.0, mission.gains,
                        replace(TackingParams(), no_go=math.radians(45.0)))
        yield f"feasibility-{model_name}", {
            "polar": s.speeds, "close_hauled": np.array(s.close_hauled),
            "tack_cost": np.array(s.tack_cost)}


SOURCES: tuple[Callable[[], Iterator[tuple[str, dict[str, Any]]]], ...] = (
    _missions, _sweep, _random_steps, _feasibility)


def _arrays(run: dict[str, Any]) -> Iterator[tuple[str, np.ndarray]]:
    for key, value in run.items():
        if value is not None:
            yield key, np.asarray(value)


def main(argv: list[str]) -> int:
    if len(argv) != 2 or argv[0] not in ("record", "compare"):
        print(__doc__.strip().splitlines()[0], file=sys.stderr)
        print("usage: guidance_identity.py record|compare DIR", file=sys.stderr)
        return 2
    action, where = argv[0], Path(argv[1])
    runs = arrays = bad = 0
    for source in SOURCES:
        for name, run in source():
            runs += 1
            folder = where / name
            folder.mkdir(parents=True, exist_ok=True)
            for key, value in _arrays(run):
                arrays += 1
                file = folder / f"{key}.npy"
                if action == "record":
                    np.save(file, value)
                    continue
                ref = np.load(file)
                if not (ref.dtype == value.dtype and np.array_equal(ref, value, equal_nan=True)):
                    bad += 1
                    print(f"DIFFERENT: {name}/{key}")
            if action == "compare":
                recorded = {p.stem for p in folder.glob("*.npy")}
                missing = recorded - {k for k, _ in _arrays(run)}
                for key in sorted(missing):
                    bad += 1
                    print(f"MISSING: {name}/{key}")
    verb = "recorded" if action == "record" else "compared"
    print(f"{verb} {arrays} arrays of {runs} runs in {where}"
          + ("" if action == "record" else f": {bad} different"))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
