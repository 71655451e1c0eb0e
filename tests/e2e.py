"""Shared by the end-to-end tests: the SITL and the companion as two real processes on
loopback, and the .tlog the companion writes, read back with pymavlink."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
import pytest
from pymavlink import mavutil

from companion.app.demo import sitl_options
from companion.core.geo import DEFAULT_ORIGIN
from companion.mission import Mission, Origin, load_mission
from tests.sitl_process import ROOT, SitlProcess, free_udp_port

MISSIONS = ROOT / "missions"
ORIGIN: Origin = DEFAULT_ORIGIN
COMPANIONS = (191, 195)  # component ids: ours over pymavlink, MAVSDK's companion computer
# The wall-clock runs (SITL at x2..x4) whose figures (loop rate, seconds to the radio) machine
# load can spoil: under pytest-xdist's --dist loadgroup they run one at a time, on one worker
REALTIME = pytest.mark.xdist_group("realtime")


def sitl_for(mission: Mission, port: int, *, lockstep: bool = True, speedup: float = 4.0,
             autopilot: str = "ardupilot", extra=(), tcp: bool = False,
             origin: Origin = ORIGIN) -> SitlProcess:
    links = [f"udpout:127.0.0.1:{port}"] + (["tcpin:127.0.0.1:0"] if tcp else [])
    return SitlProcess([*sitl_options(mission, origin, autopilot, speedup, lockstep), *extra],
                       links=links)


def companion_cmd(mission_path: Path, port: int, out: Path, *, lockstep: bool = True,
                  speedup: float = 4.0, autopilot: str = "ardupilot", extra=(),
                  origin: Origin = ORIGIN) -> list[str]:
    clock = ["--lockstep"] if lockstep else ["--speedup", f"{speedup:g}"]
    url = f"udpin://127.0.0.1:{port}" if autopilot == "px4" else f"udpin:127.0.0.1:{port}"
    return [sys.executable, "-m", "companion.app.cli", "run", str(mission_path), "--connect", url,
            "--autopilot", autopilot,
            "--origin", f"{origin.latitude_deg},{origin.longitude_deg},{origin.x1_bearing_deg}",
            "--arm", "--out", str(out), *clock, *extra]


@dataclass
class Flight:
    returncode: int
    stdout: str
    out: Path
    sitl_lines: list[str]

    def summary(self) -> dict[str, str]:
        text = (self.out / "summary.txt").read_text()
        fields = {}
        for line in text.splitlines()[1:]:
            key, _, value = line.partition("  ")
            fields[key.strip()] = value.strip()
        fields["reason"] = text.splitlines()[0].split(": ", 1)[1]
        return fields

    def rms(self) -> float:
        return float(self.summary()["cross-track RMS"].split()[0])

    def passed_line(self) -> str:
        """The summary's count: 'gates passed  6/6 ...', or on a course with marks 'passed
        gates 4/4, marks 2/2 ...' (counted apart), from its value on."""
        fields = self.summary()
        return fields["gates passed"] if "gates passed" in fields else fields["passed"]

    def gates(self) -> tuple[int, int]:
        """(items passed, items in all), gates and marks together."""
        counts = re.findall(r"(\d+)/(\d+)", self.passed_line().split(" (")[0])
        return sum(int(a) for a, _ in counts), sum(int(b) for _, b in counts)


def fly(mission_name: str, tmp: Path, *, lockstep: bool = True, speedup: float = 4.0,
        autopilot: str = "ardupilot", sitl_extra=(), companion_extra=(),
        timeout: float = 240.0, origin: Origin = ORIGIN) -> Flight:
    path = MISSIONS / mission_name
    mission = load_mission(path)
    port = free_udp_port()
    with sitl_for(mission, port, lockstep=lockstep, speedup=speedup, autopilot=autopilot,
                  extra=sitl_extra, origin=origin) as sitl:
        proc = subprocess.run(companion_cmd(path, port, tmp, lockstep=lockstep, speedup=speedup,
                                            autopilot=autopilot, extra=companion_extra,
                                            origin=origin),
                              capture_output=True, text=True, timeout=timeout, cwd=ROOT)
    return Flight(proc.returncode, proc.stdout + proc.stderr, tmp, sitl.lines)


def short_mission(tmp: Path, name: str = "paper-slalom.yaml", gates: int = 4) -> str:
    """A copy of a shipped mission with its first ``gates`` gates only, written under ``tmp``:
    for the real-time runs, whose wall time is the mission's length over the speed-up."""
    text = (MISSIONS / name).read_text()
    count = next(line for line in text.splitlines() if line.startswith("  count: "))
    path = tmp / f"{Path(name).stem}-{gates}-gates.yaml"
    path.write_text(text.replace(count, f"  count: {gates}", 1))
    return str(path)


@dataclass(frozen=True)
class Frame:
    t: float  # [s] UNIX time the companion logged it
    msg: object
    ours: bool  # sent by the companion


def read_tlog(path: Path) -> list[Frame]:
    log = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    frames = []
    while True:
        msg = log.recv_match()
        if msg is None:
            break
        if msg.get_type() == "BAD_DATA":
            continue
        frames.append(Frame(msg._timestamp, msg, msg.get_srcComponent() in COMPANIONS))
    return frames


STARTED: list[subprocess.Popen] = []  # killed after each test if still running (conftest)


def start(cmd: list[str]) -> subprocess.Popen:
    """A companion process whose output is read line by line."""
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    STARTED.append(proc)
    return proc


def kill_leftovers() -> list[subprocess.Popen]:
    """Kill the processes :func:`start` began that are still running (a test that failed
    before its companion ended); returns them."""
    left = [p for p in STARTED if p.poll() is None]
    for proc in left:
        proc.kill()
        proc.wait(10)
    for proc in STARTED:
        if proc.stdout is not None:
            proc.stdout.close()
    STARTED.clear()
    return left


def read_until(proc: subprocess.Popen, text: str) -> list[str]:
    """The process's lines up to and with the first containing ``text`` (all, if none)."""
    lines = []
    for line in proc.stdout:
        lines.append(line)
        if text in line:
            break
    return lines


def pilot_takes_over(sitl: SitlProcess, proc: subprocess.Popen, after_ms: int,
                     switch) -> tuple[float, object, str]:
    """A ground station on the SITL's TCP port waits for SITL time ``after_ms``, calls
    ``switch(gcs)`` (the pilot's mode change), and returns the SITL time of the switch, the
    first SERVO_OUTPUT_RAW with the rudder back at 1500, and the companion's output."""
    from tests.sitl_client import Client

    gcs = Client(sitl.tcp, sysid=250)
    try:
        gcs.stream_all(10)
        gcs.wait("GLOBAL_POSITION_INT", lambda m: m.time_boot_ms > after_ms, timeout=60)
        switch(gcs)
        switched = gcs.wait("SERVO_OUTPUT_RAW").time_usec / 1e6
        centred = gcs.wait("SERVO_OUTPUT_RAW", lambda m: m.servo1_raw == 1500, timeout=30)
        out, _ = proc.communicate(timeout=60)
    finally:
        gcs.close()
        if proc.poll() is None:
            proc.kill()
    return switched, centred, out
