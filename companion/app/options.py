"""The options of the live commands (``slalom run``, ``demo``, ``calibrate``): how they are
spelled on the command line, and the frozen dataclasses the commands take instead of an
``argparse.Namespace``."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

from companion.argtypes import check_lat_lon, floats, number, whole
from companion.core.geo import Origin
from companion.mission import END_MODES
from companion.mission.course import RUDDER_EFFECTIVENESS_RANGE
from companion.mission.shipped import DEMO_MISSION

__all__ = ["DEFAULT_MAX_RECORD_MB", "CalibrateOptions", "DemoOptions", "LinkOptions",
           "RunOptions", "add_calibrate_parser", "add_demo_parser", "add_run_parser"]

# [MB] that a run's records (run.csv and run.tlog) may take: about 80 hours at 10 Hz (12 MB
# an hour, measured), 20 at 50 Hz (~50); then the companion stops recording and says so
DEFAULT_MAX_RECORD_MB = 1000.0

ModePolicy = Literal["check", "set", "wait"]
Autopilot = Literal["ardupilot", "px4"]
Px4Output = Literal["offboard", "actuator"]


@dataclass(frozen=True)
class LinkOptions:
    """How the companion reaches the board and takes it (run and calibrate alike)."""

    connect: str
    autopilot: Autopilot = "ardupilot"
    px4_output: Px4Output | None = None  # PX4 only
    gcs_sysid: int | None = None  # None: the mission's
    timeout: float = 15.0  # [s] for the heartbeat and the position estimate
    mode_policy: ModePolicy = "check"  # refuse unless in the steering mode, set it, wait
    signing_key: str | None = None  # a key file
    arm: bool = False
    speedup: float = 1.0  # the board's clock runs this much faster (a SITL's --speedup)
    lockstep: bool = False  # follow the board's clock (a lockstep SITL)
    end_mode: str | None = None  # None: the mission's

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> LinkOptions:
        return cls(connect=args.connect, autopilot=args.autopilot, px4_output=args.px4_output,
                   gcs_sysid=args.gcs_sysid, timeout=args.timeout, mode_policy=args.mode_policy,
                   signing_key=args.signing_key, arm=args.arm, speedup=args.speedup,
                   lockstep=args.lockstep, end_mode=args.end_mode)


@dataclass(frozen=True)
class RunOptions:
    """``slalom run``."""

    mission: str
    link: LinkOptions
    origin: Origin | None = None
    out: str | None = None  # None: runs/MISSION-TIME
    plot: bool = False
    wind: Literal["auto", "mission"] = "auto"
    no_anticipation: bool = False
    rudder_effectiveness: float | None = None
    max_record_mb: float = DEFAULT_MAX_RECORD_MB

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> RunOptions:
        return cls(mission=args.mission, link=LinkOptions.from_args(args), origin=args.origin,
                   out=args.out, plot=args.plot, wind=args.wind,
                   no_anticipation=args.no_anticipation,
                   rudder_effectiveness=args.rudder_effectiveness,
                   max_record_mb=args.max_record_mb)


@dataclass(frozen=True)
class DemoOptions:
    """``slalom demo``: the SITL's part; the companion's is the run it makes of them."""

    mission: str = DEMO_MISSION
    autopilot: Autopilot = "ardupilot"
    px4_output: Px4Output | None = None
    speedup: float = 5.0
    lockstep: bool = False
    origin: Origin | None = None
    out: str | None = None
    timeout: float = 20.0
    no_anticipation: bool = False
    wind_shift: tuple[float, float] | None = None  # (t [s], new from [deg compass])
    signing_key: str | None = None
    max_record_mb: float = DEFAULT_MAX_RECORD_MB

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> DemoOptions:
        shift = tuple(args.wind_shift) if args.wind_shift else None
        return cls(mission=args.mission, autopilot=args.autopilot, px4_output=args.px4_output,
                   speedup=args.speedup, lockstep=args.lockstep, origin=args.origin,
                   out=args.out, timeout=args.timeout, no_anticipation=args.no_anticipation,
                   wind_shift=(shift[0], shift[1]) if shift else None,
                   signing_key=args.signing_key, max_record_mb=args.max_record_mb)

    def run(self, connect: str, origin: Origin, out: str) -> RunOptions:
        """The companion's run against the demo's SITL: it arms and sets the mode itself."""
        link = LinkOptions(connect=connect, autopilot=self.autopilot,
                           px4_output=self.px4_output, timeout=self.timeout, mode_policy="set",
                           signing_key=self.signing_key, arm=True, speedup=self.speedup,
                           lockstep=self.lockstep)
        return RunOptions(mission=self.mission, link=link, origin=origin, out=out, plot=True,
                          no_anticipation=self.no_anticipation,
                          max_record_mb=self.max_record_mb)


@dataclass(frozen=True)
class CalibrateOptions:
    """``slalom calibrate``."""

    link: LinkOptions
    wind: tuple[float, float] | None = None  # (speed [m/s], from [deg compass])
    origin: Origin | None = None
    tlog: str | None = None
    stale_after: float | None = None  # [s]; None: a mission's default
    release_after: float | None = None

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> CalibrateOptions:
        wind = (args.wind[0], args.wind[1]) if args.wind else None
        return cls(link=LinkOptions.from_args(args), wind=wind, origin=args.origin,
                   tlog=args.tlog, stale_after=args.stale_after,
                   release_after=args.release_after)


# --- the command line ------------------------------------------------------------------------

def _origin_arg(text: str) -> Origin:
    return Origin(*floats((2, 3), "LAT,LON[,X1_BEARING_DEG]", check_lat_lon)(text))


_wind_arg = floats(2, "SPEED,FROM_DEG", lambda v: None if v[0] > 0 else "the speed must be > 0")
_positive = number(positive=True)
Command = Callable[[argparse.Namespace], int]


def add_run_parser(sub: argparse._SubParsersAction, func: Command) -> None:
    """Declare ``slalom run``'s options on ``sub``; ``func`` runs it."""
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
    _record_budget(p)
    p.add_argument("--plot", action="store_true", help="also draw run.png")
    p.add_argument("--speedup", type=_positive, default=1.0,
                   help="the autopilot's time runs this much faster (a SITL's --speedup)")
    p.add_argument("--lockstep", action="store_true",
                   help="follow the autopilot's clock (a SITL started with --lockstep)")
    p.add_argument("--wind", choices=("auto", "mission"), default="auto",
                   help="auto: the autopilot's WIND message when present, else the mission's")
    _end_mode(p)
    p.add_argument("--no-anticipation", action="store_true", help="the classical baseline")
    p.add_argument("--rudder-effectiveness", type=number(*RUDDER_EFFECTIVENESS_RANGE),
                   metavar="RAD_PER_M",
                   help="override the mission's (what 'slalom calibrate' measures)")
    p.set_defaults(func=func)


