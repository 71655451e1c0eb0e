"""No false alarm for a board's boot text, and still one for a noisy line: over real TCP
sockets, a peer writes what ArduPilot prints on its first serial port at boot, then real
MAVLink 2 frames from pymavlink (and, for the noisy line, junk between frames after the first
good one). Both links: ArduPilot's pymavlink receive path, PX4's raw transport."""

from __future__ import annotations

import os
import socket
import threading
import time

os.environ.setdefault("MAVLINK20", "1")

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.link.ardupilot import ArduPilotLink
from companion.link.px4_transport import RawTransport, parse_url
from companion.link.tlog import TlogWriter

pytestmark = pytest.mark.e2e

# what ArduPilot writes on SERIAL0 before its MAVLink starts (AP_BoardConfig, AP_InertialSensor)
BOOT_TEXT = (b"\r\n\r\nInit ArduRover V4.5.7 (b2b2e6f7)\r\n\r\nFree RAM: 131072\r\n"
             b"Init Gyro***\r\n\r\nReady to drive.\r\n")
JUNK = b"\x13\x37 line noise \x00\xff\x42 more of it \x99"


def _frames(n: int) -> list[bytes]:
    board = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    out = []
    for i in range(n):
        out.append(board.heartbeat_encode(
            mavlink.MAV_TYPE_SURFACE_BOAT, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0,
            mavlink.MAV_STATE_ACTIVE).pack(board))
        out.append(board.system_time_encode(0, 1000 * i).pack(board))
    return out


class _BootingBoard:
    """A TCP server that, once the link connects, writes the boot text, then frames every
    10 ms, with ``junk`` between them after the first few if given; ``done`` once all is out."""

    def __init__(self, junk: bytes = b"") -> None:
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self.junk, self.done = junk, threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        conn, _ = self.server.accept()
        with conn:
            for piece in (BOOT_TEXT[:20], BOOT_TEXT[20:]):  # as a UART delivers it: in pieces
                conn.sendall(piece)
                time.sleep(0.02)
            for i, frame in enumerate(_frames(40)):
                if self.junk and i in (10, 20, 30):
                    conn.sendall(self.junk)
                conn.sendall(frame)
                time.sleep(0.01)
            self.done.set()
            time.sleep(0.5)  # the link drains before the peer goes

    def close(self) -> None:
        self.thread.join(timeout=3.0)
        self.server.close()


@pytest.mark.parametrize("junk", [b"", JUNK], ids=["boot text only", "noisy after sync"])
def test_the_ardupilot_link_counts_no_boot_text_but_a_noisy_line(junk):
    board = _BootingBoard(junk)
    lines: list[str] = []
    link = ArduPilotLink(f"tcp:127.0.0.1:{board.port}", log=lines.append)
    try:
        link.open(timeout=5.0)
        assert board.done.wait(5.0)
        time.sleep(0.3)  # the receive thread drains the last frames
        noise = link._receiver.noise
        assert noise.before_first > 0  # the boot text was seen, and not counted
    finally:
        link.close()
        board.close()
    said = [line for line in lines if "corrupt frames" in line]
    if junk:
        assert noise.bad >= 3 and len(said) == 1 and said[0].startswith(f"{noise.bad} corrupt")
    else:
        assert noise.bad == 0 and said == []


class _Sink:
    def __init__(self) -> None:
        self.received = bytearray()

    def pass_received_raw_bytes(self, data: bytes) -> None:
        self.received += data


@pytest.mark.parametrize("junk", [b"", JUNK], ids=["boot text only", "noisy after sync"])
def test_the_px4_raw_transport_counts_no_boot_text_but_a_noisy_line(tmp_path, junk):
    board = _BootingBoard(junk)
    lines: list[str] = []
    raw = RawTransport(parse_url(f"tcpout://127.0.0.1:{board.port}"),
                       TlogWriter(tmp_path / "run.tlog"), lines.append)
    sink = _Sink()
    raw.start(sink)
    try:
        assert board.done.wait(5.0)
        expected = len(BOOT_TEXT) + sum(map(len, _frames(40))) + 3 * len(junk)
        deadline = time.monotonic() + 3.0
        while len(sink.received) < expected and time.monotonic() < deadline:
            time.sleep(0.02)
        assert len(sink.received) == expected  # MAVSDK gets every byte, as it came
        assert raw.rx_noise.before_first > 0
    finally:
        raw.close()
        board.close()
    said = [line for line in lines if "corrupt frames" in line]
    if junk:
        assert raw.bad_frames >= 3 and len(said) == 1
    else:
        assert raw.bad_frames == 0 and said == []
