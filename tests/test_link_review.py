"""The link's review findings, one test (at least) each: NaN winds and commands, the vehicle
the ArduPilot link locks onto, the writer thread, PX4's close, resources, STATUSTEXT chunks."""

from __future__ import annotations

import math

from companion.core.geo import LocalFrame, Origin
from companion.link.actuators import (
    PwmMap,
    normalized_rudder,
    normalized_sail,
    rudder_pwm,
    sail_pwm,
)
from companion.link.ardupilot import ArduPilotLink, mavlink
from companion.link.telemetry import Telemetry, telemetry_wind


def _board(sysid: int = 1, component: int = 1):
    return mavlink.MAVLink(None, srcSystem=sysid, srcComponent=component)


def _decoded(board, msg):
    """``msg`` as the link's receive path gets it (packed, then parsed back)."""
    frame = msg.pack(board)
    return mavlink.MAVLink(None).parse_char(frame)


# --- 1. a NaN wind direction, a NaN command -------------------------------------------------
def test_a_nan_wind_direction_is_no_wind():
    frame = LocalFrame(Origin(48.39, -4.486))
    tel = Telemetry(wind_at=0.0, wind_speed=4.0, wind_from_compass_deg=math.nan)
    assert telemetry_wind(tel, frame, now=0.5, max_age=3.0) is None
    good = Telemetry(wind_at=0.0, wind_speed=4.0, wind_from_compass_deg=90.0)
    assert telemetry_wind(good, frame, now=0.5, max_age=3.0) is not None


def test_a_nan_command_is_the_safe_one_not_trim():
    m = PwmMap()
    assert normalized_rudder(math.nan) == 0.0
    assert normalized_sail(math.nan) == 1.0  # eased, what PX4 gets as 2 * 1 - 1 = 1
    assert rudder_pwm(math.nan, m) == m.rudder.trim
    assert sail_pwm(math.nan, m) == sail_pwm(math.pi / 2, m) == m.sail.max  # eased, not tight
    assert sail_pwm(math.inf, m) == m.sail.max and rudder_pwm(-math.inf, m) == m.rudder.min


def test_the_ardupilot_link_refuses_a_non_finite_wind():
    link = ArduPilotLink("udpin:127.0.0.1:0")
    board = _board()
    link._telemetry.on_wind(_decoded(board, board.wind_encode(math.nan, 4.0, 0.0)), 1.0)
    link._telemetry.on_wind(_decoded(board, board.wind_encode(90.0, math.inf, 0.0)), 1.0)
    assert link._pending == {}
    link._telemetry.on_wind(_decoded(board, board.wind_encode(-90.0, 4.0, 0.0)), 2.0)
    assert link._pending == {"wind_at": 2.0, "wind_speed": 4.0, "wind_from_compass_deg": 270.0}


# --- 2. the vehicle the ArduPilot link serves ------------------------------------------------
def _heartbeat(sysid: int, custom_mode: int = 0, component: int = 1):
    board = _board(sysid, component)
    return _decoded(board, board.heartbeat_encode(
        mavlink.MAV_TYPE_SURFACE_BOAT, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, custom_mode, 4, 3))


def test_the_link_locks_onto_the_first_autopilot_and_ignores_another_vehicle():
    lines: list[str] = []
    link = ArduPilotLink("udpin:127.0.0.1:0", log=lines.append)
    link._telemetry.on_heartbeat(_heartbeat(3, component=191), 1.0)  # a companion: not an autopilot
    assert link._pending == {}
    link._telemetry.on_heartbeat(_heartbeat(3), 1.0)
    assert link.target_system == 3 and link._pending["mode"] == "MANUAL"
    link._pending.clear()
    link._telemetry.on_heartbeat(_heartbeat(7, custom_mode=4), 2.0)  # HOLD, from another boat
    link._telemetry.on_heartbeat(_heartbeat(7, custom_mode=4), 3.0)
    assert link.target_system == 3 and link._pending == {}
    assert len(lines) == 1 and "system 7" in lines[0] and "system 3" in lines[0]


def test_a_configured_system_id_is_kept_from_the_start():
    link = ArduPilotLink("udpin:127.0.0.1:0", target_system=5)
    link._telemetry.on_heartbeat(_heartbeat(1), 1.0)
    assert link.target_system == 5 and link._pending == {}
    link._telemetry.on_heartbeat(_heartbeat(5), 1.0)
    assert link._pending["heartbeat_at"] == 1.0


# --- 3. a render that raises ------------------------------------------------------------------
def _wait(ready, seconds: float) -> bool:
    import time

    deadline = time.monotonic() + seconds
    while not ready() and time.monotonic() < deadline:
        time.sleep(0.02)
    return ready()


