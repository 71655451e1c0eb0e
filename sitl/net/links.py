"""The SITL's transport: its links' sockets and the clients on them (:class:`Links`, :class:`Peer`).

Links use pymavlink's connection syntax: ``udpout:HOST:PORT`` (send to a ground station that
listens, as ArduPilot's SITL ``--out``), ``udpin:HOST:PORT`` / ``udp:HOST:PORT`` (listen; every
sender address is a client), ``tcpin:HOST:PORT`` (a TCP server like ArduPilot SITL's 5760, but
serving several clients at once), ``tcp:HOST:PORT`` (connect out, retried). Port 0 picks a free
port; the port actually bound is printed at start-up. Bytes only: what the bytes say is the
server's (:mod:`sitl.net.server`).
"""

from __future__ import annotations

import contextlib
import selectors
import socket
from collections import deque
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.link.signing import Signer, Verdict
from companion.link.urls import Endpoint, parse_endpoint
from sitl.vehicle.board import COMPID
from sitl.vehicle.streams import StreamScheduler

__all__ = ["LINK_SCHEMES", "LinkSpec", "Links", "Message", "Peer", "parse_link"]

LINK_SCHEMES = ("udpout", "udpin", "tcpin", "tcpout")  # tcpout: pymavlink's tcp
Message = Any  # a pymavlink message (pymavlink ships no types)
Address = tuple[str, int]
Write = Callable[[bytes], None]


class LinkSpec(Endpoint):
    """A SITL link: an :class:`~companion.link.urls.Endpoint` with ``kind`` its pymavlink word
    (``tcp`` connects out); ``str()`` gives ``kind:host:port``."""

    @property
    def kind(self) -> str:
        return "tcp" if self.scheme == "tcpout" else self.scheme


def parse_link(text: str) -> LinkSpec:
    """``kind:host:port`` in pymavlink's syntax (or MAVSDK's ``kind://host:port``); port 0
    picks a free port.

    >>> parse_link("tcpin:127.0.0.1:5760")
    LinkSpec(scheme='tcpin', host='127.0.0.1', port=5760)
    >>> str(parse_link("tcp:127.0.0.1:0")), str(parse_link("udp:0.0.0.0:14550"))
    ('tcp:127.0.0.1:0', 'udpin:0.0.0.0:14550')
    """
    e = parse_endpoint(text, LINK_SCHEMES, port_zero=True)
    return LinkSpec(e.scheme, e.host, e.port)


class Peer:
    """One client: its parser and sequence numbers, its telemetry schedule and its queues."""

    def __init__(self, name: str, write: Write, link_id: int = 0) -> None:
        self.name = name
        self._write = write
        self.link_id = link_id  # in its signatures: ArduPilot's channel number
        self.signer: Signer | None = None
        self.unsigned_said: set[Verdict] = set()
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=COMPID)
        self.mav.robust_parsing = True
        self.scheduler = StreamScheduler()
        self.param_queue: deque[int] = deque()
        self.closed = False
        self.greeted = False
        self.sysid: int | None = None

    def encode(self, msg: Message) -> bytes:
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        if self.signer is not None:
            return self.signer.sign(buf, msg.crc_extra)
        return bytes(buf)

    def write(self, data: bytes) -> None:
        if not self.closed:
            self._write(data)


