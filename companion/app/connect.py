"""The link a live command flies through, opened from its options: the connection string
checked, the signing key read, the ArduPilot board's channel map read (and refused) before
anything is sent."""

from __future__ import annotations

from pathlib import Path

from companion.app.console import say
from companion.app.options import LinkOptions
from companion.argtypes import InputError
from companion.link.base import Link
from companion.link.board_channels import HasCompanion, board_pwm_map
from companion.link.plausibility import Bounds
from companion.link.signing import SigningKeyError, read_key
from companion.link.urls import EndpointError, parse_endpoint

__all__ = ["check_pymavlink_url", "open_link", "signing_key"]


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


def signing_key(path: str | None) -> bytes | None:
    """The key of ``--signing-key FILE``, None without one; InputError naming the file."""
    if not path:
        return None
    try:
        return read_key(path)
    except SigningKeyError as exc:
        raise InputError(f"--signing-key: {exc}") from None


def open_link(options: LinkOptions, mission: HasCompanion, tlog: str | None,
              key: bytes | None = None) -> Link:
    """The link, open; an ArduPilot one with its channel map read from the board (a board
    map refused closes the link it opened)."""
    if key is not None:
        say("MAVLink 2 signing on: everything sent is signed, only signed messages are used")
    spec = mission.companion
    bounds = Bounds(max_speed=spec.max_speed, max_turn_rate=spec.max_turn_rate)
    if options.autopilot == "px4":
        return _open_px4(options, tlog, key, bounds)
    if options.px4_output:
        raise InputError(f"--px4-output {options.px4_output}: only with --autopilot px4")
    from companion.link.ardupilot import ArduPilotLink

    url = check_pymavlink_url(options.connect)
    sysid = spec.gcs_sysid if options.gcs_sysid is None else options.gcs_sysid
    link = ArduPilotLink(url, gcs_sysid=sysid, tlog=tlog, log=say, signing_key=key,
                         bounds=bounds)
    link.open(options.timeout)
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


def _open_px4(options: LinkOptions, tlog: str | None, key: bytes | None,
              bounds: Bounds) -> Link:
    from companion.link.px4 import Px4Link

    link = Px4Link(options.connect, output=options.px4_output or "offboard",
                   tlog=tlog, log=say, signing_key=key, bounds=bounds)
    link.open(options.timeout)
    # Px4Link's manual_mode and released are read-only properties, which the Link Protocol
    # (companion/link/base.py) declares as settable attributes: a Link all the same
    return link  # type: ignore[return-value]