def test_a_render_that_raises_stops_its_file_only_and_close_reports_it(tmp_path):
    import pytest

    from companion.link import writer
    from companion.link.writer import QueuedFile

    def broken(items):
        raise KeyError("a render bug")

    bad = QueuedFile(tmp_path / "bad.bin", broken)
    good = QueuedFile(tmp_path / "good.bin", b"".join)
    try:
        bad.put(b"x")
        good.put(b"a")
        seconds = 4 * writer.PERIOD + 2.0
        assert _wait(lambda: bad.error is not None, seconds)
        good.put(b"b")  # after the failure: the thread still serves the other file
        assert _wait(lambda: (tmp_path / "good.bin").read_bytes() == b"ab", seconds)
    finally:
        good.close()
        with pytest.raises(OSError, match="KeyError"):
            bad.close()
    assert (tmp_path / "good.bin").read_bytes() == b"ab"


# --- 4. PX4: a ground-station message against close() -----------------------------------------
def test_px4_close_never_destroys_mavsdk_inside_a_ground_station_message():
    import threading

    from companion.link.px4 import Px4Link

    inside, leave, events = threading.Event(), threading.Event(), []

    class Direct:
        def send_message(self, msg):
            events.append("send")
            inside.set()
            leave.wait(2.0)
            events.append("sent")

    class Sdk:
        def destroy(self):
            events.append("destroy")

    link = Px4Link("udpin://0.0.0.0:14540")
    link._direct, link._sdk = Direct(), Sdk()
    sender = threading.Thread(target=link.status, args=("gate 1/6 passed",))
    sender.start()
    assert inside.wait(2.0)
    closer = threading.Thread(target=link.close)
    closer.start()
    closer.join(0.3)  # close() is waiting for the message, not destroying under it
    leave.set()
    sender.join(2.0)
    closer.join(2.0)
    assert events == ["send", "sent", "destroy"]
    link.status("after close")  # nothing more reaches MAVSDK
    assert events == ["send", "sent", "destroy"]


# --- 5. resources closed on a failure ---------------------------------------------------------
def test_the_px4_raw_socket_is_closed_when_bind_fails(monkeypatch):
    import socket

    import pytest

    from companion.link.base import LinkError
    from companion.link.px4_transport import RawTransport, parse_url

    made = []

    class Tracked(socket.socket):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            made.append(self)

    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken.bind(("127.0.0.1", 0))
    try:
        monkeypatch.setattr(socket, "socket", Tracked)
        with pytest.raises(LinkError, match="cannot open"):
            RawTransport(parse_url(f"udpin://127.0.0.1:{taken.getsockname()[1]}"), None,
                          lambda _line: None)
    finally:
        taken.close()
    assert len(made) == 1 and made[0].fileno() == -1  # closed


def test_a_queued_file_is_closed_when_its_header_cannot_be_written(tmp_path, monkeypatch):
    import builtins

    import pytest

    from companion.link import writer

    opened = []

    def tracking(*args, **kwargs):
        f = builtins.open(*args, **kwargs)  # noqa: SIM115 - the writer closes it
        opened.append(f)
        return f

    monkeypatch.setattr(writer, "open", tracking, raising=False)
    with pytest.raises(TypeError):
        writer.QueuedFile(tmp_path / "x.bin", b"".join, header="text into a binary file")
    assert len(opened) == 1 and opened[0].closed
    assert all(f._file is not opened[0] for f in writer._WRITER.open_files())


# --- 6. PX4: an empty acknowledgement, the calls through one helper ----------------------------
def test_an_empty_mode_acknowledgement_is_a_link_error_not_an_internal_one():
    import pytest

    from companion.link.base import LinkError
    from companion.link.px4 import Px4Link
    from companion.link.px4_modes import MAIN_MANUAL

    class Ack:
        fields_json = ""

    class Direct:
        def send_command(self, msg):
            return Ack()

    class System:
        def get_system_id(self):
            return 1

    link = Px4Link("udpin://0.0.0.0:14540")
    link._direct, link._system, link._action = Direct(), System(), object()
    with pytest.raises(LinkError, match="refused to switch to MANUAL: an acknowledgement"):
        link._call("switch to MANUAL",
                   lambda: link._set_main_mode(MAIN_MANUAL, "MANUAL"))


def test_px4_calls_on_a_link_not_open_are_link_errors():
    import pytest

    from companion.link.base import LinkError
    from companion.link.px4 import Px4Link

    link = Px4Link("udpin://0.0.0.0:14540")
    with pytest.raises(LinkError, match="cannot request rates: the PX4 link is not open"):
        link.request_rates(10.0)
    link._system = object()
    with pytest.raises(LinkError, match="cannot download the mission: the PX4 link is not"):
        link.download_mission()


