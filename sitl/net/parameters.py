"""The parameter protocol: PARAM_REQUEST_LIST (the list sent a batch per loop turn, so a
download never stalls the time loop), PARAM_REQUEST_READ by name or index, PARAM_SET (the new
value to every client, as ArduPilot; ``SIM_WIND_*`` change the wind)."""

from __future__ import annotations

from collections import deque

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.net.host import Handlers, Host
from sitl.net.links import Message, Peer

__all__ = ["PARAMS_PER_POLL", "ParamProtocol", "param_id"]

PARAMS_PER_POLL = 40  # PARAM_VALUEs sent per loop turn while a list is being downloaded


def param_id(raw: bytes | str) -> str:
    """A PARAM_*'s param_id field as a name (NUL-padded, at most 16 characters)."""
    text = raw.decode("ascii", "replace") if isinstance(raw, bytes) else raw
    return text.split("\x00", 1)[0].strip()


class ParamProtocol:
    """The parameters of the server ``host``'s board, over MAVLink."""

    def __init__(self, host: Host) -> None:
        self.host = host

    def handlers(self) -> Handlers:
        return {
            mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: self._on_request_list,
            mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ: self._on_request_read,
            mavlink.MAVLINK_MSG_ID_PARAM_SET: self._on_set,
        }

    def _value(self, name: str) -> Message:
        params = self.host.params
        return mavlink.MAVLink_param_value_message(
            name.encode(), params[name], params.type_of(name), len(params), params.index(name))

    def _on_request_list(self, peer: Peer, _msg: Message) -> None:
        peer.param_queue = deque(range(len(self.host.params)))

    def _on_request_read(self, peer: Peer, msg: Message) -> None:
        params = self.host.params
        if msg.param_index >= 0:
            name = params.name_at(msg.param_index)
        else:
            name = params.resolve(param_id(msg.param_id))
        if name is not None:
            self.host.send(peer, self._value(name))

    def _on_set(self, _peer: Peer, msg: Message) -> None:
        params = self.host.params
        name = params.set(param_id(msg.param_id), msg.param_value)
        if name is None:
            return
        if name in ("SIM_WIND_SPD", "SIM_WIND_DIR"):
            self.host.world.wind.speed = params["SIM_WIND_SPD"]
            self.host.world.wind.from_deg = params["SIM_WIND_DIR"]
        self.host.broadcast(self._value(name))

    def send_batches(self, peers: list[Peer]) -> None:
        """The next batch of each list being downloaded."""
        for peer in list(peers):
            for _ in range(min(PARAMS_PER_POLL, len(peer.param_queue))):
                name = self.host.params.name_at(peer.param_queue.popleft())
                if name is not None:
                    self.host.send(peer, self._value(name))
