"""The ArduPilot link's own framing and receive path, against pymavlink, over loopback UDP:
the RC override and the heartbeat it frames by hand are byte for byte pymavlink's; the receive
path decodes only what it uses, yet logs every frame; the stream requests name only what the
link uses; the heartbeat rides on the overrides while the boat is steered."""

from __future__ import annotations

import itertools
import math
import socket
import time

import pytest

from companion.link.ardupilot import (
    HEARTBEAT_OVERDUE,
    HEARTBEAT_WATCH,
    ArduPilotLink,
    mavlink,
    mavutil,
)
from companion.link.base import LinkError


@pytest.fixture
def wire():
    """A link whose connection sends to a plain UDP socket (no autopilot, no threads)."""
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(2.0)
    link = ArduPilotLink(f"udpout:127.0.0.1:{rx.getsockname()[1]}")
    link.conn = mavutil.mavlink_connection(link.url, source_system=255, source_component=191,
                                           dialect="ardupilotmega")
    yield link, rx
    link.conn.close()
    rx.close()


@pytest.mark.parametrize(("channels", "target"), [
    ({1: 1600, 3: 1700}, (1, 1)),
    ({1: 0, 3: 0}, (1, 1)),  # the release
    ({2: 1100, 8: 1900}, (7, 0)),  # a zero last byte: MAVLink 2 trims it too
])
def test_the_hand_framed_override_is_pymavlinks(wire, channels, target):
    link, rx = wire
    link.target_system, link.target_component = target
    seq = link.conn.mav.seq
    link._override(channels)
    sent = rx.recv(300)
    values = [65535] * 8
    for number, pwm in channels.items():
        values[number - 1] = pwm
    reference = mavutil.mavlink.MAVLink(None, srcSystem=255, srcComponent=191)
    reference.seq = seq
    expected = reference.rc_channels_override_encode(*target, *values).pack(reference)
    assert sent == expected
    assert link.conn.mav.seq == (seq + 1) % 256
    msg = reference.parse_char(sent)
    assert msg.get_type() == "RC_CHANNELS_OVERRIDE"
    assert [getattr(msg, f"chan{i}_raw") for i in range(1, 9)] == values


def test_the_hand_framed_heartbeat_is_pymavlinks(wire):
    link, rx = wire
    seq = link.conn.mav.seq
    link._transport.heartbeat()
    sent = rx.recv(300)
    reference = mavutil.mavlink.MAVLink(None, srcSystem=255, srcComponent=191)
    reference.seq = seq
    expected = reference.heartbeat_encode(
        mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
        mavlink.MAV_STATE_ACTIVE).pack(reference)
    assert sent == expected
    assert link.conn.mav.seq == (seq + 1) % 256
    msg = reference.parse_char(sent)
    assert (msg.get_type(), msg.type, msg.autopilot, msg.system_status, msg.mavlink_version) == (
        "HEARTBEAT", mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID,
        mavlink.MAV_STATE_ACTIVE, 3)


def test_an_override_out_of_range_is_a_link_error(wire):
    link, _ = wire
    with pytest.raises(LinkError, match="cannot send"):
        link._override({1: 70000})


def _receiving_link(tmp_path):
    from companion.link.tlog import TlogWriter

    link = ArduPilotLink("udpin:127.0.0.1:0")
    link.conn = mavutil.mavlink_connection(link.url, source_system=255, source_component=191,
                                           dialect="ardupilotmega")
    link._transport.tlog = TlogWriter(tmp_path / "run.tlog")
    return link


def _board_frames(sysid: int = 1):
    board = mavutil.mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
    return [
        board.heartbeat_encode(mavlink.MAV_TYPE_SURFACE_BOAT, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                               mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 0, 4, 3).pack(board),
        board.sys_status_encode(0, 0, 0, 500, 12000, -1, -1, 0, 0, 0, 0, 0, 0).pack(board),
        board.global_position_int_encode(1500, 483904000, -44861000, 0, 0, 120, -50, 0,
                                         9000).pack(board),
        board.attitude_encode(1500, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0).pack(board),  # zeros trimmed
    ]


