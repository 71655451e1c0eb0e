"""What the SITL's protocol handlers may reach of the server (:class:`Host`), and the shape of a
handler: each protocol module (commands, parameters, missions, routing) gives a dispatch table
from MAVLink message id to a :data:`Handler`, and the server looks a message up there."""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

from sitl.net.links import Message, Peer
from sitl.vehicle.board import Vehicle
from sitl.vehicle.messages import BoatView
from sitl.vehicle.params import ParamTable
from sitl.vehicle.world import World

__all__ = ["Handler", "Handlers", "Host"]

Handler = Callable[[Peer, Message], None]
Handlers = dict[int, Handler]  # MAVLink message id -> its handler


class Host(Protocol):
    """The server, as its protocols see it."""

    vehicle: Vehicle
    params: ParamTable
    world: World
    lockstep: bool

    def send(self, peer: Peer, msg: Message) -> None:
        """Encode for this client and send, through the link faults."""

    def broadcast(self, msg: Message) -> None:
        """Send to every client."""

    def statustext(self, text: str | None, severity: int) -> None:
        """A STATUSTEXT to every client (nothing when ``text`` is None)."""

    def view(self) -> BoatView:
        """What the sensors say now."""

    def telemetry(self, msg_id: int, view: BoatView) -> list[Message]:
        """The telemetry message(s) of ``msg_id``, through the corruptions in force."""

    def lockstep_advance(self) -> None:
        """Lockstep: one period of simulated time for one control message served."""

    def log(self, text: str) -> None:
        """A line on the SITL's output."""
