"""Who took the boat (issue 22, item 8): a mode the board takes by itself is said as what it
is (a fence breach, a failsafe), "pilot took over" only for a pilot's switch; each has its own
summary line and reason, exit status 3 all the same. Offline with the loop's fake link, then a
companion told about no fence against the SITL with an uploaded polygon it does not read; the
SITL's own circle (FENCE_ENABLE=1, a small FENCE_RADIUS) 'slalom run' reads, and refuses a
course it does not hold before sailing."""

from __future__ import annotations

import subprocess
from dataclasses import dataclass, replace

import pytest

from companion.app.takeover import RECENT, takeover_of
from companion.core.geo import LocalFrame
from companion.link.telemetry import Telemetry
from companion.mission import load_mission
from tests.e2e import MISSIONS, ORIGIN, Flight, companion_cmd, read_tlog, sitl_for
from tests.e2e import fly as fly_e2e
from tests.sitl_client import Client, mavlink
from tests.sitl_process import ROOT, free_udp_port
from tests.test_loop_rules import Boat, blocks, run, short


def test_the_fence_took_it_by_its_fence_status_or_its_words():
    by_status = takeover_of(Telemetry(mode="HOLD", heartbeat_at=50.0, fence_breached=True))
    assert by_status.reason == "the autopilot took the boat in HOLD: fence breached"
    by_text = takeover_of(Telemetry(mode="RTL", heartbeat_at=50.0,
                                    board_text="Polygon fence breached", board_text_at=49.5))
    assert by_text.who == "fence" and by_text.said == "Polygon fence breached"
    assert by_text.line == ("taken by          the autopilot, on a fence breach (mode RTL): "
                            "Polygon fence breached")


def test_a_failsafe_is_a_failsafe_and_old_words_are_no_reason():
    failsafe = takeover_of(Telemetry(mode="HOLD", heartbeat_at=20.0,
                                     board_text="Failsafe: GCS", board_text_at=19.0))
    assert failsafe.reason == "the autopilot took the boat in HOLD: failsafe (Failsafe: GCS)"
    old = takeover_of(Telemetry(mode="HOLD", heartbeat_at=20.0, board_text="Failsafe: GCS",
                                board_text_at=20.0 - RECENT - 1.0))
    assert old.reason == "pilot took over (mode HOLD)"
    assert old.line == "taken by          the pilot (mode HOLD)"
    cleared = takeover_of(Telemetry(mode="ACRO", heartbeat_at=20.0, fence_breached=False))
    assert cleared.who == "pilot"


@dataclass
class FencedBoat(Boat):
    """At ``takeover_at`` the board itself goes to RTL on a fence breach, saying so."""

    def report(self, t, box, arrived=None):
        if t >= self.takeover_at and box.get().mode == "MANUAL":
            box.update(mode="RTL", fence_breached=True, fence_status_at=t,
                       board_text="Circle fence breached", board_text_at=t)
        super().report(t, box, arrived)


def test_the_loop_says_the_fence_took_the_boat_and_releases_once_with_no_mode_change():
    r = run(FencedBoat(takeover_at=2.0), mission=short(duration=10))
    reason = "the autopilot took the boat in RTL: fence breached (Circle fence breached)"
    assert r.result.reason == reason
    assert blocks(r.link.kinds()) == ["send", "release"]  # the board's mode stands
    assert not r.result.handed_back
    assert r.events[-1] == f"{reason}: overrides released; the companion stops commanding"
    assert r.events[-1].severity == 4  # WARNING to the ground station
    assert r.result.trust_lines()[0] == ("taken by          the autopilot, on a fence breach "
                                         "(mode RTL): Circle fence breached")


def test_a_pilots_switch_is_still_the_pilots_with_its_own_summary_line():
    r = run(Boat(takeover_at=2.0), mission=short(duration=10))
    assert r.result.reason == "pilot took over (mode ACRO)"
    assert r.result.trust_lines()[0] == "taken by          the pilot (mode ACRO)"


def _upload_fence(url: str, vertices: list[tuple[float, float]]) -> int:
    """An inclusion polygon uploaded as MAV_MISSION_TYPE_FENCE with pymavlink (each vertex an
    item, param1 the vertex count); the MISSION_ACK result."""
    c = Client(url, sysid=250)
    try:
        c.conn.wait_heartbeat(timeout=15)
        c.mav.mission_count_send(1, 1, len(vertices), mavlink.MAV_MISSION_TYPE_FENCE)
        for seq, (lat, lon) in enumerate(vertices):
            c.wait("MISSION_REQUEST_INT", lambda m, seq=seq: m.seq == seq)
            c.mav.mission_item_int_send(
                1, 1, seq, mavlink.MAV_FRAME_GLOBAL,
                mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, 0, 1, len(vertices), 0, 0,
                0, round(lat * 1e7), round(lon * 1e7), 0, mavlink.MAV_MISSION_TYPE_FENCE)
        return c.wait("MISSION_ACK").type
    finally:
        c.close()