def _feed(link, datagrams, drain_between: bool) -> list[int]:
    """Send the datagrams to the link's socket and drain; the message ids pymavlink decoded."""
    decoded = []
    original = type(link.conn.mav).decode

    def counting(self, frame):
        decoded.append(frame[7])
        return original(self, frame)

    port = link.conn.port.getsockname()[1]
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        type(link.conn.mav).decode = counting
        for i, datagram in enumerate(datagrams):
            tx.sendto(datagram, ("127.0.0.1", port))
            if drain_between or i == len(datagrams) - 1:
                link.conn.select(1.0)
                link._receiver.drain()
    finally:
        type(link.conn.mav).decode = original
        tx.close()
    return decoded


@pytest.mark.parametrize("drain_between", [True, False])
def test_only_the_messages_it_uses_are_decoded_but_all_are_logged(tmp_path, drain_between):
    """A datagram of one frame of GLOBAL_POSITION_INT or ATTITUDE is unpacked by the link
    itself; several frames together, or frames behind a half-parsed one, go through pymavlink;
    either way a message the link does not use is never decoded, and every frame is logged."""
    from tests.e2e import read_tlog

    link = _receiving_link(tmp_path)
    frames = _board_frames()
    try:
        decoded = _feed(link, [frames[0] + frames[1], *frames[2:]], drain_between)
    finally:
        link.conn.close()
        link._transport.tlog.close()
    assert mavlink.MAVLINK_MSG_ID_SYS_STATUS not in decoded  # logged, never decoded
    assert len(decoded) == (1 if drain_between else 3)  # the heartbeat alone by pymavlink
    tel = link.telemetry()
    assert (tel.mode, tel.armed) == ("MANUAL", True)
    assert tel.latitude_deg == pytest.approx(48.3904) and tel.velocity_north == 1.2
    assert tel.velocity_east == -0.5 and tel.boot_time == 1.5
    assert tel.yaw_ned == pytest.approx(1.0) and tel.yaw_rate_ned == 0.0
    assert math.isfinite(tel.attitude_at) and math.isfinite(tel.position_at)
    logged = [f.msg.get_type() for f in read_tlog(tmp_path / "run.tlog")]
    assert logged == ["HEARTBEAT", "SYS_STATUS", "GLOBAL_POSITION_INT", "ATTITUDE"]
    assert link.bad_frames == 0


def test_the_status_messages_unpacked_by_the_link_read_as_pymavlink_reads_them(tmp_path):
    """HEARTBEAT, WIND, EKF_STATUS_REPORT and GPS_RAW_INT, one whole frame a datagram (as a
    board sends them), are unpacked by the link itself and give the telemetry pymavlink's
    decoding gives (the same frames behind one another in one datagram); another system's
    heartbeat is ignored on both paths alike."""
    board = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    other = mavutil.mavlink.MAVLink(None, srcSystem=7, srcComponent=1)
    frames = [  # the first autopilot heard is the one served: the board, then another
        board.heartbeat_encode(mavlink.MAV_TYPE_SURFACE_BOAT, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                               mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 0, 4, 3).pack(board),
        other.heartbeat_encode(mavlink.MAV_TYPE_SURFACE_BOAT, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                               0, 4, 4, 3).pack(other),
        board.global_position_int_encode(1500, 483904000, -44861000, 0, 0, 120, -50, 0,
                                         9000).pack(board),
        board.wind_encode(250.0, 3.5, 0.0).pack(board),
        board.ekf_status_report_encode(0x3A7, 0.1, 0.2, 0.1, 0.1, 0.0).pack(board),
        board.gps_raw_int_encode(0, 2, 483904000, -44861000, 0, 100, 100, 0, 0, 8).pack(board),
    ]
    seen = {}
    for path, datagrams in (("link", frames), ("pymavlink", [b"".join(frames)])):
        (tmp_path / path).mkdir()
        link = _receiving_link(tmp_path / path)
        try:
            decoded = _feed(link, datagrams, True)
        finally:
            link.conn.close()
            link._transport.tlog.close()
        seen[path] = (decoded, link.telemetry(), link.target_system)
    (mine, tel, system), (theirs, reference, ref_system) = seen["link"], seen["pymavlink"]
    assert mine == [] and len(theirs) == len(frames)  # none decoded by pymavlink on its own
    assert (tel.mode, tel.armed, system) == ("MANUAL", True, 1) == (
        reference.mode, reference.armed, ref_system)
    assert (tel.wind_speed, tel.wind_from_compass_deg) == (3.5, 250.0) == (
        reference.wind_speed, reference.wind_from_compass_deg)
    assert tel.unhealthy == reference.unhealthy
    assert "EKF horizontal position not good" in tel.unhealthy and "GPS 2D fix" in tel.unhealthy
    assert tel.unhealthy_since == reference.unhealthy_since == 1.5


