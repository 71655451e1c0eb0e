"""The SITL's transport and time loop: sockets, peers, the physics clock, stream scheduling per
client, and the injected link faults. The vehicle's behaviour is in
:mod:`sitl.vehicle.ardupilot`, the physics in :mod:`sitl.vehicle.world`.

Links use pymavlink's connection syntax: ``udpout:HOST:PORT`` (send to a ground station that
listens, as ArduPilot's SITL ``--out``), ``udpin:HOST:PORT`` / ``udp:HOST:PORT`` (listen; every
sender address is a client), ``tcpin:HOST:PORT`` (a TCP server like ArduPilot SITL's 5760, but
serving several clients at once), ``tcp:HOST:PORT`` (connect out). Port 0 picks a free port;
the port actually bound is printed at start-up.

Time: physics runs at a fixed step (100 Hz by default). In real time, simulated time follows
the wall clock times ``speedup``; in lockstep it advances one ``lockstep_period`` per accepted
RC_CHANNELS_OVERRIDE (in the PX4 profile: per new SET_ACTUATOR_CONTROL_TARGET, or
DO_SET_ACTUATOR of the rudder) and heartbeats follow the wall clock so that links stay up.
Telemetry is scheduled on simulated time in both cases; so is PX4's offboard-loss failsafe.

Signing (``signing_key``): as ArduPilot with a key, every frame sent is signed and every
message received unsigned or badly signed is ignored (counted, and said once per client),
except RADIO_STATUS and RADIO; one set of stream timestamps serves all links. Without a key, a
SETUP_SIGNING sets one (refused while armed), as ArduPilot's does until it reboots.
"""

from __future__ import annotations

import contextlib
import heapq
import math
import os
import random
import selectors
import socket
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.core.geo import DEFAULT_ORIGIN
from companion.link.signing import ACCEPTED_UNSIGNED, Signer, Verdict, Verifier
from companion.link.urls import Endpoint, parse_endpoint
from companion.sim.models import BoatModel, PaperSailboat
from sitl.net.corruption import Corruption, corrupt
from sitl.vehicle.ardupilot import ArduPilotBoard
from sitl.vehicle.board import ARM_FORCE_MAGIC, COMPID, CommandResult, Vehicle
from sitl.vehicle.messages import autopilot_version, build_message, deg_to_e7, home_position
from sitl.vehicle.params import ParamTable
from sitl.vehicle.profile import Profile
from sitl.vehicle.px4 import Px4Board
from sitl.vehicle.streams import STREAMED, StreamScheduler
from sitl.vehicle.world import Home, WindModel, World

__all__ = ["LinkSpec", "SitlConfig", "SitlServer", "parse_link"]

LINK_SCHEMES = ("udpout", "udpin", "tcpin", "tcpout")  # tcpout: pymavlink's tcp
PARAMS_PER_POLL = 40  # PARAM_VALUEs sent per loop turn while a list is being downloaded
MAX_LAG_S = 0.25  # [s wall] behind this, the real-time loop drops time instead of catching up
UNIX_EPOCH_OFFSET = time.time()
# MAV_FRAME_GLOBAL and its variants: a mission item's x, y are a latitude and longitude
GLOBAL_FRAMES = frozenset({0, 3, 5, 6, 10, 11})
# Messages a client sends with no target (or target system 0) go on to every other client
# that has spoken (ArduPilot's MAVLink_routing: a broadcast is forwarded on each link it has
# learned a route on), the frame as it came, signature and all; except these, which
# ArduPilot does not forward as broadcasts (HEARTBEAT: forwarded by a rule of its own there,
# not here; TIMESYNC: the SITL answers it)
NOT_FORWARDED = frozenset({mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_RADIO,
                           mavlink.MAVLINK_MSG_ID_RADIO_STATUS, mavlink.MAVLINK_MSG_ID_ADSB_VEHICLE,
                           mavlink.MAVLINK_MSG_ID_TIMESYNC})


BOARDS: dict[Profile, type[Vehicle]] = {Profile.ARDUPILOT: ArduPilotBoard, Profile.PX4: Px4Board}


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


