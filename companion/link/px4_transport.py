"""The PX4 link's connection: its URL, and the socket under MAVSDK's ``raw://`` connection.

With a ``tlog`` or a signing key the PX4 link owns the socket: MAVSDK gets a ``raw://``
connection, every received datagram goes to ``Mavsdk.pass_received_raw_bytes`` and every byte
MAVSDK sends comes out of ``subscribe_raw_bytes_to_be_sent``; both streams are split into
frames by pymavlink's parser and written to the .tlog. With a signing key (MAVLink 2 signing,
which MAVSDK does not do) every frame MAVSDK sends is signed on its way out, and only frames
signed with the key reach MAVSDK. Without either, MAVSDK opens the URL itself.
"""

from __future__ import annotations

import socket
import threading
from collections.abc import Callable
from typing import Any, Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.link import urls
from companion.link.base import LinkError
from companion.link.noise import FrameNoise, noise_line
from companion.link.signing import Signer, Verdict, Verifier, signing_problem
from companion.link.tlog import TlogWriter

__all__ = ["RAW_SCHEMES", "Endpoint", "RawTransport", "parse_url"]

RAW_SCHEMES = ("udpin", "udpout", "tcpout")  # what this link can own the socket of
_RECV_POLL = 0.1  # [s] how often the receiving thread looks at the stop flag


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


class RawSink(Protocol):
    """Where received bytes go: MAVSDK's ``Mavsdk.pass_received_raw_bytes``."""

    def pass_received_raw_bytes(self, data: bytes) -> Any: ...


def _open_socket(e: Endpoint) -> tuple[socket.socket, tuple[str, int] | None]:
    """The socket of ``e``, and the peer to send to (udpout), or LinkError."""
    sock = None
    peer = None
    try:
        if e.scheme == "tcpout":
            sock = socket.create_connection((e.host, e.port), timeout=2.0)
        else:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            if e.scheme == "udpin":
                sock.bind((e.host, e.port))
            else:
                peer = (socket.gethostbyname(e.host), e.port)
        sock.settimeout(_RECV_POLL)
    except OSError as exc:
        if sock is not None:  # made, then bind or the name lookup failed: not leaked
            sock.close()
        raise LinkError(f"cannot open {e.url}: {exc}") from None
    return sock, peer


class RawTransport:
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
        # corrupt frames each way; the board's boot text before its first frame is not
        self.rx_noise, self.tx_noise = FrameNoise(), FrameNoise()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._sock, self._peer = _open_socket(endpoint)

    @property
    def bad_frames(self) -> int:
        """Corrupt frames either way, said on close."""
        return self.rx_noise.bad + self.tx_noise.bad

    def start(self, sdk: RawSink) -> None:
        self._thread = threading.Thread(target=self._receive, args=(sdk,), name="px4-rx",
                                        daemon=True)
        self._thread.start()

    def send(self, data: bytes) -> None:
        """MAVSDK's outgoing bytes (called on a MAVSDK thread: never blocks, never raises)."""
        if self.signer is not None:
            for frame in self._frames(self._tx_parser, data, self.tx_noise):
                signed = self.signer.sign_message(frame)
                if signed is None:
                    self.unsignable += 1
                elif self._write(signed) and self._tlog is not None:
                    self._tlog.write(signed)
        elif self._write(data):
            self._record(self._tx_parser, data, self.tx_noise)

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

    def _recv(self) -> tuple[bytes, Any] | None:
        """One read: (data, sender), b"" when a TCP peer closed, None for nothing yet."""
        try:
            if self.endpoint.scheme == "tcpout":
                return self._sock.recv(65536), None
            return self._sock.recvfrom(65536)
        except TimeoutError:
            return None
        except OSError:
            self._stop.wait(_RECV_POLL)
            return None

    def _receive(self, sdk: RawSink) -> None:
        while not self._stop.is_set():
            got = self._recv()
            if got is None:
                continue
            data, sender = got
            if not data and self.endpoint.scheme == "tcpout":
                self._log(f"{self.endpoint.url}: the autopilot closed the connection")
                return
            if self.verifier is None:
                if self.endpoint.scheme == "udpin":
                    self._peer = sender
                sdk.pass_received_raw_bytes(data)
                self._record(self._rx_parser, data, self.rx_noise)
                continue
            for frame in self._frames(self._rx_parser, data, self.rx_noise):
                if self._tlog is not None:
                    self._tlog.write(frame)
                if self.verifier.check(frame) is Verdict.SIGNED:
                    if self.endpoint.scheme == "udpin":
                        self._peer = sender  # only a signed frame says where the board is
                    sdk.pass_received_raw_bytes(frame)

    def _frames(self, parser: Any, data: bytes, noise: FrameNoise) -> list[bytes]:
        """The whole frames in ``data`` (with what came before), corrupt ones counted."""
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception:  # pymavlink raises on some malformed input even when robust
            noise.corrupt()
            return []
        frames = []
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                noise.corrupt()
            else:
                noise.good()
                frames.append(bytes(msg.get_msgbuf()))
        return frames

    def _record(self, parser: Any, data: bytes, noise: FrameNoise) -> None:
        if self._tlog is None:
            return
        for frame in self._frames(parser, data, noise):
            self._tlog.write(frame)

    def signing_problem(self) -> str | None:
        """Why no autopilot may have been seen with signing on, or None."""
        if self.verifier is None:
            return None
        counts = self.verifier.counts
        return signing_problem(counts[Verdict.BAD], counts[Verdict.UNSIGNED],
                               counts[Verdict.SIGNED])

    def stop(self) -> None:
        """Stop receiving (before MAVSDK is destroyed: nothing may feed a dead instance)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def close(self) -> None:
        self.stop()
        self._sock.close()
        if self.bad_frames:
            self._log(noise_line(self.bad_frames, self.endpoint.url))
        if self.unsignable:
            self._log(f"{self.unsignable} frames MAVSDK sent could not be signed (MAVLink 1, "
                      "or a message pymavlink does not know) and were not sent")