def test_a_corrupt_or_foreign_datagram_changes_nothing(tmp_path):
    link = _receiving_link(tmp_path)
    heartbeat, _, position, _ = _board_frames()
    corrupt = bytearray(position)
    corrupt[14] ^= 0x40  # a bit of the latitude flipped: the CRC no longer holds
    try:
        _feed(link, [heartbeat, bytes(corrupt), _board_frames(sysid=7)[3]], True)
    finally:
        link.conn.close()
        link._transport.tlog.close()
    tel = link.telemetry()
    assert link.bad_frames == 1
    assert not math.isfinite(tel.position_at)  # the corrupt position was dropped
    assert not math.isfinite(tel.attitude_at)  # another system's attitude is not ours


class _Board:
    """Answers COMMAND_LONGs as a board does: accepted, or refused for these message ids."""

    def __init__(self, link: ArduPilotLink, refuse=()):
        self.link, self.refuse, self.sent = link, set(refuse), []

    def __call__(self, method: str, *args) -> None:
        self.sent.append((method, args))
        if method == "command_long_send":
            command, msg_id = args[2], int(args[4])
            result = (mavlink.MAV_RESULT_DENIED if msg_id in self.refuse
                      else mavlink.MAV_RESULT_ACCEPTED)
            ack = mavlink.MAVLink_command_ack_message(command, result)
            self.link._protocol.on_command_ack(ack, 0.0)


def _intervals(sent):
    return {int(a[4]): a[5] for m, a in sent if m == "command_long_send"
            and a[2] == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL}


def test_stream_requests_name_only_what_the_link_uses():
    link = ArduPilotLink("udpout:127.0.0.1:9")
    link._protocol.send = board = _Board(link)
    link.request_rates(25.0)
    assert _intervals(board.sent) == {
        mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 4e4,  # 25 Hz
        mavlink.MAVLINK_MSG_ID_ATTITUDE: 4e4,
        mavlink.MAVLINK_MSG_ID_WIND: 1e6,  # 1 Hz
        mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT: 5e5,  # 2 Hz: the autopilot's word on its
        mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: 5e5,  # position, the GPS fix
    }
    assert not [m for m, _ in board.sent if m == "request_data_stream_send"]  # no group raised


def test_a_refused_interval_falls_back_to_the_group_and_turns_the_rest_down():
    link = ArduPilotLink("udpout:127.0.0.1:9")
    link._protocol.send = board = _Board(link, refuse={mavlink.MAVLINK_MSG_ID_ATTITUDE})
    link.request_rates(10.0)
    streams = [a for m, a in board.sent if m == "request_data_stream_send"]
    assert streams == [(1, 1, mavlink.MAV_DATA_STREAM_EXTRA1, 10, 1)]
    turned_down = _intervals(board.sent[board.sent.index(("request_data_stream_send",
                                                          streams[0])):])
    assert turned_down[mavlink.MAVLINK_MSG_ID_AHRS2] == 1e6
    assert turned_down[mavlink.MAVLINK_MSG_ID_SIMSTATE] == 1e6
    assert mavlink.MAVLINK_MSG_ID_ATTITUDE not in turned_down


