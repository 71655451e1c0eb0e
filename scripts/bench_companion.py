#!/usr/bin/env python3
"""The companion against the SITL over UDP: latency, compute, CPU and link bandwidth.

Every figure comes from a real run of the two processes (the SITL real-time unless said) and
is printed beside its target:

* latency telemetry -> override: from the arrival at the companion of the newest
  GLOBAL_POSITION_INT or ATTITUDE to the RC override that follows it, read from the
  companion's own .tlog (both directions, time-stamped as they pass); at 50 Hz on the wall
  clock (target: median 1 ms or less) and in lockstep (the receive-compute-send path);
* compute per cycle: the run's own figure (summary.txt: the loop thread's CPU time from the
  telemetry read to the command sent, mean) at 50 Hz (target: 50 us or less);
* CPU: the companion process's CPU time (/proc/PID/task/*/schedstat, all its threads and
  the loop's own) from 1 s after it starts flying to 1 s before the end, in % of one core,
  at 10 Hz and at 50 Hz, each beside this machine's floor for such a loop
  (scripts/io_floor.py, measured right after: a program doing only the same wake-ups and
  system calls, and no work) and the ratio (target: 2x the floor or less), and beside the
  floor with the least work of a cycle (``io_floor.py --work``: the two messages unpacked,
  the law, the override framed, with the companion's own functions);
* bandwidth: the MAVLink bytes of the flight in the .tlog, each direction, per second, at
  10 Hz and at 50 Hz (target from the autopilot at 10 Hz: 1.5 kB/s or less);
* memory (``--memory``): the companion's RSS over a long lockstep run (a 400-gate paper
  slalom, an hour of mission at 10 Hz, 36,000 cycles), at 10 % and at 100 % of its cycles,
  and its growth per 1,000 cycles (target: 50 kB or less).

Figures vary with the machine's load: ``--repeat N`` flies the 50 Hz run N times and prints
the medians. Run: ``python scripts/bench_companion.py [--quick] [--seconds 24] [--repeat 3]``.
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))
os.environ.setdefault("MAVLINK20", "1")

import io_floor  # noqa: E402  (scripts/, beside this file)

from companion.link.ardupilot import MAX_STREAM_HZ  # noqa: E402
from companion.mission import load_mission  # noqa: E402
from tests.e2e import MISSIONS, companion_cmd, read_tlog, sitl_for  # noqa: E402
from tests.sitl_process import free_udp_port  # noqa: E402

__all__ = ["Run", "fly"]

TARGET_LATENCY_MS = 1.0  # median, 50 Hz, wall clock
TARGET_COMPUTE_US = 50.0  # per cycle, 50 Hz
TARGET_CPU_RATIO = 2.0  # the process's CPU against the floor's, at 10 Hz and at 50 Hz
TARGET_FROM_AUTOPILOT_BPS = 1500.0  # at 10 Hz control
TARGET_GROWTH_KB = 50.0  # RSS per 1,000 cycles of a long run
_TELEMETRY = ("GLOBAL_POSITION_INT", "ATTITUDE")


@dataclass
class Run:
    latencies: list[float] = field(default_factory=list)  # [s]
    compute_us: float = float("nan")  # mean, the run's summary
    cpu_pct: float = float("nan")  # of one core, steady flight
    loop_thread_pct: float = float("nan")  # of that, the main thread's (the loop's)
    from_autopilot_bps: float = float("nan")
    to_autopilot_bps: float = float("nan")
    returncode: int = 0
    output: str = ""

    @property
    def median_latency_ms(self) -> float:
        return statistics.median(self.latencies) * 1e3 if self.latencies else float("nan")


def _mission_at(rate_hz: float, seconds: float, folder: Path, gates: int = 8) -> Path:
    text = (MISSIONS / "paper-slalom.yaml").read_text()
    text = text.replace("  count: 8\n", f"  count: {gates}\n")
    text = text.replace("  rate_hz: 10\n", f"  rate_hz: {rate_hz:g}\n")
    text = text.replace("  after_last_gate: true\n", "  after_last_gate: false\n")
    text = text.replace("  duration_s: 400\n", f"  duration_s: {seconds:g}\n")
    text = text.replace("  step_s: 0.05\n", f"  step_s: {min(0.05, 1 / rate_hz):g}\n")
    path = folder / f"bench-{rate_hz:g}hz-{seconds:g}s-{gates}.yaml"
    path.write_text(text)
    return path


def _cpu_seconds(pid: int) -> tuple[float, float] | None:
    """CPU time of a process so far [s]: (its main thread, the loop's; all its threads), from
    the scheduler's own count (/proc/PID/task/*/schedstat, nanoseconds: the clock ticks of
    /proc/PID/stat are too coarse for a thread at 0.05 %), or None off Linux."""
    try:
        tasks = list(Path(f"/proc/{pid}/task").iterdir())
    except OSError:
        return None
    main, total = 0.0, 0.0
    for task in tasks:
        try:
            ns = int((task / "schedstat").read_text().split()[0])
        except (OSError, ValueError, IndexError):
            continue  # a thread that ended meanwhile
        total += ns / 1e9
        if task.name == str(pid):
            main = ns / 1e9
    return main, total


def fly(rate_hz: float, seconds: float, folder: Path, *, lockstep: bool = False) -> Run:
    """One run of ``seconds`` of mission at ``rate_hz`` (the SITL at real time, or in
    lockstep), and its figures."""
    mission_path = _mission_at(rate_hz, seconds, folder)
    out = folder / f"run-{rate_hz:g}hz-{'lockstep' if lockstep else 'wall'}-{time.time_ns()}"
    port = free_udp_port()
    run = Run()
    with sitl_for(load_mission(mission_path), port, lockstep=lockstep, speedup=1.0):
        cmd = companion_cmd(mission_path, port, out, lockstep=lockstep, speedup=1.0)
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True)
        lines: list[str] = []
        flying_at: list[float] = []  # monotonic, when the companion said it flies

        def read() -> None:
            for line in proc.stdout or ():
                if "flying" in line and not flying_at:
                    flying_at.append(time.monotonic())
                lines.append(line)

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        cpu: list[tuple[float, tuple[float, float] | None]] = []
        deadline = time.monotonic() + 120.0
        while not flying_at and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)
        if flying_at and not lockstep and seconds > 3.0:
            for at in (1.0, seconds - 1.0):  # the steady flight: no start-up, no hand-back
                time.sleep(max(0.0, flying_at[0] + at - time.monotonic()))
                cpu.append((time.monotonic(), _cpu_seconds(proc.pid)))
        run.returncode = proc.wait(timeout=600)
        reader.join(timeout=5)
    run.output = "".join(lines)
    first, last = (cpu[0][1], cpu[1][1]) if len(cpu) == 2 else (None, None)
    if first is not None and last is not None:
        wall = cpu[1][0] - cpu[0][0]
        run.cpu_pct = (last[1] - first[1]) / wall * 100
        run.loop_thread_pct = (last[0] - first[0]) / wall * 100
    summary = (out / "summary.txt").read_text() if (out / "summary.txt").exists() else ""
    found = re.search(r"compute per cycle\s+(\d+(?:\.\d+)?) us mean", summary)
    if found:
        run.compute_us = float(found.group(1))
    _from_tlog(run, out / "run.tlog")
    return run


def _rss_kb(pid: int) -> float | None:
    """The resident set of a process [kB], or None once it is gone (or off Linux)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return float(line.split()[1])
    except OSError:
        pass
    return None


