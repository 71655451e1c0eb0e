"""``slalom run``, ``slalom demo`` and ``slalom calibrate``: the companion against a live
autopilot. Parsing, pre-flight checks, signals and files live here; the loop is
:mod:`companion.app.loop`, the links :mod:`companion.link.ardupilot` and :mod:`companion.link.px4`.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import signal
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

from companion.app.exits import EXIT_INPUT, EXIT_LINK, EXIT_MISSED, EXIT_OK
from companion.app.loop import (
    FlightResult,
    LockstepClock,
    LoopSettings,
    WallClock,
    fly,
    hand_back,
)
from companion.app.records import RecordWriter
from companion.app.report import GroundReport
from companion.argtypes import InputError, check_lat_lon, floats, number, whole
from companion.core.geo import DEFAULT_ORIGIN, LocalFrame
from companion.link.actuators import Channel, PwmMap
from companion.link.base import Link, LinkError, Stopped, TakenOver
from companion.link.signing import SigningKeyError, read_key
from companion.link.urls import EndpointError, free_udp_port, parse_endpoint
from companion.mission import (
    END_MODES,
    SAILBOATS,
    Mission,
    MissionError,
    Origin,
    load_mission,
    placed,
)
from companion.mission.course import CourseError, course_file, with_buoys
from companion.mission.shipped import DEMO_MISSION

__all__ = ["open_link", "preflight", "register"]

MAINSAIL_OPTION = 207  # RCn_OPTION of a dedicated mainsail channel
OVERRIDE_CHANNELS = 8  # the RC override the ArduPilot link sends carries channels 1..8
MAX_RC_CHANNELS = 16  # ArduPilot's RC1..RC16


def say(text: str) -> None:
    print(f"[companion] {text}", flush=True)


def _origin_arg(text: str) -> Origin:
    return Origin(*floats((2, 3), "LAT,LON[,X1_BEARING_DEG]", check_lat_lon)(text))


_wind_arg = floats(2, "SPEED,FROM_DEG", lambda v: None if v[0] > 0 else "the speed must be > 0")
_positive = number(positive=True)


def _frame(mission: Mission) -> LocalFrame:
    origin = mission.origin
    if origin is None:
        raise MissionError(mission.source, "origin",
                           "is required to fly on real water: add origin: {latitude_deg, "
                           "longitude_deg, x1_bearing_deg} or pass --origin LAT,LON[,BEARING]")
    return LocalFrame(origin)


def board_pwm_map(link, mission: Mission) -> PwmMap:
    """The steering and mainsail channels: the mission's, else read from the board.

    Channels: RCMAP_ROLL for steering; the one with RCn_OPTION 207 (MainSail), else
    RCMAP_THROTTLE, for the sail; a MainSail past channel 8 and one channel for both are
    refused. Ranges: RCn_MIN/TRIM/MAX/REVERSED/DZ of each channel, the input calibration an
    override goes through (SERVOn_* shape the outputs to the servos, after it). A value the
    board does not give is a refusal, never a guess: a reversed rudder flown un-reversed
    steers the wrong way.
    """
    spec = mission.companion

    def param(name: str, what: str) -> float:
        value = link.read_param(name)
        if value is None:
            raise LinkError(f"could not read {name} from the board (the {what}); check the "
                            f"link, or give companion.{what} in the mission")
        return value

    def mapped(name: str, what: str, role: str) -> int:
        number = int(param(name, what))
        if not 1 <= number <= OVERRIDE_CHANNELS:  # the override would miss it, or worse
            raise LinkError(f"{name} = {number}: an RC override reaches channels "
                            f"1..{OVERRIDE_CHANNELS} only; map {role} to 1..{OVERRIDE_CHANNELS}")
        return number

    def channel(number: int, what: str) -> Channel:
        return Channel(number, *(int(param(f"RC{number}_{k}", what)) for k in
                                 ("MIN", "TRIM", "MAX")),
                       reversed=bool(param(f"RC{number}_REVERSED", what)))

    rudder = spec.rudder or channel(mapped("RCMAP_ROLL", "rudder", "steering"), "rudder")
    sail = spec.sail
    if sail is None:
        mainsail = _mainsail_channel(link)
        if mainsail is not None and mainsail > OVERRIDE_CHANNELS:
            raise LinkError(f"RC{mainsail}_OPTION = {MAINSAIL_OPTION} (MainSail): an RC override "
                            f"reaches channels 1..{OVERRIDE_CHANNELS} only; move the mainsail "
                            f"to 1..{OVERRIDE_CHANNELS}, or give companion.sail in the mission")
        sail = channel(mainsail or mapped("RCMAP_THROTTLE", "sail", "the mainsail"), "sail")
    if rudder.number == sail.number:
        raise LinkError(f"the rudder and the mainsail are both on channel {rudder.number}: "
                        "map them to two channels (RCMAP_ROLL, RCn_OPTION 207 or "
                        "RCMAP_THROTTLE; or companion.rudder and companion.sail)")
    # each channel steps over its own dead zone: the mission's when it gives the channel
    rudder_dz = spec.deadzone_us if spec.rudder else int(param(f"RC{rudder.number}_DZ", "rudder"))
    sail_dz = spec.deadzone_us if spec.sail else int(param(f"RC{sail.number}_DZ", "sail"))
    return PwmMap(rudder=rudder, sail=sail, rudder_deadzone=rudder_dz, sail_deadzone=sail_dz)


def _mainsail_channel(link) -> int | None:
    """The first channel with RCn_OPTION 207 (MainSail), looked for on every channel the
    board has (ArduPilot: 16), not only the 8 an override reaches: one past them is refused,
    not passed over. The first channel past 8 whose option the board does not give ends the
    scan (a board with fewer channels)."""
    for n in range(1, MAX_RC_CHANNELS + 1):
        option = link.read_param(f"RC{n}_OPTION")
        if option == MAINSAIL_OPTION:
            return n
        if option is None and n > OVERRIDE_CHANNELS:
            return None
    return None


def check_pymavlink_url(url: str) -> str:
    """The pymavlink connection string for ``--connect``, refusing one pymavlink would misread
    (it takes any unknown string for a host name): ``SCHEME:HOST:PORT`` (or MAVSDK's
    ``SCHEME://HOST:PORT``), or a serial ``DEVICE[:BAUD]`` that exists."""
    try:
        endpoint = parse_endpoint(url)
    except EndpointError as exc:
        raise InputError(f"--connect {url}: {exc}") from None
    device = endpoint.device
    if endpoint.scheme == "serial" and not device.startswith("COM") and not Path(device).exists():
        raise InputError(f"--connect {url}: no serial device {device}")
    return endpoint.pymavlink_url


def signing_key(args) -> bytes | None:
    """The key of ``--signing-key FILE``, None without one; InputError naming the file."""
    if not getattr(args, "signing_key", None):
        return None
    try:
        return read_key(args.signing_key)
    except SigningKeyError as exc:
        raise InputError(f"--signing-key: {exc}") from None


def open_link(args, mission: Mission, tlog: str | None, key: bytes | None = None) -> Link:
    if key is not None:
        say("MAVLink 2 signing on: everything sent is signed, only signed messages are used")
    from companion.link.plausibility import Bounds

    spec = mission.companion
    bounds = Bounds(max_speed=spec.max_speed, max_turn_rate=spec.max_turn_rate)
    if args.autopilot == "px4":
        from companion.link.px4 import Px4Link

        link = Px4Link(args.connect, output=args.px4_output or "offboard",
                       tlog=tlog, log=say, signing_key=key, bounds=bounds)
        link.open(args.timeout)
        return link
    if args.px4_output:
        raise InputError(f"--px4-output {args.px4_output}: only with --autopilot px4")
    from companion.link.ardupilot import ArduPilotLink

    url = check_pymavlink_url(args.connect)
    sysid = mission.companion.gcs_sysid if args.gcs_sysid is None else args.gcs_sysid
    link = ArduPilotLink(url, gcs_sysid=sysid, tlog=tlog, log=say, signing_key=key,
                         bounds=bounds)
    link.open(args.timeout)
    try:
        link.pwm = board_pwm_map(link, mission)
    except BaseException:  # refused (or interrupted): the caller never gets the link to close
        link.close()
        raise
    r, s = link.pwm.rudder, link.pwm.sail
    say(f"steering on RC{r.number} ({r.min}/{r.trim}/{r.max}{' reversed' if r.reversed else ''}), "
        f"mainsail on RC{s.number} ({s.min}/{s.trim}/{s.max}{' reversed' if s.reversed else ''})"
        f"; overrides sent as system id {sysid}")
    return link


def preflight(link: Link, arm: bool, timeout: float, lockstep: bool = False,
              mode: str = "check", stop: threading.Event | None = None) -> None:
    """Link alive, position estimate ready, steering mode, armed; raises LinkError.

    ``mode``: "check" refuses unless the board is already in the steering mode; "set" switches
    to it; "wait" waits, without limit, for the pilot to switch into it from another mode (a
    companion restarted mid-run never grabs a boat already in MANUAL). A lockstep SITL's clock
    moves only when it is served, so there the waits send sticks-neutral commands (rudder
    centred, sheet tight) to let its estimate settle.
    """
    stop = stop or threading.Event()
    deadline = time.monotonic() + timeout
    while True:
        tel = link.telemetry()
        if tel.position_ready and tel.has_position and not tel.unhealthy:
            break
        if stop.is_set():
            raise Stopped()
        if time.monotonic() > deadline:
            why = f": {tel.unhealthy}" if tel.unhealthy else ""
            raise LinkError("the autopilot's position estimate is not ready (no fix or EKF "
                            f"still settling after {timeout:g} s{why}); wait and try again")
        if lockstep:
            link.send(0.0, 0.0)
        time.sleep(0.02)
    say(f"position ready: {tel.latitude_deg:.7f}, {tel.longitude_deg:.7f}; mode {tel.mode}, "
        f"{'armed' if tel.armed else 'disarmed'}")
    if mode == "wait":
        _wait_for_pilot(link, stop)
        tel = link.telemetry()
    elif tel.mode != link.manual_mode:
        if mode != "set":
            raise LinkError(f"the vehicle is in {tel.mode}, not {link.manual_mode}: the "
                            f"companion steers only in {link.manual_mode}. Switch to it, or pass "
                            "--set-mode (the companion switches) or --wait-manual (it waits for "
                            "the pilot)")
        link.set_mode(link.manual_mode)
        say(f"mode {link.manual_mode}")
    if not tel.armed:
        if not arm:
            raise LinkError("the vehicle is disarmed: arm it from the radio or ground station, "
                            "or pass --arm")
        link.arm()
        say("armed (sticks neutral first)")


def _wait_for_pilot(link: Link, stop: threading.Event) -> None:
    manual = link.manual_mode
    say(f"waiting for the pilot to switch into {manual} (now {link.telemetry().mode})")
    seen_other = link.telemetry().mode != manual
    while not stop.is_set():
        current = link.telemetry().mode
        if current != manual:
            seen_other = True
        elif seen_other:
            say(f"the pilot switched to {manual}: the companion takes the boat")
            return
        time.sleep(0.05)
    raise Stopped()


def _out_dir(args, mission: Mission) -> Path:
    out = Path(args.out) if args.out else Path("runs") / (
        f"{mission.name}-{time.strftime('%Y%m%d-%H%M%S')}")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".writable"
        probe.touch()
        probe.unlink()
    except OSError as exc:
        raise InputError(f"--out {out}: cannot write the records there ({exc.strerror})") \
            from None
    return out


def _write_outputs(out: Path, mission: Mission, result: FlightResult, plot: bool) -> None:
    lines = [f"{mission.name}: {result.reason}"]
    if result.summary is not None:
        lines += result.summary.lines()
    lines += result.trust_lines() + result.timing_lines()
    (out / "summary.txt").write_text("\n".join(lines) + "\n")
    for line in lines:
        print(f"  {line}")
    if plot and result.cycles:
        from companion.app.plot import plot_run
        from companion.app.records import read_record

        c = read_record(out / "run.csv").columns
        plot_run(mission, c["t_s"], c["x1_m"], c["x2_m"], out / "run.png",
                 title=f"{mission.name}: companion run", mode=c["mode"], tack=c["tack"])
    files = ["run.csv", "run.tlog", "summary.txt", *(["course.yaml"] if (
        out / "course.yaml").exists() else []), *(["run.png"] if plot else [])]
    print(f"  records in {out}/ ({', '.join(files)})")


class _Signals:
    """SIGINT/SIGTERM set ``stop`` instead of killing the process mid-command."""

    def __init__(self, stop: threading.Event):
        self.stop, self._old = stop, {}
        self.received: int | None = None  # the first signal that came
        self._announced = False

    def __enter__(self):
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._old[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, frame) -> None:
        # nothing else: a print here, landing during one of the main flow's, raises
        # "reentrant call"; the main flow says it (announce)
        self.received = self.received or signum
        self.stop.set()

    def announce(self) -> None:
        """Say which signal stopped the run, once, from the main flow."""
        if self.received and not self._announced:
            self._announced = True
            say(f"{signal.Signals(self.received).name}: stopping as asked")

    def __exit__(self, *exc) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)


