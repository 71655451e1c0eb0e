"""The ArduPilot link's receive path: who drains the socket, and how.

One thread receives (``mavlink-rx``) except while the loop's own thread waits for fresh
telemetry (:meth:`Receiver.wait_fresh`): then the loop's thread drains the socket itself and
the receive thread stays parked for ``LOOP_RECEIVES_FOR`` after, for the next wait. The
datagrams that complete a state are thus handled and acted on in one wake-up of one thread,
not handed across threads (each wake-up costs more than the law). Whoever drains holds
``receiving``. Anything that then waits on what the board answers (an ack, a parameter, a
mode) calls :meth:`Receiver.resume` first: the receive thread is back at once, so the park
can be long and the parked thread wakes about once per ``LOOP_RECEIVES_FOR``, not per cycle.

A drain parses with pymavlink (its framing and checks, for decoded messages, without its
per-message bookkeeping), made selective: only the messages the link uses are decoded, the
rest only copied to the .tlog; a datagram of one whole unsigned MAVLink 2 frame of the
control-rate messages is unpacked by :mod:`companion.link.ardupilot_framing` instead.
"""

from __future__ import annotations

import contextlib
import math
import os
import select
import threading
import time
from collections.abc import Callable
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

from companion.link.ardupilot_framing import FAST, decode_only, fast_fields, whole_frame_id
from companion.link.ardupilot_telemetry import ArduPilotTelemetry, Handler
from companion.link.ardupilot_transport import Transport
from companion.link.noise import FrameNoise

__all__ = ["LOOP_RECEIVES_FOR", "Receiver"]

mavlink = mavutil.mavlink
UDP_MAX_PACKET_LEN = mavutil.UDP_MAX_PACKET_LEN
_PUBLISH_EVERY = 8  # messages: a receive thread that never runs dry still publishes
# [s] the receive thread stays parked this long after a wait_fresh ends, for the next: the
# loop's thread receives while it waits, and another thread on the socket would only add its
# wake-ups (a parked thread wakes once per this, to see whether the park goes on). Whatever
# waits on the board's answers, and the release of the overrides that ends a flight, resume
# it at once (Receiver.resume); only what nobody waits for (the .tlog, the autopilot's texts)
# waits this long when the loop stops receiving otherwise.
LOOP_RECEIVES_FOR = 5.0


