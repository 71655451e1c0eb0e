"""The telemetry schedule of one client, on simulated time (:class:`StreamScheduler`): every
streamed message at 1 Hz until asked, ``REQUEST_DATA_STREAM`` up to 25 Hz by ArduPilot's stream
groups, ``SET_MESSAGE_INTERVAL`` refused at 50 Hz or more (``SCHED_LOOP_RATE``)."""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.vehicle.board import ACCEPTED, CommandResult
from sitl.vehicle.params import SCHED_LOOP_RATE_HZ

__all__ = ["DEFAULT_STREAM_HZ", "REQUEST_DATA_STREAM_MAX_HZ", "STREAMED", "STREAM_GROUPS",
           "StreamScheduler"]

REQUEST_DATA_STREAM_MAX_HZ = 25.0  # ArduPilot clamps requested stream rates
DEFAULT_STREAM_HZ = 1.0

# ArduPilot's stream groups (GCS_Mavlink.cpp of Rover): which messages each data stream carries
STREAM_GROUPS: dict[int, tuple[int, ...]] = {
    mavlink.MAV_DATA_STREAM_EXTENDED_STATUS: (
        mavlink.MAVLINK_MSG_ID_SYS_STATUS,
        mavlink.MAVLINK_MSG_ID_GPS_RAW_INT,
    ),
    mavlink.MAV_DATA_STREAM_POSITION: (
        mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
        mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    ),
    mavlink.MAV_DATA_STREAM_RC_CHANNELS: (
        mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,
        mavlink.MAVLINK_MSG_ID_RC_CHANNELS,
    ),
    mavlink.MAV_DATA_STREAM_EXTRA1: (mavlink.MAVLINK_MSG_ID_ATTITUDE,),
    mavlink.MAV_DATA_STREAM_EXTRA2: (mavlink.MAVLINK_MSG_ID_VFR_HUD,),
    mavlink.MAV_DATA_STREAM_EXTRA3: (
        mavlink.MAVLINK_MSG_ID_WIND,
        mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT,
        mavlink.MAVLINK_MSG_ID_HOME_POSITION,
        mavlink.MAVLINK_MSG_ID_SYSTEM_TIME,
        mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT,
    ),
}
STREAMED = tuple(m for group in STREAM_GROUPS.values() for m in group)


class StreamScheduler:
    """Per-client telemetry timing on simulated time: every message at 1 Hz until asked.

    >>> s = StreamScheduler()
    >>> s.request_data_stream(mavlink.MAV_DATA_STREAM_EXTRA1, 100, start=True)
    25.0
    >>> s.set_message_interval(mavlink.MAVLINK_MSG_ID_ATTITUDE, 10_000).text
    'Requested rate too fast'
    """

    def __init__(self) -> None:
        self.interval_s: dict[int, float] = {m: 1.0 / DEFAULT_STREAM_HZ for m in STREAMED}
        self._next: dict[int, float] = {m: 0.0 for m in STREAMED}
        self._last: dict[int, float] = {m: 0.0 for m in STREAMED}  # sim time last sent

    def request_data_stream(self, stream_id: int, rate_hz: float, start: bool) -> float:
        """REQUEST_DATA_STREAM: returns the rate applied (Hz, 0 = stopped)."""
        rate = min(float(rate_hz), REQUEST_DATA_STREAM_MAX_HZ) if start else 0.0
        if stream_id == mavlink.MAV_DATA_STREAM_ALL:
            ids = STREAMED
        else:
            ids = STREAM_GROUPS.get(stream_id, ())
        for m in ids:
            self._set(m, 1.0 / rate if rate > 0 else 0.0)
        return rate

    def set_message_interval(self, msg_id: int, interval_us: float) -> CommandResult:
        """MAV_CMD_SET_MESSAGE_INTERVAL: -1 stops, 0 restores the default, else microseconds."""
        if msg_id not in self.interval_s:
            return CommandResult(mavlink.MAV_RESULT_DENIED)
        if interval_us < 0:
            self._set(msg_id, 0.0)
        elif interval_us == 0:
            self._set(msg_id, 1.0 / DEFAULT_STREAM_HZ)
        else:
            if interval_us < 1e6 / SCHED_LOOP_RATE_HZ:
                return CommandResult(mavlink.MAV_RESULT_DENIED, "Requested rate too fast")
            self._set(msg_id, interval_us * 1e-6)
        return ACCEPTED

    def interval_us(self, msg_id: int) -> int:
        """For MESSAGE_INTERVAL: -1 = not sent, 0 = unknown message."""
        if msg_id not in self.interval_s:
            return 0
        interval = self.interval_s[msg_id]
        return -1 if interval <= 0 else round(interval * 1e6)

    def _set(self, msg_id: int, interval_s: float) -> None:
        self.interval_s[msg_id] = interval_s
        if interval_s > 0:  # a faster rate takes effect from the last send, not the old slot
            self._next[msg_id] = min(self._next[msg_id], self._last[msg_id] + interval_s)

    def due(self, t: float) -> list[int]:
        """The messages due at sim time t; each is then scheduled one interval later."""
        out: list[int] = []
        for m, interval in self.interval_s.items():
            if interval <= 0:
                continue
            if t + 1e-9 >= self._next[m]:
                out.append(m)
                self._last[m] = t
                nxt = self._next[m] + interval
                self._next[m] = nxt if nxt > t else t + interval
        return out