# --- 7. one helper for the plausibility bookkeeping --------------------------------------------
def test_vetting_owns_the_guard_and_the_doubts_for_both_links():
    from companion.link.plausibility import PositionFix, Vetting
    from companion.link.px4 import Px4Link

    v = Vetting()
    ok, changes = v.sample("velocity", "a field is NaN or infinite", now=2.0)
    assert not ok and changes["refused"] == v.guard.rejected == 1
    ok, changes = v.position(PositionFix(1.0, 48.39, -4.486), now=2.1)
    assert ok and changes == {}  # the velocity is still in doubt: nothing changed
    ok, changes = v.sample("velocity", None, now=2.2)
    assert ok and changes == {"distrust": "", "distrust_at": -math.inf}
    assert v.health("ekf", None, 3.0) == {}
    assert v.health("ekf", "bad", 3.0) == {"unhealthy": "bad", "unhealthy_since": 3.0}

    ardupilot = ArduPilotLink("udpin:127.0.0.1:0")
    ardupilot._telemetry.position(1000, 0, 0, 0, 0, 65535, now=4.0)  # null island: refused
    assert ardupilot._pending["refused"] == 1 and "position" in ardupilot._pending["distrust"]
    assert isinstance(Px4Link("udpin://0.0.0.0:14540")._vet, Vetting)


# --- 8. STATUSTEXT chunks ----------------------------------------------------------------------
def test_a_text_never_takes_more_than_max_chunks():
    from companion.link.base import MAX_CHUNKS, STATUSTEXT_LEN, statustext_chunks

    for n in range(0, 260):
        chunks = statustext_chunks("a" * n)
        assert len(chunks) <= MAX_CHUNKS, n
        if len(chunks) > 1:  # a receiver joins until a short chunk: the last one is short
            assert len(chunks[-1][0]) < STATUSTEXT_LEN, n
    assert statustext_chunks("a" * 199)[-1][0] == b"a" * 49  # fits: not cut
    assert statustext_chunks("a" * 200)[-1][0].endswith(b"...")


# --- 9. a dead zone per channel ---------------------------------------------------------------
def test_the_sail_has_its_own_dead_zone():
    import dataclasses

    m = PwmMap(rudder_deadzone=30, sail_deadzone=0)
    assert sail_pwm(1e-9, m) == m.sail.trim  # RC3_DZ 0: nothing to step over
    assert rudder_pwm(1e-9, m) == m.rudder.trim + 30
    assert sail_pwm(1e-9, PwmMap()) == 1530 and rudder_pwm(1e-9, PwmMap()) == 1530
    both = PwmMap(deadzone=25)  # the older single value: both channels
    assert (both.rudder_deadzone, both.sail_deadzone, both.deadzone) == (25, 25, 25)
    assert dataclasses.replace(m, sail_deadzone=10).sail_deadzone == 10
    assert dataclasses.replace(m, sail_deadzone=10).rudder_deadzone == 30


# --- 10. dead state ---------------------------------------------------------------------------
def test_statustexts_are_bounded_and_corrupt_frames_are_said_on_close():
    from companion.link.ardupilot import STATUSTEXT_KEPT

    lines: list[str] = []
    link = ArduPilotLink("udpin:127.0.0.1:0", log=lines.append)
    board = _board()
    for i in range(STATUSTEXT_KEPT + 20):
        text = board.statustext_encode(6, b"text %d" % i)
        link._telemetry.on_statustext(_decoded(board, text), 1.0)
    assert len(link.statustext) == STATUSTEXT_KEPT and link.statustext[-1] == "text 69"
    lines.clear()
    link._receiver.noise.good()
    link._receiver.noise.corrupt(3)
    link.close()
    assert any("3 corrupt frames" in line for line in lines)


def test_px4_raw_transport_says_its_corrupt_frames_on_close():
    from companion.link.px4 import Px4Link
    from companion.link.px4_transport import RawTransport, parse_url
    from companion.link.urls import free_udp_port

    lines: list[str] = []
    raw = RawTransport(parse_url(f"udpin://127.0.0.1:{free_udp_port()}"), None, lines.append)
    raw.rx_noise.good()
    raw.rx_noise.corrupt(2)
    raw.close()
    assert any("2 corrupt frames" in line for line in lines)
    link = Px4Link("udpin://0.0.0.0:14540")
    assert link._param is None and link._text_ids.last == 0  # made in __init__
    assert not hasattr(link, "_have_attitude")  # the guard's attitude says it
