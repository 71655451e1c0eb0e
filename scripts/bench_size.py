#!/usr/bin/env python3
"""``slalom check`` of a survey-like WPL file of 1k, 10k and 60k waypoints: wall time and the
process's peak RSS for each (issue 21, item 5: 60,000 in <= 10 s, <= 300 MB).

The file is a lawnmower as survey planners write it: lines 400 m long with a waypoint every
10 m, the lines mostly 25 m apart and every fourth 8 m apart (``--tight-gap``), for the
realistic boat (2 m turns) in a 4 m/s wind. Its waypoints crossed along the chord of their
neighbours, the corners of the 25 m hairpins went wide (2,196 turns at 60,000 waypoints);
crossed on the bisector of their legs, none does. ``--tight-gap 3``, closer than the boat's
4 m turning diameter, makes every fourth hairpin go wide (365 turns at 60,000). Each size
runs ``slalom check`` in its own process, in a temporary directory.
Run: ``python scripts/bench_size.py [--sizes 1000 10000 60000]``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SIZES = (1000, 10_000, 60_000)
LAT0, LON0 = 48.39, -4.486
M_PER_DEG_LAT = 111_132.0  # near 48 deg N: enough for a realistic spacing, not a survey datum
LINE_M, STEP_M, GAP_M, TIGHT_GAP_M = 400.0, 10.0, 25.0, 8.0  # every fourth gap the tight one


def survey_rows(n: int, tight_gap: float = TIGHT_GAP_M) -> list[str]:
    """``n`` waypoints (NAV_WAYPOINT, frame 3) of the lawnmower, home line first; every
    fourth line ``tight_gap`` [m] past the one before."""
    import math

    per_line = int(LINE_M / STEP_M) + 1
    m_per_deg_lon = M_PER_DEG_LAT * math.cos(math.radians(LAT0))
    rows = ["QGC WPL 110", f"0\t1\t0\t16\t0\t0\t0\t0\t{LAT0:.8f}\t{LON0:.8f}\t0\t1"]
    north = 0.0
    for i in range(n):
        line, k = divmod(i, per_line)
        if k == 0 and line > 0:
            north += tight_gap if line % 4 == 0 else GAP_M
        east = STEP_M * (k if line % 2 == 0 else per_line - 1 - k)
        rows.append(f"{i + 1}\t0\t3\t16\t0\t0\t0\t0\t{LAT0 + north / M_PER_DEG_LAT:.8f}\t"
                    f"{LON0 + east / m_per_deg_lon:.8f}\t0\t1")
    return rows


def write_case(folder: Path, n: int, tight_gap: float = TIGHT_GAP_M) -> Path:
    """The WPL file and a mission file naming it; the mission's path."""
    (folder / "survey.txt").write_text("\n".join(survey_rows(n, tight_gap)) + "\n")
    mission = folder / "survey.yaml"
    mission.write_text(
        "name: survey\npath: {kind: through_gates}\n"
        "gates: {source: plan, file: survey.txt, width_m: 6}\n"
        "wind: {speed_mps: 4, from_compass_deg: 0}\nboat: {model: realistic}\n"
        "controller: {rate_hz: 10, rudder_effectiveness: 1.0}\n"
        "end: {after_last_gate: true, duration_s: 3600}\n")
    return mission


def run_check(mission: Path, timeout: float
              ) -> tuple[float, float, float, int | None, str]:
    """(wall [s], CPU [s], peak RSS [MB], exit status (None: stopped after ``timeout``
    seconds), first stdout line) of ``slalom check``. The CPU time (user and system) is
    what a busy machine's other work does not add to, as it does to the wall time."""
    cmd = [sys.executable, "-m", "companion", "check", str(mission)]
    out = mission.with_suffix(".out")
    t0 = time.perf_counter()
    with out.open("w") as sink:
        proc = subprocess.Popen(cmd, stdout=sink, stderr=subprocess.DEVNULL)
        code: int | None = None
        while True:
            pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
            if pid:
                code = os.waitstatus_to_exitcode(status)
                break
            if time.perf_counter() - t0 > timeout:
                proc.kill()
                _, _, usage = os.wait4(proc.pid, 0)
                break
            time.sleep(0.02)
    proc.returncode = -1 if code is None else code  # reaped here, not by Popen
    wall = time.perf_counter() - t0
    lines = out.read_text().splitlines()
    return (wall, usage.ru_utime + usage.ru_stime, usage.ru_maxrss / 1024.0, code,
            lines[0] if lines else "")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=list(SIZES))
    parser.add_argument("--tight-gap", type=float, default=TIGHT_GAP_M, metavar="M",
                        help="every fourth line this far [m] past the one before (default "
                             f"{TIGHT_GAP_M:g}; 3, closer than the boat's 4 m turning "
                             "diameter: those hairpins go wide)")
    parser.add_argument("--timeout", type=float, default=300.0,
                        help="stop a check after this many seconds (default 300)")
    args = parser.parse_args(argv)
    load = os.getloadavg()[0]
    print(f"slalom check of a survey WPL file, every fourth gap {args.tight_gap:g} m (load "
          f"average {load:.2f} on {os.cpu_count()} cores):")
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.sizes:
            case = Path(tmp) / str(n)
            case.mkdir()
            wall, cpu, rss, code, first = run_check(write_case(case, n, args.tight_gap),
                                                    args.timeout)
            if code is None:
                print(f"  {n:>6,} waypoints: stopped after {wall:.0f} s, peak RSS by then "
                      f"{rss:5.0f} MB", flush=True)
                continue
            print(f"  {n:>6,} waypoints: {wall:6.2f} s (CPU {cpu:6.2f} s), peak RSS "
                  f"{rss:5.0f} MB, exit {code}"
                  + ("" if code == 0 else f" ({first[:80]})"), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
