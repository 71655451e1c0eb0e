"""The telemetry each client gets: what falls due on its schedule after a physics step (encoded
together, sent back to back, as a board's scheduler tick writes its messages in microseconds),
through the corruptions in force (:mod:`sitl.net.corruption`); REQUEST_DATA_STREAM; and, in
lockstep, one of every streamed message to a new client at once, so that an event-driven
client has something to answer before time starts moving."""

from __future__ import annotations

from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.net.corruption import Corruption, corrupt
from sitl.net.host import Handlers
from sitl.net.links import Message, Peer
from sitl.vehicle.board import Vehicle
from sitl.vehicle.messages import BoatView, build_message
from sitl.vehicle.streams import STREAMED

__all__ = ["Telemetry"]


class Telemetry:
    """Builds the telemetry of ``vehicle`` and hands each client's burst to ``send_all``."""

    def __init__(self, vehicle: Vehicle, corruptions: tuple[Corruption, ...], lockstep: bool,
                 send_all: Callable[[Peer, list[Message]], None],
                 comm_errors: Callable[[], int]) -> None:
        self.vehicle = vehicle
        self.corruptions = corruptions
        self.lockstep = lockstep
        self.send_all = send_all
        self.comm_errors = comm_errors  # corrupt frames received, for SYS_STATUS.errors_comm

    def handlers(self) -> Handlers:
        return {mavlink.MAVLINK_MSG_ID_REQUEST_DATA_STREAM: self._on_request_data_stream}

    def build(self, msg_id: int, view: BoatView) -> list[Message]:
        """The telemetry message(s) of ``msg_id`` now, through the corruptions in force."""
        msgs = build_message(msg_id, self.vehicle, view, self.comm_errors())
        return corrupt(self.corruptions, view.t, msg_id, msgs) if self.corruptions else msgs

    def emit_due(self, t: float, peers: list[Peer], view: Callable[[], BoatView]) -> None:
        """Each client's messages due at sim time ``t``, each built once for all."""
        cache: dict[int, list[Message]] = {}
        now: BoatView | None = None
        for peer in list(peers):
            burst: list[Message] = []
            for msg_id in peer.scheduler.due(t):
                if msg_id not in cache:
                    now = now or view()
                    cache[msg_id] = self.build(msg_id, now)
                burst.extend(cache[msg_id])
            self.send_all(peer, burst)

    def greet(self, peer: Peer, view: Callable[[], BoatView]) -> None:
        """A client's first message: in lockstep, one of every streamed message at once."""
        peer.greeted = True
        if not self.lockstep:
            return
        now = view()
        for msg_id in STREAMED:
            for msg in self.build(msg_id, now):
                self.send_all(peer, [msg])

    def _on_request_data_stream(self, peer: Peer, msg: Message) -> None:
        peer.scheduler.request_data_stream(
            msg.req_stream_id, msg.req_message_rate, bool(msg.start_stop))