def cmd_run(args) -> int:
    key = signing_key(args)
    mission = load_mission(args.mission)
    if mission.boat.model not in SAILBOATS:
        raise MissionError(mission.source, "boat.model",
                           f"'{mission.boat.model}' is a simulation model; a live run needs a "
                           f"sailboat ({', '.join(SAILBOATS)})")
    if args.no_anticipation:
        mission = replace(mission, gains=replace(mission.gains, anticipation=False))
    if args.rudder_effectiveness:
        mission = replace(mission, gains=replace(mission.gains,
                                                 rudder_effectiveness=args.rudder_effectiveness))
    if args.origin:
        mission = placed(mission, args.origin)
    frame = None if mission.gates_pending else _frame(mission)  # pending: once laid
    out = _out_dir(args, mission)
    if not mission.gates_pending:
        _say_feasibility(mission)
    stop = threading.Event()
    settings = LoopSettings(stale_after=mission.companion.stale_after,
                            release_after=mission.companion.release_after,
                            end_mode=args.end_mode or mission.companion.end_mode,
                            wind_source=args.wind,
                            health_grace=mission.companion.health_grace)
    result: FlightResult | None = None  # once set, the flight has handed back (or yielded)
    with _Signals(stop) as signals, contextlib.ExitStack() as closing:
        try:
            link = open_link(args, mission, str(out / "run.tlog"), key)
        except LinkError as exc:
            print(f"slalom run: {exc}", file=sys.stderr)
            return EXIT_LINK
        closing.callback(link.close)  # whatever happens from here on, last
        recorded_as = mission.source  # the mission file the record names
        report = GroundReport(link, say, gates=len(mission.gates),
                              cross_track=_cross_track(mission))
        closing.callback(report.close)
        if mission.gates_pending:  # before anything that could change the board
            try:
                source = mission.source
                mission, buoys = _autopilot_gates(link, mission, args.timeout)
                recorded_as = _save_course(out, source, buoys, mission.course.width)
                frame = _frame(mission)
                report.gates, report.cross_track = len(mission.gates), _cross_track(mission)
            except (InputError, MissionError, LinkError) as exc:
                print(f"slalom run: {exc}", file=sys.stderr)
                report.refusal(str(exc))
                return EXIT_LINK if isinstance(exc, LinkError) else EXIT_INPUT
        try:
            if settings.end_mode not in link.end_modes:
                raise LinkError(f"the end mode {settings.end_mode} is not one this autopilot "
                                f"can be switched to here ({', '.join(link.end_modes)})")
            preflight(link, args.arm, args.timeout, args.lockstep, args.mode_policy, stop)
            link.request_rates(min(25.0, mission.rate_hz))
            clock = (LockstepClock(link) if args.lockstep else WallClock(args.speedup))
            _start_fresh(link, clock, settings.stale_after / 2, args.lockstep)
            say(f"flying {mission.name}: {len(mission.gates)} gates, {mission.rate_hz:g} Hz, "
                f"{'lockstep' if args.lockstep else f'x{args.speedup:g} clock'}")
            with RecordWriter(out / "run.csv", recorded_as,
                              cross_track=_cross_track(mission)) as record:
                result = fly(mission, link, frame, clock, settings, stop,
                             on_event=report.event,
                             on_row=lambda row: (record.write(row), report.row(row)))
        except Stopped:
            signals.announce()
            say("stopped before the flight began")
            return EXIT_OK
        except LinkError as exc:
            print(f"slalom run: {exc}", file=sys.stderr)
            report.refusal(str(exc))
            if result is None:  # after the flight: it handed back, or the pilot has it
                _release_quietly(link)
            return EXIT_LINK
        except BaseException:
            if result is None:  # whatever went wrong, the board gets its channels back
                _release_quietly(link)
            raise
        signals.announce()
    _write_outputs(out, mission, result, args.plot)
    if result.completed:
        return EXIT_OK if result.summary and result.summary.all_gates else EXIT_MISSED
    return EXIT_OK if result.reason == "stopped" else EXIT_LINK


