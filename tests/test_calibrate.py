"""slalom calibrate against the SITL, and what calibration buys on the realistic boat."""

from __future__ import annotations

import math
import re
import subprocess
import sys

import pytest

from companion.app.calibrate import Sample, fit_rudder
from companion.core.law import RUDDER_MAX
from tests.e2e import fly
from tests.sitl_process import ROOT, SitlProcess, free_udp_port


def _calibrate(tmp_path, model: str, wind: str, extra=()) -> tuple[int, str]:
    port = free_udp_port()
    args = ["--home", "48.39,-4.48,0,90", "--wind", wind, "--model", model, "--lockstep",
            *extra]
    with SitlProcess(args, links=[f"udpout:127.0.0.1:{port}"]):
        proc = subprocess.run(
            [sys.executable, "-m", "companion.app.cli", "calibrate", "--connect",
             f"udpin:127.0.0.1:{port}", "--arm", "--lockstep", "--tlog",
             str(tmp_path / "cal.tlog")],
            capture_output=True, text=True, timeout=120, cwd=ROOT)
    return proc.returncode, proc.stdout + proc.stderr


def _effectiveness(out: str) -> float:
    found = re.search(r"rudder effectiveness ([\d.]+) rad/m", out)
    assert found is not None, out
    return float(found.group(1))


@pytest.mark.e2e
@pytest.mark.parametrize(("model", "wind", "truth", "tol"),
                         [("paper", "2,0", 0.2, 0.05), ("realistic", "3,0", 1.0, 0.15)])
def test_calibrate_measures_the_boats_turn_rate(tmp_path, model, wind, truth, tol):
    code, out = _calibrate(tmp_path, model, wind)
    assert code == 0, out
    assert _effectiveness(out) == pytest.approx(truth, rel=tol)
    assert f"rudder_effectiveness: {_effectiveness(out):.3f}" in out
    assert "REVERSED" not in out
    # the trim runs (issue 20): the fastest angle of attack on this beam reach, to paste
    found = re.search(r"sail_ideal_deg: (\d+)", out)
    assert found is not None, out
    if model != "paper":  # the model's own best there (its table: 20 deg near |AWA| 50)
        assert 15 <= int(found.group(1)) <= 25, out


@pytest.mark.e2e
def test_calibrate_finds_a_reversed_rudder(tmp_path):
    code, out = _calibrate(tmp_path, "paper", "2,0", ["--param", "SERVO1_REVERSED=1"])
    assert code == 0, out
    assert "the rudder is REVERSED" in out
    assert "reversed: true" in out
    assert _effectiveness(out) == pytest.approx(0.2, rel=0.05)


def test_fit_recovers_a_known_effectiveness_and_sign():
    step = 0.25 * RUDDER_MAX
    samples = [Sample(i * 0.1, u, 2.0, 0.7 * 2.0 * math.sin(2 * u))
               for i, u in enumerate([step] * 10 + [0.0] * 5 + [-step] * 10)]
    cal = fit_rudder(samples)  # turn rate +k v sin 2u: the boat turns against the command
    assert cal.reversed and cal.effectiveness == pytest.approx(0.7)
    assert cal.residual == pytest.approx(0.0, abs=1e-12)


@pytest.mark.e2e
def test_calibrated_companion_sails_the_realistic_slalom_uncalibrated_lags(tmp_path):
    """After calibration (about 1.0 rad/m) every gate is passed closely; with the paper's
    rho2 = 0.2 the law believes the rudder five times weaker than it is, saturates it, and
    the boat lags the path by several times the calibrated error."""
    code, out = _calibrate(tmp_path, "realistic", "3,0")
    assert code == 0, out
    k = _effectiveness(out)
    good = fly("realistic-slalom.yaml", tmp_path / "calibrated",
               companion_extra=["--rudder-effectiveness", f"{k}"])
    bad = fly("realistic-slalom.yaml", tmp_path / "uncalibrated",
              companion_extra=["--rudder-effectiveness", "0.2"])
    assert good.returncode == 0, good.stdout
    passed, total = good.gates()
    assert passed == total == 6
    assert good.rms() < 0.5
    assert bad.rms() > 3.0 * good.rms()


