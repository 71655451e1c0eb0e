"""The ArduPilot link's heartbeat against a pymavlink board over loopback UDP: 1 Hz from its
own thread while nothing is commanded; carried by the overrides while the rudder and sail are
(each right after a cycle's override, the thread looking only every HEARTBEAT_WATCH); taken
back by its thread once the sends stop, before ArduPilot's GCS failsafe (5 s) could trip."""

from __future__ import annotations

import itertools
import threading
import time

import pytest

from companion.link.ardupilot import (
    HEARTBEAT_OVERDUE,
    HEARTBEAT_WATCH,
    ArduPilotLink,
    mavlink,
    mavutil,
)
from companion.link.urls import free_udp_port


class Board:
    """A board's side of the link: its HEARTBEAT every 0.2 s, and what it hears, in order,
    with the time each frame arrived."""

    def __init__(self) -> None:
        self.port = free_udp_port()
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{self.port}",
                                               source_system=1, source_component=1,
                                               dialect="ardupilotmega")
        self.heard: list[tuple[float, str]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        next_beat = 0.0
        while not self._stop.is_set():
            if time.monotonic() >= next_beat and self.conn.clients:
                self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_SURFACE_BOAT,
                                             mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0,
                                             mavlink.MAV_STATE_ACTIVE)
                next_beat = time.monotonic() + 0.2
            msg = self.conn.recv_match(blocking=True, timeout=0.05)
            if msg is not None and msg.get_type() != "BAD_DATA":
                self.heard.append((time.monotonic(), msg.get_type()))

    def beats(self, start: float, end: float = float("inf")) -> list[float]:
        return [t for t, kind in list(self.heard) if kind == "HEARTBEAT" and start <= t < end]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.conn.close()


@pytest.fixture
def board():
    b = Board()
    yield b
    b.close()


def _command(link: ArduPilotLink, seconds: float, rate_hz: float = 20.0) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        link.send(0.1, 0.5)
        time.sleep(1.0 / rate_hz)


def test_the_heartbeat_rides_on_the_overrides_and_its_thread_takes_it_back(board):
    link = ArduPilotLink(f"udpout:127.0.0.1:{board.port}")
    link.open(timeout=5.0)
    try:
        t0 = time.monotonic()
        time.sleep(2.6)
        idle = board.beats(t0)
        assert 2 <= len(idle) <= 4, idle  # its own thread, once a second

        t1 = time.monotonic()
        _command(link, 5.6)
        t2 = time.monotonic()
        carried = board.beats(t1, t2)[1:]  # the first may be the thread's, as commanding began
        assert 3 <= len(carried) <= 6, carried
        gaps = [b - a for a, b in itertools.pairwise(carried)]
        assert all(0.9 <= g <= 2.0 for g in gaps), gaps  # a second, and a loaded machine's slack
        heard = list(board.heard)
        for t in carried:
            at, kind = [(at, kind) for at, kind in heard if at <= t and kind != "HEARTBEAT"][-1]
            # sent by the cycle right after its override (a thread's would fall anywhere in
            # the 50 ms between two)
            assert kind == "RC_CHANNELS_OVERRIDE" and t - at < 0.02, (t, at, kind)

        time.sleep(4.5)  # the sends stopped without a release: the thread takes it back
        t3 = time.monotonic()
        after = board.beats(t2, t3)
        assert after, "no heartbeat once the sends stopped"
        took_back = after[0] - carried[-1]
        # not before the carried one is overdue (its thread slept), well before 5 s
        assert HEARTBEAT_OVERDUE - 0.1 <= took_back <= HEARTBEAT_OVERDUE + HEARTBEAT_WATCH + 0.5, (
            took_back)
        assert all(0.8 <= g <= 1.5 for g in (b - a for a, b in itertools.pairwise(after))), after

        link.release()
        time.sleep(2.3)
        assert 2 <= len(board.beats(t3)) <= 4  # its thread, once a second
    finally:
        link.close()