class Receiver:
    """Drains the connection into the handlers, from its thread or the loop's."""

    def __init__(self, transport: Transport, telemetry: ArduPilotTelemetry,
                 handlers: dict[int, Handler], clock: Callable[[], float]) -> None:
        self._transport, self._tel, self._clock = transport, telemetry, clock
        self._handlers = handlers
        # what datagram() unpacks itself (ardupilot_framing.FAST), by message id
        self._unpacked = {msg_id: on for msg_id, on in telemetry.fast_handlers().items()
                          if msg_id in FAST}
        self.noise = FrameNoise()  # corrupt frames, or junk between frames: said on close
        self._decoding: Any = None  # the pymavlink parser made selective
        self._fast = False  # datagrams unpacked here: UDP, no signing
        self.receiving = threading.Lock()
        self._loop_receives_until = -math.inf
        self._wake: tuple[int, int] | None = None  # a pipe: gets the receive thread out of select
        self._stop = threading.Event()
        self._resumed = threading.Event()  # ends a park early: resume(), stop()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        self._wake = os.pipe()
        for fd in self._wake:
            os.set_blocking(fd, False)
        self._thread = threading.Thread(target=self._run, name="mavlink-rx", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """The thread joined, the pipe closed (the connection is the transport's)."""
        self._stop.set()
        self._resumed.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self._wake is not None:
            for fd in self._wake:
                os.close(fd)
            self._wake = None

    def _run(self) -> None:
        while not self._stop.is_set():
            parked = self._loop_receives_until - time.monotonic()
            if parked > 0:  # the loop receives in wait_fresh
                self._resumed.wait(parked)
                self._resumed.clear()
                continue
            try:
                with self.receiving:
                    if not self.drain() and self._wake is not None:
                        # a close() or a wait_fresh is noticed within this
                        self._wait_readable(0.25, wake=self._wake[0])
            except (OSError, ValueError):
                time.sleep(0.05)

    def resume(self) -> None:
        """The receive thread back at once from a park (before a wait on the board's answer:
        the loop's thread no longer receives)."""
        self._loop_receives_until = -math.inf
        self._resumed.set()

    def wait_fresh(self, fresh: Callable[[], bool], timeout: float) -> bool | None:
        """Drain in the calling thread until ``fresh()`` or ``timeout`` [s]; whether it got
        fresh, or None when this link cannot receive here (no thread or no descriptor)."""
        if self._wake is None or self._transport.conn.fd is None:
            return None
        deadline = time.monotonic() + timeout
        self._loop_receives_until = deadline + LOOP_RECEIVES_FOR
        if not self.receiving.acquire(blocking=False):
            with contextlib.suppress(OSError):  # a full pipe has woken it already
                os.write(self._wake[1], b"\0")
            if not self.receiving.acquire(timeout=max(timeout, 1e-3)):
                return fresh()
        try:
            while True:
                # fresh already (the receive thread's doing), else the socket is waited on
                # first: a drain before the wait would find it empty, after the cycle that
                # used the newest state
                if fresh():
                    return True
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return False
                self._wait_readable(remaining)
                self.drain()
        except (OSError, ValueError):  # the receive thread takes over, with its retries
            self._loop_receives_until = -math.inf
            return fresh()
        finally:
            self._loop_receives_until = min(self._loop_receives_until,
                                            time.monotonic() + LOOP_RECEIVES_FOR)
            self.receiving.release()

    def _wait_readable(self, timeout: float, wake: int | None = None) -> None:
        """Until the connection has data, ``wake`` is written to, or ``timeout`` [s]."""
        fd = self._transport.conn.fd
        if fd is None:  # a port select cannot watch (pymavlink sleeps too)
            time.sleep(min(timeout, 0.01))
            return
        ready, _, _ = select.select([fd] if wake is None else [fd, wake], [], [], timeout)
        if wake is not None and wake in ready:
            with contextlib.suppress(OSError):
                os.read(wake, 64)

    def _selective_parser(self) -> Any:
        conn = self._transport.conn
        mav = conn.mav
        if mav is not self._decoding:  # pymavlink replaces it when it switches protocol
            decode_only(mav, self._handlers)
            self._decoding = mav
            self._fast = (isinstance(conn, mavutil.mavudp)
                          and mav.signing.secret_key is None)  # signed: pymavlink checks
        return mav

    def drain(self) -> bool:
        """Parse and handle everything that has arrived; whether anything had."""
        conn = self._transport.conn
        mav = self._selective_parser()
        if self._fast and not conn.first_byte and mav.buf_len() == 0:
            return self._drain_datagrams(mav)
        return self._drain_parsed(mav, conn.recv, False)

    def _drain_datagrams(self, mav: Any) -> bool:
        """The usual drain: UDP datagrams of one whole frame each, handled here, until one is
        not (the rest then goes through pymavlink's parser)."""
        got, handled = False, 0
        while True:
            data = self._udp_recv(0)
            if not data:
                self._tel.publish()
                return got
            got = True
            if not self.datagram(data):  # pymavlink's parser takes it from here
                return self._drain_parsed(mav, self._udp_recv, True, data)
            handled += 1
            if handled % _PUBLISH_EVERY == 0:
                self._tel.publish()

    def _drain_parsed(self, mav: Any, recv: Callable[[int], bytes], got: bool,
                      first: bytes | None = None) -> bool:
        """Drain through pymavlink's parser, from ``first`` if given (a datagram of one whole
        frame still handled by :meth:`datagram` when nothing is half-parsed); whether anything
        came."""
        conn = self._transport.conn
        handled = 0
        while True:
            data, first = (recv(mav.bytes_needed()) if first is None else first), None
            if not data and mav.buf_len() == 0:  # dry, and nothing half-parsed
                self._tel.publish()
                return got
            if data and conn.first_byte:
                conn.auto_mavlink_version(data)
                mav = self._selective_parser()
            if self._fast and data and mav.buf_len() == 0 and self.datagram(data):
                got = True  # a whole frame, nothing half-parsed in pymavlink
            else:
                msg = mav.parse_char(data)
                if msg is None:
                    if not data:
                        self._tel.publish()
                        return got
                    continue
                got = True
                if not self._handle(msg):
                    continue
            handled += 1
            if handled % _PUBLISH_EVERY == 0:
                self._tel.publish()

    def _udp_recv(self, _size: int) -> bytes:
        """The next datagram, b"" when none is waiting: pymavlink's ``mavudp.recv`` without
        what costs it per datagram (the wall clock read, an exception turned into an errno
        test), the peer's address kept where its ``write`` sends."""
        conn = self._transport.conn
        try:
            data, peer = conn.port.recvfrom(UDP_MAX_PACKET_LEN)
        except (BlockingIOError, ConnectionRefusedError):
            return b""
        if conn.udp_server:
            if peer not in conn.clients:
                conn.clients.add(peer)
            if conn.timeout > 0:  # only then does write() look at when a client was heard
                conn.clients_last_alive[peer] = time.time()
        elif conn.broadcast:
            conn.last_address = peer
        return data

    def _handle(self, msg: Any) -> bool:
        """One thing pymavlink parsed: logged, and handled if decoded; whether it was a
        message of this link's vehicle that a handler took."""
        if isinstance(msg, bytearray):  # a message the link does not use
            self.noise.good()
            self._transport.record(msg)
            return False
        msg_id = msg.get_msgId()
        if msg_id < 0:  # BAD_DATA: a corrupt frame or junk between frames
            self.noise.corrupt()
            return False
        self.noise.good()
        self._transport.record(msg.get_msgbuf())
        if (msg.get_srcSystem() != self._tel.target.system
                and msg_id != mavlink.MAVLINK_MSG_ID_HEARTBEAT):
            return False
        self._handlers[msg_id](msg, self._clock())
        return True

    def datagram(self, data: bytes) -> bool:
        """Handle a datagram that is one whole unsigned MAVLink 2 frame of a message the link
        does not use or of one it unpacks itself (``ardupilot_framing.FAST``), as the
        pymavlink path would; False for anything else (left to pymavlink)."""
        msg_id = whole_frame_id(data)
        if msg_id is None:
            return False
        on = self._unpacked.get(msg_id)
        if on is None:
            if msg_id in self._handlers:  # pymavlink decodes it
                return False
            self.noise.good()  # logged only
            self._transport.record(data)
            return True
        fields = fast_fields(data, msg_id)
        if fields is None:
            self.noise.corrupt()
            return True
        self.noise.good()
        self._transport.record(data)
        if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:  # any system's: it may be the first
            on(data[5], data[6], *fields, self._clock())
        elif data[5] == self._tel.target.system:
            on(*fields, self._clock())
        return True
