"""MAVLink 2 framing done by the ArduPilot link itself, on its two hot paths, bytes only.

Out: RC_CHANNELS_OVERRIDE goes out every control cycle, and the HEARTBEAT every second after
one of them, so both are framed here rather than through pymavlink's generic encoder;
MAVLink 2 drops the extension channels 9-18 (zeros) of the override from the payload. In:
GLOBAL_POSITION_INT and ATTITUDE come at the control rate, the board's word on its position
(EKF_STATUS_REPORT, GPS_RAW_INT), its wind and its HEARTBEAT every second or so, and a UDP
datagram holding one unsigned MAVLink 2 frame of any of them (the usual case) is unpacked here
without pymavlink's message objects. Everything else is pymavlink's, made selective by
:func:`decode_only`.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Callable, Collection, Sequence
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

__all__ = ["FAST", "RC_IGNORE", "RC_RELEASE", "crc", "decode_only", "fast_fields",
           "heartbeat_frame", "rc_override_frame", "whole_frame_id"]

mavlink = mavutil.mavlink
RC_IGNORE, RC_RELEASE = 65535, 0  # RC_CHANNELS_OVERRIDE, channels 1-8
_RC_PAYLOAD = struct.Struct("<8HBB")  # chan1_raw..chan8_raw, target system, target component
_V2_HEADER = struct.Struct("<BBBBBBBHB")  # magic, len, incompat, compat, seq, sys, comp, id
_CRC = struct.Struct("<H")
_RC_ID = mavlink.MAVLINK_MSG_ID_RC_CHANNELS_OVERRIDE
_RC_CRC_EXTRA = bytes([mavlink.MAVLink_rc_channels_override_message.crc_extra])
# custom_mode, type, autopilot, base_mode, system_status, mavlink_version
_HEARTBEAT_PAYLOAD = struct.Struct("<IBBBBB")
_HEARTBEAT_ID = mavlink.MAVLINK_MSG_ID_HEARTBEAT
_HEARTBEAT_CRC_EXTRA = bytes([mavlink.MAVLink_heartbeat_message.crc_extra])
_V2_MAGIC = 0xFD
_MCRF4XX = getattr(mavlink, "mcrf4xx", None)  # pymavlink's C CRC (fastcrc), if installed
# id -> (payload struct in wire order, CRC extra byte, the fields the link reads)
FAST: dict[int, tuple[struct.Struct, bytes, tuple[int, ...]]] = {}
for _cls, _fields in (
        (mavlink.MAVLink_global_position_int_message,
         ("time_boot_ms", "lat", "lon", "vx", "vy", "hdg")),
        (mavlink.MAVLink_attitude_message, ("time_boot_ms", "yaw", "yawspeed")),
        (mavlink.MAVLink_heartbeat_message, ("autopilot", "custom_mode", "base_mode")),
        (mavlink.MAVLink_ekf_status_report_message,
         ("flags", "velocity_variance", "pos_horiz_variance", "compass_variance")),
        (mavlink.MAVLink_gps_raw_int_message, ("fix_type",)),
        (mavlink.MAVLink_wind_message, ("direction", "speed"))):
    if all(f in _cls.ordered_fieldnames for f in _fields):  # else pymavlink decodes them
        FAST[_cls.id] = (_cls.unpacker, bytes([_cls.crc_extra]),
                         tuple(_cls.ordered_fieldnames.index(f) for f in _fields))


def crc(buf: bytes | bytearray, extra: bytes) -> int:
    """MAVLink's CRC-16/MCRF4XX of ``buf`` then its CRC-extra byte."""
    if _MCRF4XX is not None:  # pymavlink's C implementation (fastcrc)
        return int(_MCRF4XX(extra, _MCRF4XX(buf, 0xFFFF)))
    acc = mavlink.x25crc(buf)
    acc.accumulate(extra)
    return int(acc.crc)


def rc_override_frame(values: Sequence[int], target: tuple[int, int], seq: int,
                      source: tuple[int, int]) -> bytearray:
    """The unsigned MAVLink 2 frame of RC_CHANNELS_OVERRIDE for channels 1-8 ``values``, to
    ``target`` (system, component), numbered ``seq``, from ``source`` (system, component);
    byte for byte pymavlink's. struct.error for a value out of range."""
    return _v2_frame(_RC_ID, _RC_CRC_EXTRA, _RC_PAYLOAD.pack(*values, *target), seq, source)


def heartbeat_frame(mav_type: int, autopilot: int, system_status: int, seq: int,
                    source: tuple[int, int]) -> bytearray:
    """The unsigned MAVLink 2 frame of a HEARTBEAT (custom mode and base mode 0), numbered
    ``seq``, from ``source`` (system, component); byte for byte pymavlink's."""
    payload = _HEARTBEAT_PAYLOAD.pack(0, mav_type, autopilot, 0, system_status, 3)
    return _v2_frame(_HEARTBEAT_ID, _HEARTBEAT_CRC_EXTRA, payload, seq, source)


def _v2_frame(msg_id: int, extra: bytes, payload: bytes, seq: int,
              source: tuple[int, int]) -> bytearray:
    payload = payload.rstrip(b"\0") or b"\0"  # MAVLink 2 sends no trailing zeros
    frame = bytearray(_V2_HEADER.pack(_V2_MAGIC, len(payload), 0, 0, seq, *source,
                                      msg_id & 0xFFFF, msg_id >> 16))
    frame += payload
    frame += _CRC.pack(crc(frame[1:], extra))
    return frame


def whole_frame_id(data: bytes) -> int | None:
    """The message id of a datagram that is exactly one unsigned MAVLink 2 frame, else None."""
    if len(data) < 12 or data[0] != _V2_MAGIC or data[1] != len(data) - 12 or data[2] != 0:
        return None
    return data[7] | data[8] << 8 | data[9] << 16


def fast_fields(data: bytes, msg_id: int) -> list[Any] | None:
    """The fields the link reads (:data:`FAST`) of a whole frame of ``msg_id``, or None when
    its CRC does not hold (a corrupt frame)."""
    unpacker, extra, picks = FAST[msg_id]
    n = len(data) - 12
    if crc(data[1:10 + n], extra) != data[10 + n] | data[11 + n] << 8:
        return None
    payload = data[10:10 + n]
    size = unpacker.size  # MAVLink 2 drops trailing zeros: put them back
    values = unpacker.unpack(payload[:size] if n >= size else payload.ljust(size, b"\0"))
    return [values[i] for i in picks]


def decode_only(mav: Any, wanted: Collection[int]) -> None:
    """Make ``mav``'s parser decode only the message ids in ``wanted``: any other frame comes
    out of ``parse_char`` as its raw bytes (a bytearray), for the .tlog, unchecked."""
    decode: Callable[[bytearray], Any] = type(mav).decode.__get__(mav)

    def selective(frame: bytearray) -> Any:
        msg_id = (frame[7] | frame[8] << 8 | frame[9] << 16) if frame[0] == _V2_MAGIC \
            else frame[5]
        return decode(frame) if msg_id in wanted else frame

    mav.decode = selective
