"""The SITL boat served over MAVLink: :class:`SitlServer` puts together the board
(:mod:`sitl.vehicle`), its world, the links (:mod:`sitl.net.links`) with their faults
(:mod:`sitl.net.faults`), the routing between clients (:mod:`sitl.net.routing`), the protocols
(:mod:`sitl.net.commands`, :mod:`sitl.net.parameters`, :mod:`sitl.net.missions`), the telemetry
(:mod:`sitl.net.telemetry`) and the time loop (:mod:`sitl.net.timeloop`), and receives: every
message is checked (signing, loss), routed, then dispatched by its message id through one
table (:attr:`SitlServer.handlers`).

Signing (``signing_key``): as ArduPilot with a key, every frame sent is signed and every
message received unsigned or badly signed is ignored (counted, and said once per client),
except RADIO_STATUS and RADIO; one set of stream timestamps serves all links. Without a key, a
SETUP_SIGNING sets one (refused while armed), as ArduPilot's does until it reboots.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.core.frames import Current
from companion.core.geo import DEFAULT_ORIGIN
from companion.link.signing import ACCEPTED_UNSIGNED, Verdict, Verifier
from companion.sim.models import BoatModel, PaperSailboat
from sitl.net.commands import CommandProtocol
from sitl.net.corruption import Corruption
from sitl.net.faults import Faults
from sitl.net.fence import FenceGuard
from sitl.net.host import Handlers
from sitl.net.links import Links, LinkSpec, Message, Peer, parse_link
from sitl.net.missions import MissionProtocol
from sitl.net.parameters import ParamProtocol
from sitl.net.routing import Router
from sitl.net.telemetry import Telemetry
from sitl.net.timeloop import TimeLoop
from sitl.vehicle.ardupilot import ArduPilotBoard
from sitl.vehicle.board import Vehicle
from sitl.vehicle.messages import BoatView
from sitl.vehicle.params import ParamTable
from sitl.vehicle.profile import Profile
from sitl.vehicle.px4 import Px4Board
from sitl.vehicle.world import X1_BEARING_DEG, Home, WindModel, World

__all__ = ["BOARDS", "LinkSpec", "SitlConfig", "SitlServer", "parse_link"]

UNIX_EPOCH_OFFSET = time.time()
BOARDS: dict[Profile, type[Vehicle]] = {Profile.ARDUPILOT: ArduPilotBoard, Profile.PX4: Px4Board}


def _default_links() -> list[LinkSpec]:
    return [parse_link("udpout:127.0.0.1:14550"), parse_link("tcpin:127.0.0.1:5760")]


def _default_home() -> Home:
    return Home(DEFAULT_ORIGIN.latitude_deg, DEFAULT_ORIGIN.longitude_deg, 0.0, 0.0)


@dataclass
class SitlConfig:
    """Everything ``slalom sitl`` can be told."""

    links: list[LinkSpec] = field(default_factory=_default_links)
    home: Home = field(default_factory=_default_home)
    wind_speed: float = 2.0  # [m/s]
    wind_from_deg: float = 0.0  # compass FROM
    current_speed: float = 0.0  # [m/s] water that moves (a river, a tide): SIM_TIDE_SPEED
    current_toward_deg: float = 0.0  # compass, the direction it sets TOWARD (SIM_TIDE_DIR: FROM)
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


def _world(config: SitlConfig, params: ParamTable) -> World:
    shift_t, shift_from = config.wind_shift if config.wind_shift else (None, 0.0)
    gust_a, gust_p = config.gusts if config.gusts else (0.0, 0.0)
    wind = WindModel(
        params["SIM_WIND_SPD"], params["SIM_WIND_DIR"], shift_t, shift_from,
        gust_a, gust_p, config.seed,
    )  # fmt: skip
    current = Current.from_ardupilot(params["SIM_TIDE_SPEED"], params["SIM_TIDE_DIR"],
                                     X1_BEARING_DEG)
    return World(
        config.model, config.home, wind, 1.0 / config.physics_hz, config.start_speed,
        config.gps_dropout, current,
    )  # fmt: skip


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
        self.log: Callable[[str], None] = log or (lambda text: print(text, flush=True))
        self.params = ParamTable(
            {"SIM_WIND_SPD": config.wind_speed, "SIM_WIND_DIR": config.wind_from_deg,
             "SIM_TIDE_SPEED": config.current_speed,
             "SIM_TIDE_DIR": (config.current_toward_deg + 180.0) % 360.0},
            config.profile,
        )
        for name, value in config.params.items():
            if self.params.set(name, value) is None:
                raise KeyError(name)
        self.vehicle: Vehicle = BOARDS[config.profile](self.params, config.ekf_settle_s)
        self.world = _world(config, self.params)
        self.lockstep = config.lockstep
        self.bound: list[LinkSpec] = []
        self.rx_bad = 0  # corrupt or garbage frames received
        self.rx_messages = 0
        self.tx_messages = 0
        self.verifier: Verifier | None = None
        self.rx_ignored = dict.fromkeys((Verdict.UNSIGNED, Verdict.BAD), 0)
        self.links = Links(self._feed, self.log)
        self.faults = Faults(config.loss_pct, config.latency_ms, config.silence_after,
                             config.seed, clock)
        self.router = Router(self.faults, self.params, self.silenced, self.log)
        self.telemetry_out = Telemetry(self.vehicle, config.corrupt, config.lockstep,
                                       self.send_all, lambda: self.rx_bad)
        self.param_protocol = ParamProtocol(self)
        self.missions = MissionProtocol(self, config.home)
        self.commands = CommandProtocol(self)
        self.fence = FenceGuard(self) if FenceGuard.applies(self) else None
        if self.fence is not None:
            self.commands.commands |= self.fence.commands()
        self.loop = TimeLoop(self)
        self.handlers: Handlers = self._dispatch_table()
        self._set_signing(config.signing_key)

    def _dispatch_table(self) -> Handlers:
        """MAVLink message id -> handler, for every message the board answers or obeys."""
        own: Handlers = {
            mavlink.MAVLINK_MSG_ID_SETUP_SIGNING: self._on_setup_signing,
            mavlink.MAVLINK_MSG_ID_RC_CHANNELS_OVERRIDE: self._on_rc_channels_override,
            mavlink.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET:
                self._on_set_actuator_control_target,
        }
        tables = (own, self.commands.handlers(), self.param_protocol.handlers(),
                  self.missions.handlers(), self.telemetry_out.handlers(),
                  self.router.handlers(), self.loop.handlers())
        merged: Handlers = {}
        for table in tables:
            assert not merged.keys() & table.keys(), "one handler per message"
            merged |= table
        return merged

    # ------------------------------------------------------------------ the public surface
    @property
    def peers(self) -> list[Peer]:
        return self.links.peers

    @property
    def forwarded(self) -> int:
        """Client messages forwarded to other clients."""
        return self.router.forwarded

    def open(self) -> list[LinkSpec]:
        if self.verifier is not None:
            self.log("SITL: MAVLink 2 signing on: everything sent is signed, unsigned or "
                     "badly signed messages are ignored")
        for c in self.cfg.corrupt:
            self.log(f"SITL: telemetry corrupted ({c.kind}) from t={c.start:g} s for "
                     f"{c.duration:g} s")
        for spec in self.cfg.links:
            self.bound.append(self.links.open(spec))
        return self.bound

    def close(self) -> None:
        self.links.close()

    def stop(self) -> None:
        self.loop.stop()

    def poll(self, timeout: float) -> None:
        """Serve the sockets for up to ``timeout`` seconds of wall time."""
        self.links.poll(timeout)

    def run(self) -> int:
        """Serve until :meth:`stop` or the configured duration; returns the exit status."""
        return self.loop.run()

    def step(self) -> None:
        self.loop.step()

    def advance_to(self, t_target: float, max_steps: int | None = None) -> int:
        return self.loop.advance_to(t_target, max_steps)

    def lockstep_advance(self) -> None:
        self.loop.lockstep_advance()

    # ------------------------------------------------------------------ sending
    def silenced(self) -> bool:
        return self.cfg.silence_after is not None and self.world.t >= self.cfg.silence_after

    def send(self, peer: Peer, msg: Message) -> None:
        """Encode for this peer and push through the fault layer (loss, latency, silence)."""
        self.send_all(peer, [msg])

    def send_all(self, peer: Peer, msgs: list[Message]) -> None:
        """As :meth:`send`, every message encoded before the first goes out: what falls due
        in one step leaves back to back, as a board's scheduler tick writes its messages in
        microseconds (not one Python encode apart)."""
        if self.silenced() or peer.closed or not msgs:
            return
        frames = [peer.encode(msg) for msg in msgs]
        self.tx_messages += len(frames)
        for data in frames:
            self.faults.deliver(peer, data)

    def broadcast(self, msg: Message) -> None:
        for peer in list(self.links.peers):
            self.send(peer, msg)

    def statustext(self, text: str | None, severity: int) -> None:
        if text:
            self.broadcast(mavlink.MAVLink_statustext_message(severity, text.encode()[:50]))

    def heartbeat(self) -> None:
        self.broadcast(self.vehicle.heartbeat())

    def view(self) -> BoatView:
        return self.world.view(UNIX_EPOCH_OFFSET + self.world.t)

    def telemetry(self, msg_id: int, view: BoatView) -> list[Message]:
        return self.telemetry_out.build(msg_id, view)

    def board_tick(self) -> None:
        """What the board does as time passes (the fence, PX4's offboard-loss failsafe), said."""
        if self.fence is not None:
            self.fence.tick()
        note = self.vehicle.tick(self.world.t)
        if note is not None:
            self.log(f"SITL: {note.log}")
            self.statustext(note.text, note.severity)

    # ------------------------------------------------------------------ receiving
    def _set_signing(self, key: bytes | None) -> None:
        """Signing on with ``key`` (every client, at once), or off with None."""
        self.verifier = Verifier(key) if key else None
        self.links.set_signing(key)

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
            if self.faults.lost():
                continue
            self.rx_messages += 1
            try:
                self.handle(peer, msg)
            except Exception as exc:  # a message we cannot make sense of must not stop us
                self.rx_bad += 1
                self.log(f"SITL: ignored {msg.get_type()}: {exc!r}")

    def _signed(self, peer: Peer, msg: Message) -> bool:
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

    def _for_us(self, msg: Message) -> bool:
        target = getattr(msg, "target_system", 0)
        return target in (0, self.params.int("MAV_SYSID"))

    def handle(self, peer: Peer, msg: Message) -> None:
        """One message received: greet a new client, route, then the message's handler."""
        if not peer.greeted:
            self.telemetry_out.greet(peer, self.view)
        self.router.route(peer, msg, self.links.peers)
        msg_id = msg.get_msgId()
        if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            peer.sysid = msg.get_srcSystem()
            return
        handler = self.handlers.get(msg_id)
        if handler is not None and self._for_us(msg):
            handler(peer, msg)

    # ------------------------------------------------------------------ the board's inputs
    def _on_setup_signing(self, _peer: Peer, msg: Message) -> None:
        """ArduPilot's: a new key (all zeros and timestamp 0: signing off), not while armed.
        With signing on, only a signed SETUP_SIGNING gets here."""
        if self.vehicle.armed:
            self.statustext("ERROR: Won't setup signing when armed", mavlink.MAV_SEVERITY_WARNING)
            return
        key = bytes(msg.secret_key)
        off = not any(key) and msg.initial_timestamp == 0
        self._set_signing(None if off else key)
        self.log(f"SITL: SETUP_SIGNING from system {msg.get_srcSystem()}: signing "
                 f"{'off' if off else 'on'}")

    def _on_rc_channels_override(self, _peer: Peer, msg: Message) -> None:
        chans = [getattr(msg, f"chan{i}_raw", 0) for i in range(1, 19)]
        obeyed = self.vehicle.rc_override(msg.get_srcSystem(), msg.target_system, chans,
                                          self.world.t)
        if obeyed and self.lockstep:
            self.lockstep_advance()

    def _on_set_actuator_control_target(self, _peer: Peer, msg: Message) -> None:
        """PX4 Offboard setpoints (the PX4 board; ArduPilot's ignores the message)."""
        new = self.vehicle.offboard_setpoint(msg.group_mlx, list(msg.controls), msg.time_usec,
                                             self.world.t)
        self.board_tick()
        if new and self.lockstep:
            self.lockstep_advance()
