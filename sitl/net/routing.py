"""Routing between the SITL's clients, as ArduPilot's ``MAVLink_routing.cpp`` does it: a message
a client sends with no target system (or target 0), a companion's STATUSTEXT and
NAMED_VALUE_FLOAT among them, goes on unchanged (its ids, sequence and signature) to every other
client that has sent something (ArduPilot forwards a broadcast on each link it has learned a
route on), through the same faults as the SITL's own messages. And a STATUSTEXT from another
system is written to the log, as ArduPilot writes it to its onboard log."""

from __future__ import annotations

from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.net.faults import Faults
from sitl.net.host import Handlers
from sitl.net.links import Message, Peer
from sitl.vehicle.params import ParamTable

__all__ = ["NOT_FORWARDED", "Router"]

# Not forwarded as broadcasts, as ArduPilot: HEARTBEAT (forwarded by a rule of its own there,
# not here), TIMESYNC (the SITL answers it), RADIO, RADIO_STATUS and ADSB_VEHICLE
NOT_FORWARDED = frozenset({mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_RADIO,
                           mavlink.MAVLINK_MSG_ID_RADIO_STATUS, mavlink.MAVLINK_MSG_ID_ADSB_VEHICLE,
                           mavlink.MAVLINK_MSG_ID_TIMESYNC})


class Router:
    """Forwards the broadcasts of one client to the others; counts them (:attr:`forwarded`)."""

    def __init__(self, faults: Faults, params: ParamTable, silenced: Callable[[], bool],
                 log: Callable[[str], None]) -> None:
        self.faults = faults
        self.params = params
        self.silenced = silenced
        self.log = log
        self.forwarded = 0  # client messages forwarded to other clients

    def handlers(self) -> Handlers:
        return {mavlink.MAVLINK_MSG_ID_STATUSTEXT: self._on_statustext}

    def route(self, peer: Peer, msg: Message, peers: list[Peer]) -> None:
        """A broadcast from ``peer`` to every other client that has spoken."""
        if msg.get_msgId() in NOT_FORWARDED or getattr(msg, "target_system", 0) != 0:
            return
        data = bytes(msg.get_msgbuf())
        for other in list(peers):
            if other is not peer and other.greeted:
                self._relay(other, data)

    def _relay(self, peer: Peer, data: bytes) -> None:
        if self.silenced() or peer.closed:
            return
        self.forwarded += 1
        self.faults.deliver(peer, data)

    def _on_statustext(self, _peer: Peer, msg: Message) -> None:
        """ArduPilot writes another system's STATUSTEXT to its onboard log (GCS_Common.cpp,
        handle_statustext): "GCS:" and the text from its GCS system id, else "SRC=sys/comp:";
        the SITL prints that line."""
        src, comp = msg.get_srcSystem(), msg.get_srcComponent()
        prefix = "GCS:" if src == self.params.int("MAV_GCS_SYSID") else f"SRC={src}/{comp}:"
        self.log(f"SITL: log: {prefix}{msg.text}")