class _RowCount:
    """Rows of a record written so far: the lines its writer has flushed (every
    companion.link.writer.PERIOD)."""

    def __init__(self, path: Path):
        self.path, self.rows, self._at = path, -2, 0  # the header's two lines

    def read(self) -> int:
        try:
            with open(self.path, "rb") as src:
                src.seek(self._at)
                chunk = src.read()
        except OSError:
            return max(self.rows, 0)
        self._at += len(chunk)
        self.rows += chunk.count(b"\n")
        return max(self.rows, 0)


@dataclass
class Memory:
    cycles: int  # the run's
    rss_10_kb: float  # at 10 % of its cycles
    rss_100_kb: float  # at its last cycle (before the hand-back, summary and plot)
    slope_kb: float  # least-squares growth per 1,000 cycles, 10 % .. 100 %
    returncode: int

    @property
    def growth_kb(self) -> float:
        """Per 1,000 cycles, from 10 % to 100 %."""
        return (self.rss_100_kb - self.rss_10_kb) / (0.9 * self.cycles / 1000.0)


def memory(seconds: float, folder: Path, rate_hz: float = 10.0, gates: int = 400) -> Memory:
    """The companion's RSS through a long lockstep run of a ``gates``-gate paper slalom,
    sampled every 0.2 s wall beside the rows its record has so far."""
    mission_path = _mission_at(rate_hz, seconds, folder, gates)
    out = folder / f"memory-{time.time_ns()}"
    port = free_udp_port()
    samples: list[tuple[int, float]] = []  # (rows, RSS kB)
    with sitl_for(load_mission(mission_path), port, lockstep=True, speedup=1.0):
        cmd = companion_cmd(mission_path, port, out, lockstep=True, speedup=1.0)
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL,
                                stderr=subprocess.STDOUT)
        rows = _RowCount(out / "run.csv")
        while proc.poll() is None:
            time.sleep(0.2)
            n, rss = rows.read(), _rss_kb(proc.pid)
            if rss is not None:
                samples.append((n, rss))
        returncode = proc.wait(timeout=600)
    total = rows.read()
    # the flight only: the last rows are written as the record closes, and the summary and
    # the plot (which reads the record back) follow
    flying = [(n, r) for n, r in samples if 0.1 * total <= n < total]
    ns = [n for n, _ in flying]
    slope = (statistics.linear_regression(ns, [r for _, r in flying]).slope * 1000.0
             if len(set(ns)) > 1 else float("nan"))
    return Memory(total, flying[0][1] if flying else float("nan"),
                  flying[-1][1] if flying else float("nan"), slope, returncode)