def _cross_track(mission: Mission):
    """The mission field's distance to its path; None while the course is still the
    autopilot's to give (no field yet)."""
    return None if mission.field is None else mission.field.cross_track


def _say_feasibility(mission: Mission) -> None:
    from companion.sim.sailing import feasibility_lines

    for line in feasibility_lines(mission):  # in the mission's wind: the autopilot's may differ
        say(line.strip())


def _autopilot_gates(link: Link, mission: Mission, timeout: float
                     ) -> tuple[Mission, list[tuple[float, float]]]:
    """``mission`` with its gates at the NAV_WAYPOINTs of the autopilot's stored mission,
    downloaded now, and those buoys (latitude, longitude); InputError (bad input: exit 2) for
    none, or for waypoints no course can be laid through, LinkError if the board does not
    send it. Nothing on the board changes."""
    say("downloading the autopilot's stored mission (its waypoints are the buoys)")
    waypoints = link.download_mission(timeout)
    if not waypoints:
        raise InputError("the autopilot has no stored mission (no NAV_WAYPOINT item): plan "
                         "the buoys as waypoints in the ground station and upload them "
                         "(QGroundControl: Plan, Upload; Mission Planner: Write WPs; MAVProxy: "
                         "wp load FILE), or list the gates in the mission file")
    for w in waypoints:
        if not w.geographic or (w.latitude_deg == 0.0 and w.longitude_deg == 0.0):
            where = f"in frame {w.frame}" if not w.geographic else "at 0, 0"
            raise InputError(f"the autopilot's mission item {w.seq} is a waypoint {where}, "
                             "not a buoy's latitude and longitude: plan each buoy as a waypoint "
                             "on the map")
    buoys = [(w.latitude_deg, w.longitude_deg) for w in waypoints]
    try:
        laid = with_buoys(mission, buoys, label=lambda i: f"mission item {waypoints[i].seq}")
    except CourseError as exc:
        raise InputError(f"the autopilot's mission: {exc.message}") from None
    say(f"{len(waypoints)} buoys from the autopilot's mission (items "
        f"{', '.join(str(w.seq) for w in waypoints)}), gates {mission.course.width:g} m wide; "
        f"first buoy {waypoints[0].latitude_deg:.7f}, {waypoints[0].longitude_deg:.7f}")
    _say_feasibility(laid)
    return laid, buoys