class _LiveBoard:
    """A board over real UDP (pymavlink): heartbeats at 20 Hz in its mode, COMMAND_LONGs
    acknowledged (DO_SET_MODE switches it), a position plus an attitude on ``report()``, and
    what it hears kept in order with the time each frame arrived (``heard``)."""

    def __init__(self, port: int):
        import threading

        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1,
                                               source_component=1, dialect="ardupilotmega")
        self.mode, self.stop = 0, threading.Event()  # 0: MANUAL
        self.heard: list[tuple[float, str]] = []
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        next_beat = 0.0
        while not self.stop.is_set():
            if time.monotonic() >= next_beat:
                self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_SURFACE_BOAT,
                                             mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                             mavlink.MAV_MODE_FLAG_SAFETY_ARMED, self.mode, 4)
                next_beat = time.monotonic() + 0.05
            msg = self.conn.recv_match(blocking=True, timeout=0.05)
            if msg is None or msg.get_type() == "BAD_DATA":
                continue
            self.heard.append((time.monotonic(), msg.get_type()))
            if msg.get_type() == "COMMAND_LONG":
                if msg.command == mavlink.MAV_CMD_DO_SET_MODE:
                    self.mode = int(msg.param2)
                self.conn.mav.command_ack_send(msg.command, mavlink.MAV_RESULT_ACCEPTED)

    def beats(self, start: float, end: float = math.inf) -> list[float]:
        """When the link's heartbeats arrived, between ``start`` and ``end``."""
        return [t for t, kind in list(self.heard) if kind == "HEARTBEAT" and start <= t < end]

    def report(self, ms: int) -> None:
        self.conn.mav.global_position_int_send(ms, 483904000, -44861000, 0, 0, 120, -50, 0,
                                               9000)
        self.conn.mav.attitude_send(ms, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=2.0)
        self.conn.close()


def test_the_waiting_thread_receives_and_the_receive_thread_takes_over_after(monkeypatch):
    """wait_fresh handles the position and attitude in the calling thread (one wake-up, not a
    hand-over between threads), and returns False on time when none come; afterwards the
    receive thread takes the socket back, so a mode change is still acknowledged."""
    import threading
    import time

    from companion.link.ardupilot_telemetry import ArduPilotTelemetry
    from companion.link.urls import free_udp_port

    handled_in: list[str] = []
    position = ArduPilotTelemetry.position

    def spy(self, *args):
        handled_in.append(threading.current_thread().name)
        position(self, *args)

    # on the class, before the link is made: its receive path takes its handlers once
    monkeypatch.setattr(ArduPilotTelemetry, "position", spy)
    port = free_udp_port()
    link = ArduPilotLink(f"udpin:127.0.0.1:{port}")
    board = _LiveBoard(port)
    try:
        link.open(timeout=5.0)
        before = link.telemetry()
        t0 = time.monotonic()
        assert not link.wait_fresh(before.position_at, before.attitude_at, 0.2)
        assert 0.19 <= time.monotonic() - t0 < 1.0
        board.report(2000)
        assert link.wait_fresh(before.position_at, before.attitude_at, 2.0)
        assert handled_in[-1] == threading.current_thread().name  # not "mavlink-rx"
        assert link.telemetry().boot_time == 2.0
        link.set_mode("HOLD", timeout=3.0)  # the ack and the heartbeat, by the receive thread
        assert link.telemetry().mode == "HOLD"
    finally:
        link.close()
        board.close()


def _command(link: ArduPilotLink, seconds: float, rate_hz: float = 20.0) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        link.send(0.1, 0.5)
        time.sleep(1.0 / rate_hz)


def test_the_heartbeat_rides_on_the_overrides_and_its_thread_takes_it_back():
    """1 Hz from its own thread while nothing is commanded; carried by the overrides while
    the rudder and sail are (each right after a cycle's override, the thread looking only
    every HEARTBEAT_WATCH); taken back by its thread once the sends stop, before ArduPilot's
    GCS failsafe (5 s) could trip."""
    from companion.link.urls import free_udp_port

    port = free_udp_port()
    link = ArduPilotLink(f"udpin:127.0.0.1:{port}")
    board = _LiveBoard(port)
    try:
        link.open(timeout=5.0)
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
        board.close()