def _from_tlog(run: Run, path: Path) -> None:
    if not path.exists():
        return
    # (t, message, sent by the companion); pymavlink's messages have no types
    frames: list[tuple[float, Any, bool]] = [(f.t, f.msg, f.ours) for f in read_tlog(path)]
    steering = [t for t, msg, ours in frames if ours
                and msg.get_type() == "RC_CHANNELS_OVERRIDE" and msg.chan1_raw not in (0, 65535)]
    newest_in = None  # the newest telemetry not yet answered
    for t, msg, ours in frames:
        kind = msg.get_type()
        if not ours and kind in _TELEMETRY:
            newest_in = t
        elif (ours and kind == "RC_CHANNELS_OVERRIDE" and msg.chan1_raw not in (0, 65535)
              and newest_in is not None):
            run.latencies.append(t - newest_in)
            newest_in = None
    if len(steering) < 2:
        return
    t0, t1 = steering[0], steering[-1]
    sent = {True: 0, False: 0}
    for t, msg, ours in frames:
        if t0 <= t <= t1:
            sent[ours] += len(msg.get_msgbuf())
    run.from_autopilot_bps = sent[False] / (t1 - t0)
    run.to_autopilot_bps = sent[True] / (t1 - t0)


def _pct(values: list[float], q: float) -> float:
    return sorted(values)[min(len(values) - 1, int(q * len(values)))]


def _median(values: list[float]) -> float:
    values = [v for v in values if v == v]
    return statistics.median(values) if values else float("nan")


def _mark(ok: bool) -> str:
    return "meets" if ok else "MISSES"


def _print_cpu(runs: dict[float, list[Run]], floor_s: float) -> None:
    """The companion's process CPU at each rate beside this machine's floor for the same loop
    (scripts/io_floor.py, run right after it: the same wake-ups and system calls against a
    peer that wakes as the SITL does, the streams the companion asks of the board at the rates
    it asks, no work), and the ratio."""
    print(f"companion process CPU beside the floor (scripts/io_floor.py), start-up excluded, "
          f"target <= {TARGET_CPU_RATIO:g}x the floor:")
    for rate, flown in runs.items():
        cpu = _median([r.cpu_pct for r in flown])
        loop = _median([r.loop_thread_pct for r in flown])
        telemetry = min(MAX_STREAM_HZ, rate)  # what the run asks of the board
        floor = io_floor.measure(floor_s, rate, telemetry)
        least = io_floor.measure(floor_s, rate, telemetry, work=True)
        ratio = cpu / floor.cpu_pct if floor.cpu_pct > 0 else float("nan")
        of = f"median of {len(flown)} runs" if len(flown) > 1 else "one run"
        print(f"  {rate:g} Hz: companion {cpu:.2f}% of a core ({cpu / rate * 1e4:.0f} us per "
              f"cycle; the loop's thread {loop:.2f}%, the others {cpu - loop:.2f}%; {of}) | "
              f"floor {floor.cpu_pct:.2f}% ({floor.per_cycle_us:.0f} us per cycle, telemetry "
              f"at {telemetry:g} Hz) | {ratio:.1f}x the floor: "
              f"{_mark(ratio <= TARGET_CPU_RATIO)}")
        print(f"        the floor with the least work of a cycle (io_floor.py --work: unpack, "
              f"law, framing; no vetting, rules, gates or records) {least.cpu_pct:.2f}%, "
              f"{least.cpu_pct / floor.cpu_pct:.1f}x the floor; the companion "
              f"{cpu / least.cpu_pct:.1f}x that")


