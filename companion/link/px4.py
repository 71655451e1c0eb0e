"""The PX4 link: MAVSDK 4 (the in-process native binding), with one of two outputs.

The companion speaks as MAVSDK's COMPANION_COMPUTER (system 1, component 195). Telemetry comes
from MAVSDK's subscriptions, whose callbacks run on MAVSDK's one callback thread and only copy
values into a :class:`~companion.link.TelemetryBox`: a blocking MAVSDK call from a callback
would deadlock that thread for good.

How the rudder and sail reach PX4 is the link's *output* (``Px4Link(output=...)``,
``--px4-output``), a small piece of its own: :class:`OffboardOutput` or
:class:`ActuatorOutput`. Everything else (connection, telemetry, modes, arming) is shared.

**offboard** (the default; PX4 v1.13): steering through something PX4 times out. The companion
steers only in PX4's **Offboard** mode, with a stream of SET_ACTUATOR_CONTROL_TARGET setpoints
(group 0: control 2, yaw, the rudder -1..1; control 3, throttle, the sail -1 tight .. +1
eased; the others 0), sent through MAVSDK's MavlinkDirect at every control cycle and at least
every ``KEEPALIVE`` seconds between them (:class:`_Setpoints`). PX4 takes each one as the proof
of life its offboard check wants (``commander/HealthAndArmingChecks/checks/offboardCheck.cpp``):
with none for ``COM_OF_LOSS_T`` (default 1 s) it leaves Offboard at once for the
``COM_OBL_RC_ACT`` action (``commander/failsafe/failsafe.cpp``, ``checkModeFallback``; set 5,
Hold, for a boat), and its own controller drives the outputs again. SIGKILL, a crash or a
power cut of the companion thus ends in PX4's failsafe within COM_OF_LOSS_T. Armed, PX4 refuses
Offboard until the setpoints stream (``Commander.cpp``: TEMPORARILY_REJECTED), so switching to
it (``set_mode("OFFBOARD")``) or arming in it streams safe setpoints for ``OFFBOARD_LEAD``
first ("the signal for more than a second", PX4's Offboard page).

The stream is the companion's alone: between the loop's commands it repeats the last one for
at most ``HOLD_LAST`` seconds, then safe values (rudder centred, sail eased); when nothing
has called the link for ``SILENT_AFTER`` seconds (a hung loop in a live process) it stops, so
PX4's failsafe acts then too. MAVSDK's Offboard plugin is not used: it resends the last
setpoint at 20 Hz from its own thread for as long as the process lives, a hung loop included.

SET_ACTUATOR_CONTROL_TARGET in Offboard drives the outputs on PX4 v1.13 only
(``mavlink_receiver.cpp``, offboard_control_mode.actuator). PX4 v1.14 and later dropped the
message with the control-allocation rework; direct actuators in Offboard are there only
through ROS 2 / uXRCE-DDS (OffboardControlMode.direct_actuator with ActuatorServos), which this
link does not speak. Such a board never sees the stream, so it refuses the switch to Offboard
or arming in it, and the refusal names ``--px4-output actuator`` and its cost.

**actuator** (PX4 v1.14 and later): MAV_CMD_DO_SET_ACTUATOR in PX4's **MANUAL** mode, the
rudder as param1 and the sail as param2 (-1 tight .. +1 eased) of one command, for outputs
given the functions "Peripheral via Actuator Set 1" and "2" (:class:`_Actuators`). PX4 does
not time these values out (``src/lib/mixer_module/functions/FunctionActuatorSet.hpp`` keeps
them until the next command, in every mode): a companion that dies leaves the rudder and the
sail where it last put them until the boat is disarmed (the outputs' disarmed values) or the
kill switch is used. The run says so when the link opens. Both values go in one command
because PX4 sets all six actuator-set outputs from every DO_SET_ACTUATOR, a NaN as the
output's disarmed value: MAVSDK's ``Action.set_actuator`` (one value, NaN in the others) would
put the other servo to its disarmed value after each command. MavlinkDirect cannot send NaN,
so params 3..6 go as 0 (actuator sets 3..6 belong to this link).

With a ``tlog`` or a signing key, this module owns the socket: MAVSDK gets a ``raw://``
connection, every received datagram goes to ``Mavsdk.pass_received_raw_bytes`` and every byte
MAVSDK sends comes out of ``subscribe_raw_bytes_to_be_sent``; both streams are split into
frames by pymavlink's parser and written to the .tlog. Without either, MAVSDK opens the URL
itself. With a signing key (MAVLink 2 signing, which MAVSDK does not do) every frame MAVSDK
sends is signed on its way out, and only frames signed with the key reach MAVSDK.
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
from mavsdk.plugins.action import Action, ActionError
from mavsdk.plugins.mavlink_direct import (
    MavlinkDirect,
    MavlinkDirectError,
    MavlinkDirectResult,
    MavlinkMessage,
)
from mavsdk.plugins.telemetry import FlightMode, Telemetry, TelemetryError
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.core.frames import wind_vector_from
from companion.link import urls
from companion.link.actuators import normalized_rudder, normalized_sail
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
    gps_fix_fault,
)
from companion.link.signing import Signer, Verdict, Verifier
from companion.link.telemetry import Telemetry as Snapshot
from companion.link.tlog import TlogWriter

__all__ = ["OFFBOARD_RUDDER", "OFFBOARD_SAIL", "PX4_OUTPUTS", "ActuatorOutput", "Endpoint",
           "OffboardOutput", "Px4Link", "parse_url"]

OFFBOARD_RUDDER, OFFBOARD_SAIL = 2, 3  # SET_ACTUATOR_CONTROL_TARGET group 0: yaw, throttle
SAFE = (0.0, 1.0)  # rudder centred, sail fully eased (-1..1 each)
KEEPALIVE = 0.15  # [s] longest gap between setpoints (PX4 wants > 2 Hz; x4 SITL: 0.6 s)
HOLD_LAST = 0.5  # [s] the loop's last command repeated at most this long, then safe values
SILENT_AFTER = 3.0  # [s] nothing called the link this long: the stream stops (PX4 takes over)
OFFBOARD_LEAD = 1.0  # [s] setpoints streamed before asking for Offboard or arming in it
MAX_STREAM_HZ = 25.0
CLOSE_WAIT = 3.0  # [s] longer than MAVSDK's command timeout (4 tries x 0.5 s)
FAIL_AFTER = 2.0  # [s] every actuator command failing this long (none acked) -> LinkError
PX4_MAIN_MODE_MANUAL, PX4_MAIN_MODE_OFFBOARD = 1, 6  # px4_custom_mode.h main modes
# MavlinkDirect results that say nothing about the autopilot's will: the command or its ack lost
_TRANSIENT = frozenset({MavlinkDirectResult.TIMEOUT, MavlinkDirectResult.NO_SYSTEM,
                        MavlinkDirectResult.CONNECTION_ERROR})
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
        self.bad_frames = 0  # corrupt frames (either way), said on close
        e = endpoint
        sock = None
        try:
            if e.scheme == "tcpout":
                sock = socket.create_connection((e.host, e.port), timeout=2.0)
            else:
                sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                if e.scheme == "udpin":
                    sock.bind((e.host, e.port))
                else:
                    self._peer = (socket.gethostbyname(e.host), e.port)
            sock.settimeout(_RECV_POLL)
        except OSError as exc:
            if sock is not None:  # made, then bind or the name lookup failed: not leaked
                sock.close()
            raise LinkError(f"cannot open {e.url}: {exc}") from None
        self._sock = sock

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
        if self.bad_frames:
            self._log(f"{self.bad_frames} corrupt frames on {self.endpoint.url} were dropped (a "
                      "noisy link: check the cable or the radio)")
        if self.unsignable:
            self._log(f"{self.unsignable} frames MAVSDK sent could not be signed (MAVLink 1, "
                      "or a message pymavlink does not know) and were not sent")


class _Setpoints:
    """The Offboard setpoint stream: SET_ACTUATOR_CONTROL_TARGET through MavlinkDirect.

    :meth:`stream` sends at once and keeps streaming: a background thread sends the values
    again whenever ``KEEPALIVE`` seconds pass without a setpoint, the loop's last command for
    ``HOLD_LAST`` seconds, then safe values; it stops by itself once ``alive`` has not been
    called for ``SILENT_AFTER`` seconds outside a call (:meth:`busy`). Each new value gets a
    new ``time_usec``; a repeat keeps its stamp (a lockstep SITL advances only on new ones).
    """

    def __init__(self, direct: MavlinkDirect, target_system: int,
                 clock: Callable[[], float], log: Callable[[str], None]):
        self._direct, self._target, self._clock, self._log = direct, target_system, clock, log
        self._cond = threading.Condition()
        self._values: tuple[float, float] | None = None  # (rudder, sail); None: not streaming
        self._safe = False  # the values are the safe ones (kept for good, not HOLD_LAST)
        self._stamp = 0  # time_usec of the values
        self._set_at = 0.0  # when the companion asked for them
        self._sent_at = -math.inf
        self._alive_at = clock()
        self._in_calls = 0
        self._closed = False
        self._failure: str | None = None  # a send that failed, for the next stream()
        self._thread: threading.Thread | None = None
        self.sent = 0

    @property
    def streaming(self) -> bool:
        with self._cond:
            return self._values is not None

    def alive(self) -> None:
        """The companion called the link: the stream may go on."""
        self._alive_at = self._clock()

    @contextlib.contextmanager
    def busy(self):
        """A call into the link that may block (a MAVSDK call, a wait): alive throughout."""
        with self._cond:
            self._in_calls += 1
        try:
            yield
        finally:
            with self._cond:
                self._in_calls -= 1
            self.alive()

    def stream(self, rudder: float, sail: float, safe: bool = False) -> None:
        """Send these values now and keep streaming them; raises LinkError if a send failed."""
        with self._cond:
            if self._failure is not None:
                failure, self._failure = self._failure, None
                raise LinkError(failure)
            if self._closed:
                raise LinkError("cannot set the actuators: the PX4 link is not open")
            self._set(rudder, sail, safe)
            self._send()
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name="px4-setpoints",
                                                daemon=True)
                self._thread.start()
            self._cond.notify_all()
        self.alive()

    def stop(self, last: tuple[float, float] | None = None) -> bool:
        """Stop streaming, after one more setpoint ``last`` if given; whether it was streaming
        (nothing is sent if it was not)."""
        with self._cond:
            was = self._values is not None
            if was and last is not None and not self._closed:
                self._set(*last, safe=True)
                self._send()
            self._values = None
            self._cond.notify_all()
            return was

    def close(self) -> None:
        """Nothing is sent after this (before MAVSDK is destroyed)."""
        with self._cond:
            self._closed = True
            self._values = None
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def _set(self, rudder: float, sail: float, safe: bool) -> None:
        self._values, self._safe = (rudder, sail), safe
        self._stamp = max(self._stamp + 1, int(self._clock() * 1e6))
        self._set_at = self._clock()

    def _send(self) -> None:
        """One setpoint with the values (the lock held; MavlinkDirect only queues it)."""
        rudder, sail = self._values
        controls = [0.0] * 8
        controls[OFFBOARD_RUDDER], controls[OFFBOARD_SAIL] = rudder, sail
        fields = {"time_usec": self._stamp, "group_mlx": 0, "target_system": self._target,
                  "target_component": mavlink.MAV_COMP_ID_AUTOPILOT1, "controls": controls}
        try:
            self._direct.send_message(MavlinkMessage(
                "SET_ACTUATOR_CONTROL_TARGET", 0, 0, self._target,
                mavlink.MAV_COMP_ID_AUTOPILOT1, json.dumps(fields)))
        except MavlinkDirectError as exc:
            self._failure = f"MAVSDK could not send the Offboard setpoint: {exc.result.name}"
            return
        self._sent_at = self._clock()
        self.sent += 1

    def _run(self) -> None:
        with self._cond:
            while not self._closed:
                if self._values is None:
                    self._cond.wait()
                    continue
                now = self._clock()
                due = self._sent_at + KEEPALIVE
                if now < due:
                    self._cond.wait(due - now)
                    continue
                if self._in_calls == 0 and now - self._alive_at > SILENT_AFTER:
                    self._values = None
                    self._log(f"nothing called the PX4 link for {now - self._alive_at:.1f} s: "
                              "the Offboard setpoints stop, PX4 leaves Offboard after "
                              "COM_OF_LOSS_T (COM_OBL_RC_ACT)")
                    continue
                if not self._safe and now - self._set_at > HOLD_LAST:
                    self._set(*SAFE, safe=True)  # the loop went quiet: safe values only
                self._send()


class _Actuators:
    """MAV_CMD_DO_SET_ACTUATOR through ``MavlinkDirect.send_command_async``: the rudder
    (param1) and the sail (param2) in one command, at most one in flight, and only the newest
    values wait for it.

    A TIMEOUT (MAVSDK's retries lost) sends those values again unless newer ones wait. With
    one command in flight, its acknowledgement is its own (MAVSDK matches an ack to a command
    by the command id alone). Results come on MAVSDK's callback thread, never blocked here:
    the lock is only held to copy values, and ``send_command_async`` only queues.
    """

    def __init__(self, direct: MavlinkDirect, target_system: int, clock: Callable[[], float]):
        self._direct, self._target, self._clock = direct, target_system, clock
        # reentrant: a result delivered inside send_command_async would find it held
        self._cond = threading.Condition(threading.RLock())
        self._waiting: tuple[float, float] | None = None  # the newest values to send
        self._in_flight = False
        self._tokens = itertools.count()
        self._trampolines: dict[int, object] = {}  # token -> its ctypes callback, in flight
        self._answered: list = []  # ctypes callbacks of answered commands, oldest first
        self._failing_since: float | None = None  # first failure since the last success
        self._failure = ""
        self._refusal: str | None = None  # for the next check()
        self._stopped = False
        self.commanded = False  # anything asked for since open
        self.sent = 0

    def set(self, rudder: float, sail: float) -> None:
        with self._cond:
            self.commanded = True
            self._waiting = (rudder, sail)
            self._pump()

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
            self._cond.wait_for(lambda: not self._in_flight and self._waiting is None, timeout)
            self._stopped = True

    def _pump(self) -> None:
        if self._stopped or self._in_flight or self._waiting is None:
            return
        values, self._waiting = self._waiting, None
        self._dispatch(values)

    def _dispatch(self, values: tuple[float, float]) -> None:
        self._in_flight = True
        token = next(self._tokens)
        rudder, sail = values
        fields = {"target_system": self._target,
                  "target_component": mavlink.MAV_COMP_ID_AUTOPILOT1,
                  "command": mavlink.MAV_CMD_DO_SET_ACTUATOR, "confirmation": 0,
                  "param1": rudder, "param2": sail, "param3": 0.0, "param4": 0.0,
                  "param5": 0.0, "param6": 0.0, "param7": 0.0}  # param7: actuator set 0
        kept = getattr(self._direct, "_callbacks", None)
        before = {id(c) for c in kept} if isinstance(kept, list) else None
        self.sent += 1
        self._direct.send_command_async(
            MavlinkMessage("COMMAND_LONG", target_system_id=self._target,
                           target_component_id=mavlink.MAV_COMP_ID_AUTOPILOT1,
                           fields_json=json.dumps(fields)),
            self._result, (values, token))
        # the wrapper keeps every ctypes callback for good (about 1 kB each, 10 a second at
        # 10 Hz): note ours, to let it go once it has surely returned (see _forget)
        if before is not None:
            new = [c for c in kept if id(c) not in before]
            if len(new) == 1:
                self._trampolines[token] = new[0]

    def _result(self, result: MavlinkDirectResult, ack: MavlinkMessage,
                user_data: tuple[tuple[float, float], int]) -> None:
        values, token = user_data
        with self._cond:
            self._forget(token)
            if result == MavlinkDirectResult.SUCCESS:
                code = json.loads(ack.fields_json or "{}").get("result")
                if code == mavlink.MAV_RESULT_ACCEPTED:
                    self._failing_since = None
                elif self._refusal is None:
                    enum = mavlink.enums["MAV_RESULT"].get(code)
                    self._refusal = ("the autopilot refused to set the rudder and sail "
                                     f"(DO_SET_ACTUATOR): {enum.name if enum else code}")
            elif result in _TRANSIENT:
                if self._failing_since is None:
                    self._failing_since, self._failure = self._clock(), result.name
                if result == MavlinkDirectResult.TIMEOUT and self._waiting is None:
                    self._waiting = values  # lost: again, unless newer values wait
            elif self._refusal is None:
                self._refusal = f"MAVSDK could not send the actuator command: {result.name}"
            self._in_flight = False
            self._pump()
            self._cond.notify_all()

    def _forget(self, token: int) -> None:
        """Drop the ctypes callbacks of commands answered two or more results ago: MAVSDK
        calls each once, and its one callback thread has returned from those since."""
        trampoline = self._trampolines.pop(token, None)
        if trampoline is None:
            return
        self._answered.append(trampoline)
        kept = getattr(self._direct, "_callbacks", None)
        while len(self._answered) > 2:
            old = self._answered.pop(0)
            if isinstance(kept, list):
                with contextlib.suppress(ValueError):
                    kept.remove(old)


OFFBOARD_REFUSED = (
    "PX4 v1.14 and later no longer take SET_ACTUATOR_CONTROL_TARGET: on such a board run with "
    "--px4-output actuator (DO_SET_ACTUATOR in MANUAL), which PX4 never times out, so after a "
    "companion crash the rudder and sail stay where they were until the boat is disarmed (see "
    "the README, PX4)")


class OffboardOutput:
    """``--px4-output offboard`` (PX4 v1.13): Offboard setpoints that PX4 times out.

    The steering mode is OFFBOARD; :class:`_Setpoints` streams the values, and when the stream
    stops PX4's offboard-loss failsafe takes the boat after COM_OF_LOSS_T.
    """

    name = "offboard"
    steering_mode = "OFFBOARD"
    main_mode = PX4_MAIN_MODE_OFFBOARD
    released = "Offboard setpoints stopped after a safe one (rudder centred, sail eased)"
    note: str | None = None  # nothing to warn of: PX4 times the setpoints out

    def __init__(self, direct: MavlinkDirect, target_system: int,
                 clock: Callable[[], float], log: Callable[[str], None]):
        self._setpoints = _Setpoints(direct, target_system, clock, log)

    def send(self, rudder: float, sail: float) -> None:
        self._setpoints.stream(rudder, sail, safe=(rudder, sail) == SAFE)

    def release(self) -> None:
        """One safe setpoint, then the stream stops (nothing if it never streamed)."""
        self._setpoints.stop(last=SAFE)

    def lead(self) -> None:
        """Before switching to Offboard or arming in it: safe setpoints for ``OFFBOARD_LEAD``
        (unless already streaming), as PX4 takes neither before the signal."""
        if not self._setpoints.streaming:
            self._setpoints.stream(*SAFE, safe=True)
            time.sleep(OFFBOARD_LEAD)

    def stop(self) -> None:
        """Out of Offboard (or refused it): no stream left behind."""
        self._setpoints.stop()

    def refused(self, text: str) -> str:
        return f"{text}, although the setpoints have streamed for {OFFBOARD_LEAD:g} s: " \
               f"{OFFBOARD_REFUSED}"

    def alive(self) -> None:
        self._setpoints.alive()

    def busy(self):
        return self._setpoints.busy()

    def close(self) -> None:
        self._setpoints.close()


class ActuatorOutput:
    """``--px4-output actuator`` (PX4 v1.14 and later): DO_SET_ACTUATOR in MANUAL.

    The values never expire on PX4, so this output has nothing to keep alive: :meth:`send`
    queues one command (see :class:`_Actuators`) and raises :class:`LinkError` for a refusal
    (DENIED, UNSUPPORTED, FAILED ...) since the last call, or once every command has failed
    for ``FAIL_AFTER`` seconds; :meth:`release` leaves the actuators safe (rudder centred,
    sail eased), the end-mode switch that follows being the hand-back proper.
    """

    name = "actuator"
    steering_mode = "MANUAL"
    main_mode = PX4_MAIN_MODE_MANUAL
    released = "actuators left safe (rudder centred, sail eased)"
    note = ("--px4-output actuator: the rudder and sail are DO_SET_ACTUATOR values, which PX4 "
            "does not time out. If the companion dies (crash, SIGKILL, power) they stay where it "
            "last put them, in every mode, until the boat is disarmed (the outputs' disarmed "
            "values) or the kill switch is used: the person at the radio is then the only "
            "protection. While it runs, stale telemetry still centres the rudder and eases the "
            "sail, and every hand-back leaves them so")

    def __init__(self, direct: MavlinkDirect, target_system: int,
                 clock: Callable[[], float], log: Callable[[str], None]):
        self._actuators = _Actuators(direct, target_system, clock)

    def send(self, rudder: float, sail: float) -> None:
        self._actuators.check()
        self._actuators.set(rudder, sail)

    def release(self) -> None:
        """The safe values, queued and never waited for (a lost command is resent until
        :meth:`close`, which waits at most ``CLOSE_WAIT`` for it), even after a failure
        :meth:`send` reported; nothing if the companion never commanded the actuators."""
        if self._actuators.commanded:
            self._actuators.set(*SAFE)

    def lead(self) -> None:
        """MANUAL needs nothing first."""

    def stop(self) -> None:
        """Nothing streams."""

    def refused(self, text: str) -> str:
        return text

    def alive(self) -> None:
        pass

    def busy(self):
        return contextlib.nullcontext()

    def close(self) -> None:
        """Let the commands in flight end (the hand-back's safe values among them)."""
        self._actuators.drain(CLOSE_WAIT)


PX4_OUTPUTS = {"offboard": OffboardOutput, "actuator": ActuatorOutput}


class Px4Link:
    """:class:`~companion.link.Link` to a PX4 autopilot through MAVSDK 4.

    ``output`` (:data:`PX4_OUTPUTS`) is how the rudder and sail reach PX4, and so the one mode
    the companion steers in: "offboard" (:class:`OffboardOutput`, OFFBOARD, PX4's main mode 6,
    a stream of setpoints PX4 times out) or "actuator" (:class:`ActuatorOutput`, MANUAL, main
    mode 1, DO_SET_ACTUATOR values PX4 keeps). The pilot switching away from that mode, or
    PX4's own offboard-loss failsafe, stops the loop. :meth:`send` never waits for the
    autopilot (the loop's staleness rule acts on a silent one). ``position_ready`` needs a
    position and MAVSDK's health ``is_global_position_ok`` (SYS_STATUS), as PX4 refuses to
    arm before that.
    """

    autopilot = "px4"
    end_modes = ("MANUAL", "HOLD", "RTL", "RETURN_TO_LAUNCH")  # what set_mode can hand back in

    def __init__(
        self,
        url: str,
        output: str = "offboard",
        tlog: str | None = None,
        clock: Callable[[], float] = time.monotonic,
        log: Callable[[str], None] = lambda _line: None,
        signing_key: bytes | None = None,
        bounds: Bounds | None = None,
    ):
        if output not in PX4_OUTPUTS:
            raise LinkError(f"unknown PX4 output {output!r}: one of {', '.join(PX4_OUTPUTS)}")
        self.output = output
        self._output_kind = PX4_OUTPUTS[output]
        self.endpoint = parse_url(url)
        self._signing_key = signing_key
        self.url = self.endpoint.url
        self._tlog_path, self._clock, self._log = tlog, clock, log
        self._box = TelemetryBox()
        self._cmd_lock = threading.Lock()  # one blocking MAVSDK call at a time, none at close
        # a ground-station message (status, named_value: any thread, never blocking for long)
        # against close()'s destroy: none is inside MAVSDK when it goes
        self._send_lock = threading.Lock()
        self._output: OffboardOutput | ActuatorOutput | None = None  # made by open()
        self._closing = False  # no new command: close() is under way
        self._closed = False
        self._global_position_ok = False
        # plausibility, owned by MAVSDK's callback thread: refused samples never reach the box
        self._vet = Vetting(bounds or Bounds())
        self._tlog: TlogWriter | None = None
        self._raw: _RawTransport | None = None
        self._sdk: Mavsdk | None = None
        self._system = None
        self._tel: Telemetry | None = None
        self._action: Action | None = None
        self._direct: MavlinkDirect | None = None
        self._param = None  # MAVSDK's Param plugin, made on the first read_param
        self._text_ids = 0  # the last STATUSTEXT id given to a chunked text

    @property
    def manual_mode(self) -> str:
        """The one mode the companion steers in: OFFBOARD, or MANUAL with the actuator output."""
        return self._output_kind.steering_mode

    @property
    def released(self) -> str:
        return self._output_kind.released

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
            self._direct = MavlinkDirect(system)
            self._output = self._output_kind(self._direct, system.get_system_id(),
                                             self._clock, self._log)
            self._subscribe()
            if not self._box.wait_for(lambda tel: tel.mode != "UNKNOWN",
                                      max(0.0, deadline - self._clock())):
                raise LinkError(f"the autopilot on {self.url} reports no flight mode "
                                f"within {timeout:g} s")
            mode = self._box.get().mode
        except BaseException:
            self.close()
            raise
        self._log(f"PX4 link on {self.url}: system {system.get_system_id()}, mode {mode}, "
                  f"output {self.output} (steering in {self.manual_mode})"
                  + (f", .tlog {self._tlog_path}" if self._tlog else ""))
        if self._output.note:
            self._log(self._output.note)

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
            # MAVSDK's position has no time stamp: the autopilot's newest (the attitude's)
            now = clock()
            tel_now = box.get()
            fix = PositionFix(tel_now.boot_time if math.isfinite(tel_now.boot_time) else 0.0,
                              p.latitude_deg, p.longitude_deg)
            if self._trust(*self._vet.position(fix, now)):
                box.update(position_at=now, latitude_deg=p.latitude_deg,
                           longitude_deg=p.longitude_deg, position_ready=self._global_position_ok)

        def on_velocity(v, _ud) -> None:
            finite = math.isfinite(v.north_m_s) and math.isfinite(v.east_m_s)
            if self._trust(*self._vet.sample(
                    "velocity", None if finite else "a field is NaN or infinite", clock())):
                box.update(velocity_north=v.north_m_s, velocity_east=v.east_m_s)

        def on_attitude(a, _ud) -> None:
            now = clock()
            # ATTITUDE.time_boot_ms: the autopilot's clock, in the same MAVLink cycle as the
            # position just before it; none (MAVSDK's 0): judged as at the last good one's
            last = self._vet.guard.attitude
            boot = (a.timestamp_us * 1e-6 if a.timestamp_us > 0
                    else last.boot_time if last is not None else 0.0)
            fix = AttitudeFix(boot, math.radians(a.yaw_deg) % (2 * math.pi))
            if not self._trust(*self._vet.attitude(fix, now)):
                return
            changes = {"yaw_ned": fix.yaw_ned, "attitude_at": now}
            if a.timestamp_us > 0:
                changes["boot_time"] = boot
            box.update(**changes)

        def on_rates(w, _ud) -> None:
            if math.isfinite(w.yaw_rad_s):
                box.update(yaw_rate_ned=w.yaw_rad_s)  # body z ~ down for a boat

        def on_heading(h, _ud) -> None:
            if self._vet.guard.attitude is None and math.isfinite(h.heading_deg):
                box.update(yaw_ned=math.radians(h.heading_deg) % (2 * math.pi),
                           attitude_at=clock())

        def on_health(h, _ud) -> None:
            # SYS_STATUS: PX4 refuses to arm before its estimator has a global position
            self._global_position_ok = bool(h.is_global_position_ok)
            box.update(position_ready=self._global_position_ok and box.get().has_position)
            self._health_report("estimator", None if self._global_position_ok else
                                "global position not ok (SYS_STATUS, MAVSDK health)")

        def on_gps_info(g, _ud) -> None:
            self._health_report("gps", gps_fix_fault(int(g.fix_type)))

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
        tel.subscribe_gps_info(on_gps_info)
        tel.subscribe_armed(on_armed)
        tel.subscribe_flight_mode(on_mode)
        tel.subscribe_wind(on_wind)
        self._direct.subscribe_message("HEARTBEAT", on_heartbeat)
        # the mode and arming state of the heartbeat that discovery already consumed
        box.update(mode=tel.flight_mode().name, armed=bool(tel.armed()))

    def _trust(self, ok: bool, changes: dict) -> bool:
        """Whether a sample :class:`Vetting` judged may be used; its changes (a refusal, or
        the good sample that ends one) go into the box. MAVSDK's thread only."""
        if changes:
            self._box.update(**changes)
        return ok

    def _health_report(self, source: str, why: str | None) -> None:
        """The autopilot's word on its position, stamped with its newest time (as boot_time)."""
        changes = self._vet.health(source, why, self._box.get().boot_time)
        if changes:
            self._box.update(**changes)

    def close(self) -> None:
        """Close the output (Offboard: the stream stops, and PX4 leaves Offboard after
        COM_OF_LOSS_T if nothing handed back before; actuator: the commands in flight end, at
        most ``CLOSE_WAIT``), stop receiving, then destroy MAVSDK: never with a blocking call
        in flight, which would stay blocked for good (the instance is then left to the
        interpreter's exit, and the socket and .tlog are closed all the same)."""
        self._closing = True
        if self._output is not None:
            self._output.close()
        got = self._cmd_lock.acquire(timeout=CLOSE_WAIT)
        self._closed = True
        try:
            if self._raw is not None:
                self._raw.stop()
            if self._sdk is not None:
                if got:
                    with self._send_lock:  # no _broadcast inside send_message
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

    def _busy(self):
        """A call that may block: the setpoint stream knows the companion is alive."""
        return self._output.busy() if self._output is not None else contextlib.nullcontext()

    # --- the Link interface -----------------------------------------------------------
    def telemetry(self) -> Snapshot:
        if self._output is not None:
            self._output.alive()
        return self._box.get()

    def wait_telemetry(self, after_boot_time: float, timeout: float) -> Snapshot:
        with self._busy():
            return self._box.wait_position(after_boot_time, timeout)

    def wait_fresh(self, after_position_at: float, after_attitude_at: float,
                   timeout: float) -> bool:
        with self._busy():
            return self._box.wait_fresh(after_position_at, after_attitude_at, timeout)

    def request_rates(self, hz: float) -> None:
        """SET_MESSAGE_INTERVAL through MAVSDK: GLOBAL_POSITION_INT and ATTITUDE at the
        control rate (at most 25 Hz); a refusal only costs resolution, so it is logged."""
        rate = min(MAX_STREAM_HZ, hz)
        def set_rate(name: str) -> None:
            try:
                getattr(self._tel, f"set_rate_{name}")(rate)
            except TelemetryError as exc:
                self._log(f"the autopilot kept its rate for {name} ({exc.result.name})")

        for name in ("position", "velocity_ned", "attitude_euler"):
            with self._busy():
                self._call("request rates", lambda name=name: set_rate(name))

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
        params = self._param = self._param or Param(self._system)
        deadline = self._clock() + tries * timeout
        while True:
            with self._busy():
                value = self._call(f"read {name}", ask)
            if not isinstance(value, ParamResult):
                return value
            if self._clock() >= deadline:
                return None


    def set_mode(self, mode: str, timeout: float = 3.0) -> None:
        """The steering mode (:attr:`manual_mode`: OFFBOARD, safe setpoints streamed for
        ``OFFBOARD_LEAD`` first as PX4 wants; or MANUAL with the actuator output) and MANUAL by
        DO_SET_MODE with PX4's custom main mode, through MAVSDK's MavlinkDirect;
        :attr:`end_modes` HOLD and RETURN_TO_LAUNCH (or RTL) through its Action. Leaving
        Offboard by any of them ends the stream once the board says so."""
        target = "RETURN_TO_LAUNCH" if mode == "RTL" else mode
        if target == self._box.get().mode:
            return
        if mode not in (*self.end_modes, self.manual_mode):
            raise LinkError(f"MAVSDK cannot switch a PX4 autopilot to {mode!r} (it can: "
                            f"{', '.join(self.end_modes)}); switch it from the radio")
        with self._busy():
            if target == self.manual_mode:
                output = self._open_output()
                output.lead()
                try:
                    self._call(f"switch to {target}",
                               lambda: self._set_main_mode(output.main_mode, target))
                except LinkError:
                    output.stop()  # no stream left behind a refusal
                    raise
            elif target == "MANUAL":
                self._call("switch to MANUAL",
                           lambda: self._set_main_mode(PX4_MAIN_MODE_MANUAL, "MANUAL"))
            elif target == "HOLD":
                self._call("switch to HOLD", lambda: self._action.hold())
            else:
                self._call(f"switch to {mode}", lambda: self._action.return_to_launch())
            if not self._box.wait_for(lambda tel: tel.mode == target, timeout):
                raise LinkError(f"the autopilot accepted {mode} but still reports "
                                f"{self._box.get().mode}")
        if target != self.manual_mode and self._output is not None:
            self._output.stop()

    def _open_output(self) -> OffboardOutput | ActuatorOutput:
        if self._output is None or self._closing:
            raise LinkError("cannot set the actuators: the PX4 link is not open")
        return self._output

    def _set_main_mode(self, main: int, name: str) -> None:
        """MAV_CMD_DO_SET_MODE: param1 custom mode enabled, param2 PX4's main mode, param3 no
        sub mode (px4_custom_mode.h); acknowledged, or LinkError."""
        fields = {"target_system": self._system.get_system_id(),
                  "target_component": mavlink.MAV_COMP_ID_AUTOPILOT1,
                  "command": mavlink.MAV_CMD_DO_SET_MODE, "confirmation": 0,
                  "param1": float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
                  "param2": float(main), "param3": 0.0, "param4": 0.0,
                  "param5": 0.0, "param6": 0.0, "param7": 0.0}
        ack = self._direct.send_command(MavlinkMessage(
            "COMMAND_LONG", target_system_id=fields["target_system"],
            target_component_id=fields["target_component"], fields_json=json.dumps(fields)))
        result = json.loads(ack.fields_json or "{}").get("result")  # empty: no result
        if result == mavlink.MAV_RESULT_ACCEPTED:
            return
        enum = mavlink.enums["MAV_RESULT"].get(result)
        why = enum.name if enum else "an acknowledgement without a result" if result is None \
            else result
        if main == PX4_MAIN_MODE_OFFBOARD and self._output is not None:
            raise LinkError(self._output.refused(f"the autopilot refused to switch to OFFBOARD "
                                                 f"({why})"))
        raise LinkError(f"the autopilot refused to switch to {name}: {why}")

    def arm(self, timeout: float = 5.0) -> None:
        """``Action.arm()``, then wait until the heartbeat says armed. In Offboard, safe
        setpoints stream first: PX4 arms only in a mode that can run."""
        if self._system is None:
            raise LinkError("cannot arm: the PX4 link is not open")
        with self._busy():
            in_steering = self._box.get().mode == self.manual_mode
            if in_steering:
                self._open_output().lead()
            try:
                self._call("arm", lambda: self._action.arm())
            except LinkError as exc:
                if in_steering and self._output is not None:
                    raise LinkError(self._output.refused(str(exc))) from None
                raise
            if not self._box.wait_for(lambda tel: tel.armed, timeout):
                raise LinkError("the autopilot accepted arming but still reports disarmed")

    def send(self, rudder: float, sail: float) -> Actuation:
        """Rudder -1..1 (-pi/4..pi/4, positive turns clockwise) and sail -1..1 (0..pi/2)
        through the output: one Offboard setpoint, sent now and then streamed (see
        :class:`_Setpoints`), or one DO_SET_ACTUATOR queued (see :class:`_Actuators`); never
        waits. Raises :class:`LinkError` if the link is closed, MAVSDK could not send the last
        setpoint, or (actuator) the autopilot refused a command since the last call or none
        has been acknowledged for ``FAIL_AFTER`` seconds."""
        r = normalized_rudder(rudder)
        s = 2.0 * normalized_sail(sail) - 1.0
        self._open_output().send(r, s)
        return Actuation(r, s)

    def send_safe(self) -> Actuation:
        return self.send(0.0, math.pi / 2)

    def release(self) -> None:
        """Hand back, and leave rudder centred and sail eased.

        Offboard: one safe setpoint, then the stream stops. Out of Offboard (the pilot took
        over) PX4 ignores it, and nothing follows it; in Offboard the end-mode switch that
        follows leaves Offboard, and if it does not come, PX4 does after COM_OF_LOSS_T (to
        COM_OBL_RC_ACT). If the companion dies without this (SIGKILL, a crash, power), PX4's
        failsafe takes the boat COM_OF_LOSS_T after the last setpoint.

        Actuator: PX4 has no override to hand back and keeps a DO_SET_ACTUATOR value until the
        next one, so the safe values are queued (sent even after a failure :meth:`send`
        reported); the hand-back proper is the end-mode switch that follows. If the companion
        dies without this, PX4 keeps the last values it received, in every mode, until the
        boat is disarmed. Either way nothing is sent if the companion never commanded.
        """
        if self._output is not None and not self._closing:
            self._output.release()

    # --- the autopilot's stored mission, and what ground stations show ----------------
    def download_mission(self, timeout: float = 10.0) -> list[Waypoint]:
        """The NAV_WAYPOINT items of PX4's stored mission, in order, through MAVSDK's
        MissionRaw download (the MAVLink mission protocol: MISSION_REQUEST_LIST,
        MISSION_REQUEST_INT for each item, MISSION_ACK, with MAVSDK's own retries and
        timeout, so ``timeout`` is not used); PX4 keeps no home item. [] for none."""
        from mavsdk.plugins.mission_raw import MissionRaw, MissionRawError, MissionRawResult

        if self._system is None:
            raise LinkError("cannot download the mission: the PX4 link is not open")

        def download() -> list:
            try:
                return MissionRaw(self._system).download_mission()
            except MissionRawError as exc:
                if exc.result == MissionRawResult.NO_MISSION_AVAILABLE:
                    return []
                raise LinkError(f"the autopilot did not send its mission: "
                                f"{exc.result.name}") from None

        with self._busy():
            items = self._call("download the mission", download)
        return [Waypoint(i.seq, i.x * 1e-7, i.y * 1e-7, i.frame) for i in items
                if i.command == mavlink.MAV_CMD_NAV_WAYPOINT]

    def status(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        """STATUSTEXT through MavlinkDirect, from MAVSDK's companion-computer ids (the
        vehicle's system id, component 195); PX4 passes it to the ground station's link when
        that MAVLink instance forwards (MAV_n_FORWARD 1). Chunked beyond 50 characters."""
        chunks = statustext_chunks(text)
        text_id = 0
        if len(chunks) > 1:
            self._text_ids = text_id = self._text_ids % 65535 + 1
        for chunk, seq in chunks:
            self._broadcast("STATUSTEXT", {"severity": severity, "text": chunk.decode("ascii"),
                                           "id": text_id, "chunk_seq": seq})

    def named_value(self, name: str, value: float) -> None:
        """NAMED_VALUE_FLOAT through MavlinkDirect, as :meth:`status`."""
        ms = int(self._clock() * 1000) & 0xFFFFFFFF
        self._broadcast("NAMED_VALUE_FLOAT", {"time_boot_ms": ms, "name": name[:10],
                                              "value": float(value)})

    def _broadcast(self, name: str, fields: dict) -> None:
        with self._send_lock:  # close() destroys MAVSDK under it: never mid-message
            if self._direct is None or self._closing:
                return
            try:
                self._direct.send_message(MavlinkMessage(name, 0, 0, 0, 0, json.dumps(fields)))
            except MavlinkDirectError as exc:
                self._log(f"could not send {name} for the ground station: {exc.result.name}")