def _save_course(out: Path, source: str, buoys: list[tuple[float, float]], width: float) -> str:
    """The course flown, as a mission file in the run's folder (``course.yaml``: the mission
    file with the downloaded buoys listed), so that the record plots and the course flies
    offline after the stored mission has changed; the path the record names: that file, or
    the mission file itself if it cannot be written (said)."""
    path = out / "course.yaml"
    note = (f"The course 'slalom run' flew: {source} with its gates at the {len(buoys)} "
            f"waypoints of the\nautopilot's stored mission, downloaded "
            f"{time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime())}.")
    try:
        path.write_text(course_file(Path(source).read_text(encoding="utf-8"), buoys, width,
                                    note), encoding="utf-8")
    except (OSError, ValueError) as exc:  # not a file to read or write: the run goes on
        why = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
        say(f"the course flown is not saved ({path}: {why}); the record names {source}")
        return source
    return str(path)


def _start_fresh(link: Link, clock, max_age: float, lockstep: bool,
                 timeout: float = 3.0) -> None:
    """Start on telemetry at the new rates, not on a 1 Hz sample from before the request.

    A lockstep SITL's clock stood still through pre-flight and moves only when served, so
    there the wait sends sticks-neutral commands (rudder centred, sheet tight) meanwhile.
    """
    deadline = time.monotonic() + timeout
    while clock.age(link.telemetry()) > max_age and time.monotonic() < deadline:
        if lockstep:
            link.send(0.0, 0.0)
            link.wait_telemetry(link.telemetry().boot_time, 0.05)
        else:
            time.sleep(0.01)


