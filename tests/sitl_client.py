"""A small pymavlink client for the SITL tests: waits on messages with sim-time checks."""

from __future__ import annotations

import os
import time

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

mavlink = mavutil.mavlink

WAIT_S = 15.0  # [s wall] guard on every wait: a failure bound, never asserted on


class Client:
    def __init__(self, url: str, sysid: int = 255) -> None:
        self.conn = mavutil.mavlink_connection(url, source_system=sysid, source_component=190)
        self.mav = self.conn.mav
        self.texts: list[str] = []
        self.last: dict[str, object] = {}

    def close(self) -> None:
        self.conn.close()

    def recv(self, timeout: float = 0.5):
        msg = self.conn.recv_match(blocking=True, timeout=timeout)
        if msg is not None:
            kind = msg.get_type()
            self.last[kind] = msg
            if kind == "STATUSTEXT":
                self.texts.append(msg.text)
        return msg

    def wait(self, kind: str, cond=lambda m: True, timeout: float = WAIT_S, each=None):
        """The next ``kind`` message meeting ``cond``; ``each()`` is called on every message
        received meanwhile (e.g. to keep an override alive)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            msg = self.recv()
            if each is not None:
                each()
            if msg is not None and msg.get_type() == kind and cond(msg):
                return msg
        raise AssertionError(f"no {kind} in {timeout} s; texts: {self.texts}")

    def command(self, command: int, *params: float, timeout: float = WAIT_S):
        p = [*params, 0, 0, 0, 0, 0, 0, 0][:7]
        self.mav.command_long_send(1, 1, command, 0, *p)
        return self.wait("COMMAND_ACK", lambda m: m.command == command, timeout)

    def override(self, **chans: int) -> None:
        """``override(ch1=1900, ch3=0)``; channels not named are left as they are."""
        values = [65535] * 8 + [0] * 10
        for name, value in chans.items():
            values[int(name[2:]) - 1] = value
        self.mav.rc_channels_override_send(1, 1, *values)

    def set_mode(self, mode: int):
        return self.command(
            mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode
        )

    def stream_all(self, hz: int) -> None:
        self.mav.request_data_stream_send(1, 1, mavlink.MAV_DATA_STREAM_ALL, hz, 1)
