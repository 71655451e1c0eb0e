"""The PX4 link: MAVSDK 4 (the in-process native binding), actuator commands.

The companion speaks as MAVSDK's COMPANION_COMPUTER (system 1, component 195). The rudder and
the sail are actuators 1 and 2 of ``MAV_CMD_DO_SET_ACTUATOR`` (``Action.set_actuator``,
-1..1; the board maps them with its "Offboard Actuator Set" outputs). Telemetry comes from
MAVSDK's subscriptions, whose callbacks run on MAVSDK's one callback thread and only copy
values into a :class:`~companion.link.TelemetryBox`: a blocking MAVSDK call from a callback
would deadlock that thread for good.

With a ``tlog`` or a signing key, this module owns the socket: MAVSDK gets a ``raw://``
connection, every received datagram goes to ``Mavsdk.pass_received_raw_bytes`` and every byte
MAVSDK sends comes out of ``subscribe_raw_bytes_to_be_sent``; both streams are split into
frames by pymavlink's parser and written to the .tlog. Without either, MAVSDK opens the URL
itself. With a signing key (MAVLink 2 signing, which MAVSDK does not do) every frame MAVSDK
sends is signed on its way out, and only frames signed with the key reach MAVSDK.

PX4 has no RC override: a DO_SET_ACTUATOR value stays until the next one, so
:meth:`Px4Link.release` leaves the actuators safe (rudder centred, sail eased) and the
hand-back proper is the end-mode switch that follows it. The commands are asynchronous: a
lost acknowledgement never stalls the loop (see :class:`Px4Link`).
"""

from __future__ import annotations

import contextlib
import itertools
import json
import math
import socket
import threading
import time
from collections.abc import Callable

from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk
from mavsdk.plugins.action import Action, ActionError, ActionResult
from mavsdk.plugins.mavlink_direct import MavlinkDirect, MavlinkDirectError, MavlinkMessage
from mavsdk.plugins.telemetry import FlightMode, Telemetry, TelemetryError
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.core.frames import wind_vector_from
from companion.link import urls
from companion.link.actuators import normalized_rudder, normalized_sail
from companion.link.base import Actuation, LinkError, TelemetryBox
from companion.link.signing import Signer, Verdict, Verifier
from companion.link.telemetry import Telemetry as Snapshot
from companion.link.tlog import TlogWriter

__all__ = ["RUDDER_ACTUATOR", "SAIL_ACTUATOR", "Endpoint", "Px4Link", "parse_url"]

RUDDER_ACTUATOR, SAIL_ACTUATOR = 1, 2  # DO_SET_ACTUATOR index (MAVSDK counts from 1)
_NAMES = {RUDDER_ACTUATOR: "rudder", SAIL_ACTUATOR: "sail"}
MAX_STREAM_HZ = 25.0
CLOSE_WAIT = 3.0  # [s] longer than MAVSDK's command timeout (4 tries x 0.5 s)
FAIL_AFTER = 2.0  # [s] every actuator command failing this long (none acked) -> LinkError
PX4_MAIN_MODE_MANUAL = 1  # DO_SET_MODE param2 (px4_custom_mode.h PX4_CUSTOM_MAIN_MODE_MANUAL)
# results that say nothing about the autopilot's will: the command or its ack was lost
_TRANSIENT = frozenset({ActionResult.TIMEOUT, ActionResult.NO_SYSTEM,
                        ActionResult.CONNECTION_ERROR, ActionResult.BUSY})
_RECV_POLL = 0.1  # [s] how often the receiving thread looks at the stop flag
_RAW_SCHEMES = ("udpin", "udpout", "tcpout")  # what this module can own the socket of


class Endpoint(urls.Endpoint):
    """A checked MAVSDK connection URL, ``scheme://host:port`` (serial: ``serial://dev:baud``)."""

    @property
    def url(self) -> str:
        return self.mavsdk_url


