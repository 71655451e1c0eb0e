"""The ArduPilot Rover-sailboat link: pymavlink, RC_CHANNELS_OVERRIDE in MANUAL.

ArduPilot obeys RC overrides only from its GCS system id (MAV_GCS_SYSID, formerly
SYSID_MYGCS, default 255), so the companion speaks as that system id, from component 191
(MAV_COMP_ID_ONBOARD_COMPUTER), with a MAV_TYPE_ONBOARD_CONTROLLER heartbeat at 1 Hz. An
override lasts RC_OVERRIDE_TIME (3 s) on the board: if the companion dies, the channels fall
back to the radio by themselves.
"""

from __future__ import annotations

import contextlib
import math
import os
import select
import struct
import threading
import time
from collections import deque
from collections.abc import Callable

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

from companion.link.actuators import (
    PwmMap,
    normalized_rudder,
    normalized_sail,
    rudder_pwm,
    sail_pwm,
)
from companion.link.base import (
    Actuation,
    LinkError,
    TelemetryBox,
    Waypoint,
    statustext_chunks,
)
from companion.link.plausibility import (
    AttitudeFix,
    Bounds,
    PositionFix,
    Vetting,
    ekf_position_fault,
    gps_fix_fault,
)
from companion.link.signing import signing_timestamp
from companion.link.telemetry import Telemetry
from companion.link.tlog import TlogWriter

__all__ = ["ROVER_MODES", "ArduPilotLink"]

mavlink = mavutil.mavlink
ROVER_MODES = {name: number for number, name in mavutil.mode_mapping_rover.items()}
COMPANION_COMPONENT = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER  # 191
_IGNORE, _RELEASE = 65535, 0  # RC_CHANNELS_OVERRIDE, channels 1-8
# What the link asks for, by SET_MESSAGE_INTERVAL, and nothing else: the state at the control
# rate (None), the autopilot's wind at 1 Hz, its word on its position (EKF status, GPS fix) at
# 2 Hz. Everything else keeps the board's own rates.
_STREAMS: dict[int, float | None] = {
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: None,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: None,
    mavlink.MAVLINK_MSG_ID_WIND: 1.0,
    mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT: 2.0,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: 2.0,
}
MAX_STREAM_HZ = 25.0  # per stream, what a board at SCHED_LOOP_RATE 50 grants
# Only for a board that will not set a message's interval: the data stream carrying it
# (REQUEST_DATA_STREAM raises the whole group), and the rest of that group in Rover
# (GCS_Mavlink.cpp), put back to 1 Hz message by message where the board allows it.
_FALLBACK_GROUPS: dict[int, tuple[int, tuple[int, ...]]] = {
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: (
        mavlink.MAV_DATA_STREAM_POSITION, (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,)),
    mavlink.MAVLINK_MSG_ID_ATTITUDE: (
        mavlink.MAV_DATA_STREAM_EXTRA1,
        (mavlink.MAVLINK_MSG_ID_SIMSTATE, mavlink.MAVLINK_MSG_ID_AHRS2,
         mavlink.MAVLINK_MSG_ID_AHRS3, mavlink.MAVLINK_MSG_ID_RPM,
         mavlink.MAVLINK_MSG_ID_PID_TUNING)),
    mavlink.MAVLINK_MSG_ID_WIND: (
        mavlink.MAV_DATA_STREAM_EXTRA3, (mavlink.MAVLINK_MSG_ID_AHRS,
                                         mavlink.MAVLINK_MSG_ID_SYSTEM_TIME)),
    mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT: (
        mavlink.MAV_DATA_STREAM_EXTRA3, (mavlink.MAVLINK_MSG_ID_AHRS,
                                         mavlink.MAVLINK_MSG_ID_SYSTEM_TIME,
                                         mavlink.MAVLINK_MSG_ID_VIBRATION)),
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: (
        mavlink.MAV_DATA_STREAM_EXTENDED_STATUS, (mavlink.MAVLINK_MSG_ID_SYS_STATUS,
                                                  mavlink.MAVLINK_MSG_ID_POWER_STATUS,
                                                  mavlink.MAVLINK_MSG_ID_MEMINFO,
                                                  mavlink.MAVLINK_MSG_ID_MISSION_CURRENT,
                                                  mavlink.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT)),
}
# The messages the receive thread decodes, with their handlers; any other frame is only
# copied to the .tlog, never decoded.
_HANDLERS = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: "_on_heartbeat",
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: "_on_global_position_int",
    mavlink.MAVLINK_MSG_ID_ATTITUDE: "_on_attitude",
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: "_on_local_position_ned",
    mavlink.MAVLINK_MSG_ID_WIND: "_on_wind",
    mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT: "_on_ekf_status_report",
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: "_on_gps_raw_int",
    mavlink.MAVLINK_MSG_ID_COMMAND_ACK: "_on_command_ack",
    mavlink.MAVLINK_MSG_ID_STATUSTEXT: "_on_statustext",
    mavlink.MAVLINK_MSG_ID_PARAM_VALUE: "_on_param_value",
    mavlink.MAVLINK_MSG_ID_MISSION_COUNT: "_on_mission_count",  # download_mission
    mavlink.MAVLINK_MSG_ID_MISSION_ITEM_INT: "_on_mission_item_int",
    mavlink.MAVLINK_MSG_ID_MISSION_ITEM: "_on_mission_item",
    mavlink.MAVLINK_MSG_ID_MISSION_ACK: "_on_mission_ack",
}
# RC_CHANNELS_OVERRIDE framed here, not through pymavlink's generic encoder: it goes out every
# control cycle. MAVLink 2 drops the extension channels 9-18 (zeros) from the payload.
_RC_PAYLOAD = struct.Struct("<8HBB")  # chan1_raw..chan8_raw, target system, target component
_V2_HEADER = struct.Struct("<BBBBBBBHB")  # magic, len, incompat, compat, seq, sys, comp, id
_CRC = struct.Struct("<H")
_RC_ID = mavlink.MAVLINK_MSG_ID_RC_CHANNELS_OVERRIDE
_RC_CRC_EXTRA = bytes([mavlink.MAVLink_rc_channels_override_message.crc_extra])
STATUSTEXT_KEPT = 50  # the autopilot's newest texts kept (a refusal's reason is the last)
_PUBLISH_EVERY = 8  # messages: a receive thread that never runs dry still publishes
# [s] the receive thread stays parked this long after a wait_fresh ends, for the next: the
# loop's thread receives while it waits, and another thread on the socket would only add its
# wake-ups. Anything else that waits on the receiving (an ack, a parameter, a mission item)
# is served at most this much later.
LOOP_RECEIVES_FOR = 0.25
# The two messages that come at the control rate, unpacked here from a UDP datagram holding
# one unsigned MAVLink 2 frame (the usual case), without pymavlink's message objects:
# id -> (payload struct in wire order, CRC extra byte, the fields the link reads)
_FAST: dict[int, tuple[struct.Struct, bytes, tuple[int, ...]]] = {}
for _cls, _fields in (
        (mavlink.MAVLink_global_position_int_message,
         ("time_boot_ms", "lat", "lon", "vx", "vy", "hdg")),
        (mavlink.MAVLink_attitude_message, ("time_boot_ms", "yaw", "yawspeed"))):
    if all(f in _cls.ordered_fieldnames for f in _fields):  # else pymavlink decodes them
        _FAST[_cls.id] = (_cls.unpacker, bytes([_cls.crc_extra]),
                          tuple(_cls.ordered_fieldnames.index(f) for f in _fields))


