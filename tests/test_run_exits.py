"""``slalom run`` on its way out, fast: the fake link of tests/test_loop_rules.py behind
cmd_run, the flight itself stood in for, so what is checked is what the run sends after it."""

from __future__ import annotations

import pytest

import companion.app.run as run_module
import companion.app.session as session_module
from companion.app.loop import FlightResult
from companion.app.options import LinkOptions, RunOptions
from companion.app.safety import hand_back
from tests.test_loop_rules import FakeLink


class Closing(FakeLink):
    closed: int = 0

    def close(self) -> None:
        self.closed += 1

    def status(self, text: str, severity: int = 6) -> None: ...

    def named_value(self, name: str, value: float) -> None: ...


def _args(tmp_path) -> RunOptions:
    return RunOptions(mission="paper-slalom", link=_link(), out=str(tmp_path))


def _link() -> LinkOptions:
    return LinkOptions(connect="udpin:127.0.0.1:9", timeout=1.0)


@pytest.fixture
def fake_run(monkeypatch):
    """cmd_run against a fake link whose flight hands back at once; the link returned."""
    link = Closing()
    monkeypatch.setattr(run_module, "open_link", lambda *a, **k: link)
    monkeypatch.setattr(run_module, "preflight", lambda *a, **k: None)
    monkeypatch.setattr(run_module, "start_fresh", lambda *a, **k: None)
    monkeypatch.setattr(run_module, "_frame", lambda mission: None)

    def fly(mission, link, frame, clock, settings, stop, on_event, on_row, on_course=None):
        result = FlightResult(reason="stopped", handed_back=False, summary=None)
        result.handed_back = hand_back(link, settings.end_mode, result.reason, on_event)
        return result

    monkeypatch.setattr(run_module, "fly", fly)
    return link


class FailingRecord:
    def __init__(self, *a, **k):
        pass

    def __enter__(self):
        return self

    def write(self, row) -> None: ...

    def __exit__(self, *exc) -> None:
        raise OSError(28, "No space left on device")


def test_a_failure_after_the_hand_back_sends_no_second_release(tmp_path, monkeypatch, fake_run):
    monkeypatch.setattr(run_module, "RecordWriter", FailingRecord)
    with pytest.raises(OSError, match="No space left"):
        run_module.cmd_run(_args(tmp_path))
    assert fake_run.sent == [("release",), ("mode", "HOLD")]  # one release, the hand-back's
    assert fake_run.closed == 1


def test_the_signal_handler_only_sets_the_stop_and_the_main_flow_says_it(monkeypatch):
    import signal
    import threading

    said: list[str] = []

    def say(text: str) -> None:  # a print interrupted by the signal: "reentrant call"
        if said and said[-1] == "<printing>":
            raise RuntimeError("reentrant call inside <_io.BufferedWriter name='<stdout>'>")
        said.append(text)

    monkeypatch.setattr(session_module, "say", say)
    stop = threading.Event()
    signals = session_module.Signals(stop)
    said.append("<printing>")
    signals._handle(signal.SIGTERM, None)
    signals._handle(signal.SIGINT, None)
    assert stop.is_set() and said == ["<printing>"]
    said.clear()
    signals.announce()
    signals.announce()
    assert said == ["SIGTERM: stopping as asked"]  # the first signal, once


def test_a_board_map_refused_closes_the_link_it_opened(tmp_path, monkeypatch):
    import companion.link.ardupilot as ardupilot
    from companion.link.base import LinkError
    from companion.mission import load_mission

    link = Closing()  # no parameters: RCMAP_ROLL cannot be read
    monkeypatch.setattr(ardupilot, "ArduPilotLink", lambda *a, **k: link)
    with pytest.raises(LinkError, match="could not read RCMAP_ROLL"):
        run_module.open_link(_link(), load_mission("paper-slalom"), None)
    assert link.closed == 1


def test_an_unexpected_error_laying_the_autopilots_gates_still_closes_the_link(
        tmp_path, monkeypatch, fake_run):
    from companion.mission import load_mission

    class Pending:  # the mission, its gates to come from the autopilot
        gates_pending = True

        def __getattr__(self, name):
            return getattr(load_mission("paper-slalom"), name)

    monkeypatch.setattr(run_module, "load_mission", lambda path, *_: Pending())

    def broken(*a):
        raise RuntimeError("a bug")

    monkeypatch.setattr(run_module, "_autopilot_gates", broken)
    with pytest.raises(RuntimeError, match="a bug"):
        run_module.cmd_run(_args(tmp_path))
    assert fake_run.closed == 1 and fake_run.sent == []


# --- the session's ladder, shared by run and calibrate -------------------------------------

def _session(tmp_path):
    from companion.app.run_files import Records

    return session_module.Session("run", Records(tmp_path))


def _raise(exc: BaseException):
    raise exc


@pytest.mark.parametrize(("stage", "sent"), [("UNTOUCHED", []), ("COMMANDING", [("release",)]),
                                             ("AFTER", [])])
def test_a_link_failure_is_exit_3_and_the_stage_says_what_the_boat_gets(tmp_path, capsys,
                                                                        stage, sent):
    from companion.link.base import LinkError

    link = Closing()
    with _session(tmp_path) as session:
        session.open(lambda: link)
        session.stage = getattr(session_module, stage)
        _raise(LinkError("the board went quiet"))
    assert session.exit == 3 and link.sent == sent and link.closed == 1
    assert capsys.readouterr().err == "slalom run: the board went quiet\n"


def test_a_stop_is_exit_0_said_once_and_the_manoeuvre_is_handed_back(tmp_path, capsys):
    from companion.link.base import Stopped

    link = Closing()
    with _session(tmp_path) as session:
        session.open(lambda: link)
        session.stage = session_module.Stage.handing_back("HOLD", "calibration")
        _raise(Stopped())
    assert session.exit == 0 and link.sent == [("release",), ("mode", "HOLD")]
    out = capsys.readouterr().out
    assert out.count("calibration interrupted: handed back") == 1


def test_bad_input_is_exit_2_and_a_bug_is_raised_on_with_the_channels_released(tmp_path):
    from companion.argtypes import InputError

    link = Closing()
    with _session(tmp_path) as session:
        session.open(lambda: link)
        _raise(InputError("no buoys"))
    assert session.exit == 2 and link.sent == []
    link = Closing()
    with pytest.raises(ZeroDivisionError), _session(tmp_path) as session:
        session.open(lambda: link)
        session.stage = session_module.COMMANDING
        _raise(ZeroDivisionError())
    assert session.exit is None and link.sent == [("release",)] and link.closed == 1


def test_a_taken_over_boat_is_released_never_handed_back(tmp_path):
    from companion.link.base import TakenOver

    link = Closing()
    with _session(tmp_path) as session:
        session.open(lambda: link)
        session.stage = session_module.Stage.handing_back("HOLD", "calibration")
        _raise(TakenOver("the pilot switched to ACRO"))
    assert session.exit == 3 and link.sent == [("release",)]  # no mode change: the pilot's