def parse_url(url: str) -> Endpoint:
    """A MAVSDK URL, or pymavlink's ``udpin:HOST:PORT`` / ``udpout:`` / ``tcp:`` spelling of one
    (see :func:`companion.link.urls.parse_endpoint`).

    >>> parse_url("udpin://0.0.0.0:14540").url
    'udpin://0.0.0.0:14540'
    >>> parse_url("udpin:127.0.0.1:14550").url  # pymavlink syntax
    'udpin://127.0.0.1:14550'
    >>> parse_url("tcp:127.0.0.1:5760").url
    'tcpout://127.0.0.1:5760'
    >>> parse_url("bogus")
    Traceback (most recent call last):
    ...
    companion.link.base.LinkError: bad PX4 connection URL 'bogus': expected SCHEME:HOST:PORT or \
SCHEME://HOST:PORT with SCHEME one of udp, udpin, udpout, tcp, tcpout, tcpin (e.g. \
udpin:0.0.0.0:14550), or a serial device /dev/ttyX:BAUD or serial:///dev/ttyX:BAUD
    """
    try:
        e = urls.parse_endpoint(url, urls.MAVSDK_SCHEMES)
    except urls.EndpointError as exc:
        raise LinkError(f"bad PX4 connection URL {url!r}: {exc}") from None
    endpoint = Endpoint(e.scheme, e.host, e.port)
    if endpoint.scheme == "serial" and endpoint.baud is None:
        raise LinkError(f"bad PX4 connection URL {url!r}: MAVSDK needs the baud rate, "
                        "serial:///dev/ttyX:BAUD")
    if endpoint.scheme == "udpout" and endpoint.host == "0.0.0.0":
        raise LinkError(f"bad PX4 connection URL {url!r}: udpout needs the autopilot's address, "
                        "not 0.0.0.0 (to listen, use udpin://0.0.0.0:PORT)")
    return endpoint