def _release_quietly(link: Link) -> None:
    with contextlib.suppress(Exception):
        link.release()


def _hand_back_quietly(link: Link, end_mode: str, reason: str = "calibration over") -> None:
    """The loop's hand-back (no mode change if the pilot switched away meanwhile), whatever
    the link raises."""
    with contextlib.suppress(Exception):
        hand_back(link, end_mode, reason, say)




def sitl_options(mission: Mission, origin: Origin, autopilot: str, speedup: float,
                 lockstep: bool) -> list[str]:
    """``slalom sitl`` options that put the boat at the mission's start, in its wind. It waits
    there at rest, sheet tight, until the companion takes it."""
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
    for name, value in mission.boat.params.items():
        argv += ["--model-param", f"{name}={value:g}"]
    argv += ["--lockstep", "--lockstep-period", f"{1.0 / mission.rate_hz:g}"] if lockstep else [
        "--speedup", f"{speedup:g}"]
    return argv


def cmd_demo(args) -> int:
    """The SITL in its own process, the companion against it over UDP, summary and plot."""
    import subprocess


    signing_key(args)  # a bad key file: said before anything starts
    mission = load_mission(args.mission)
    if mission.gates_pending:
        raise InputError(f"{args.mission}: the gates come from the autopilot's stored mission "
                         "and the built-in SITL starts with none: run 'slalom sitl', upload "
                         "the buoys to it (MAVProxy: wp load FILE) and fly with 'slalom run'")
    origin = args.origin or mission.origin or DEFAULT_ORIGIN
    mission = placed(mission, origin)
    out = _out_dir(args, mission)
    port = free_udp_port()
    argv = [sys.executable, "-m", "sitl", "--link", f"udpout:127.0.0.1:{port}",
            "--exit-with-parent",
            *sitl_options(mission, origin, args.autopilot, args.speedup, args.lockstep)]
    if args.signing_key:
        argv += ["--signing-key", args.signing_key]
    if args.wind_shift:
        argv += ["--wind-shift", f"{args.wind_shift[0]:g},{args.wind_shift[1]:g}"]
    say(f"starting the SITL boat ({args.autopilot} profile, {mission.boat.model} model, "
        f"{'lockstep' if args.lockstep else f'x{args.speedup:g}'}); log in {out}/sitl.log")
    with open(out / "sitl.log", "w") as log:
        sitl = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT)
    try:
        url = (f"udpin://127.0.0.1:{port}" if args.autopilot == "px4"
               else f"udpin:127.0.0.1:{port}")
        run_args = argparse.Namespace(
            mission=args.mission, connect=url, autopilot=args.autopilot, gcs_sysid=None,
            timeout=args.timeout, arm=True, origin=origin, out=str(out), plot=True,
            mode_policy="set",
            speedup=args.speedup, lockstep=args.lockstep, wind="auto", end_mode=None,
            no_anticipation=args.no_anticipation, rudder_effectiveness=None,
            signing_key=args.signing_key, px4_output=args.px4_output)
        return cmd_run(run_args)
    finally:
        sitl.terminate()
        try:
            sitl.wait(timeout=5)
        except subprocess.TimeoutExpired:
            sitl.kill()