def print_memory(mem: Memory) -> None:
    print(f"companion memory, lockstep, {mem.cycles:,} cycles at 10 Hz (400-gate paper slalom): "
          f"RSS {mem.rss_10_kb / 1024:.1f} MB at 10 %, {mem.rss_100_kb / 1024:.1f} MB at 100 %; "
          f"growth {mem.growth_kb:.1f} kB per 1,000 cycles (least squares {mem.slope_kb:.1f}) | "
          f"target <= {TARGET_GROWTH_KB:g} kB: {_mark(mem.growth_kb <= TARGET_GROWTH_KB)}")
    if mem.returncode not in (0, 1):
        print(f"  (the memory run exited {mem.returncode})", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=24.0, help="run length at 50 Hz")
    parser.add_argument("--repeat", type=int, default=3,
                        help="runs at 50 Hz and at 10 Hz (medians printed)")
    parser.add_argument("--quick", action="store_true", help="shorter runs, one of each")
    parser.add_argument("--memory", type=float, nargs="?", const=3600.0, metavar="SECONDS",
                        help="also the memory run: a lockstep flight of SECONDS of mission at "
                        "10 Hz (default 3600: 36,000 cycles); alone with --memory-only")
    parser.add_argument("--memory-only", action="store_true", help="only the memory run")
    args = parser.parse_args(argv)
    if args.quick:
        args.seconds, args.repeat = min(args.seconds, 12.0), 1
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        if args.memory or args.memory_only:
            print_memory(memory(args.memory or 3600.0, folder))
            if args.memory_only:
                return 0
        lock = fly(10, 60, folder, lockstep=True)
        lat = lock.latencies
        print(f"companion latency telemetry -> override, lockstep (event-driven): median "
              f"{lock.median_latency_ms:.2f} ms, p95 {_pct(lat, 0.95) * 1e3:.2f} ms "
              f"({len(lat)} pairs)" if lat else "companion lockstep run: no override")
        runs = [fly(50, args.seconds, folder) for _ in range(max(1, args.repeat))]
        for r in runs:
            if r.returncode not in (0, 1):  # 1: gates missed, as a short bench run does
                print(f"companion run failed ({r.returncode}):\n{r.output}", file=sys.stderr)
        of = f"median of {len(runs)} runs" if len(runs) > 1 else "one run"
        lat_ms = _median([r.median_latency_ms for r in runs])
        p95 = _median([_pct(r.latencies, 0.95) * 1e3 for r in runs if r.latencies])
        print(f"companion latency telemetry -> override, 50 Hz wall clock: median "
              f"{lat_ms:.2f} ms, p95 {p95:.2f} ms ({of}) | target <= {TARGET_LATENCY_MS:g} ms "
              f"median: {_mark(lat_ms <= TARGET_LATENCY_MS)}")
        compute = _median([r.compute_us for r in runs])
        print(f"companion compute per cycle at 50 Hz (the run's summary, mean): "
              f"{compute:.0f} us ({of}) | target <= {TARGET_COMPUTE_US:g} us: "
              f"{_mark(compute <= TARGET_COMPUTE_US)}")
        slows = [fly(10, max(10.0, args.seconds * 0.8), folder)
                 for _ in range(max(1, args.repeat))]
        _print_cpu({10.0: slows, 50.0: runs}, min(args.seconds, 10.0))
        slow = slows[0]
        print(f"link at 10 Hz: {slow.from_autopilot_bps / 1e3:.2f} kB/s from the autopilot, "
              f"{slow.to_autopilot_bps / 1e3:.2f} kB/s to it | target from the autopilot <= "
              f"{TARGET_FROM_AUTOPILOT_BPS / 1e3:g} kB/s: "
              f"{_mark(slow.from_autopilot_bps <= TARGET_FROM_AUTOPILOT_BPS)}")
        up = _median([r.from_autopilot_bps for r in runs])
        down = _median([r.to_autopilot_bps for r in runs])
        print(f"link at 50 Hz: {up / 1e3:.2f} kB/s from the autopilot, {down / 1e3:.2f} kB/s "
              f"to it ({of})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