class _RawTransport:
    """The socket under MAVSDK's ``raw://`` connection: both directions in a .tlog (if any),
    MAVLink 2 signing (with a key): MAVSDK's frames signed, only signed ones passed to it."""

    def __init__(self, endpoint: Endpoint, tlog: TlogWriter | None, log: Callable[[str], None],
                 signing_key: bytes | None = None):
        self.endpoint, self._tlog, self._log = endpoint, tlog, log
        self.signer = Signer(signing_key) if signing_key else None
        self.verifier = Verifier(signing_key) if signing_key else None
        self.unsignable = 0  # MAVSDK frames that could not be signed (MAVLink 1, unknown id)
        self._rx_parser, self._tx_parser = mavlink.MAVLink(None), mavlink.MAVLink(None)
        for parser in (self._rx_parser, self._tx_parser):
            parser.robust_parsing = True
        self._peer: tuple | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.bad_frames = 0
        e = endpoint
        try:
            if e.scheme == "tcpout":
                self._sock = socket.create_connection((e.host, e.port), timeout=2.0)
            else:
                self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                if e.scheme == "udpin":
                    self._sock.bind((e.host, e.port))
                else:
                    self._peer = (socket.gethostbyname(e.host), e.port)
            self._sock.settimeout(_RECV_POLL)
        except OSError as exc:
            raise LinkError(f"cannot open {e.url}: {exc}") from None

    def start(self, sdk: Mavsdk) -> None:
        self._thread = threading.Thread(target=self._receive, args=(sdk,), name="px4-rx",
                                        daemon=True)
        self._thread.start()

    def send(self, data: bytes) -> None:
        """MAVSDK's outgoing bytes (called on a MAVSDK thread: never blocks, never raises)."""
        if self.signer is not None:
            for frame in self._frames(self._tx_parser, data):
                signed = self.signer.sign_message(frame)
                if signed is None:
                    self.unsignable += 1
                elif self._write(signed) and self._tlog is not None:
                    self._tlog.write(signed)
        elif self._write(data):
            self._record(self._tx_parser, data)

    def _write(self, data: bytes) -> bool:
        """Whether ``data`` went out."""
        try:
            if self.endpoint.scheme == "tcpout":
                self._sock.sendall(data)
            elif self._peer is not None:  # udpin: nobody to send to before the first packet
                self._sock.sendto(data, self._peer)
            else:
                return False
        except OSError:
            return False
        return True

    def _receive(self, sdk: Mavsdk) -> None:
        while not self._stop.is_set():
            try:
                if self.endpoint.scheme == "tcpout":
                    data = self._sock.recv(65536)
                    if not data:
                        self._log(f"{self.endpoint.url}: the autopilot closed the connection")
                        return
                else:
                    data, sender = self._sock.recvfrom(65536)
                    if self.endpoint.scheme == "udpin" and self.verifier is None:
                        self._peer = sender
            except TimeoutError:
                continue
            except OSError:
                if self._stop.wait(_RECV_POLL):
                    return
                continue
            if self.verifier is None:
                sdk.pass_received_raw_bytes(data)
                self._record(self._rx_parser, data)
                continue
            for frame in self._frames(self._rx_parser, data):
                if self._tlog is not None:
                    self._tlog.write(frame)
                if self.verifier.check(frame) is Verdict.SIGNED:
                    if self.endpoint.scheme == "udpin":
                        self._peer = sender  # only a signed frame says where the board is
                    sdk.pass_received_raw_bytes(frame)

    def _frames(self, parser, data: bytes) -> list[bytes]:
        """The whole frames in ``data`` (with what came before), corrupt ones counted."""
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception:  # pymavlink raises on some malformed input even when robust
            self.bad_frames += 1
            return []
        frames = []
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                self.bad_frames += 1
            else:
                frames.append(bytes(msg.get_msgbuf()))
        return frames

    def _record(self, parser, data: bytes) -> None:
        if self._tlog is None:
            return
        for frame in self._frames(parser, data):
            self._tlog.write(frame)

    def signing_problem(self) -> str | None:
        """Why no autopilot may have been seen with signing on, or None."""
        if self.verifier is None:
            return None
        counts = self.verifier.counts
        if counts[Verdict.BAD]:
            return (f"{counts[Verdict.BAD]} messages were signed with another key than the "
                    "signing key: give the passphrase the board was set up with")
        if counts[Verdict.UNSIGNED] and not counts[Verdict.SIGNED]:
            return (f"{counts[Verdict.UNSIGNED]} messages came unsigned, and with a signing key "
                    "only signed ones are used: set the board up with the key (MAVProxy's "
                    "'signing setup PASSPHRASE'), or run without the signing key")
        return None

    def stop(self) -> None:
        """Stop receiving (before MAVSDK is destroyed: nothing may feed a dead instance)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def close(self) -> None:
        self.stop()
        self._sock.close()
        if self.unsignable:
            self._log(f"{self.unsignable} frames MAVSDK sent could not be signed (MAVLink 1, "
                      "or a message pymavlink does not know) and were not sent")


class _Actuators:
    """DO_SET_ACTUATOR commands through ``Action.set_actuator_async``: at most one in flight
    per actuator, and only the newest value waits for it.

    A TIMEOUT (MAVSDK's 4 tries lost) sends that value again unless a newer one waits.
    MAVSDK matches an acknowledgement to its command by the command id alone, so with the
    rudder's and the sail's in flight together the ack of one can complete the other (a lost
    rudder command reported as a success, the next cycle's value making up for it): once
    :meth:`final` is called, commands go one at a time, so that the safe values' results are
    their own. Results come on MAVSDK's callback thread, never blocked here: the lock is only
    held to copy values, and ``set_actuator_async`` only queues.
    """

    def __init__(self, action: Action, clock: Callable[[], float]):
        self._action, self._clock = action, clock
        # reentrant: a result delivered inside set_actuator_async would find it held
        self._cond = threading.Condition(threading.RLock())
        self._waiting: dict[int, float] = {}  # actuator -> newest value to send, in turn order
        self._in_flight: set[int] = set()  # actuators whose command MAVSDK holds
        self._one_at_a_time = False
        self._tokens = itertools.count()
        self._trampolines: dict[int, object] = {}  # token -> its ctypes callback, in flight
        self._answered: list = []  # ctypes callbacks of answered commands, oldest first
        self._failing_since: float | None = None  # first failure since the last success
        self._failure = ""
        self._refusal: str | None = None  # for the next check()
        self._stopped = False
        self.commanded = False  # anything asked for since open

    def set(self, index: int, value: float) -> None:
        with self._cond:
            self.commanded = True
            self._waiting[index] = value  # a value already waiting keeps its turn
            self._pump()

    def final(self, values: dict[int, float]) -> None:
        """The last values: sent one at a time from now on, each result its own."""
        with self._cond:
            self._one_at_a_time = True
            for index, value in values.items():
                self.set(index, value)

    def check(self) -> None:
        """Raise :class:`LinkError` for a refusal since the last call, or for every command
        failing (none acknowledged) for more than ``FAIL_AFTER`` seconds."""
        with self._cond:
            if self._refusal is not None:
                refusal, self._refusal = self._refusal, None
                raise LinkError(refusal)
            if self._failing_since is not None:
                failing = self._clock() - self._failing_since
                if failing > FAIL_AFTER:
                    raise LinkError(f"no actuator command acknowledged for {failing:.1f} s "
                                    f"({self._failure}): is the autopilot still there?")

    def drain(self, timeout: float) -> None:
        """Wait (at most ``timeout``) for what is waiting or in flight, then send nothing."""
        with self._cond:
            self._cond.wait_for(lambda: not self._in_flight and not self._waiting, timeout)
            self._stopped = True

    def _pump(self) -> None:
        for index in list(self._waiting):
            if self._stopped or (self._in_flight and self._one_at_a_time):
                return
            if index not in self._in_flight:
                self._dispatch(index, self._waiting.pop(index))

    def _dispatch(self, index: int, value: float) -> None:
        self._in_flight.add(index)
        token = next(self._tokens)
        kept = getattr(self._action, "_callbacks", None)
        before = {id(c) for c in kept} if isinstance(kept, list) else None
        self._action.set_actuator_async(index, value, self._result, (index, value, token))
        # the wrapper keeps every ctypes callback for good (about 1 kB each, 20 a second at
        # 10 Hz): note ours, to let it go once it has surely returned (see _forget)
        if before is not None:
            new = [c for c in kept if id(c) not in before]
            if len(new) == 1:
                self._trampolines[token] = new[0]

    def _result(self, result: ActionResult, user_data: tuple[int, float, int]) -> None:
        index, value, token = user_data
        with self._cond:
            self._forget(token)
            if result == ActionResult.SUCCESS:
                self._failing_since = None
            elif result in _TRANSIENT:
                if self._failing_since is None:
                    self._failing_since, self._failure = self._clock(), result.name
                if result == ActionResult.TIMEOUT:
                    self._waiting.setdefault(index, value)  # lost: again, unless newer waits
            elif self._refusal is None:
                self._refusal = (f"the autopilot refused to set the {_NAMES[index]}: "
                                 f"{result.name}")
            self._in_flight.discard(index)
            self._pump()
            self._cond.notify_all()

    def _forget(self, token: int) -> None:
        """Drop the ctypes callbacks of commands answered two or more results ago: MAVSDK
        calls each once, and its one callback thread has returned from those since."""
        trampoline = self._trampolines.pop(token, None)
        if trampoline is None:
            return
        self._answered.append(trampoline)
        kept = getattr(self._action, "_callbacks", None)
        while len(self._answered) > 2:
            old = self._answered.pop(0)
            if isinstance(kept, list):
                with contextlib.suppress(ValueError):
                    kept.remove(old)


class Px4Link:
    """:class:`~companion.link.Link` to a PX4 autopilot through MAVSDK 4.

    The companion steers only in ``MANUAL`` (PX4's main mode 1): the pilot switching away
    from it stops the loop. ``position_ready`` needs a position and MAVSDK's health
    ``is_global_position_ok`` (SYS_STATUS), as PX4 refuses to arm before that.

    Actuator commands are asynchronous (``Action.set_actuator_async``, see
    :class:`_Actuators`): :meth:`send` never waits for an acknowledgement, and a value asked
    for while a command is in flight waits, only the newest of it. A lost command (MAVSDK's
    TIMEOUT after 4 tries) costs no more than its turn; :meth:`send` raises
    :class:`LinkError` when the autopilot refuses one (DENIED, UNSUPPORTED, FAILED) or when
    every command has failed for ``FAIL_AFTER`` seconds. The loop's staleness rule acts on a
    silent autopilot before that.
    """

    autopilot = "px4"
    manual_mode = "MANUAL"
    end_modes = ("MANUAL", "HOLD", "RTL", "RETURN_TO_LAUNCH")  # what set_mode can do
    released = "actuators left safe (rudder centred, sail eased)"

    def __init__(
        self,
        url: str,
        tlog: str | None = None,
        clock: Callable[[], float] = time.monotonic,
        log: Callable[[str], None] = lambda _line: None,
        signing_key: bytes | None = None,
    ):
        self.endpoint = parse_url(url)
        self._signing_key = signing_key
        self.url = self.endpoint.url
        self._tlog_path, self._clock, self._log = tlog, clock, log
        self._box = TelemetryBox()
        self._cmd_lock = threading.Lock()  # one blocking MAVSDK call at a time, none at close
        self._actuators: _Actuators | None = None
        self._closing = False  # no new command: close() is waiting for those in flight
        self._closed = False
        self._have_attitude = False
        self._global_position_ok = False
        self._tlog: TlogWriter | None = None
        self._raw: _RawTransport | None = None
        self._sdk: Mavsdk | None = None
        self._system = None
        self._tel: Telemetry | None = None
        self._action: Action | None = None
        self._direct: MavlinkDirect | None = None

    # --- connection -------------------------------------------------------------------
    def open(self, timeout: float = 10.0) -> None:
        deadline = self._clock() + timeout
        self._sdk = Mavsdk(Configuration.create_with_component_type(
            ComponentType.COMPANION_COMPUTER))
        try:
            self._connect()
            system = self._sdk.first_autopilot(max(timeout, 0.0))
            if system is None:
                why = self._raw.signing_problem() if self._raw is not None else None
                raise LinkError(
                    f"no autopilot heartbeat on {self.url} within {timeout:g} s: " + (why or
                    "is the autopilot powered and sending MAVLink to this address and port "
                    "(PX4: a MAVLink instance in Onboard mode on it)?"))
            # first_autopilot() returns on the autopilot's heartbeat: that one is now
            self._box.update(heartbeat_at=self._clock())
            self._system = system
            self._tel, self._action = Telemetry(system), Action(system)
            self._actuators = _Actuators(self._action, self._clock)
            self._direct = MavlinkDirect(system)
            self._subscribe()
            if not self._box.wait_for(lambda tel: tel.mode != "UNKNOWN",
                                      max(0.0, deadline - self._clock())):
                raise LinkError(f"the autopilot on {self.url} reports no flight mode "
                                f"within {timeout:g} s")
            mode = self._box.get().mode
        except BaseException:
            self.close()
            raise
        self._log(f"PX4 link on {self.url}: system {system.get_system_id()}, mode {mode}"
                  + (f", .tlog {self._tlog_path}" if self._tlog else ""))

    def _connect(self) -> None:
        e = self.endpoint
        if self._signing_key is not None and e.scheme not in _RAW_SCHEMES:
            raise LinkError(f"MAVLink 2 signing on PX4 needs a connection this link owns the "
                            f"socket of (udpin, udpout, tcpout), not {e.scheme}")
        if (self._tlog_path or self._signing_key) and e.scheme in _RAW_SCHEMES:
            self._tlog = TlogWriter(self._tlog_path) if self._tlog_path else None
            self._raw = _RawTransport(e, self._tlog, self._log, self._signing_key)
            result = self._sdk.add_any_connection("raw://")
            self._sdk.subscribe_raw_bytes_to_be_sent(self._raw.send)
            self._raw.start(self._sdk)
        else:
            if self._tlog_path:
                self._log(f"no .tlog over {e.scheme}: only udpin, udpout and tcpout are "
                          "recorded")
            result = self._sdk.add_any_connection(self.url)
        if result != ConnectionResult.SUCCESS:
            raise LinkError(f"MAVSDK cannot open {self.url}: {result.name}")

    def _subscribe(self) -> None:
        """Callbacks run on MAVSDK's callback thread: copy into the box, nothing more."""
        tel, box, clock = self._tel, self._box, self._clock

        def on_position(p, _ud) -> None:
            if math.isfinite(p.latitude_deg) and math.isfinite(p.longitude_deg):
                now = clock()
                box.update(position_at=now, latitude_deg=p.latitude_deg,
                           longitude_deg=p.longitude_deg, position_ready=self._global_position_ok)

        def on_velocity(v, _ud) -> None:
            box.update(velocity_north=v.north_m_s, velocity_east=v.east_m_s)

        def on_attitude(a, _ud) -> None:
            if not math.isfinite(a.yaw_deg):
                return
            self._have_attitude = True
            changes = {"yaw_ned": math.radians(a.yaw_deg) % (2 * math.pi),
                       "attitude_at": clock()}
            if a.timestamp_us > 0:  # ATTITUDE.time_boot_ms: the autopilot's clock, in the
                # same MAVLink cycle as the position just before it
                changes["boot_time"] = a.timestamp_us * 1e-6
            box.update(**changes)

        def on_rates(w, _ud) -> None:
            if math.isfinite(w.yaw_rad_s):
                box.update(yaw_rate_ned=w.yaw_rad_s)  # body z ~ down for a boat

        def on_heading(h, _ud) -> None:
            if not self._have_attitude and math.isfinite(h.heading_deg):
                box.update(yaw_ned=math.radians(h.heading_deg) % (2 * math.pi),
                           attitude_at=clock())

        def on_health(h, _ud) -> None:
            # SYS_STATUS: PX4 refuses to arm before its estimator has a global position
            self._global_position_ok = bool(h.is_global_position_ok)
            box.update(position_ready=self._global_position_ok and box.get().has_position)

        def on_armed(armed, _ud) -> None:
            box.update(armed=bool(armed))

        def on_mode(mode, _ud) -> None:
            box.update(mode=FlightMode(mode).name)

        sysid = self._system.get_system_id()

        def on_heartbeat(msg, _ud) -> None:
            # the autopilot's own HEARTBEAT (not a camera's, a GCS's, nor ours)
            if msg.system_id == sysid and msg.component_id == mavlink.MAV_COMP_ID_AUTOPILOT1:
                box.update(heartbeat_at=clock())

        def on_wind(w, _ud) -> None:
            if math.isfinite(w.wind_x_ned_m_s) and math.isfinite(w.wind_y_ned_m_s):
                speed, from_deg = wind_vector_from(w.wind_x_ned_m_s, w.wind_y_ned_m_s)
                box.update(wind_at=clock(), wind_speed=speed, wind_from_compass_deg=from_deg)

        tel.subscribe_position(on_position)
        tel.subscribe_velocity_ned(on_velocity)
        tel.subscribe_attitude_euler(on_attitude)
        tel.subscribe_attitude_angular_velocity_body(on_rates)
        tel.subscribe_heading(on_heading)
        tel.subscribe_health(on_health)
        tel.subscribe_armed(on_armed)
        tel.subscribe_flight_mode(on_mode)
        tel.subscribe_wind(on_wind)
        self._direct.subscribe_message("HEARTBEAT", on_heartbeat)
        # the mode and arming state of the heartbeat that discovery already consumed
        box.update(mode=tel.flight_mode().name, armed=bool(tel.armed()))

    def close(self) -> None:
        """Let the actuator commands in flight end (the hand-back's safe values among them,
        at most ``CLOSE_WAIT``), stop receiving, then destroy MAVSDK: never with a blocking
        call in flight, which would stay blocked for good (the instance is then left to the
        interpreter's exit, and the socket and .tlog are closed all the same)."""
        self._closing = True
        if self._actuators is not None:
            self._actuators.drain(CLOSE_WAIT)
        got = self._cmd_lock.acquire(timeout=CLOSE_WAIT)
        self._closed = True
        try:
            if self._raw is not None:
                self._raw.stop()
            if self._sdk is not None:
                if got:
                    self._sdk.destroy()
                else:
                    self._log("a MAVSDK call is still in flight: MAVSDK is not destroyed")
            if self._raw is not None:
                self._raw.close()
            if self._tlog is not None:
                self._tlog.close()
        finally:
            if got:
                self._cmd_lock.release()

    def _call(self, what: str, fn: Callable[[], object]):
        """One blocking MAVSDK call, from the caller's thread (never a MAVSDK callback)."""
        with self._cmd_lock:
            if self._closed or self._action is None:
                raise LinkError(f"cannot {what}: the PX4 link is not open")
            try:
                return fn()
            except (ActionError, MavlinkDirectError) as exc:
                raise LinkError(f"the autopilot refused to {what}: {exc.result.name}") from None

    # --- the Link interface -----------------------------------------------------------
    def telemetry(self) -> Snapshot:
        return self._box.get()

    def wait_telemetry(self, after_boot_time: float, timeout: float) -> Snapshot:
        return self._box.wait_position(after_boot_time, timeout)

    def wait_fresh(self, after_position_at: float, after_attitude_at: float,
                   timeout: float) -> bool:
        return self._box.wait_fresh(after_position_at, after_attitude_at, timeout)

    def request_rates(self, hz: float) -> None:
        """SET_MESSAGE_INTERVAL through MAVSDK: GLOBAL_POSITION_INT and ATTITUDE at the
        control rate (at most 25 Hz); a refusal only costs resolution, so it is logged."""
        rate = min(MAX_STREAM_HZ, hz)
        for name in ("position", "velocity_ned", "attitude_euler"):
            with self._cmd_lock:
                if self._closed or self._tel is None:
                    raise LinkError("cannot request rates: the PX4 link is not open")
                try:
                    getattr(self._tel, f"set_rate_{name}")(rate)
                except TelemetryError as exc:
                    self._log(f"the autopilot kept its rate for {name} ({exc.result.name})")

    def read_param(self, name: str, timeout: float = 0.3, tries: int = 10) -> float | None:
        """The board's value of ``name`` (PX4's parameters are typed: the float one, else the
        int one), or None if the board has no such parameter or gave no answer. MAVSDK sends
        each request several times itself, for about 3 s, so requests are made again only
        while the ArduPilot link's budget (``tries * timeout``) is not spent."""
        from mavsdk.plugins.param import Param, ParamError, ParamResult

        lost = {ParamResult.TIMEOUT, ParamResult.CONNECTION_ERROR, ParamResult.NO_SYSTEM}

        def ask() -> float | ParamResult | None:
            for getter in (params.get_param_float, params.get_param_int):
                try:
                    return float(getter(name))
                except ParamError as exc:
                    if exc.result == ParamResult.DOES_NOT_EXIST:
                        return None
                    if exc.result in lost:
                        return exc.result
                    if exc.result != ParamResult.WRONG_TYPE:
                        raise LinkError(f"the autopilot refused to read {name}: "
                                        f"{exc.result.name}") from None
            return None

        if self._system is None:
            raise LinkError(f"cannot read {name}: the PX4 link is not open")
        # made on first use: nothing but a board map reads parameters
        params = self._param = getattr(self, "_param", None) or Param(self._system)
        deadline = self._clock() + tries * timeout
        while True:
            value = self._call(f"read {name}", ask)
            if not isinstance(value, ParamResult):
                return value
            if self._clock() >= deadline:
                return None

    def set_mode(self, mode: str, timeout: float = 3.0) -> None:
        """:attr:`end_modes`: MANUAL (DO_SET_MODE with PX4's custom main mode 1, through
        MAVSDK's MavlinkDirect), HOLD and RETURN_TO_LAUNCH (or RTL) through its Action."""
        target = "RETURN_TO_LAUNCH" if mode == "RTL" else mode
        if target == self._box.get().mode:
            return
        if mode not in self.end_modes:
            raise LinkError(f"MAVSDK cannot switch a PX4 autopilot to {mode!r} (it can: "
                            f"{', '.join(self.end_modes)}); switch it from the radio")
        if target == "MANUAL":
            self._call("switch to MANUAL", self._set_manual)
        elif target == "HOLD":
            self._call("switch to HOLD", lambda: self._action.hold())
        else:
            self._call(f"switch to {mode}", lambda: self._action.return_to_launch())
        if not self._box.wait_for(lambda tel: tel.mode == target, timeout):
            raise LinkError(f"the autopilot accepted {mode} but still reports "
                            f"{self._box.get().mode}")

    def _set_manual(self) -> None:
        """MAV_CMD_DO_SET_MODE: param1 custom mode enabled, param2 PX4's main mode MANUAL,
        param3 no sub mode (px4_custom_mode.h); acknowledged, or LinkError."""
        fields = {"target_system": self._system.get_system_id(),
                  "target_component": mavlink.MAV_COMP_ID_AUTOPILOT1,
                  "command": mavlink.MAV_CMD_DO_SET_MODE, "confirmation": 0,
                  "param1": float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
                  "param2": float(PX4_MAIN_MODE_MANUAL), "param3": 0.0, "param4": 0.0,
                  "param5": 0.0, "param6": 0.0, "param7": 0.0}
        ack = self._direct.send_command(MavlinkMessage(
            "COMMAND_LONG", target_system_id=fields["target_system"],
            target_component_id=fields["target_component"], fields_json=json.dumps(fields)))
        result = json.loads(ack.fields_json).get("result")
        if result != mavlink.MAV_RESULT_ACCEPTED:
            name = mavlink.enums["MAV_RESULT"].get(result)
            raise LinkError("the autopilot refused to switch to MANUAL: "
                            f"{name.name if name else result}")

    def arm(self, timeout: float = 5.0) -> None:
        """``Action.arm()``, then wait until the heartbeat says armed."""
        if self._system is None:
            raise LinkError("cannot arm: the PX4 link is not open")
        self._call("arm", lambda: self._action.arm())
        if not self._box.wait_for(lambda tel: tel.armed, timeout):
            raise LinkError("the autopilot accepted arming but still reports disarmed")

    def send(self, rudder: float, sail: float) -> Actuation:
        """Rudder -1..1 (-pi/4..pi/4, positive turns clockwise) and sail -1..1 (0..pi/2) as
        DO_SET_ACTUATOR 1 and 2, without waiting for either acknowledgement (see the class).
        Raises :class:`LinkError` for a refusal since the last call, or after ``FAIL_AFTER``
        seconds with every command failing."""
        r = normalized_rudder(rudder)
        s = 2.0 * normalized_sail(sail) - 1.0
        if self._closing or self._actuators is None:
            raise LinkError("cannot set the actuators: the PX4 link is not open")
        self._actuators.check()
        self._actuators.set(RUDDER_ACTUATOR, r)
        self._actuators.set(SAIL_ACTUATOR, s)
        return Actuation(r, s)

    def send_safe(self) -> Actuation:
        return self.send(0.0, math.pi / 2)

    def release(self) -> None:
        """PX4 has no override to hand back: a DO_SET_ACTUATOR value stays on the output
        until the next one, so leave the actuators safe (rudder centred, sail eased).

        The two commands are queued, never waited for (a lost one is resent until
        :meth:`close`, which waits at most ``CLOSE_WAIT`` for them), and sent even after a
        failure :meth:`send` reported; nothing is sent if the companion never commanded the
        actuators. If the companion dies without this (SIGKILL, a crash, power), PX4 keeps
        the last values it received: the rudder stays where the companion last put it until
        the pilot or the autopilot's mode drives that output again.
        """
        a = self._actuators
        if a is not None and a.commanded and not self._closing:
            a.final({RUDDER_ACTUATOR: 0.0, SAIL_ACTUATOR: 1.0})