@dataclass
class SitlConfig:
    """Everything ``slalom sitl`` can be told."""

    links: list[LinkSpec] = field(
        default_factory=lambda: [
            parse_link("udpout:127.0.0.1:14550"),
            parse_link("tcpin:127.0.0.1:5760"),
        ]
    )
    home: Home = field(default_factory=lambda: Home(DEFAULT_ORIGIN.latitude_deg,
                                                   DEFAULT_ORIGIN.longitude_deg, 0.0, 0.0))
    wind_speed: float = 2.0  # [m/s]
    wind_from_deg: float = 0.0  # compass FROM
    model: BoatModel = field(default_factory=PaperSailboat)
    start_speed: float = 0.0
    speedup: float = 1.0
    lockstep: bool = False
    lockstep_period: float = 0.1  # [s] of sim time per served control message
    physics_hz: float = 100.0
    ekf_settle_s: float = 3.0
    profile: Profile = Profile.ARDUPILOT
    params: dict[str, float] = field(default_factory=dict)
    loss_pct: float = 0.0
    latency_ms: float = 0.0
    gps_dropout: tuple[float, float] | None = None
    wind_shift: tuple[float, float] | None = None  # (t [s], new FROM deg)
    gusts: tuple[float, float] | None = None  # (amplitude [m/s], period [s])
    seed: int = 0
    silence_after: float | None = None  # [s sim]: stop sending anything after this
    duration: float | None = None  # [s sim]: stop the run after this
    signing_key: bytes | None = None  # MAVLink 2 signing: sign all, ignore unsigned
    corrupt: tuple[Corruption, ...] = ()  # telemetry corrupted for an interval (corruption.py)
    parent_pid: int | None = None  # stop once this process is no longer the parent


class Peer:
    """One client: its parser and sequence numbers, its telemetry schedule and its queues."""

    def __init__(self, name: str, write: Callable[[bytes], None], link_id: int = 0) -> None:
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
        self.upload: tuple[int, int, list] | None = None  # (mission_type, count, items)

    def encode(self, msg) -> bytes:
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