def cmd_calibrate(args) -> int:
    from companion.app.calibrate import fit_rudder, manoeuvre
    from companion.core.frames import Wind

    origin = args.origin or DEFAULT_ORIGIN  # the fit needs no absolute position
    frame = LocalFrame(origin)
    wind = Wind.from_compass(args.wind[0], args.wind[1], origin.x1_bearing_deg) if args.wind \
        else None
    key = signing_key(args)
    stop = threading.Event()
    mission = _CalibrationMission()
    spec = mission.companion  # the limits and end mode a mission would give, by default
    settings = LoopSettings(stale_after=args.stale_after or spec.stale_after,
                            release_after=args.release_after or spec.release_after,
                            end_mode=args.end_mode or spec.end_mode,
                            health_grace=spec.health_grace)
    with _Signals(stop) as signals, contextlib.ExitStack() as closing:
        try:
            link = open_link(args, mission, args.tlog, key)
        except LinkError as exc:
            print(f"slalom calibrate: {exc}", file=sys.stderr)
            return EXIT_LINK
        closing.callback(link.close)  # on every way out, unexpected ones too
        try:
            preflight(link, args.arm, args.timeout, args.lockstep, args.mode_policy, stop)
        except (Stopped, LinkError) as exc:  # refused: the board is left exactly as it was
            if isinstance(exc, Stopped):
                signals.announce()
                return EXIT_OK
            print(f"slalom calibrate: {exc}", file=sys.stderr)
            return EXIT_LINK
        end_mode = settings.end_mode
        try:
            link.request_rates(10.0)
            clock = LockstepClock(link) if args.lockstep else WallClock(args.speedup)
            _start_fresh(link, clock, settings.stale_after / 2, args.lockstep)
            samples = manoeuvre(link, frame, wind, clock, stop, on_event=say,
                                staleness=settings.staleness(say),
                                health_grace=settings.health_grace)
            cal = fit_rudder(samples)
        except TakenOver as exc:  # the pilot has it: give the sticks back, touch no mode
            _release_quietly(link)
            print(f"slalom calibrate: {exc}", file=sys.stderr)
            return EXIT_LINK
        except (Stopped, LinkError) as exc:
            _hand_back_quietly(link, end_mode, "calibration stopped" if isinstance(exc, Stopped)
                               else f"calibration failed: {exc}")
            if isinstance(exc, Stopped):
                signals.announce()
                say("calibration interrupted: handed back")
                return EXIT_OK
            print(f"slalom calibrate: {exc}", file=sys.stderr)
            return EXIT_LINK
        except BaseException:
            _release_quietly(link)
            raise
        _hand_back_quietly(link, end_mode)
    print(f"rudder effectiveness {cal.effectiveness:.3f} rad/m "
          f"({cal.samples} samples, fit residual {cal.residual:.3f} rad/s)"
          f"{'; the rudder is REVERSED' if cal.reversed else ''}")
    print("paste into the mission:")
    for line in cal.mission_lines(getattr(link, "pwm", None) if args.autopilot != "px4"
                                  else None):
        print(f"  {line}")
    return EXIT_OK


