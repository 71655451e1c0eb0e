"""The ArduPilot link's connection: pymavlink's, opened, signed and recorded, and what goes out.

The companion speaks as ArduPilot's GCS system id (MAV_GCS_SYSID, formerly SYSID_MYGCS,
default 255: ArduPilot obeys RC overrides only from it), from component 191
(MAV_COMP_ID_ONBOARD_COMPUTER). Everything sent goes through one lock (pymavlink's sequence
numbers and signing timestamps are not thread-safe) and into the .tlog, if there is one, before
it is written (so an answer is never recorded before the request that caused it).
"""

from __future__ import annotations

import os
import struct
import threading
from collections.abc import Callable, Sequence
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

from companion.link.ardupilot_framing import heartbeat_frame, rc_override_frame
from companion.link.base import LinkError
from companion.link.signing import signing_problem, signing_timestamp
from companion.link.tlog import TlogWriter

__all__ = ["COMPANION_COMPONENT", "Transport"]

mavlink = mavutil.mavlink
COMPANION_COMPONENT = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER  # 191


class Transport:
    """pymavlink's connection to the board, and every way the link sends on it."""

    def __init__(self, url: str, gcs_sysid: int, signing_key: bytes | None,
                 tlog_path: str | None, log: Callable[[str], None]) -> None:
        self.url, self.gcs_sysid = url, gcs_sysid
        self.signing_key = signing_key  # MAVLink 2 signing: sign all, decode only signed
        self._tlog_path, self._log = tlog_path, log
        self.tlog: TlogWriter | None = None
        self.conn: Any = None  # pymavlink's mavfile
        self.lock = threading.Lock()
        self._gcs_mav: Any = None  # packs what ground stations show (status, named_value)

    def open(self) -> None:
        """The connection, signing set up and the .tlog recording what pymavlink sends."""
        try:
            self.conn = mavutil.mavlink_connection(
                self.url, source_system=self.gcs_sysid, source_component=COMPANION_COMPONENT,
                dialect="ardupilotmega", autoreconnect=True)
        except Exception as exc:  # pymavlink raises bare OSErrors and others for bad URLs
            raise LinkError(f"cannot open {self.url}: {exc}") from None
        if self.signing_key is not None:  # unsigned frames are refused, whatever they are
            self.conn.setup_signing(self.signing_key, sign_outgoing=True,
                                    allow_unsigned_callback=lambda _mav, _msg_id: False)
        if self._tlog_path:  # every frame sent is recorded by send(), _write or send_to_gcs
            self.tlog = TlogWriter(self._tlog_path)

    def record(self, frame: bytes | bytearray) -> None:
        """A frame received or sent, into the .tlog if there is one."""
        if self.tlog is not None:
            self.tlog.write(frame)

    def send(self, method: str, *args: Any) -> None:
        """pymavlink's ``conn.mav.<method>(*args)`` (a ``..._send``): packed by pymavlink,
        recorded and written as :meth:`_write` does; LinkError if it cannot go out."""
        mav = self.conn.mav
        encode = getattr(mav, method.removesuffix("_send") + "_encode")
        try:
            with self.lock:
                self._write(mav, encode(*args).pack(mav))
        except (OSError, struct.error) as exc:  # a serial port gone, a value out of range
            raise LinkError(f"cannot send on {self.url}: {exc}") from None

    def send_override(self, values: Sequence[int], target: tuple[int, int]) -> None:
        """RC_CHANNELS_OVERRIDE of channels 1-8, framed by the link (pymavlink's own when
        signing or on MAVLink 1)."""
        if not self._frames_itself():
            self.send("rc_channels_override_send", *target, *values)
            return
        self._send_framed(rc_override_frame, values, target)

    def _frames_itself(self) -> bool:
        """Whether the link frames what it sends often: unsigned MAVLink 2."""
        return (not self.conn.mav.signing.sign_outgoing
                and mavlink.WIRE_PROTOCOL_VERSION == "2.0")

    def _send_framed(self, frame_of: Callable[..., bytearray], *args: Any) -> None:
        """``frame_of(*args, seq, (system, component))`` sent as pymavlink would send it, its
        sequence number and counts kept; LinkError if it cannot go out."""
        mav = self.conn.mav
        try:
            with self.lock:
                self._write(mav, frame_of(*args, mav.seq, (mav.srcSystem, mav.srcComponent)))
        except (OSError, struct.error) as exc:  # a serial port gone, a value out of range
            raise LinkError(f"cannot send on {self.url}: {exc}") from None

    def _write(self, mav: Any, frame: bytes | bytearray) -> None:
        """One frame out as pymavlink's ``send`` writes it, its counts kept, and into the .tlog
        first: the board's answer can come back, and be recorded by the receiving thread,
        before ``write`` returns (a frame that then fails to go out is in the .tlog with the
        LinkError that follows)."""
        self.record(frame)
        self.conn.write(frame)
        mav.seq = (mav.seq + 1) % 256
        mav.total_packets_sent += 1
        mav.total_bytes_sent += len(frame)

    def send_to_gcs(self, msg: Any, vehicle: int) -> None:
        """``msg`` from the vehicle's system id ``vehicle`` and this companion's component, as
        an onboard computer speaks to ground stations; a failure is logged only."""
        if self.conn is None:
            return
        try:
            with self.lock:
                if self._gcs_mav is None:
                    self._gcs_mav = mavlink.MAVLink(None, srcComponent=COMPANION_COMPONENT)
                packer = self._gcs_mav
                packer.srcSystem = vehicle
                packer.signing = self.conn.mav.signing  # signed alike, one timestamp
                frame = msg.pack(packer)
                packer.seq = (packer.seq + 1) % 256
                self.record(frame)  # first, as _write does
                self.conn.write(frame)
        except (OSError, struct.error) as exc:
            self._log(f"could not send {msg.get_type()} for the ground station: {exc}")

    def heartbeat(self) -> None:
        """One MAV_TYPE_ONBOARD_CONTROLLER heartbeat, the signing time kept up first."""
        self._keep_signing_time()
        kind, autopilot = mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID
        if not self._frames_itself():
            self.send("heartbeat_send", kind, autopilot, 0, 0, mavlink.MAV_STATE_ACTIVE)
            return
        self._send_framed(heartbeat_frame, kind, autopilot, mavlink.MAV_STATE_ACTIVE)

    def _keep_signing_time(self) -> None:
        """Never behind the wall clock, as MAVProxy does: pymavlink adds one per frame only,
        and a board that restarts refuses a stream more than a minute behind its clock."""
        signing = self.conn.mav.signing
        if signing.sign_outgoing:
            with self.lock:
                signing.timestamp = max(signing.timestamp, signing_timestamp())

    def why_silent(self) -> str:
        """Why no heartbeat may have come: what signing refused, or the usual question."""
        signing = self.conn.mav.signing
        why = None
        if self.signing_key is not None and signing.reject_count:
            why = signing_problem(signing.badsig_count, signing.reject_count, 0)
        return why or "is it connected and sending?"

    def unsigned_but_board_signs(self) -> bool:
        """The board signs its messages and this link has no key: it will ignore the link."""
        return self.signing_key is None and bool(self.conn.mav.signing.sig_count)

    def close(self) -> None:
        if self.conn is not None:
            self.conn.close()
        if self.tlog is not None:
            try:
                self.tlog.close()
            except OSError as exc:
                self._log(f"the .tlog is incomplete: {exc}")