@pytest.mark.e2e
def test_a_companion_told_of_no_fence_meets_the_boards_polygon_and_says_so(tmp_path):
    """The paper slalom's boat starts at home; the SITL's fence is an inclusion square 60 m
    across round it, uploaded (FENCE_ENABLE=1, FENCE_TYPE=4: the polygon, no circle;
    FENCE_ACTION 1: RTL) and the mission knows nothing of it (no ``fence:``, so the companion
    does not download it). The board takes the boat in RTL past 30 m with its own words; the
    companion says the fence took it (not a pilot), exit 3, one release and no mode change of
    its own."""
    path = MISSIONS / "paper-slalom.yaml"
    mission = load_mission(path)
    frame = LocalFrame(ORIGIN)
    x1, x2 = mission.start.x1, mission.start.x2
    square = [frame.to_geodetic(x1 + a, x2 + b)
              for a, b in [(-30, -30), (30, -30), (30, 30), (-30, 30)]]
    port = free_udp_port()
    with sitl_for(mission, port, lockstep=True, tcp=True, extra=[
            "--param", "FENCE_ENABLE=1", "--param", "FENCE_TYPE=4"]) as sitl:
        assert _upload_fence(sitl.tcp, square) == mavlink.MAV_MISSION_ACCEPTED
        proc = subprocess.run(companion_cmd(path, port, tmp_path), capture_output=True,
                              text=True, timeout=240, cwd=ROOT)
    flight = Flight(proc.returncode, proc.stdout + proc.stderr, tmp_path, sitl.lines)
    assert flight.returncode == 3, flight.stdout
    summary = flight.summary()
    assert summary["reason"] == ("the autopilot took the boat in RTL: fence breached "
                                 "(Polygon fence breached)")
    assert summary["taken by"] == ("the autopilot, on a fence breach (mode RTL): "
                                   "Polygon fence breached")
    passed, total = flight.gates()
    assert 0 < passed < total  # some of the course, then the fence
    assert "pilot took over" not in flight.stdout
    assert any("Polygon fence breached" in line and "mode RTL" in line
               for line in flight.sitl_lines)
    frames = read_tlog(tmp_path / "run.tlog")
    rtl_seen = min(f.t for f in frames if not f.ours and f.msg.get_type() == "HEARTBEAT"
                   and f.msg.custom_mode == 11)
    fence = [f.msg for f in frames if not f.ours and f.msg.get_type() == "FENCE_STATUS"
             and f.t <= rtl_seen]
    assert fence and fence[-1].breach_status == 1  # the board said it before the mode showed
    assert not [f for f in frames if f.ours and f.t > rtl_seen
                and f.msg.get_type() == "COMMAND_LONG"]  # the board's mode stands
    overrides = [f.msg for f in frames if f.ours and f.t > rtl_seen
                 and f.msg.get_type() == "RC_CHANNELS_OVERRIDE"]
    assert overrides and (overrides[-1].chan1_raw, overrides[-1].chan3_raw) == (0, 0)


@pytest.mark.e2e
def test_a_course_the_boards_circle_does_not_hold_is_refused_before_sailing(tmp_path):
    """The SITL's circle fence of 30 m round home (FENCE_ENABLE=1, FENCE_RADIUS=30): 'slalom
    run' reads it and, the paper slalom's gates lying further out, refuses the course before
    it arms or commands anything, exit 2, in one line naming the gate and the circle."""
    flight = fly_e2e("paper-slalom.yaml", tmp_path,
                     sitl_extra=["--param", "FENCE_ENABLE=1", "--param", "FENCE_RADIUS=30"])
    assert flight.returncode == 2, flight.stdout
    assert ("slalom run: the course does not fit the fence: gates[" in flight.stdout
            and "is outside the board's circle (FENCE_RADIUS 30 m round home), an inclusion "
                "circle, by" in flight.stdout)
    sent = {f.msg.get_type() for f in read_tlog(tmp_path / "run.tlog") if f.ours}
    assert not sent & {"RC_CHANNELS_OVERRIDE", "COMMAND_LONG", "SET_MODE"}, sent


def test_every_takeover_is_exit_status_3():
    from companion.app.exits import EXIT_LINK
    from companion.app.loop import FlightResult
    from companion.app.run import _exit_of

    for tel in (Telemetry(mode="RTL", heartbeat_at=1.0, fence_breached=True),
                Telemetry(mode="HOLD", heartbeat_at=1.0, board_text="Failsafe: GCS",
                          board_text_at=1.0),
                Telemetry(mode="ACRO", heartbeat_at=1.0)):
        taken = takeover_of(tel)
        result = FlightResult(reason=taken.reason, handed_back=False, summary=None, taken=taken)
        assert _exit_of(result) == EXIT_LINK, taken.reason


def test_the_px4_links_texts_tell_its_failsafe_from_a_pilot():
    """PX4's offboard-loss failsafe says "Failsafe activated" (MAVSDK's status_text) as it
    leaves Offboard for Hold: the failsafe took the boat."""
    from types import SimpleNamespace

    from tests.test_loop_trust import _px4

    link, clock, on = _px4()
    on["status_text"](SimpleNamespace(text="Failsafe activated"), None)
    tel = link.telemetry()
    assert (tel.board_text, tel.board_text_at) == ("Failsafe activated", clock.t)
    taken = takeover_of(replace(tel, mode="HOLD", heartbeat_at=clock.t + 0.5))
    assert taken.reason == "the autopilot took the boat in HOLD: failsafe (Failsafe activated)"
