#!/usr/bin/env python3
"""The companion against the SITL over UDP: end-to-end latency and CPU per control cycle.

* latency: from the arrival of a telemetry message (GLOBAL_POSITION_INT) at the companion to
  the RC override it causes leaving it, read from the companion's own .tlog (both directions,
  time-stamped as they pass). In lockstep the loop is event-driven, so this is the
  receive-compute-send path; at 50 Hz on the wall clock it adds the wait for the next tick.
* CPU per control cycle at 50 Hz: the companion process's user+system CPU time over the
  number of cycles it flew, against a real-time SITL.

Run: ``python scripts/bench_companion.py [--seconds 20]``.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from companion.app.records import read_record  # noqa: E402
from companion.mission import load_mission  # noqa: E402
from tests.e2e import MISSIONS, companion_cmd, read_tlog, sitl_for  # noqa: E402
from tests.sitl_process import free_udp_port  # noqa: E402


def _mission_at(rate_hz: float, seconds: float, folder: Path) -> Path:
    text = (MISSIONS / "paper-slalom.yaml").read_text()
    text = text.replace("  rate_hz: 10\n", f"  rate_hz: {rate_hz:g}\n")
    text = text.replace("  after_last_gate: true\n", "  after_last_gate: false\n")
    text = text.replace("  duration_s: 400\n", f"  duration_s: {seconds:g}\n")
    text = text.replace("  step_s: 0.05\n", f"  step_s: {min(0.05, 1 / rate_hz):g}\n")
    path = folder / f"bench-{rate_hz:g}hz.yaml"
    path.write_text(text)
    return path


def _fly(mission_path: Path, out: Path, lockstep: bool) -> tuple[list[float], float, int]:
    """Latencies [s], companion CPU [s], cycles."""
    mission = load_mission(mission_path)
    port = free_udp_port()
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    with sitl_for(mission, port, lockstep=lockstep, speedup=1.0):
        cmd = companion_cmd(mission_path, port, out, lockstep=lockstep, speedup=1.0)
        subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600, check=False)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    frames = read_tlog(out / "run.tlog")
    latencies, last_in = [], None
    for f in frames:
        kind = f.msg.get_type()
        if not f.ours and kind == "GLOBAL_POSITION_INT":
            last_in = f.t
        elif f.ours and kind == "RC_CHANNELS_OVERRIDE" and last_in is not None:
            if f.msg.chan1_raw not in (0, 65535):
                latencies.append(f.t - last_in)
            last_in = None
    cycles = len(read_record(out / "run.csv").columns["t_s"])
    return latencies, cpu, cycles


def _pct(values: list[float], q: float) -> float:
    return sorted(values)[min(len(values) - 1, int(q * len(values)))]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=24.0, help="run length at 50 Hz")
    parser.add_argument("--quick", action="store_true", help="shorter runs")
    args = parser.parse_args(argv)
    if args.quick:
        args.seconds = min(args.seconds, 12.0)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        lat, _, _ = _fly(_mission_at(10, 60, folder), folder / "lockstep", lockstep=True)
        print(f"companion latency telemetry -> override, lockstep (event-driven): "
              f"median {statistics.median(lat) * 1e3:.2f} ms, p95 {_pct(lat, 0.95) * 1e3:.2f} ms "
              f"({len(lat)} pairs)")
        # RUSAGE_CHILDREN is read once the companion has exited and before the SITL is
        # reaped, so it is the companion's alone; two run lengths cancel its start-up
        # (interpreter, imports, pre-flight)
        short = max(4.0, args.seconds / 3)
        _, cpu_short, cycles_short = _fly(_mission_at(50, short, folder), folder / "short",
                                          lockstep=False)
        lat, cpu_long, cycles_long = _fly(_mission_at(50, args.seconds, folder),
                                          folder / "long", lockstep=False)
        print(f"companion latency telemetry -> override, 50 Hz wall clock: "
              f"median {statistics.median(lat) * 1e3:.2f} ms, p95 {_pct(lat, 0.95) * 1e3:.2f} ms")
        per_cycle = (cpu_long - cpu_short) / (cycles_long - cycles_short)
        print(f"companion CPU per control cycle at 50 Hz: {per_cycle * 1e6:.0f} us "
              f"(steady state: {cycles_long - cycles_short} cycles between a {short:g} s and "
              f"a {args.seconds:g} s run; {per_cycle * 50 * 100:.1f}% of a core)")
    return 0


if __name__ == "__main__":
    os.environ.setdefault("MAVLINK20", "1")
    sys.exit(main())
