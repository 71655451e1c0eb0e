#!/usr/bin/env python3
"""Benchmarks: prints figures, asserts nothing. Run: ``python scripts/bench.py [--quick]``.

* one control step (field, law, rudder eq. 29, sail) for one boat, microseconds;
* the live cycle's pure work (estimate, wind, law) back to back and after sleeping 1 ms
  and 20 ms, in thread CPU time: what a 50 Hz loop pays for waking up cold on this machine;
* the offline simulator in simulated seconds per wall second, one boat and a batch;
* the wind sweep (``slalom sweep``): the realistic slalom in 24 directions x 3 wind speeds,
  72 boats in one batch, its wall time (and what one boat alone takes);
* ``slalom check`` of a survey-like plan file of 1k, 10k and 60k waypoints: wall time and
  peak RSS of each (scripts/bench_size.py; issue 21: 60,000 in <= 10 s, <= 300 MB);
* the SITL's real-time factor with one client attached (scripts/bench_sitl.py);
* the companion against the SITL (scripts/bench_companion.py), each beside its target: the
  telemetry-to-override latency at 50 Hz on the wall clock (median <= 1 ms), the compute per
  cycle (<= 50 us), the whole process's CPU at 10 Hz and at 50 Hz without its start-up, each
  beside this machine's floor for the same loop (scripts/io_floor.py) with the ratio (<= 2x),
  the link's bytes per second each way at 10 Hz (<= 1.5 kB/s from the autopilot) and 50 Hz,
  and (not with ``--quick``) the companion's memory over a lockstep hour of mission, 36,000
  cycles: its RSS at 10 % and 100 % and the growth per 1,000 cycles (<= 50 kB).

Shared machines make the live figures noisy: the full run repeats the 50 Hz flight and prints
medians (``--quick`` flies it once).
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import sys
import time
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from companion.core.frames import Wind  # noqa: E402
from companion.core.law import BoatState, control_step  # noqa: E402
from companion.mission import Mission, load_mission  # noqa: E402
from companion.sim.simulate import simulate, start_states  # noqa: E402

PAPER = ROOT / "missions" / "paper-slalom.yaml"
REALISTIC = ROOT / "missions" / "realistic-slalom.yaml"


def _best_of(fn, repeat: int) -> float:
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def bench_control_step(n: int) -> float:
    mission = load_mission(PAPER)
    field, gains, toward = mission.field, mission.gains, _wind(mission).toward
    state = BoatState(x1=12.0, x2=8.5, heading=0.4, speed=3.1)

    def run() -> None:
        for _ in range(n):
            control_step(field, gains, state, toward)

    return _best_of(run, 5) / n * 1e6


def bench_cycle_after_sleep(cycles: int, gaps_s=(0.0, 0.001, 0.02)) -> list[tuple[float, float]]:
    """The live cycle's pure work (estimate, the autopilot's wind, the law) in this thread's
    CPU time, run back to back and after sleeping ``gap`` seconds as a 50 Hz loop does: how
    much of a live cycle's cost is the machine waking up cold rather than the code."""
    import statistics

    from companion.core.geo import DEFAULT_ORIGIN, LocalFrame
    from companion.link.telemetry import Telemetry, estimate, telemetry_wind

    mission = load_mission(PAPER)
    field, gains = mission.field, mission.gains
    frame = LocalFrame(DEFAULT_ORIGIN)
    tel = Telemetry(latitude_deg=48.3905, longitude_deg=-4.4861, velocity_north=1.0,
                    velocity_east=1.0, yaw_ned=0.5, position_at=1.0, attitude_at=1.0,
                    wind_at=1.0, wind_speed=3.0, wind_from_compass_deg=40.0)
    medians = []
    for gap in gaps_s:
        cpu = []
        for _ in range(cycles):
            if gap:
                time.sleep(gap)
            t0 = time.thread_time_ns()
            state = estimate(tel, frame, 0.01)
            wind = telemetry_wind(tel, frame, 1.0, 5.0)
            control_step(field, gains, state, 0.0 if wind is None else wind.toward)
            cpu.append(time.thread_time_ns() - t0)
        medians.append((gap, statistics.median(cpu) / 1e3))
    return medians