class _TcpConn:
    """A non-blocking TCP connection with an output buffer."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.out = bytearray()

    def write(self, data: bytes) -> None:
        self.out += data
        self.flush()

    def flush(self) -> None:
        if not self.out:
            return
        try:
            n = self.sock.send(self.out)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self.out.clear()
            return
        del self.out[:n]


def _udp_send(sock: socket.socket, data: bytes, addr: Address) -> None:
    with contextlib.suppress(OSError):
        sock.sendto(data, addr)


class Links:
    """The sockets of every link and the clients on them: :meth:`open` each link, then
    :meth:`poll`, which hands every chunk received to ``on_data(peer, chunk)``."""

    def __init__(self, on_data: Callable[[Peer, bytes], None],
                 log: Callable[[str], None]) -> None:
        self.on_data = on_data
        self.log = log
        self.peers: list[Peer] = []
        self.sel = selectors.DefaultSelector()
        self.key: bytes | None = None  # the signing key of every frame sent, if any
        self._udp_peers: dict[tuple[socket.socket, Address], Peer] = {}
        self._tcp_clients: list[tuple[LinkSpec, float]] = []  # (connect out, next try)
        self._peers_made = 0

    def set_signing(self, key: bytes | None) -> None:
        """Sign every frame with ``key`` (every client, at once), or nothing with None."""
        self.key = key
        for peer in self.peers:
            peer.signer = Signer(key, peer.link_id) if key else None

    def _add(self, name: str, write: Write) -> Peer:
        """A new client, numbered (its link id in signatures)."""
        peer = Peer(name, write, self._peers_made % 256)
        self._peers_made += 1
        if self.key is not None:
            peer.signer = Signer(self.key, peer.link_id)
        self.peers.append(peer)
        return peer

    # ---- opening
    def open(self, spec: LinkSpec) -> LinkSpec:
        """Open one link; returns it with the port actually bound."""
        opener = {"udpout": self._open_udpout, "udpin": self._open_udpin,
                  "tcpin": self._open_tcpin}.get(spec.kind, self._open_tcp)
        return opener(spec)

    def _open_udpout(self, spec: LinkSpec) -> LinkSpec:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setblocking(False)
        addr = (socket.gethostbyname(spec.host), spec.port)
        peer = self._add(str(spec), lambda data: _udp_send(sock, data, addr))
        self._udp_peers[(sock, addr)] = peer
        self.sel.register(sock, selectors.EVENT_READ, ("udpout", peer))
        self.log(f"SITL: sending to {spec}")
        return spec

    def _open_udpin(self, spec: LinkSpec) -> LinkSpec:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind((spec.host, spec.port))
        sock.setblocking(False)
        bound = LinkSpec("udpin", spec.host, sock.getsockname()[1])
        self.sel.register(sock, selectors.EVENT_READ, ("udpin", None))
        self.log(f"SITL: listening on {bound}")
        return bound

    def _open_tcpin(self, spec: LinkSpec) -> LinkSpec:
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((spec.host, spec.port))
        sock.listen(8)
        sock.setblocking(False)
        bound = LinkSpec("tcpin", spec.host, sock.getsockname()[1])
        self.sel.register(sock, selectors.EVENT_READ, ("listen", None))
        self.log(f"SITL: listening on {bound}")
        return bound

    def _open_tcp(self, spec: LinkSpec) -> LinkSpec:
        self._tcp_clients.append((spec, 0.0))  # connect out, retried until it works
        self.log(f"SITL: connecting to {spec}")
        return spec

    def _add_tcp_peer(self, sock: socket.socket, name: str) -> None:
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        conn = _TcpConn(sock)
        peer = self._add(name, conn.write)
        self.sel.register(sock, selectors.EVENT_READ, ("tcp", peer))
        self.log(f"SITL: client {name} connected")

    def connect_out(self, now: float) -> None:
        """Try the ``tcp`` links not yet connected (each once a second)."""
        pending = []
        for spec, next_try in self._tcp_clients:
            if now < next_try:
                pending.append((spec, next_try))
                continue
            try:
                sock = socket.create_connection((spec.host, spec.port), timeout=0.2)
            except OSError:
                pending.append((spec, now + 1.0))
                continue
            self._add_tcp_peer(sock, str(spec))
        self._tcp_clients = pending

    @property
    def connecting(self) -> bool:
        return bool(self._tcp_clients)

    def close(self) -> None:
        for key in list(self.sel.get_map().values()):
            self.sel.unregister(key.fileobj)
            with contextlib.suppress(OSError):
                key.fileobj.close()  # type: ignore[union-attr]  # sockets only, never an fd
        self.sel.close()

    def _drop(self, peer: Peer, sock: socket.socket) -> None:
        peer.closed = True
        if peer in self.peers:
            self.peers.remove(peer)
        with contextlib.suppress(KeyError, ValueError):
            self.sel.unregister(sock)
        with contextlib.suppress(OSError):
            sock.close()
        self.log(f"SITL: client {peer.name} disconnected")

    # ---- receiving
    def poll(self, timeout: float) -> None:
        """Serve the sockets for up to ``timeout`` seconds of wall time."""
        for key, _ in self.sel.select(max(timeout, 0.0)):
            kind, peer = key.data
            sock: socket.socket = key.fileobj  # type: ignore[assignment]  # only sockets
            if kind == "listen":
                self._accept(sock)
            elif kind == "tcp":
                self._read_tcp(peer, sock)
            else:
                self._read_udp(kind, peer, sock)

    def _accept(self, sock: socket.socket) -> None:
        try:
            conn, addr = sock.accept()
        except OSError:
            return
        self._add_tcp_peer(conn, f"tcp:{addr[0]}:{addr[1]}")

    def _read_tcp(self, peer: Peer, sock: socket.socket) -> None:
        try:
            chunk = sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            chunk = b""
        if not chunk:
            self._drop(peer, sock)
            return
        self.on_data(peer, chunk)

    def _read_udp(self, kind: str, peer: Peer | None, sock: socket.socket) -> None:
        while True:  # drain every datagram waiting
            try:
                chunk, addr = sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return  # e.g. ICMP port unreachable on udpout before the GCS listens
            # a udpout link is one client; on udpin every sender address is one
            sender = peer if peer is not None else self._udp_sender(sock, addr)
            self.on_data(sender, chunk)

    def _udp_sender(self, sock: socket.socket, addr: Address) -> Peer:
        """The client of a ``udpin`` link at ``addr``, new on its first datagram."""
        peer = self._udp_peers.get((sock, addr))
        if peer is None:
            peer = self._add(f"udp:{addr[0]}:{addr[1]}",
                             lambda d: _udp_send(sock, d, addr))
            self._udp_peers[(sock, addr)] = peer
            self.log(f"SITL: client {peer.name} connected")
        return peer