class _CalibrationMission:
    """What open_link needs of a mission when there is none: the companion defaults."""

    def __init__(self):
        from companion.mission import CompanionSpec

        self.companion = CompanionSpec()


def _link_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--autopilot", choices=("ardupilot", "px4"), default="ardupilot",
                   help="ArduPilot Rover (RC override in MANUAL, pymavlink) or PX4 (MAVSDK: "
                        "Offboard setpoints, or DO_SET_ACTUATOR in MANUAL, see --px4-output); "
                        "default ardupilot")
    _px4_output_option(p)
    p.add_argument("--gcs-sysid", type=whole(low=1, high=255), metavar="ID",
                   help="system id to send as; must equal the board's MAV_GCS_SYSID "
                        "(default: the mission's, else 255)")
    p.add_argument("--timeout", type=_positive, default=15.0,
                   help="seconds to wait for the autopilot and its position (default 15)")
    group = p.add_mutually_exclusive_group()
    group.add_argument("--set-mode", dest="mode_policy", action="store_const", const="set",
                       help="switch the board to the steering mode, MANUAL (PX4: OFFBOARD, or "
                            "MANUAL with --px4-output actuator); default: refuse unless it is")
    group.add_argument("--wait-manual", dest="mode_policy", action="store_const", const="wait",
                       help="wait for the pilot to switch into MANUAL, then fly (for a service "
                            "started at boot)")
    p.set_defaults(mode_policy="check")
    _signing_option(p)


def _px4_output_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--px4-output", choices=("offboard", "actuator"),
                   help="PX4 only, how the rudder and sail reach the board. offboard (default; "
                        "PX4 v1.13): SET_ACTUATOR_CONTROL_TARGET setpoints in OFFBOARD, which "
                        "PX4 times out (COM_OF_LOSS_T, then COM_OBL_RC_ACT) if the companion "
                        "dies. actuator (PX4 v1.14 and later): DO_SET_ACTUATOR in MANUAL, which "
                        "PX4 never times out: after a crash the rudder and sail stay where they "
                        "were until the boat is disarmed")


def _signing_option(p: argparse.ArgumentParser, whose: str = "the one given to MAVProxy's "
                    "'signing setup PASSPHRASE' on the board") -> None:
    p.add_argument("--signing-key", metavar="FILE",
                   help=f"MAVLink 2 signing with the key of the passphrase in FILE, {whose}")