def bench_simulator(boats: int, repeat: int) -> tuple[float, float]:
    mission = load_mission(PAPER)
    starts = start_states(mission, boats, 2.0)
    sim_seconds = 0.0

    def run() -> None:
        nonlocal sim_seconds
        traj = simulate(mission, starts)
        sim_seconds = float(traj.t[-1]) * boats

    wall = _best_of(run, repeat)
    return sim_seconds / wall, wall


def bench_sweep(repeat: int) -> tuple[float, float, int]:
    """(wall of the 24 x 3 sweep [s], wall of one boat dead upwind [s], winds with all gates)."""
    from dataclasses import replace

    from companion.sim.sweep import Sweep, sweep

    mission = load_mission(REALISTIC)
    results: list[Sweep] = []

    def run() -> None:
        results.append(sweep(mission, 24, [2.0, 3.0, 4.0]))

    wall = _best_of(run, repeat)
    upwind = replace(mission, wind=Wind.from_compass(3.0, 90.0))
    one = _best_of(lambda: simulate(upwind), repeat)
    last = results[-1]
    return wall, one, int(np.count_nonzero(last.passed == last.gates))


def _wind(mission: Mission) -> Wind:
    if mission.wind is None:
        raise SystemExit(f"{mission.source}: the benchmark needs a mission with a wind")
    return mission.wind


def _optional(name: str) -> ModuleType | None:
    path = ROOT / "scripts" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path) if path.exists() else None
    if spec is None or spec.loader is None:
        return None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repetitions")
    parser.add_argument("--batch", type=int, default=1000, help="boats in the batch run")
    parser.add_argument("--skip-live", action="store_true", help="skip the SITL/companion runs")
    parser.add_argument("--skip-size", action="store_true",
                        help="skip slalom check of the 1k/10k/60k-waypoint files")
    parser.add_argument("--memory", type=float, metavar="SECONDS",
                        help="mission seconds of the memory run (default 3600; 0: none; "
                        "none with --quick unless given)")
    args = parser.parse_args()
    repeat = 2 if args.quick else 5

    print(f"control step (law + rudder + sail), one boat: {bench_control_step(20000):.2f} us")
    cold = bench_cycle_after_sleep(100 if args.quick else 300)
    said = [f"{us:.0f} us " + (f"after {gap * 1e3:g} ms asleep" if gap else "back to back")
            for gap, us in cold]
    print("live cycle's pure work (estimate + wind + law), thread CPU, median: "
          + ", ".join(said))
    rtf, wall = bench_simulator(1, repeat)
    print(f"offline simulator, one boat: {rtf:,.0f} x real time ({wall * 1e3:.0f} ms per run)")
    rtf, wall = bench_simulator(args.batch, max(1, repeat // 2))
    print(f"offline simulator, batch of {args.batch}: {rtf:,.0f} boat-seconds per wall second "
          f"({wall:.2f} s per run)")
    wall, one, ok = bench_sweep(max(1, repeat // 2))
    print(f"wind sweep, realistic slalom, 24 directions x 3 speeds (72 boats, one batch): "
          f"{wall:.2f} s wall, all gates in {ok}/72 winds (one boat dead upwind alone: "
          f"{one:.2f} s)")
    size = None if args.skip_size else _optional("bench_size")
    if size is not None:
        size.main([])
    if args.skip_live:
        return 0
    memory = args.memory if args.memory is not None else (0.0 if args.quick else 3600.0)
    for name in ("bench_sitl", "bench_companion"):
        module = _optional(name)
        if module is not None:
            argv = ["--quick"] if args.quick else []
            if name == "bench_companion" and memory > 0:
                argv += ["--memory", f"{memory:g}"]
            module.main(argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
