"""``slalom run``: fly a mission against a live autopilot, and the registration of the three
live commands (``run``; ``demo`` in :mod:`companion.app.demo`; ``calibrate`` in
:mod:`companion.app.calibrate_command`).

The pieces: the options (:mod:`companion.app.options`), the link opened from them
(:mod:`companion.app.connect`, the board's channels :mod:`companion.link.board_channels`),
pre-flight (:mod:`companion.app.preflight`), the session that holds signals, records, link
and exit codes (:mod:`companion.app.session`), the records folder
(:mod:`companion.app.run_files`) and the loop (:mod:`companion.app.loop`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import replace
from pathlib import Path

from companion.app.clock import LockstepClock, WallClock
from companion.app.connect import check_pymavlink_url, open_link, signing_key
from companion.app.console import say
from companion.app.exits import EXIT_LINK, EXIT_MISSED, EXIT_OK, Exit
from companion.app.loop import FlightResult, LoopSettings, Row, fly
from companion.app.options import (
    RunOptions,
)
from companion.app.preflight import preflight, start_fresh
from companion.app.records import CrossTrack, RecordWriter
from companion.app.report import GroundReport
from companion.app.run_fence import fence_for_run
from companion.app.run_files import Records, out_dir
from companion.app.session import AFTER, COMMANDING, Session
from companion.app.session import (  # noqa: F401 - tests/test_loop_rules.py takes it from here
    hand_back_quietly as _hand_back_quietly,
)
from companion.argtypes import InputError
from companion.core.geo import DEFAULT_ORIGIN, LocalFrame
from companion.core.marks import Mark
from companion.core.race import RaceCourse
from companion.link.base import Link, LinkError
from companion.link.board_channels import board_pwm_map
from companion.mission import SAILBOATS, Mission, MissionError, load_mission, placed
from companion.mission.course import CourseError, course_file, with_buoys

__all__ = ["DEFAULT_ORIGIN", "board_pwm_map", "check_pymavlink_url", "cmd_run", "fly_run",
           "open_link", "preflight"]


def cmd_run(options: RunOptions) -> int:
    """Fly the mission; the exit code of the flight (the records' state does not change it)."""
    key = signing_key(options.link.signing_key)  # a bad key file: said first
    return fly_run(options, load_mission(options.mission, options.rudder_effectiveness), key)


def fly_run(options: RunOptions, mission: Mission, key: bytes | None) -> int:
    """``slalom run`` with the mission loaded and the signing key read (``slalom demo``
    reads both before it starts its SITL)."""
    mission = _as_flown(options, mission)
    if not mission.gates_pending:  # refused before anything starts; pending: once laid
        _frame(mission)
    out = out_dir(options.out, mission.name)
    if not mission.gates_pending:
        _say_feasibility(mission)
    records = Records(out, options.max_record_mb)
    with Session("run", records) as session:
        link = session.open(lambda: open_link(options.link, mission, str(out / "run.tlog"), key))
        followed = _Followed(mission)
        report = session.ground_report(gates=len(mission.gates),
                                       cross_track=followed.cross_track())
        recorded_as = mission.source  # the mission file the record names
        if mission.gates_pending:  # before anything that could change the board
            mission, recorded_as = _lay_autopilot_course(link, mission, out, options, report)
            followed = _Followed(mission)
            report.cross_track = followed.cross_track()
        frame = _frame(mission)
        routed = mission.race
        mission, _ = fence_for_run(link, mission, options.link.timeout)  # refused: exit 2
        if mission.race is not routed:  # legs routed round the autopilot's zones
            followed = _Followed(mission)
            report.cross_track = followed.cross_track()
        session.stage = COMMANDING
        result = _fly(options, mission, link, frame, session, report, recorded_as, followed)
    if session.exit is not None:
        return session.exit
    records.finish(mission, result, options.plot)
    return _exit_of(result)


def _as_flown(options: RunOptions, mission: Mission) -> Mission:
    """The mission with the command line's changes: a sailboat, checked; the baseline law,
    a measured rudder effectiveness, an origin."""
    if mission.boat.model not in SAILBOATS:
        raise MissionError(mission.source, "boat.model",
                           f"'{mission.boat.model}' is a simulation model; a live run needs a "
                           f"sailboat ({', '.join(SAILBOATS)})")
    if options.no_anticipation:
        mission = replace(mission, gains=replace(mission.gains, anticipation=False))
    if options.rudder_effectiveness and (
            mission.gains.rudder_effectiveness != options.rudder_effectiveness):
        raise ValueError("load the mission with the command line's rudder effectiveness "
                         "(load_mission(path, rudder_effectiveness)): the course's default "
                         "turn radius follows from it")
    if options.origin:
        mission = placed(mission, options.origin)
    return mission


def _settings(options: RunOptions, mission: Mission) -> LoopSettings:
    spec = mission.companion
    return LoopSettings(stale_after=spec.stale_after, release_after=spec.release_after,
                        end_mode=options.link.end_mode or spec.end_mode,
                        wind_source=options.wind, health_grace=spec.health_grace)


def _fly(options: RunOptions, mission: Mission, link: Link, frame: LocalFrame,
         session: Session, report: GroundReport, recorded_as: str,
         followed: _Followed) -> FlightResult:
    """Pre-flight, then the flight with its record; the session's stage moves on once the
    flight has handed back (or the pilot has the boat)."""
    lo, settings = options.link, _settings(options, mission)
    if settings.end_mode not in link.end_modes:
        raise LinkError(f"the end mode {settings.end_mode} is not one this autopilot "
                        f"can be switched to here ({', '.join(link.end_modes)})")
    preflight(link, lo.arm, lo.timeout, lo.lockstep, lo.mode_policy, session.stop)
    link.request_rates(min(25.0, mission.rate_hz))
    clock = (LockstepClock(link, patience=settings.stale_after) if lo.lockstep
             else WallClock(lo.speedup))
    start_fresh(link, clock, settings.stale_after / 2, lo.lockstep)
    say(f"flying {mission.name}: {len(mission.gates)} gates, {mission.rate_hz:g} Hz, "
        f"{'lockstep' if lo.lockstep else f'x{lo.speedup:g} clock'}")
    assert session.records.out is not None
    with RecordWriter(session.records.out / "run.csv", recorded_as,
                      cross_track=followed.cross_track()) as record:
        result = fly(mission, link, frame, clock, settings, session.stop,
                     on_event=report.event, on_row=_on_row(record, report, session.records),
                     on_course=followed.laid)
        session.stage = AFTER  # handed back, or the pilot has it: nothing more is sent
    return result


def _on_row(record: RecordWriter, report: GroundReport,
            records: Records) -> Callable[[Row], None]:
    """Each row of the loop: to the record, to the ground report, its time to the records'
    warnings."""
    def on_row(row: Row) -> None:
        records.t = row["t_s"]
        record.write(row)
        report.row(row)

    return on_row


def _exit_of(result: FlightResult) -> Exit:
    """The flight's own exit code."""
    if result.completed:
        return EXIT_OK if result.summary and result.summary.all_gates else EXIT_MISSED
    return EXIT_OK if result.reason == "stopped" else EXIT_LINK


def _frame(mission: Mission) -> LocalFrame:
    origin = mission.origin
    if origin is None:
        raise MissionError(mission.source, "origin",
                           "is required to fly on real water: add origin: {latitude_deg, "
                           "longitude_deg, x1_bearing_deg} or pass --origin LAT,LON[,BEARING]")
    return LocalFrame(origin)


class _Followed:
    """The course the records' and the ground report's distances are measured to: the
    mission's, and a race course as the loop lays it from where the boat is (:meth:`laid`,
    its approach included), or the distances of a boat sailing its approach would be
    measured to a lead-in it never sails."""

    def __init__(self, mission: Mission) -> None:
        self.field, self.race = mission.field, mission.race

    def laid(self, race: RaceCourse) -> None:
        self.race = race

    def cross_track(self) -> CrossTrack | None:
        """The distance to the path (a race course: to the part of it a boat that expects the
        row's next item follows); None while the course is still the autopilot's to give."""
        return None if self.field is None and self.race is None else self._distance

    def _distance(self, x1: float, x2: float, next_item: int) -> float:
        if self.race is not None:
            return float(self.race.cross_track(x1, x2, next_item))
        assert self.field is not None
        return float(self.field.cross_track(x1, x2))


def _say_feasibility(mission: Mission) -> None:
    from companion.sim.sailing import feasibility_lines

    for line in feasibility_lines(mission):  # in the mission's wind: the autopilot's may differ
        say(line.strip())


# --- a course from the autopilot's stored mission ------------------------------------------

def _lay_autopilot_course(link: Link, mission: Mission, out: Path, options: RunOptions,
                          report: GroundReport) -> tuple[Mission, str]:
    """The mission laid through the autopilot's waypoints, and the file the record names
    (``course.yaml``, else the mission file); the ground report told of its gates."""
    source = mission.source
    laid, buoys = _autopilot_gates(link, mission, options.link.timeout)
    race, course = laid.race, laid.course
    marks = {i + 1: it.side for i, it in enumerate(race.items if race else ())
             if isinstance(it, Mark)}  # by the buoy's place in the list the file keeps
    recorded_as = _save_course(out, source, buoys, _width(laid), marks,
                               course.clearance if course else None)
    report.gates = len(laid.gates)
    return laid, recorded_as


def _width(mission: Mission) -> float:
    """The gates' width of a course laid through buoys given by position only."""
    assert mission.course is not None and mission.course.width is not None
    return mission.course.width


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
        laid = with_buoys(mission, buoys, label=lambda i: f"mission item {waypoints[i].seq}",
                          items=[w.seq for w in waypoints])
    except CourseError as exc:
        raise InputError(f"the autopilot's mission: {exc.message}") from None
    say(f"{len(waypoints)} buoys from the autopilot's mission (items "
        f"{', '.join(str(w.seq) for w in waypoints)}), gates {_width(mission):g} m wide; "
        f"first buoy {waypoints[0].latitude_deg:.7f}, {waypoints[0].longitude_deg:.7f}")
    _say_feasibility(laid)
    return laid, buoys


def _save_course(out: Path, source: str, buoys: list[tuple[float, float]], width: float,
                 marks: Mapping[int, int] | None = None, clearance: float | None = None) -> str:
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
                                    note, marks, clearance), encoding="utf-8")
    except (OSError, ValueError) as exc:  # not a file to read or write: the run goes on
        why = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
        say(f"the course flown is not saved ({path}: {why}); the record names {source}")
        return source
    return str(path)