def register(sub) -> None:
    p = sub.add_parser("run", help="fly a mission against a live MAVLink autopilot",
                       description="Fly MISSION against an autopilot. Steering mode MANUAL "
                                   "(ArduPilot); the pilot switching away stops the companion.")
    p.add_argument("mission", help="mission YAML file")
    p.add_argument("--connect", required=True, metavar="URL",
                   help="pymavlink connection: /dev/serial0:921600, udpin:0.0.0.0:14550, "
                        "tcp:127.0.0.1:5760 (PX4: MAVSDK URLs, udpin://0.0.0.0:14540)")
    _link_options(p)
    p.add_argument("--arm", action="store_true", help="arm (sticks neutral first) if disarmed")
    p.add_argument("--origin", type=_origin_arg, metavar="LAT,LON[,BEARING]",
                   help="the mission frame's origin, if the mission has none")
    p.add_argument("--out", metavar="DIR", help="records folder (default runs/MISSION-TIME)")
    p.add_argument("--plot", action="store_true", help="also draw run.png")
    p.add_argument("--speedup", type=_positive, default=1.0,
                   help="the autopilot's time runs this much faster (a SITL's --speedup)")
    p.add_argument("--lockstep", action="store_true",
                   help="follow the autopilot's clock (a SITL started with --lockstep)")
    p.add_argument("--wind", choices=("auto", "mission"), default="auto",
                   help="auto: the autopilot's WIND message when present, else the mission's")
    p.add_argument("--end-mode", choices=END_MODES, metavar="MODE",
                   help=f"mode at the end: {', '.join(END_MODES)} (default HOLD)")
    p.add_argument("--no-anticipation", action="store_true", help="the classical baseline")
    p.add_argument("--rudder-effectiveness", type=_positive, metavar="RAD_PER_M",
                   help="override the mission's (what 'slalom calibrate' measures)")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("demo", help="the slalom flown by the companion against the built-in SITL",
                       description="Start the SITL boat in its own process at the mission's "
                                   "start, fly the mission against it over UDP, print the "
                                   "summary and draw the plot.")
    p.add_argument("mission", nargs="?", default=DEMO_MISSION,
                   help="mission YAML (default: the paper's slalom)")
    p.add_argument("--autopilot", choices=("ardupilot", "px4"), default="ardupilot")
    _px4_output_option(p)
    p.add_argument("--speedup", type=_positive, default=5.0,
                   help="simulated time runs this much faster than real time (default 5)")
    p.add_argument("--lockstep", action="store_true",
                   help="lockstep instead: as fast as both sides go, independent of load")
    p.add_argument("--origin", type=_origin_arg, metavar="LAT,LON[,BEARING]",
                   help="where on Earth (default: the mission's, else Brest harbour)")
    p.add_argument("--out", metavar="DIR", help="records folder (default runs/MISSION-TIME)")
    p.add_argument("--timeout", type=_positive, default=20.0,
                   help="seconds to wait for the SITL and its position (default 20)")
    p.add_argument("--no-anticipation", action="store_true", help="the classical baseline")
    p.add_argument("--wind-shift", type=floats(2, "T,NEW_FROM_DEG"), metavar="T,NEW_FROM_DEG",
                   help="the SITL's wind comes from NEW_FROM_DEG (compass) from its time T [s] "
                        "on (its boot: the companion starts a few seconds later)")
    _signing_option(p, "for the SITL and the companion both")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("calibrate", help="measure the boat's rudder effectiveness and sign",
                       description="Sail a short manoeuvre in MANUAL (straight, a quarter "
                                   "rudder each way) and print the mission lines to paste. "
                                   "Start on a reach with room to turn.")
    p.add_argument("--connect", required=True, metavar="URL", help="as for 'slalom run'")
    _link_options(p)
    p.add_argument("--arm", action="store_true", help="arm (sticks neutral first) if disarmed")
    p.add_argument("--wind", type=_wind_arg, metavar="SPEED,FROM_DEG",
                   help="the wind, if the autopilot sends no WIND message")
    p.add_argument("--origin", type=_origin_arg, metavar="LAT,LON[,BEARING]",
                   help="mission frame origin (default: any; only turn rates are measured)")
    p.add_argument("--speedup", type=_positive, default=1.0, help="a SITL's --speedup")
    p.add_argument("--lockstep", action="store_true", help="a SITL started with --lockstep")
    p.add_argument("--tlog", metavar="FILE", help="record the link to this .tlog")
    p.add_argument("--end-mode", choices=END_MODES, metavar="MODE",
                   help=f"mode at the end: {', '.join(END_MODES)} (default HOLD)")
    p.add_argument("--stale-after", type=_positive, metavar="S",
                   help="telemetry older than this: rudder centred, sail eased (default 1, as "
                        "a mission's companion.stale_after_s)")
    p.add_argument("--release-after", type=_positive, metavar="S",
                   help="this much older still: release and hand back (default 2, as a "
                        "mission's companion.release_after_s)")
    p.set_defaults(func=cmd_calibrate)