class SitlServer:
    """The SITL boat: call :meth:`open`, then :meth:`run` (or :meth:`poll` in your own loop)."""

    def __init__(
        self,
        config: SitlConfig,
        clock: Callable[[], float] = time.monotonic,
        log: Callable[[str], None] | None = None,
    ) -> None:
        self.cfg = config
        self.clock = clock
        self.log = log or (lambda text: print(text, flush=True))
        self.params = ParamTable(
            {"SIM_WIND_SPD": config.wind_speed, "SIM_WIND_DIR": config.wind_from_deg},
            config.profile,
        )
        for name, value in config.params.items():
            if self.params.set(name, value) is None:
                raise KeyError(name)
        self.vehicle: Vehicle = BOARDS[config.profile](self.params, config.ekf_settle_s)
        shift_t, shift_from = config.wind_shift if config.wind_shift else (None, 0.0)
        gust_a, gust_p = config.gusts if config.gusts else (0.0, 0.0)
        wind = WindModel(
            self.params["SIM_WIND_SPD"], self.params["SIM_WIND_DIR"], shift_t, shift_from,
            gust_a, gust_p, config.seed,
        )  # fmt: skip
        self.world = World(
            config.model, config.home, wind, 1.0 / config.physics_hz, config.start_speed,
            config.gps_dropout,
        )  # fmt: skip
        self.rng = random.Random(config.seed)
        self.peers: list[Peer] = []
        self.sel = selectors.DefaultSelector()
        self.bound: list[LinkSpec] = []
        self.rx_bad = 0  # corrupt or garbage frames received
        self.rx_messages = 0
        self.tx_messages = 0
        self._delayed: list[tuple[float, int, Peer, bytes]] = []
        self._delayed_seq = 0
        self._udp_peers: dict[tuple[socket.socket, tuple], Peer] = {}
        self._tcp_clients: list[tuple[LinkSpec, float]] = []
        self._stop = False
        self._lockstep_target = 0.0
        self._next_heartbeat = 0.0
        self._missions: dict[int, list] = {}
        self.forwarded = 0  # client messages forwarded to other clients
        self._peers_made = 0
        self.verifier: Verifier | None = None
        self.rx_ignored = dict.fromkeys((Verdict.UNSIGNED, Verdict.BAD), 0)
        self._set_signing(config.signing_key)

    def _set_signing(self, key: bytes | None) -> None:
        """Signing on with ``key`` (every client, at once), or off with None."""
        self.verifier = Verifier(key) if key else None
        for peer in self.peers:
            peer.signer = Signer(key, peer.link_id) if key else None

    def _peer(self, name: str, write: Callable[[bytes], None]) -> Peer:
        """A new client, numbered (its link id in signatures)."""
        peer = Peer(name, write, self._peers_made % 256)
        self._peers_made += 1
        if self.verifier is not None:
            peer.signer = Signer(self.verifier.key, peer.link_id)
        return peer

    # ------------------------------------------------------------------ links
    def open(self) -> list[LinkSpec]:
        if self.verifier is not None:
            self.log("SITL: MAVLink 2 signing on: everything sent is signed, unsigned or "
                     "badly signed messages are ignored")
        for c in self.cfg.corrupt:
            self.log(f"SITL: telemetry corrupted ({c.kind}) from t={c.start:g} s for "
                     f"{c.duration:g} s")
        for spec in self.cfg.links:
            self.bound.append(self._open(spec))
        return self.bound

    def _open(self, spec: LinkSpec) -> LinkSpec:
        if spec.kind == "udpout":
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.setblocking(False)
            addr = (socket.gethostbyname(spec.host), spec.port)
            peer = self._peer(str(spec), lambda data: self._udp_send(sock, data, addr))
            self._udp_peers[(sock, addr)] = peer
            self.peers.append(peer)
            self.sel.register(sock, selectors.EVENT_READ, ("udpout", peer))
            self.log(f"SITL: sending to {spec}")
            return spec
        if spec.kind == "udpin":
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.bind((spec.host, spec.port))
            sock.setblocking(False)
            bound = LinkSpec("udpin", spec.host, sock.getsockname()[1])
            self.sel.register(sock, selectors.EVENT_READ, ("udpin", None))
            self.log(f"SITL: listening on {bound}")
            return bound
        if spec.kind == "tcpin":
            sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.bind((spec.host, spec.port))
            sock.listen(8)
            sock.setblocking(False)
            bound = LinkSpec("tcpin", spec.host, sock.getsockname()[1])
            self.sel.register(sock, selectors.EVENT_READ, ("listen", None))
            self.log(f"SITL: listening on {bound}")
            return bound
        self._tcp_clients.append((spec, 0.0))  # "tcp": connect out, retried until it works
        self.log(f"SITL: connecting to {spec}")
        return spec

    def _udp_send(self, sock: socket.socket, data: bytes, addr: tuple) -> None:
        with contextlib.suppress(OSError):
            sock.sendto(data, addr)

    def _add_tcp_peer(self, sock: socket.socket, name: str) -> None:
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        conn = _TcpConn(sock)
        peer = self._peer(name, conn.write)
        self.peers.append(peer)
        self.sel.register(sock, selectors.EVENT_READ, ("tcp", (peer, conn)))
        self.log(f"SITL: client {name} connected")

    def _connect_out(self, now: float) -> None:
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

    def close(self) -> None:
        for key in list(self.sel.get_map().values()):
            self.sel.unregister(key.fileobj)
            with contextlib.suppress(OSError):
                key.fileobj.close()  # type: ignore[union-attr]
        self.sel.close()

    def _drop_peer(self, peer: Peer, sock: socket.socket) -> None:
        peer.closed = True
        if peer in self.peers:
            self.peers.remove(peer)
        with contextlib.suppress(KeyError, ValueError):
            self.sel.unregister(sock)
        with contextlib.suppress(OSError):
            sock.close()
        self.log(f"SITL: client {peer.name} disconnected")

    # ------------------------------------------------------------------ sending
    def silenced(self) -> bool:
        return self.cfg.silence_after is not None and self.world.t >= self.cfg.silence_after

    def send(self, peer: Peer, msg) -> None:
        """Encode for this peer and push through the fault layer (loss, latency, silence)."""
        self.send_all(peer, [msg])

    def send_all(self, peer: Peer, msgs: list) -> None:
        """As :meth:`send`, every message encoded before the first goes out: what falls due
        in one step leaves back to back, as a board's scheduler tick writes its messages in
        microseconds (not one Python encode apart)."""
        if self.silenced() or peer.closed or not msgs:
            return
        frames = [peer.encode(msg) for msg in msgs]
        self.tx_messages += len(frames)
        for data in frames:
            self._through_faults(peer, data)

    def broadcast(self, msg) -> None:
        for peer in list(self.peers):
            self.send(peer, msg)

    def _statustext(self, result: CommandResult) -> None:
        if result.text:
            self.broadcast(
                mavlink.MAVLink_statustext_message(result.severity, result.text.encode()[:50])
            )

    def _flush_delayed(self, now: float) -> None:
        while self._delayed and self._delayed[0][0] <= now:
            _, _, peer, data = heapq.heappop(self._delayed)
            peer.write(data)

    def _heartbeat(self) -> None:
        self.broadcast(self.vehicle.heartbeat())

    # ------------------------------------------------------------------ physics and telemetry
    def view(self):
        return self.world.view(UNIX_EPOCH_OFFSET + self.world.t)

    def step(self) -> None:
        """One physics step, then the telemetry that fell due."""
        _, u1, u2 = self.vehicle.model_inputs(self.world.t)
        self.world.step(u1, u2)
        self._failsafe_check()
        self._emit_due()

    def _failsafe_check(self) -> None:
        """PX4's offboard-loss failsafe (PX4 profile), on simulated time."""
        note = self.vehicle.tick(self.world.t)
        if note is not None:
            self.log(f"SITL: {note.log}")
            self._statustext(CommandResult(mavlink.MAV_RESULT_ACCEPTED, note.text, note.severity))

    def advance_to(self, t_target: float, max_steps: int | None = None) -> int:
        steps = 0
        dt = self.world.dt
        while self.world.t + 0.5 * dt <= t_target and (max_steps is None or steps < max_steps):
            self.step()
            steps += 1
        return steps

    def _emit_due(self) -> None:
        if self.silenced():
            return
        cache: dict[int, list] = {}
        view = None
        for peer in list(self.peers):
            burst = []
            for msg_id in peer.scheduler.due(self.world.t):
                if msg_id not in cache:
                    view = view or self.view()
                    cache[msg_id] = self._build(msg_id, view)
                burst.extend(cache[msg_id])
            self.send_all(peer, burst)

    def _build(self, msg_id: int, view) -> list:
        """The telemetry message(s) of ``msg_id`` now, through the corruptions in force."""
        msgs = build_message(msg_id, self.vehicle, view, self.rx_bad)
        return corrupt(self.cfg.corrupt, view.t, msg_id, msgs) if self.cfg.corrupt else msgs

    def _greet(self, peer: Peer) -> None:
        """Lockstep: a new client gets one of every streamed message at once, so that an
        event-driven client has something to answer before time starts moving."""
        peer.greeted = True
        if not self.cfg.lockstep:
            return
        view = self.view()
        for msg_id in STREAMED:
            for msg in self._build(msg_id, view):
                self.send(peer, msg)

    def lockstep_advance(self) -> None:
        self._lockstep_target = max(self._lockstep_target, self.world.t) + self.cfg.lockstep_period
        self.advance_to(self._lockstep_target)

    # ------------------------------------------------------------------ receiving
    def _on_readable(self, key) -> None:
        kind, data = key.data
        sock = key.fileobj
        if kind == "listen":
            try:
                conn, addr = sock.accept()
            except OSError:
                return
            self._add_tcp_peer(conn, f"tcp:{addr[0]}:{addr[1]}")
            return
        if kind == "tcp":
            peer, conn = data
            try:
                chunk = sock.recv(65536)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                chunk = b""
            if not chunk:
                self._drop_peer(peer, sock)
                return
            self._feed(peer, chunk)
            return
        while True:  # UDP: drain every datagram waiting
            try:
                chunk, addr = sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return  # e.g. ICMP port unreachable on udpout before the GCS listens
            if kind == "udpout":
                peer = data
            else:
                peer = self._udp_peers.get((sock, addr))
                if peer is None:
                    peer = self._peer(
                        f"udp:{addr[0]}:{addr[1]}",
                        lambda d, s=sock, a=addr: self._udp_send(s, d, a),
                    )
                    self._udp_peers[(sock, addr)] = peer
                    self.peers.append(peer)
                    self.log(f"SITL: client {peer.name} connected")
            self._feed(peer, chunk)

    def _feed(self, peer: Peer, chunk: bytes) -> None:
        try:
            msgs = peer.mav.parse_buffer(chunk) or []
        except Exception:  # pymavlink raises on some malformed input even when robust
            self.rx_bad += 1
            return
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                self.rx_bad += 1
                continue
            if self.verifier is not None and not self._signed(peer, msg):
                continue
            if self.cfg.loss_pct > 0 and self.rng.random() * 100.0 < self.cfg.loss_pct:
                continue
            self.rx_messages += 1
            try:
                self.handle(peer, msg)
            except Exception as exc:  # a message we cannot make sense of must not stop us
                self.rx_bad += 1
                self.log(f"SITL: ignored {msg.get_type()}: {exc!r}")

    def _signed(self, peer: Peer, msg) -> bool:
        """Signing is on: whether ``msg`` is signed with the key (or may come unsigned); an
        ignored one is counted, and said once per client and kind."""
        assert self.verifier is not None
        verdict = self.verifier.check(msg.get_msgbuf())
        if verdict is Verdict.SIGNED or msg.get_msgId() in ACCEPTED_UNSIGNED:
            return True
        self.rx_ignored[verdict] += 1
        if verdict not in peer.unsigned_said:
            peer.unsigned_said.add(verdict)
            self.log(f"SITL: signing is on: ignoring {verdict.value} messages from {peer.name} "
                     f"(first: {msg.get_type()} from system {msg.get_srcSystem()})")
        return False

    # ------------------------------------------------------------------ protocol
    def _for_us(self, msg) -> bool:
        target = getattr(msg, "target_system", 0)
        return target in (0, self.params.int("MAV_SYSID"))

    def handle(self, peer: Peer, msg) -> None:
        kind = msg.get_type()
        if not peer.greeted:
            self._greet(peer)
        self._route(peer, msg)
        if kind == "HEARTBEAT":
            peer.sysid = msg.get_srcSystem()
            return
        handler = getattr(self, f"_on_{kind.lower()}", None)
        if handler is not None and self._for_us(msg):
            handler(peer, msg)

    def _route(self, peer: Peer, msg) -> None:
        """A broadcast (no target system, or 0) goes on, unchanged, to every other client
        that has sent something (a route learned), as ArduPilot forwards a companion's
        STATUSTEXT and NAMED_VALUE_FLOAT to the ground stations on its other links; through
        the same faults (loss, latency, silence) as the SITL's own messages."""
        if msg.get_msgId() in NOT_FORWARDED or getattr(msg, "target_system", 0) != 0:
            return
        data = bytes(msg.get_msgbuf())
        for other in list(self.peers):
            if other is not peer and other.greeted:
                self._relay(other, data)

    def _relay(self, peer: Peer, data: bytes) -> None:
        if self.silenced() or peer.closed:
            return
        self.forwarded += 1
        self._through_faults(peer, data)

    def _through_faults(self, peer: Peer, data: bytes) -> None:
        """The injected loss and latency, then the wire: what the board says and what it
        relays cross the same faulty link."""
        if self.cfg.loss_pct > 0 and self.rng.random() * 100.0 < self.cfg.loss_pct:
            return
        if self.cfg.latency_ms > 0:
            self._delayed_seq += 1
            due = self.clock() + self.cfg.latency_ms / 1000.0
            heapq.heappush(self._delayed, (due, self._delayed_seq, peer, data))
            return
        peer.write(data)

    def _on_statustext(self, peer: Peer, msg) -> None:
        """ArduPilot writes another system's STATUSTEXT to its onboard log (GCS_Common.cpp,
        handle_statustext): "GCS:" and the text from its GCS system id, else "SRC=sys/comp:";
        the SITL prints that line."""
        src, comp = msg.get_srcSystem(), msg.get_srcComponent()
        prefix = "GCS:" if src == self.params.int("MAV_GCS_SYSID") else f"SRC={src}/{comp}:"
        self.log(f"SITL: log: {prefix}{msg.text}")

    def _ack(self, peer: Peer, msg, command: int, result: CommandResult) -> None:
        self.send(
            peer,
            mavlink.MAVLink_command_ack_message(
                command, result.result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            ),
        )
        self._statustext(result)

    def _on_rc_channels_override(self, peer: Peer, msg) -> None:
        chans = [getattr(msg, f"chan{i}_raw", 0) for i in range(1, 19)]
        t = self.world.t
        if (
            self.vehicle.rc_override(msg.get_srcSystem(), msg.target_system, chans, t)
            and self.cfg.lockstep
        ):
            self.lockstep_advance()

    def _on_set_actuator_control_target(self, peer: Peer, msg) -> None:
        """PX4 Offboard setpoints (PX4 profile; ArduPilot ignores the message)."""
        t = self.world.t
        new = self.vehicle.offboard_setpoint(msg.group_mlx, list(msg.controls), msg.time_usec, t)
        self._failsafe_check()
        if new and self.cfg.lockstep:
            self.lockstep_advance()

    def _on_command_long(self, peer: Peer, msg) -> None:
        if msg.target_component not in (0, COMPID):
            return
        params = [
            msg.param1,
            msg.param2,
            msg.param3,
            msg.param4,
            msg.param5,
            msg.param6,
            msg.param7,
        ]
        self._command(peer, msg, msg.command, params)

    def _on_command_int(self, peer: Peer, msg) -> None:
        if msg.target_component not in (0, COMPID):
            return
        params = [msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z]
        self._command(peer, msg, msg.command, params)

    def _command(self, peer: Peer, msg, command: int, p: list[float]) -> None:
        m = mavlink
        t = self.world.t
        v = self.vehicle
        result = CommandResult(m.MAV_RESULT_UNSUPPORTED)
        after: list = []
        actuator_set = command == m.MAV_CMD_DO_SET_ACTUATOR and not math.isnan(p[0])
        if command != m.MAV_CMD_DO_SET_ACTUATOR:  # there NaN means "leave as it is"
            p = [0.0 if math.isnan(x) else x for x in p]  # elsewhere an unset param (MAVSDK)
        if command == m.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] == 1.0:
                result = v.arm(t, force=round(p[1]) == ARM_FORCE_MAGIC)
            elif p[0] == 0.0:
                result = v.disarm()
            else:
                result = CommandResult(m.MAV_RESULT_DENIED)
        elif command == m.MAV_CMD_DO_SET_MODE:
            result = v.do_set_mode(p)
        elif command == m.MAV_CMD_GET_HOME_POSITION:
            if v.position_ready(t):
                result, after = CommandResult(m.MAV_RESULT_ACCEPTED), [home_position(self.view())]
            else:
                result = CommandResult(m.MAV_RESULT_FAILED)
        elif command == m.MAV_CMD_REQUEST_MESSAGE:
            result, after = self._request_message(round(p[0]))
        elif command == m.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            result, after = CommandResult(m.MAV_RESULT_ACCEPTED), [autopilot_version()]
        elif command == m.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = peer.scheduler.set_message_interval(round(p[0]), p[1])
        elif command == m.MAV_CMD_GET_MESSAGE_INTERVAL:
            msg_id = round(p[0])
            result = CommandResult(m.MAV_RESULT_ACCEPTED)
            after = [m.MAVLink_message_interval_message(msg_id, peer.scheduler.interval_us(msg_id))]
        elif command == m.MAV_CMD_DO_SET_SERVO:
            result = v.do_set_servo(round(p[0]), round(p[1]))
        elif command == m.MAV_CMD_DO_SET_ACTUATOR:
            result = v.do_set_actuator(p)
        self._ack(peer, msg, command, result)
        for out in after:
            self.send(peer, out)
        # one control cycle sends one DO_SET_ACTUATOR (rudder and sail together): time
        # advances on it, once per cycle
        if actuator_set and result.ok and self.cfg.lockstep:
            self.lockstep_advance()

    def _request_message(self, msg_id: int) -> tuple[CommandResult, list]:
        m = mavlink
        if msg_id == m.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return CommandResult(m.MAV_RESULT_ACCEPTED), [autopilot_version()]
        if msg_id == m.MAVLINK_MSG_ID_HEARTBEAT:
            return CommandResult(m.MAV_RESULT_ACCEPTED), [self.vehicle.heartbeat()]
        if msg_id in STREAMED:
            out = self._build(msg_id, self.view())
            if out:
                return CommandResult(m.MAV_RESULT_ACCEPTED), out
            return CommandResult(m.MAV_RESULT_FAILED), []
        return CommandResult(m.MAV_RESULT_UNSUPPORTED), []

    def _on_set_mode(self, peer: Peer, msg) -> None:
        if not msg.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return
        result = self.vehicle.set_mode_message(msg.custom_mode)
        self._ack(peer, msg, mavlink.MAVLINK_MSG_ID_SET_MODE, result)

    def _on_setup_signing(self, peer: Peer, msg) -> None:
        """ArduPilot's: a new key (all zeros and timestamp 0: signing off), not while armed.
        With signing on, only a signed SETUP_SIGNING gets here."""
        if self.vehicle.armed:
            self._statustext(CommandResult(mavlink.MAV_RESULT_DENIED,
                                           "ERROR: Won't setup signing when armed",
                                           mavlink.MAV_SEVERITY_WARNING))
            return
        key = bytes(msg.secret_key)
        off = not any(key) and msg.initial_timestamp == 0
        self._set_signing(None if off else key)
        self.log(f"SITL: SETUP_SIGNING from system {msg.get_srcSystem()}: signing "
                 f"{'off' if off else 'on'}")

    def _on_request_data_stream(self, peer: Peer, msg) -> None:
        peer.scheduler.request_data_stream(
            msg.req_stream_id, msg.req_message_rate, bool(msg.start_stop)
        )

    def _on_timesync(self, peer: Peer, msg) -> None:
        if msg.tc1 == 0:
            self.send(peer, mavlink.MAVLink_timesync_message(int(self.world.t * 1e9) + 1, msg.ts1))

    # ---- parameters
    def _param_value(self, name: str) -> mavlink.MAVLink_param_value_message:
        return mavlink.MAVLink_param_value_message(
            name.encode(), self.params[name], self.params.type_of(name), len(self.params),
            self.params.index(name),
        )  # fmt: skip

    def _on_param_request_list(self, peer: Peer, msg) -> None:
        peer.param_queue = deque(range(len(self.params)))

    def _on_param_request_read(self, peer: Peer, msg) -> None:
        if msg.param_index >= 0:
            name = self.params.name_at(msg.param_index)
        else:
            name = self.params.resolve(_param_id(msg.param_id))
        if name is not None:
            self.send(peer, self._param_value(name))

    def _on_param_set(self, peer: Peer, msg) -> None:
        name = self.params.set(_param_id(msg.param_id), msg.param_value)
        if name is None:
            return
        if name in ("SIM_WIND_SPD", "SIM_WIND_DIR"):
            self.world.wind.speed = self.params["SIM_WIND_SPD"]
            self.world.wind.from_deg = self.params["SIM_WIND_DIR"]
        self.broadcast(self._param_value(name))

    def _send_param_batches(self) -> None:
        for peer in list(self.peers):
            for _ in range(min(PARAMS_PER_POLL, len(peer.param_queue))):
                name = self.params.name_at(peer.param_queue.popleft())
                if name is not None:
                    self.send(peer, self._param_value(name))

    # ---- missions: items kept as MISSION_ITEM_INT fields (frame, command, current,
    # autocontinue, param1-4, x, y, z). ArduPilot keeps home as item 0 of the mission: an
    # empty one has count 1, and item 0 is always reported as home (AP_Mission reads it from
    # the AHRS), whatever an upload put there. PX4 has no home item: empty is count 0.
    def _mission(self, mission_type: int) -> list:
        items = self._missions.get(mission_type, [])
        if mission_type != mavlink.MAV_MISSION_TYPE_MISSION or not self.vehicle.keeps_home_item:
            return items
        h = self.cfg.home
        home = (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_CMD_NAV_WAYPOINT, 0, 1, 0.0, 0.0, 0.0, 0.0,
                deg_to_e7(h.lat_deg), deg_to_e7(h.lon_deg), h.alt_m)
        return [home, *items[1:]]

    def _on_mission_request_list(self, peer: Peer, msg) -> None:
        mtype = getattr(msg, "mission_type", 0)
        count = len(self._mission(mtype))
        self.send(
            peer,
            mavlink.MAVLink_mission_count_message(
                msg.get_srcSystem(), msg.get_srcComponent(), count, mtype
            ),
        )

    def _send_item(self, peer: Peer, msg, integer: bool) -> None:
        mtype = getattr(msg, "mission_type", 0)
        items = self._mission(mtype)
        if not 0 <= msg.seq < len(items):
            self.send(
                peer,
                mavlink.MAVLink_mission_ack_message(
                    msg.get_srcSystem(),
                    msg.get_srcComponent(),
                    mavlink.MAV_MISSION_INVALID_SEQUENCE,
                    mtype,
                ),
            )
            return
        frame, command, current, auto, p1, p2, p3, p4, x, y, z = items[msg.seq]
        src = (msg.get_srcSystem(), msg.get_srcComponent(), msg.seq, frame, command, current,
               auto, p1, p2, p3, p4)
        if integer:
            out = mavlink.MAVLink_mission_item_int_message(*src, x, y, z, mtype)
        else:
            scale = 1e-7 if frame in GLOBAL_FRAMES else 1.0
            out = mavlink.MAVLink_mission_item_message(*src, x * scale, y * scale, z, mtype)
        self.send(peer, out)

    def _on_mission_request_int(self, peer: Peer, msg) -> None:
        self._send_item(peer, msg, integer=True)

    def _on_mission_request(self, peer: Peer, msg) -> None:
        self._send_item(peer, msg, integer=False)

    def _mission_ack(self, peer: Peer, msg, result: int, mtype: int) -> None:
        self.send(
            peer,
            mavlink.MAVLink_mission_ack_message(
                msg.get_srcSystem(), msg.get_srcComponent(), result, mtype
            ),
        )

    def _on_mission_clear_all(self, peer: Peer, msg) -> None:
        mtype = getattr(msg, "mission_type", 0)
        self._missions.pop(mtype, None)
        self._mission_ack(peer, msg, mavlink.MAV_MISSION_ACCEPTED, mtype)

    def _on_mission_count(self, peer: Peer, msg) -> None:
        mtype = getattr(msg, "mission_type", 0)
        if msg.count == 0:
            self._missions.pop(mtype, None)
            self._mission_ack(peer, msg, mavlink.MAV_MISSION_ACCEPTED, mtype)
            return
        peer.upload = (mtype, msg.count, [])
        self.send(
            peer,
            mavlink.MAVLink_mission_request_int_message(
                msg.get_srcSystem(), msg.get_srcComponent(), 0, mtype
            ),
        )

    def _on_mission_item_int(self, peer: Peer, msg) -> None:
        self._receive_item(peer, msg, (msg.x, msg.y))

    def _on_mission_item(self, peer: Peer, msg) -> None:
        if msg.frame in GLOBAL_FRAMES:  # degrees as floats: as MISSION_ITEM_INT's degE7
            self._receive_item(peer, msg, (deg_to_e7(msg.x), deg_to_e7(msg.y)))
        else:
            self._receive_item(peer, msg, (round(msg.x), round(msg.y)))

    def _receive_item(self, peer: Peer, msg, xy: tuple[int, int]) -> None:
        if peer.upload is None:
            return
        mtype, count, items = peer.upload
        if msg.seq != len(items):
            return
        items.append((msg.frame, msg.command, msg.current, msg.autocontinue, msg.param1,
                      msg.param2, msg.param3, msg.param4, *xy, msg.z))
        if len(items) < count:
            req = mavlink.MAVLink_mission_request_int_message(
                msg.get_srcSystem(), msg.get_srcComponent(), len(items), mtype
            )
            self.send(peer, req)
            return
        self._missions[mtype] = items
        peer.upload = None
        self._mission_ack(peer, msg, mavlink.MAV_MISSION_ACCEPTED, mtype)

    # ------------------------------------------------------------------ the loop
    def stop(self) -> None:
        self._stop = True

    def poll(self, timeout: float) -> None:
        """Serve the sockets for up to ``timeout`` seconds of wall time."""
        for key, _ in self.sel.select(max(timeout, 0.0)):
            self._on_readable(key)

    def run(self) -> int:
        """Serve until :meth:`stop` or the configured duration; returns the exit status."""
        cfg = self.cfg
        dt = self.world.dt
        wall0 = self.clock()
        sim0 = self.world.t
        self._next_heartbeat = 0.0
        next_hb_wall = next_parent_check = wall0
        try:
            while not self._stop:
                now = self.clock()
                if self._tcp_clients:
                    self._connect_out(now)
                if cfg.parent_pid is not None and now >= next_parent_check:
                    next_parent_check = now + 1.0
                    if os.getppid() != cfg.parent_pid:  # orphaned: nobody will stop it
                        self.log(f"SITL: the process that started it ({cfg.parent_pid}) is "
                                 "gone: stopping")
                        break
                if cfg.lockstep:
                    if now >= next_hb_wall:
                        self._heartbeat()
                        next_hb_wall = now + 1.0
                    timeout = min(next_hb_wall - now, 0.05)
                else:
                    target = sim0 + (now - wall0) * cfg.speedup
                    if target - self.world.t > MAX_LAG_S * cfg.speedup:
                        sim0, wall0 = self.world.t, now  # too slow: drop time, do not burst
                        target = self.world.t + dt
                    while self.world.t + 0.5 * dt <= target:
                        if self.world.t + 1e-9 >= self._next_heartbeat:
                            self._heartbeat()
                            self._next_heartbeat += 1.0
                        self.step()
                    next_step_wall = wall0 + (self.world.t + dt - sim0) / cfg.speedup
                    timeout = next_step_wall - self.clock()
                self._send_param_batches()
                if self._delayed:
                    self._flush_delayed(self.clock())
                    timeout = (
                        min(timeout, self._delayed[0][0] - self.clock())
                        if self._delayed
                        else timeout
                    )
                if any(p.param_queue for p in self.peers):
                    timeout = 0.0
                if cfg.duration is not None and self.world.t >= cfg.duration - 1e-9:
                    break
                self.poll(timeout)
        finally:
            signing = ""
            if self.verifier is not None or any(self.rx_ignored.values()):
                signing = (f", {self.rx_ignored[Verdict.UNSIGNED]} unsigned and "
                           f"{self.rx_ignored[Verdict.BAD]} badly signed ignored")
            self.log(
                f"SITL: stopped at t={self.world.t:.2f} s; received {self.rx_messages} messages, "
                f"{self.rx_bad} corrupt frames ignored{signing}; sent {self.tx_messages}"
                + (f", forwarded {self.forwarded}" if self.forwarded else "")
            )
        return 0


def _param_id(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return raw.split("\x00", 1)[0].strip()