def _crc(buf: bytes, extra: bytes) -> int:
    """MAVLink's CRC-16/MCRF4XX of ``buf`` then its CRC-extra byte."""
    if mavlink.mcrf4xx is not None:  # pymavlink's C implementation (fastcrc)
        return mavlink.mcrf4xx(bytes(buf) + extra, 0xFFFF)
    crc = mavlink.x25crc(buf)
    crc.accumulate(extra)
    return crc.crc


def _deg_e7(value: int) -> float:
    return value * 1e-7


def _decode_only(mav, wanted) -> None:
    """Make ``mav``'s parser decode only the message ids in ``wanted``: any other frame comes
    out of ``parse_char`` as its raw bytes (a bytearray), for the .tlog, unchecked."""
    decode = type(mav).decode.__get__(mav)

    def selective(frame: bytearray):
        msg_id = (frame[7] | frame[8] << 8 | frame[9] << 16) if frame[0] == 0xFD else frame[5]
        return decode(frame) if msg_id in wanted else frame

    mav.decode = selective


class ArduPilotLink:
    autopilot = "ardupilot"
    manual_mode = "MANUAL"
    end_modes = tuple(ROVER_MODES)
    released = "overrides released"

    def __init__(
        self,
        url: str,
        pwm: PwmMap | None = None,
        gcs_sysid: int = 255,
        tlog: str | None = None,
        clock: Callable[[], float] = time.monotonic,
        log: Callable[[str], None] = lambda _line: None,
        signing_key: bytes | None = None,
        bounds: Bounds | None = None,
        target_system: int | None = None,
    ):
        self.url, self.pwm, self.gcs_sysid = url, pwm or PwmMap(), gcs_sysid
        self._signing_key = signing_key  # MAVLink 2 signing: sign all, decode only signed
        self._clock, self._log = clock, log
        self._tlog_path = tlog
        self._tlog: TlogWriter | None = None
        self._box = TelemetryBox()
        self._send_lock = threading.Lock()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._acks: dict[int, int] = {}
        self._ack_cond = threading.Condition()
        self._params: dict[str, float] = {}
        self._download: _Download | None = None  # a mission download under way
        self._gcs_mav = None  # packs what ground stations show (status, named_value)
        self._text_ids = 0  # the last STATUSTEXT id given to a chunked text
        self._opened_at = clock()
        self.statustext: deque[str] = deque(maxlen=STATUSTEXT_KEPT)
        self.target_system, self.target_component = target_system or 1, 1
        # the vehicle the link serves: the given system id, else the first autopilot heard;
        # another vehicle on the same router is never followed, only logged once
        self._locked = target_system is not None
        self._others: set[int] = set()
        self.conn = None
        self.bad_frames = 0  # corrupt frames, or junk between frames: said on close
        self._handlers = {msg_id: getattr(self, name) for msg_id, name in _HANDLERS.items()}
        self._decoding = None  # the pymavlink parser made selective
        self._fast = False  # datagrams unpacked here (_FAST): UDP, no signing
        self._pending: dict = {}  # telemetry handled, not yet in the box (receive thread)
        # whoever drains the connection holds this: the receive thread, or the loop's thread
        # inside wait_fresh (until the monotonic time below, the receive thread leaves it)
        self._receiving = threading.Lock()
        self._loop_receives_until = -math.inf
        self._wake: tuple[int, int] | None = None  # a pipe: gets the receive thread out of select
        # plausibility, owned by the receive thread: refused samples never reach the box
        self._vet = Vetting(bounds or Bounds())

    # --- connection -------------------------------------------------------------------
    def open(self, timeout: float = 10.0) -> None:
        try:
            self.conn = mavutil.mavlink_connection(
                self.url, source_system=self.gcs_sysid, source_component=COMPANION_COMPONENT,
                dialect="ardupilotmega", autoreconnect=True)
        except Exception as exc:  # pymavlink raises bare OSErrors and others for bad URLs
            raise LinkError(f"cannot open {self.url}: {exc}") from None
        if self._signing_key is not None:  # unsigned frames are refused, whatever they are
            self.conn.setup_signing(self._signing_key, sign_outgoing=True,
                                    allow_unsigned_callback=lambda _mav, _msg_id: False)
        if self._tlog_path:
            self._tlog = TlogWriter(self._tlog_path)
            self.conn.mav.set_send_callback(lambda msg: self._tlog.write(msg.get_msgbuf()))
        self._selective_parser()
        self._wake = os.pipe()
        for fd in self._wake:
            os.set_blocking(fd, False)
        self._spawn(self._receive, "mavlink-rx")
        self._spawn(self._heartbeat, "mavlink-heartbeat")
        if not self._box.wait_for(lambda tel: math.isfinite(tel.heartbeat_at), timeout):
            self.close()
            raise LinkError(f"no heartbeat from an autopilot on {self.url} within "
                            f"{timeout:g} s: {self._why_silent()}")
        if self._signing_key is None and self.conn.mav.signing.sig_count:
            self._log("the autopilot signs its messages (MAVLink 2 signing is on) and this "
                      "link has no signing key: the board will ignore what it sends (except "
                      "over USB); give the key file of its passphrase")

    def _why_silent(self) -> str:
        signing = self.conn.mav.signing
        if self._signing_key is None or not signing.reject_count:
            return "is it connected and sending?"
        if signing.badsig_count:
            return (f"{signing.badsig_count} messages were signed with another key than the "
                    "signing key: give the passphrase the board was set up with")
        return (f"{signing.reject_count} messages came unsigned, and with a signing key only "
                "signed ones are used: set the board up with MAVProxy's 'signing setup "
                "PASSPHRASE', or run without the signing key")

    def _keep_signing_time(self) -> None:
        """Never behind the wall clock, as MAVProxy does: pymavlink adds one per frame only,
        and a board that restarts refuses a stream more than a minute behind its clock."""
        signing = self.conn.mav.signing
        if signing.sign_outgoing:
            with self._send_lock:
                signing.timestamp = max(signing.timestamp, signing_timestamp())

    def _spawn(self, target: Callable[[], None], name: str) -> None:
        thread = threading.Thread(target=target, name=name, daemon=True)
        thread.start()
        self._threads.append(thread)

    def close(self) -> None:
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=2.0)
        if self.conn is not None:
            self.conn.close()
        if self._wake is not None:
            for fd in self._wake:
                os.close(fd)
            self._wake = None
        if self.bad_frames:
            self._log(f"{self.bad_frames} corrupt frames from {self.url} were dropped (a noisy "
                      "link: check the cable or the radio)")
        if self._tlog is not None:
            try:
                self._tlog.close()
            except OSError as exc:
                self._log(f"the .tlog is incomplete: {exc}")

    def _send(self, method: str, *args) -> None:
        try:
            with self._send_lock:
                getattr(self.conn.mav, method)(*args)
        except (OSError, struct.error) as exc:  # a serial port gone, a value out of range
            raise LinkError(f"cannot send on {self.url}: {exc}") from None

    def _heartbeat(self) -> None:
        while not self._stop.is_set():
            self._keep_signing_time()
            with contextlib.suppress(LinkError):  # the loop notices a dead link
                self._send("heartbeat_send", mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                           mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE)
            self._stop.wait(1.0)

    # --- receiving --------------------------------------------------------------------
    def _receive(self) -> None:
        while not self._stop.is_set():
            parked = self._loop_receives_until - time.monotonic()
            if parked > 0:  # the loop receives in wait_fresh
                self._stop.wait(parked)
                continue
            try:
                with self._receiving:
                    if not self._drain():  # a close() or a wait_fresh is noticed within this
                        self._wait_readable(0.25, wake=self._wake[0])
            except (OSError, ValueError):
                time.sleep(0.05)

    def _wait_readable(self, timeout: float, wake: int | None = None) -> None:
        """Until the connection has data, ``wake`` is written to, or ``timeout`` [s]."""
        fd = self.conn.fd
        if fd is None:  # a port select cannot watch (pymavlink sleeps too)
            time.sleep(min(timeout, 0.01))
            return
        ready, _, _ = select.select([fd] if wake is None else [fd, wake], [], [], timeout)
        if wake is not None and wake in ready:
            with contextlib.suppress(OSError):
                os.read(wake, 64)

    def _selective_parser(self):
        mav = self.conn.mav
        if mav is not self._decoding:  # pymavlink replaces it when it switches protocol
            _decode_only(mav, self._handlers)
            self._decoding = mav
            self._fast = (isinstance(self.conn, mavutil.mavudp)
                          and mav.signing.secret_key is None)  # signed: pymavlink checks
        return mav

    def _drain(self) -> bool:
        """Parse and handle everything that has arrived (pymavlink's framing and checks, for
        decoded messages, without its per-message bookkeeping); whether anything had."""
        conn = self.conn
        mav = self._selective_parser()
        got, handled = False, 0
        while True:
            data = conn.recv(mav.bytes_needed())
            if data and conn.first_byte:
                conn.auto_mavlink_version(data)
                mav = self._selective_parser()
            if self._fast and mav.buf_len() == 0:  # nothing half-parsed in pymavlink
                if not data:
                    self._publish()
                    return got
                if self._datagram(data):
                    got = True
                    handled += 1
                    if handled % _PUBLISH_EVERY == 0:
                        self._publish()
                    continue
            msg = mav.parse_char(data)
            if msg is None:
                if not data:
                    self._publish()
                    return got
                continue
            got = True
            if isinstance(msg, bytearray):  # a message the link does not use
                if self._tlog is not None:
                    self._tlog.write(msg)
                continue
            msg_id = msg.get_msgId()
            if msg_id < 0:  # BAD_DATA: a corrupt frame or junk between frames
                self.bad_frames += 1
                continue
            if self._tlog is not None:
                self._tlog.write(msg.get_msgbuf())
            if (msg.get_srcSystem() != self.target_system
                    and msg_id != mavlink.MAVLINK_MSG_ID_HEARTBEAT):
                continue
            self._handlers[msg_id](msg, self._clock())
            handled += 1
            if handled % _PUBLISH_EVERY == 0:
                self._publish()

    def _datagram(self, data: bytes) -> bool:
        """Handle a datagram that is one whole unsigned MAVLink 2 frame of a message the link
        does not use or of one in _FAST, as the pymavlink path would; False for anything else
        (left to pymavlink)."""
        n = len(data) - 12
        if data[0] != 0xFD or data[1] != n or data[2] != 0:
            return False
        msg_id = data[7] | data[8] << 8 | data[9] << 16
        if msg_id not in self._handlers:  # logged only
            if self._tlog is not None:
                self._tlog.write(data)
            return True
        fast = _FAST.get(msg_id)
        if fast is None:
            return False
        unpacker, extra, picks = fast
        if _crc(data[1:10 + n], extra) != data[10 + n] | data[11 + n] << 8:
            self.bad_frames += 1
            return True
        if self._tlog is not None:
            self._tlog.write(data)
        if data[5] == self.target_system:
            payload = data[10:10 + n]
            size = unpacker.size  # MAVLink 2 drops trailing zeros: put them back
            values = unpacker.unpack(payload[:size] if n >= size else payload.ljust(size, b"\0"))
            fields = [values[i] for i in picks]
            if msg_id == mavlink.MAVLINK_MSG_ID_ATTITUDE:
                self._attitude(*fields, self._clock())
            else:
                self._position(*fields, self._clock())
        return True

    def _publish(self) -> None:
        """Into the box at once what one drain brought (a position and an attitude sent
        together): one snapshot and one wake-up for the loop, not one per message."""
        if self._pending:
            changes, self._pending = self._pending, {}
            self._box.update(**changes)

    def _on_heartbeat(self, msg, now: float) -> None:
        if msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID or msg.get_srcComponent() != 1:
            return  # ground stations, companions, other components
        sysid = msg.get_srcSystem()
        if not self._locked:
            self.target_system, self._locked = sysid, True
        elif sysid != self.target_system:
            if sysid not in self._others:
                self._others.add(sysid)
                self._log(f"another vehicle (system {sysid}) is on {self.url}: ignored, this "
                          f"link serves system {self.target_system}")
            return
        mode = mavutil.mode_mapping_rover.get(msg.custom_mode, f"MODE{msg.custom_mode}")
        armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        self._pending.update(heartbeat_at=now, mode=mode, armed=armed)

    def _on_global_position_int(self, msg, now: float) -> None:
        self._position(msg.time_boot_ms, msg.lat, msg.lon, msg.vx, msg.vy, msg.hdg, now)

    def _position(self, time_boot_ms: int, lat: int, lon: int, vx: int, vy: int, hdg: int,
                  now: float) -> None:
        fix = PositionFix(time_boot_ms / 1000.0, _deg_e7(lat), _deg_e7(lon), vx / 100.0,
                          vy / 100.0)
        ok, changes = self._vet.position(fix, now)
        self._pending.update(changes)
        if not ok:
            return
        yaw = self._pending.get("yaw_ned")
        if yaw is None:
            yaw = self._box.get().yaw_ned
        if not math.isfinite(yaw) and hdg != 65535:
            yaw = math.radians(hdg / 100.0)
        self._pending.update(position_at=now, boot_time=fix.boot_time,
                             latitude_deg=fix.latitude_deg, longitude_deg=fix.longitude_deg,
                             velocity_north=fix.velocity_north, velocity_east=fix.velocity_east,
                             yaw_ned=yaw)

    def _on_attitude(self, msg, now: float) -> None:
        self._attitude(msg.time_boot_ms, msg.yaw, msg.yawspeed, now)

    def _attitude(self, time_boot_ms: int, yaw: float, yawspeed: float, now: float) -> None:
        fix = AttitudeFix(time_boot_ms / 1000.0, yaw % (2 * math.pi), yawspeed)
        ok, changes = self._vet.attitude(fix, now)
        self._pending.update(changes)
        if not ok:
            return
        self._pending.update(attitude_at=now, yaw_ned=fix.yaw_ned, yaw_rate_ned=yawspeed)

    def _on_ekf_status_report(self, msg, now: float) -> None:
        armed = self._pending.get("armed", self._box.get().armed)
        self._health_report("ekf", ekf_position_fault(
            msg.flags, msg.velocity_variance, msg.pos_horiz_variance, msg.compass_variance,
            armed))

    def _on_gps_raw_int(self, msg, now: float) -> None:
        self._health_report("gps", gps_fix_fault(msg.fix_type))

    def _health_report(self, source: str, why: str | None) -> None:
        """The autopilot's word on its position, stamped with its own newest time."""
        self._pending.update(self._vet.health(
            source, why, self._pending.get("boot_time", self._box.get().boot_time)))

    def _on_local_position_ned(self, msg, now: float) -> None:
        if not self._box.get().position_ready:  # once: the waiters want the change only
            self._pending["position_ready"] = True  # ArduPilot sends it once the EKF is ready

    def _on_wind(self, msg, now: float) -> None:
        if not (math.isfinite(msg.speed) and math.isfinite(msg.direction)):
            return  # refused: a NaN wind would reach the sail
        self._pending.update(wind_at=now, wind_speed=msg.speed,
                             wind_from_compass_deg=msg.direction % 360.0)

    def _on_command_ack(self, msg, now: float) -> None:
        with self._ack_cond:
            self._acks[msg.command] = msg.result
            self._ack_cond.notify_all()

    def _on_statustext(self, msg, now: float) -> None:
        self.statustext.append(msg.text)
        self._log(f"autopilot: {msg.text}")

    def _on_param_value(self, msg, now: float) -> None:
        with self._ack_cond:
            self._params[msg.param_id] = msg.param_value
            self._ack_cond.notify_all()

    # --- the Link interface -----------------------------------------------------------
    def telemetry(self) -> Telemetry:
        return self._box.get()

    def wait_telemetry(self, after_boot_time: float, timeout: float) -> Telemetry:
        return self._box.wait_position(after_boot_time, timeout)

    def wait_fresh(self, after_position_at: float, after_attitude_at: float,
                   timeout: float) -> bool:
        """As :meth:`TelemetryBox.wait_fresh`, with the calling thread doing the receiving
        while it waits (the receive thread parks meanwhile and for LOOP_RECEIVES_FOR after):
        the datagrams that complete a state are handled and acted on in one wake-up of one
        thread, not handed across threads (each wake-up costs more than the law)."""
        def fresh() -> bool:
            return self._box.fresh(after_position_at, after_attitude_at)

        if self._wake is None or self.conn.fd is None:
            return self._box.wait_fresh(after_position_at, after_attitude_at, timeout)
        deadline = time.monotonic() + timeout
        self._loop_receives_until = deadline + LOOP_RECEIVES_FOR
        if not self._receiving.acquire(blocking=False):
            with contextlib.suppress(OSError):  # a full pipe has woken it already
                os.write(self._wake[1], b"\0")
            if not self._receiving.acquire(timeout=max(timeout, 1e-3)):
                return fresh()
        try:
            while True:
                self._drain()
                if fresh():
                    return True
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return False
                self._wait_readable(remaining)
        except (OSError, ValueError):  # the receive thread takes over, with its retries
            self._loop_receives_until = -math.inf
            return fresh()
        finally:
            self._loop_receives_until = min(self._loop_receives_until,
                                            time.monotonic() + LOOP_RECEIVES_FOR)
            self._receiving.release()

    def request_rates(self, hz: float) -> None:
        """SET_MESSAGE_INTERVAL for each message the link uses (ArduPilot streams at 1 Hz
        until asked), acknowledged; REQUEST_DATA_STREAM only for a message the board would
        not set, as older firmware understands, the rest of its group then turned back down."""
        failed = []
        for msg_id, fixed in _STREAMS.items():
            rate = min(MAX_STREAM_HZ, max(1.0, hz)) if fixed is None else fixed
            name = mavlink.mavlink_map[msg_id].msgname
            try:  # acknowledged, re-sent until it is: a lost request would leave it at 1 Hz
                self._command_wait(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, 1e6 / rate),
                                   3.0, f"stream {name} at {rate:g} Hz")
            except LinkError as exc:
                self._log(f"{exc}; asking for its data stream instead")
                failed.append((msg_id, rate))
        for msg_id, rate in failed:
            stream, others = _FALLBACK_GROUPS[msg_id]
            self._send("request_data_stream_send", self.target_system, self.target_component,
                       stream, max(1, round(rate)), 1)
            for other in others:  # unanswered or refused on such a board: no matter
                self._command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, other, 1e6)

    def _command(self, command: int, *params: float) -> None:
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        with self._ack_cond:
            self._acks.pop(command, None)
        self._send("command_long_send", self.target_system, self.target_component, command,
                   0, *p)

    def _command_wait(self, command: int, params: tuple, timeout: float, what: str) -> None:
        deadline = self._clock() + timeout
        while True:
            self._command(command, *params)
            with self._ack_cond:
                self._ack_cond.wait_for(lambda: command in self._acks, 0.5)
                result = self._acks.get(command)
            if result == mavlink.MAV_RESULT_ACCEPTED:
                return
            if result is not None and result != mavlink.MAV_RESULT_IN_PROGRESS:
                why = self.statustext[-1] if self.statustext else f"result {result}"
                raise LinkError(f"the autopilot refused to {what}: {why}")
            if self._clock() > deadline:
                raise LinkError(f"the autopilot did not answer the request to {what} within "
                                f"{timeout:g} s")

    def read_param(self, name: str, timeout: float = 0.3, tries: int = 10) -> float | None:
        """The board's value of ``name``, or None if it does not answer (asked ``tries``
        times: on a link losing 20 % each way a round trip fails one time in three, and a
        missing value is a refusal, so ask until that is vanishingly rare)."""
        with self._ack_cond:
            self._params.pop(name, None)
        for _ in range(tries):
            self._send("param_request_read_send", self.target_system, self.target_component,
                       name.encode(), -1)
            with self._ack_cond:
                if self._ack_cond.wait_for(lambda: name in self._params, timeout):
                    return self._params[name]
        return None

    def set_mode(self, mode: str, timeout: float = 3.0) -> None:
        if mode not in ROVER_MODES:
            raise LinkError(f"unknown Rover mode {mode!r} (known: {', '.join(ROVER_MODES)})")
        self._command_wait(mavlink.MAV_CMD_DO_SET_MODE,
                           (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ROVER_MODES[mode]),
                           timeout, f"switch to {mode}")
        if not self._box.wait_for(lambda tel: tel.mode == mode, timeout):
            raise LinkError(f"the autopilot accepted {mode} but still reports "
                            f"{self._box.get().mode}")

    def arm(self, timeout: float = 5.0) -> None:
        # ArduPilot refuses to arm unless the steering and throttle sticks are neutral
        self._override({self.pwm.rudder.number: self.pwm.rudder.trim,
                        self.pwm.sail.number: self.pwm.sail.trim})
        time.sleep(0.1)
        self._command_wait(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), timeout, "arm")

    def _override(self, channels: dict[int, int]) -> None:
        values = [_IGNORE] * 8
        for number, pwm in channels.items():
            if not 1 <= number <= len(values):  # 0 would index channel 8, silently
                raise LinkError(f"RC{number}: an RC override reaches channels 1..8 only; map "
                                "steering and the mainsail to 1..8")
            values[number - 1] = pwm
        self._send_override(values)

    def _send_override(self, values: list[int]) -> None:
        mav = self.conn.mav
        if mav.signing.sign_outgoing or mavlink.WIRE_PROTOCOL_VERSION != "2.0":
            self._send("rc_channels_override_send", self.target_system,
                       self.target_component, *values)
            return
        try:
            payload = _RC_PAYLOAD.pack(*values, self.target_system, self.target_component)
        except struct.error as exc:
            raise LinkError(f"cannot send on {self.url}: {exc}") from None
        payload = payload.rstrip(b"\0") or b"\0"  # MAVLink 2 sends no trailing zeros
        try:
            with self._send_lock:
                frame = bytearray(_V2_HEADER.pack(0xFD, len(payload), 0, 0, mav.seq,
                                                  mav.srcSystem, mav.srcComponent,
                                                  _RC_ID & 0xFFFF, _RC_ID >> 16))
                frame += payload
                frame += _CRC.pack(_crc(frame[1:], _RC_CRC_EXTRA))
                self.conn.write(frame)
                mav.seq = (mav.seq + 1) % 256
                mav.total_packets_sent += 1
                mav.total_bytes_sent += len(frame)
        except OSError as exc:  # a serial port gone
            raise LinkError(f"cannot send on {self.url}: {exc}") from None
        if self._tlog is not None:
            self._tlog.write(frame)

    def send(self, rudder: float, sail: float) -> Actuation:
        r, s = rudder_pwm(rudder, self.pwm), sail_pwm(sail, self.pwm)
        self._override({self.pwm.rudder.number: r, self.pwm.sail.number: s})
        return Actuation(normalized_rudder(rudder), 2.0 * normalized_sail(sail) - 1.0, r, s)

    def send_safe(self) -> Actuation:
        return self.send(0.0, math.pi / 2)

    def release(self) -> None:
        self._override({self.pwm.rudder.number: _RELEASE, self.pwm.sail.number: _RELEASE})

    # --- the autopilot's stored mission (MAVLink mission protocol, download) -----------
    def download_mission(self, timeout: float = 10.0, retry: float = 0.5) -> list[Waypoint]:
        """The NAV_WAYPOINT items of the board's stored mission, in order: MISSION_REQUEST_LIST
        -> MISSION_COUNT, MISSION_REQUEST_INT -> MISSION_ITEM_INT for each item (each request
        made again after ``retry`` seconds unanswered: a lost packet), then MISSION_ACK.
        ArduPilot keeps its home as item 0, which is not a buoy: left out, so an empty mission
        (count 1) gives []. LinkError if the board refuses or does not finish within
        ``timeout`` seconds."""
        mav = mavlink
        deadline = self._clock() + timeout
        with self._ack_cond:
            self._download = job = _Download()

        def wait(ready: Callable[[], bool], what: str, send: Callable[[], None]) -> None:
            while True:
                send()
                with self._ack_cond:
                    self._ack_cond.wait_for(lambda: ready() or job.refused is not None, retry)
                    if ready():
                        return
                    refused = job.refused
                if refused is not None:
                    name = mav.enums["MAV_MISSION_RESULT"].get(refused)
                    raise LinkError(f"the autopilot refused to send its mission ("
                                    f"{name.name if name else refused}) at {what}")
                if self._clock() > deadline:
                    raise LinkError(f"the autopilot did not send its mission within "
                                    f"{timeout:g} s (no answer to {what})")

        ts, tc, mission = self.target_system, self.target_component, mav.MAV_MISSION_TYPE_MISSION
        try:
            wait(lambda: job.count is not None, "MISSION_REQUEST_LIST",
                 lambda: self._send("mission_request_list_send", ts, tc, mission))
            for seq in range(job.count):
                wait(lambda seq=seq: seq in job.items, f"MISSION_REQUEST_INT {seq}",
                     lambda seq=seq: self._send("mission_request_int_send", ts, tc, seq, mission))
            self._send("mission_ack_send", ts, tc, mav.MAV_MISSION_ACCEPTED, mission)
        finally:
            with self._ack_cond:
                self._download = None
        return [Waypoint(seq, lat, lon, frame)  # from 1: item 0 is ArduPilot's home
                for seq, (frame, command, lat, lon) in sorted(job.items.items())
                if seq >= 1 and command == mav.MAV_CMD_NAV_WAYPOINT]

    def _for_me(self, msg) -> bool:
        """A reply addressed to this link (a ground station on the same link, with the same
        system id, gets its own replies: told apart by the component)."""
        return (getattr(msg, "mission_type", 0) == mavlink.MAV_MISSION_TYPE_MISSION
                and msg.target_system in (0, self.gcs_sysid)
                and msg.target_component in (0, COMPANION_COMPONENT))

    def _on_mission_count(self, msg, now: float) -> None:
        with self._ack_cond:
            if self._download is not None and self._for_me(msg):
                self._download.count = msg.count
                self._ack_cond.notify_all()

    def _mission_item(self, msg, lat: float, lon: float) -> None:
        with self._ack_cond:
            job = self._download
            if job is not None and self._for_me(msg) and job.count is not None:
                job.items[msg.seq] = (msg.frame, msg.command, lat, lon)
                self._ack_cond.notify_all()

    def _on_mission_item_int(self, msg, now: float) -> None:
        self._mission_item(msg, _deg_e7(msg.x), _deg_e7(msg.y))

    def _on_mission_item(self, msg, now: float) -> None:
        self._mission_item(msg, float(msg.x), float(msg.y))

    def _on_mission_ack(self, msg, now: float) -> None:
        with self._ack_cond:
            if (self._download is not None and self._for_me(msg)
                    and msg.type != mavlink.MAV_MISSION_ACCEPTED):
                self._download.refused = msg.type
                self._ack_cond.notify_all()

    # --- what ground stations show ----------------------------------------------------
    def status(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        """STATUSTEXT from the vehicle's system id and this companion's component (1/191 for
        a board of system 1): the MAVLink way for an onboard computer to speak, and what
        QGroundControl shows among the vehicle's messages (it drops any message whose system
        id is not the vehicle's, so the companion's own 255 would be invisible there). The
        board forwards it, as a broadcast, to every other link it has heard from. Longer
        than 50 characters: MAVLink 2 chunks with one id. A failure to send is logged only."""
        chunks = statustext_chunks(text)
        text_id = 0
        if len(chunks) > 1:  # one id for the chunks of one text
            self._text_ids = text_id = self._text_ids % 65535 + 1
        for chunk, seq in chunks:
            self._send_to_gcs(mavlink.MAVLink_statustext_message(severity, chunk, text_id, seq))

    def named_value(self, name: str, value: float) -> None:
        """NAMED_VALUE_FLOAT ``name`` = ``value``, from the same ids as :meth:`status`;
        ``time_boot_ms`` is the companion's time since the link opened."""
        ms = int((self._clock() - self._opened_at) * 1000) & 0xFFFFFFFF
        self._send_to_gcs(mavlink.MAVLink_named_value_float_message(
            ms, name.encode("ascii")[:10], float(value)))

    def _send_to_gcs(self, msg) -> None:
        if self.conn is None:
            return
        try:
            with self._send_lock:
                if self._gcs_mav is None:
                    self._gcs_mav = mavlink.MAVLink(None, srcComponent=COMPANION_COMPONENT)
                packer = self._gcs_mav
                packer.srcSystem = self.target_system
                packer.signing = self.conn.mav.signing  # signed alike, one timestamp
                frame = msg.pack(packer)
                packer.seq = (packer.seq + 1) % 256
                self.conn.write(frame)
        except (OSError, struct.error) as exc:
            self._log(f"could not send {msg.get_type()} for the ground station: {exc}")
            return
        if self._tlog is not None:
            self._tlog.write(frame)


class _Download:
    """What a mission download has received so far (under the link's lock)."""

    def __init__(self) -> None:
        self.count: int | None = None
        self.items: dict[int, tuple[int, int, float, float]] = {}  # seq: frame, cmd, lat, lon
        self.refused: int | None = None  # a MISSION_ACK's error