def add_demo_parser(sub: argparse._SubParsersAction, func: Command) -> None:
    """Declare ``slalom demo``'s options on ``sub``; ``func`` runs it."""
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
    _record_budget(p)
    p.add_argument("--timeout", type=_positive, default=20.0,
                   help="seconds to wait for the SITL and its position (default 20)")
    p.add_argument("--no-anticipation", action="store_true", help="the classical baseline")
    p.add_argument("--wind-shift", type=floats(2, "T,NEW_FROM_DEG"), metavar="T,NEW_FROM_DEG",
                   help="the SITL's wind comes from NEW_FROM_DEG (compass) from its time T [s] "
                        "on (its boot: the companion starts a few seconds later)")
    _signing_option(p, "for the SITL and the companion both")
    p.set_defaults(func=func)


def add_calibrate_parser(sub: argparse._SubParsersAction, func: Command) -> None:
    """Declare ``slalom calibrate``'s options on ``sub``; ``func`` runs it."""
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
    _end_mode(p)
    p.add_argument("--stale-after", type=_positive, metavar="S",
                   help="telemetry older than this: rudder centred, sail eased (default 1, as "
                        "a mission's companion.stale_after_s)")
    p.add_argument("--release-after", type=_positive, metavar="S",
                   help="this much older still: release and hand back (default 2, as a "
                        "mission's companion.release_after_s)")
    p.set_defaults(func=func)


def _end_mode(p: argparse.ArgumentParser) -> None:
    p.add_argument("--end-mode", choices=END_MODES, metavar="MODE",
                   help=f"mode at the end: {', '.join(END_MODES)} (default HOLD)")


def _record_budget(p: argparse.ArgumentParser) -> None:
    p.add_argument("--max-record-mb", type=_positive, default=DEFAULT_MAX_RECORD_MB,
                   metavar="MB",
                   help="the run's records (run.csv, run.tlog) stop growing past this: the "
                        "companion says so and flies on (default "
                        f"{DEFAULT_MAX_RECORD_MB:g})")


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
