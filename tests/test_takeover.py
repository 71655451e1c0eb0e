"""Who took the boat (issue 22, item 8): a mode the board takes by itself is said as what it
is (a fence breach, a failsafe), "pilot took over" only for a pilot's switch; each has its own
summary line and reason, exit status 3 all the same. Offline with the loop's fake link, then a
companion told about no fence against the SITL with FENCE_ENABLE=1 and a small FENCE_RADIUS."""

from __future__ import annotations

from dataclasses import dataclass, replace

import pytest

from companion.app.takeover import RECENT, takeover_of
from companion.link.telemetry import Telemetry
from tests.e2e import fly as fly_e2e
from tests.e2e import read_tlog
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


@pytest.mark.e2e
def test_a_companion_told_of_no_fence_meets_the_boards_own_fence_and_says_so(tmp_path):
    """The paper slalom's boat starts at home; the SITL's fence is a 30 m circle round it
    (FENCE_ENABLE=1, FENCE_RADIUS=30, FENCE_ACTION 1: RTL) and the mission knows nothing of
    it. The board takes the boat in RTL past 30 m with its own words; the companion says the
    fence took it (not a pilot), exit 3, one release and no mode change of its own."""
    flight = fly_e2e("paper-slalom.yaml", tmp_path,
                     sitl_extra=["--param", "FENCE_ENABLE=1", "--param", "FENCE_RADIUS=30"])
    assert flight.returncode == 3, flight.stdout
    summary = flight.summary()
    assert summary["reason"] == ("the autopilot took the boat in RTL: fence breached "
                                 "(Circle fence breached)")
    assert summary["taken by"] == ("the autopilot, on a fence breach (mode RTL): "
                                   "Circle fence breached")
    passed, total = flight.gates()
    assert 0 < passed < total  # some of the course, then the fence
    assert "pilot took over" not in flight.stdout
    assert any("Circle fence breached" in line and "mode RTL" in line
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
