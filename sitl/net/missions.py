"""The mission protocol: MISSION_COUNT / MISSION_REQUEST_INT / MISSION_ITEM_INT (or the older
MISSION_ITEM) / MISSION_ACK, both ways, for the mission, fence and rally types. Uploads are
stored whole (:class:`MissionItem`: frame, command, params, position; not flown); clear-all and
a count of 0 empty one.

As ArduPilot's, a board that keeps home as item 0 (``Vehicle.keeps_home_item``) reports an empty
mission as count 1, and item 0 always as the home (AP_Mission reads it from the AHRS), whatever
an upload put there. PX4 has no home item: empty is count 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.mission.plan_files import GLOBAL_FRAMES  # a mission item's x, y in degrees
from sitl.net.host import Handlers, Host
from sitl.net.links import Message, Peer
from sitl.vehicle.messages import deg_to_e7
from sitl.vehicle.world import Home

__all__ = ["GLOBAL_FRAMES", "MissionItem", "MissionProtocol", "Upload"]

m = mavlink


@dataclass(frozen=True)
class MissionItem:
    """One stored item, as MISSION_ITEM_INT carries it (x, y in degE7 in a global frame)."""

    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float

    @classmethod
    def home(cls, home: Home) -> MissionItem:
        return cls(m.MAV_FRAME_GLOBAL, m.MAV_CMD_NAV_WAYPOINT, 0, 1, 0.0, 0.0, 0.0, 0.0,
                   deg_to_e7(home.lat_deg), deg_to_e7(home.lon_deg), home.alt_m)

    @classmethod
    def received(cls, msg: Message, x: int, y: int) -> MissionItem:
        return cls(msg.frame, msg.command, msg.current, msg.autocontinue, msg.param1,
                   msg.param2, msg.param3, msg.param4, x, y, msg.z)

    def _head(self) -> tuple[int, int, int, int, float, float, float, float]:
        return (self.frame, self.command, self.current, self.autocontinue, self.param1,
                self.param2, self.param3, self.param4)

    def item_int(self, target: tuple[int, int], seq: int, mtype: int) -> Message:
        return m.MAVLink_mission_item_int_message(*target, seq, *self._head(), self.x, self.y,
                                                  self.z, mtype)

    def item_float(self, target: tuple[int, int], seq: int, mtype: int) -> Message:
        """MISSION_ITEM: degrees as floats in a global frame."""
        scale = 1e-7 if self.frame in GLOBAL_FRAMES else 1.0
        return m.MAVLink_mission_item_message(*target, seq, *self._head(), self.x * scale,
                                              self.y * scale, self.z, mtype)


@dataclass
class Upload:
    """A mission being uploaded by one client: its type, the count announced, what came."""

    mission_type: int
    count: int
    items: list[MissionItem] = field(default_factory=list)


def _mission_type(msg: Message) -> int:
    return getattr(msg, "mission_type", 0)  # MAVLink 1 senders have no mission_type


def _sender(msg: Message) -> tuple[int, int]:
    return msg.get_srcSystem(), msg.get_srcComponent()


class MissionProtocol:
    """The missions of the server ``host``'s board, stored by mission type."""

    def __init__(self, host: Host, home: Home) -> None:
        self.host = host
        self.home = home
        self._missions: dict[int, list[MissionItem]] = {}
        self._uploads: dict[Peer, Upload] = {}  # the client -> what it is uploading

    def handlers(self) -> Handlers:
        return {
            m.MAVLINK_MSG_ID_MISSION_REQUEST_LIST: self._on_request_list,
            m.MAVLINK_MSG_ID_MISSION_REQUEST_INT: lambda p, msg: self._send_item(p, msg, True),
            m.MAVLINK_MSG_ID_MISSION_REQUEST: lambda p, msg: self._send_item(p, msg, False),
            m.MAVLINK_MSG_ID_MISSION_CLEAR_ALL: self._on_clear_all,
            m.MAVLINK_MSG_ID_MISSION_COUNT: self._on_count,
            m.MAVLINK_MSG_ID_MISSION_ITEM_INT: lambda p, msg: self._receive(p, msg, msg.x, msg.y),
            m.MAVLINK_MSG_ID_MISSION_ITEM: self._on_item,
        }

    def mission(self, mission_type: int) -> list[MissionItem]:
        """The items a download gets: ArduPilot's item 0 is always the home."""
        items = self._missions.get(mission_type, [])
        if mission_type != m.MAV_MISSION_TYPE_MISSION or not self.host.vehicle.keeps_home_item:
            return items
        return [MissionItem.home(self.home), *items[1:]]

    def _ack(self, peer: Peer, msg: Message, result: int, mtype: int) -> None:
        self.host.send(peer, m.MAVLink_mission_ack_message(*_sender(msg), result, mtype))

    # ---- download
    def _on_request_list(self, peer: Peer, msg: Message) -> None:
        mtype = _mission_type(msg)
        count = len(self.mission(mtype))
        self.host.send(peer, m.MAVLink_mission_count_message(*_sender(msg), count, mtype))

    def _send_item(self, peer: Peer, msg: Message, integer: bool) -> None:
        mtype = _mission_type(msg)
        items = self.mission(mtype)
        if not 0 <= msg.seq < len(items):
            self._ack(peer, msg, m.MAV_MISSION_INVALID_SEQUENCE, mtype)
            return
        item = items[msg.seq]
        send = item.item_int if integer else item.item_float
        self.host.send(peer, send(_sender(msg), msg.seq, mtype))

    # ---- upload
    def _on_clear_all(self, peer: Peer, msg: Message) -> None:
        mtype = _mission_type(msg)
        self._missions.pop(mtype, None)
        self._ack(peer, msg, m.MAV_MISSION_ACCEPTED, mtype)

    def _on_count(self, peer: Peer, msg: Message) -> None:
        mtype = _mission_type(msg)
        if msg.count == 0:
            self._missions.pop(mtype, None)
            self._ack(peer, msg, m.MAV_MISSION_ACCEPTED, mtype)
            return
        self._uploads[peer] = Upload(mtype, msg.count)
        self.host.send(peer, m.MAVLink_mission_request_int_message(*_sender(msg), 0, mtype))

    def _on_item(self, peer: Peer, msg: Message) -> None:
        if msg.frame in GLOBAL_FRAMES:  # degrees as floats: as MISSION_ITEM_INT's degE7
            self._receive(peer, msg, deg_to_e7(msg.x), deg_to_e7(msg.y))
        else:
            self._receive(peer, msg, round(msg.x), round(msg.y))

    def _receive(self, peer: Peer, msg: Message, x: int, y: int) -> None:
        upload = self._uploads.get(peer)
        if upload is None or msg.seq != len(upload.items):
            return
        upload.items.append(MissionItem.received(msg, x, y))
        if len(upload.items) < upload.count:
            self.host.send(peer, m.MAVLink_mission_request_int_message(
                *_sender(msg), len(upload.items), upload.mission_type))
            return
        self._missions[upload.mission_type] = upload.items
        del self._uploads[peer]
        self._ack(peer, msg, m.MAV_MISSION_ACCEPTED, upload.mission_type)
