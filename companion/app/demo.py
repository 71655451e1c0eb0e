"""``slalom demo``: the built-in SITL boat in its own process at the mission's start, and the
companion flying the mission against it over UDP (a ``slalom run`` of its own)."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

from companion.app.connect import signing_key
from companion.app.console import say
from companion.app.options import DemoOptions
from companion.app.run_files import out_dir
from companion.argtypes import InputError
from companion.core.geo import DEFAULT_ORIGIN, LocalFrame, Origin
from companion.link.urls import free_udp_port
from companion.mission import Mission, load_mission, placed

__all__ = ["cmd_demo", "sitl_options"]


def sitl_options(mission: Mission, origin: Origin, autopilot: str, speedup: float,
                 lockstep: bool) -> list[str]:
    """``slalom sitl`` options that put the boat at the mission's start, in its wind and its
    current. It waits there at rest, sheet tight, until the companion takes it."""
    from companion.core.frames import heading_to_compass

    frame = LocalFrame(origin)
    lat, lon = frame.to_geodetic(mission.start.x1, mission.start.x2)
    heading = math.degrees(float(heading_to_compass(mission.start.heading, origin.x1_bearing_deg)))
    argv = ["--home", f"{lat:.8f},{lon:.8f},0,{heading:.3f}",
            "--model", mission.boat.model, "--profile", autopilot,
            "--duration", f"{mission.end.duration + 30:g}"]
    if mission.wind is not None:
        argv += ["--wind", f"{mission.wind.speed:g},"
                           f"{mission.wind.from_compass_deg(origin.x1_bearing_deg):.3f}"]
    if mission.current is not None and not mission.current.still:
        argv += ["--current", f"{mission.current.speed:g},"
                              f"{mission.current.toward_compass_deg(origin.x1_bearing_deg):.3f}"]
    for name, value in mission.boat.params.items():
        argv += ["--model-param", f"{name}={value:g}"]
    argv += ["--lockstep", "--lockstep-period", f"{1.0 / mission.rate_hz:g}"] if lockstep else [
        "--speedup", f"{speedup:g}"]
    return argv


def cmd_demo(options: DemoOptions) -> int:
    """The SITL in its own process, the companion against it over UDP, summary and plot."""
    from companion.app.run import fly_run

    key = signing_key(options.signing_key)  # a bad key file: said before anything starts
    loaded = load_mission(options.mission)
    if loaded.gates_pending:
        raise InputError(f"{options.mission}: the gates come from the autopilot's stored "
                         "mission and the built-in SITL starts with none: run 'slalom sitl', "
                         "upload the buoys to it (MAVProxy: wp load FILE) and fly with "
                         "'slalom run'")
    origin = options.origin or loaded.origin or DEFAULT_ORIGIN
    mission = placed(loaded, origin)
    out = out_dir(options.out, mission.name)
    port = free_udp_port()
    sitl = _start_sitl(options, mission, origin, port, out)
    try:
        url = (f"udpin://127.0.0.1:{port}" if options.autopilot == "px4"
               else f"udpin:127.0.0.1:{port}")
        return fly_run(options.run(url, origin, str(out)), loaded, key)
    finally:
        sitl.terminate()
        try:
            sitl.wait(timeout=5)
        except subprocess.TimeoutExpired:
            sitl.kill()


def _start_sitl(options: DemoOptions, mission: Mission, origin: Origin, port: int,
                out: Path) -> subprocess.Popen:
    """``python -m sitl`` sending to ``port``, its output in ``out/sitl.log``."""
    argv = [sys.executable, "-m", "sitl", "--link", f"udpout:127.0.0.1:{port}",
            "--exit-with-parent",
            *sitl_options(mission, origin, options.autopilot, options.speedup, options.lockstep)]
    if options.signing_key:
        argv += ["--signing-key", options.signing_key]
    if options.wind_shift:
        argv += ["--wind-shift", f"{options.wind_shift[0]:g},{options.wind_shift[1]:g}"]
    say(f"starting the SITL boat ({options.autopilot} profile, {mission.boat.model} model, "
        f"{'lockstep' if options.lockstep else f'x{options.speedup:g}'}); log in {out}/sitl.log")
    with open(out / "sitl.log", "w") as log:
        return subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT)