@pytest.mark.e2e
def test_calibrate_refused_leaves_the_board_as_it_was(tmp_path):
    """A board in ACRO is refused, and the refusal switches no mode and sends no command."""
    from tests.e2e import read_tlog
    from tests.sitl_client import mavlink

    code, out = _calibrate(tmp_path, "paper", "2,0", ["--param", "INITIAL_MODE=1"])
    assert code == 3
    assert "the vehicle is in ACRO, not MANUAL" in out
    frames = read_tlog(tmp_path / "cal.tlog")
    assert [f for f in frames if not f.ours and f.msg.get_type() == "HEARTBEAT"
            and f.msg.custom_mode == 1]  # the board's ACRO is in the tlog
    assert not [f for f in frames if f.ours and f.msg.get_type() == "COMMAND_LONG"
                and f.msg.command == mavlink.MAV_CMD_DO_SET_MODE]
    assert not [f for f in frames if f.ours and f.msg.get_type() == "RC_CHANNELS_OVERRIDE"
                and f.msg.chan1_raw not in (0, 65535, 1500)]


def test_calibrate_counts_a_refused_sample_stale_at_once_as_the_loop_does():
    """The loop's doubt, not only the age: refused from t = 1 s, the safe command goes out on
    the first cycle that sees it, and after release_after the calibration stops saying why."""
    import threading

    from companion.app.calibrate import manoeuvre
    from companion.core.frames import Wind
    from companion.link.base import LinkError
    from tests.test_loop_rules import FRAME, FakeClock, FakeLink
    from tests.test_loop_trust import REFUSED, DoubtedBoat

    boat, link = DoubtedBoat(refused=lambda t: t > 1.0), FakeLink()
    clock = link.clock = FakeClock(boat, link)
    events: list[str] = []
    with pytest.raises(LinkError) as err:
        manoeuvre(link, FRAME, Wind(2.0, 0.0), clock, threading.Event(), on_event=events.append)
    assert re.fullmatch(rf"telemetry not trusted during calibration for 2\.[01] s "
                        rf"\({re.escape(REFUSED)}\)", str(err.value)), err.value
    assert link.when("safe")[0] == pytest.approx(1.1)
    assert f"{REFUSED}: rudder centred, sail eased" in events


def test_a_reversed_rudder_on_ardupilot_gives_the_boards_whole_channel_to_paste():
    import yaml

    from companion.app.calibrate import Calibration
    from companion.link.actuators import Channel, PwmMap

    board = PwmMap(rudder=Channel(2, 1100, 1490, 1900, reversed=False),
                   sail=Channel(3), deadzone=25)
    lines = Calibration(0.5, True, 0.01, 40).mission_lines(board)
    pasted = yaml.safe_load("\n".join(lines))
    assert pasted["companion"] == {"rudder": {"channel": 2, "min_us": 1100, "trim_us": 1490,
                                              "max_us": 1900, "reversed": True},
                                   "deadzone_us": 25}
    flipped = PwmMap(rudder=Channel(2, 1100, 1490, 1900, reversed=True), sail=Channel(3))
    pasted = yaml.safe_load("\n".join(Calibration(0.5, True, 0.01, 40).mission_lines(flipped)))
    assert pasted["companion"]["rudder"]["reversed"] is False  # the board's, undone


def test_a_reversed_rudder_on_px4_is_reversed_in_px4s_parameters_not_the_mission():
    import yaml

    from companion.app.calibrate import Calibration

    lines = Calibration(0.5, True, 0.01, 40).mission_lines(None)
    assert "companion" not in yaml.safe_load("\n".join(lines))  # nothing Px4Link would ignore
    text = "\n".join(lines)
    assert "PWM_MAIN_REV" in text and "PWM_AUX_REV" in text


def test_the_fastest_trim_run_is_kept_and_pasted():
    import yaml

    from companion.app.calibrate import Calibration, TrimRun, best_trim
    from companion.link.base import LinkError

    runs = [TrimRun(math.radians(a), v, math.radians(55.0))
            for a, v in ((10, 1.9), (15, 2.1), (20, 2.25), (25, 2.2), (30, 2.0))]
    assert best_trim(runs).ideal == pytest.approx(math.radians(20.0))
    pasted = yaml.safe_load("\n".join(Calibration(1.0, False, 0.01, 40).with_trim(runs)
                                      .mission_lines(None)))
    assert pasted["controller"] == {"rudder_effectiveness": 1.0, "sail_ideal_deg": 20}
    with pytest.raises(LinkError, match="no way"):
        best_trim([TrimRun(0.2, 0.0, 1.0)])
