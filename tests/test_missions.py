"""Mission files: the shipped ones load; malformed ones give one clear line, never a crash."""

import subprocess
import sys

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from companion.mission import MissionError, load_mission, parse_mission
from tests.conftest import MISSIONS


def _paper_text(missions_dir):
    return (missions_dir / "paper-slalom.yaml").read_text()


def test_shipped_missions_load(missions_dir):
    names = sorted(p.name for p in missions_dir.glob("*.yaml"))
    assert {"paper-slalom.yaml", "dubins-line.yaml", "van-der-pol.yaml"} <= set(names)
    for path in missions_dir.glob("*.yaml"):
        mission = load_mission(path)
        assert mission.name


def test_paper_mission_is_the_papers(missions_dir):
    m = load_mission(missions_dir / "paper-slalom.yaml")
    assert (m.field.amplitude, m.field.wavelength, m.field.gain) == (10.0, 10.0, 0.1)
    assert m.wind.speed == 2.0
    assert m.wind.toward == pytest.approx(-1.5707963, abs=1e-6)  # blowing toward -x2
    assert m.boat.model == "paper" and dict(m.boat.params) == {"rho1": 0.003, "rho2": 0.2,
                                                               "rho3": 3.0}


def _edit(text, old, new):
    assert old in text, old
    return text.replace(old, new, 1)


BAD = [
    # (old, new, key path in the message, words in the message)
    ("  width_m: 3\n", "  width_m: -3\n", "gates.width_m", "greater than 0"),
    ("  speed_mps: 2\n", "  speed_mps: 0\n", "wind.speed_mps", "greater than 0"),
    ("  speed_mps: 2\n", "  speed_mps: .nan\n", "wind.speed_mps", "finite"),
    ("  amplitude_m: 10 ", "  amplitude_m: .inf ", "path.amplitude_m", "finite"),
    ("  gain: 0.1 ", "  gain: fast ", "path.gain", "must be a number"),
    ("  kind: sine\n", "  kind: spiral\n", "path.kind", "one of sine, line, van_der_pol"),
    ("  rho2: 0.2\n", "  rho2: 0.2\n  rho4: 1\n", "boat.rho4", "unknown key"),
    ("wind:\n", "wnd:\n", "wind", "is required (is 'wnd' a typo for it?)"),
    ("  rate_hz: 10\n", "  rate_hz: 500\n", "controller.rate_hz", "between 10 and 50"),
    ("  anticipation: true\n", "  anticipation: maybe\n", "controller.anticipation",
     "true or false"),
    ("  count: 8\n", "  count: 2.5\n", "gates.count", "whole number"),
    ("  x1_m: -10\n", "", "start.x1_m", "is required"),
    ("  model: paper\n", "  model: catamaran\n", "boat.model", "one of"),
    ("  step_s: 0.05\n", "  step_s: 0.5\n", "simulation.step_s", "control period"),
]


@pytest.mark.parametrize(("old", "new", "key", "words"), BAD, ids=[b[2] for b in BAD])
def test_malformed_missions_name_the_key_and_the_line(missions_dir, old, new, key, words):
    text = _edit(_paper_text(missions_dir), old, new)
    with pytest.raises(MissionError) as info:
        parse_mission(text, "bad.yaml")
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith("bad.yaml:")
    assert f" {key}: " in msg and words in msg
    assert info.value.line is not None  # YAML knows where the key stands


def test_a_gate_off_the_path_is_refused(missions_dir):
    text = _edit(_paper_text(missions_dir), """gates:
  place: extrema         # one gate at every crest and trough
  width_m: 3
  count: 8
  first_x1_m: 0
""", """gates:
  - center: [15.708, 10.0]
    width_m: 3
  - center: [47.12, -4.0]
    width_m: 3
""")
    with pytest.raises(MissionError, match=r"bad.yaml:\d+: gates\[1\].center: the gate does not "
                                           r"cross the path"):
        parse_mission(text, "bad.yaml")


def test_broken_yaml_gives_the_line(missions_dir):
    text = _paper_text(missions_dir).replace("  gain: 0.1", "  gain: [0.1", 1)
    with pytest.raises(MissionError, match=r"bad.yaml:\d+: not valid YAML"):
        parse_mission(text, "bad.yaml")


@pytest.mark.e2e
def test_cli_reports_one_line_and_exit_2(tmp_path, missions_dir):
    bad = tmp_path / "bad.yaml"
    bad.write_text(_edit(_paper_text(missions_dir), "  width_m: 3\n", "  width_m: -3\n"))
    for cmd in ("check", "sim"):
        proc = subprocess.run([sys.executable, "-m", "companion.app.cli", cmd, str(bad)],
                              capture_output=True, text=True)
        assert proc.returncode == 2
        assert "Traceback" not in proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and "gates.width_m: must be greater than 0, got -3" in lines[0]
    missing = subprocess.run([sys.executable, "-m", "companion.app.cli", "check",
                              str(tmp_path / "nope.yaml")], capture_output=True, text=True)
    assert missing.returncode == 2 and "cannot read the file" in missing.stderr


# Property-based: any YAML document, and any mutation of a valid one, is either a Mission or
# one MissionError line; nothing else escapes.
scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8))
values = st.recursive(scalars, lambda kids: st.one_of(
    st.lists(kids, max_size=4), st.dictionaries(st.text(max_size=8), kids, max_size=4)),
    max_leaves=12)


def _check(text):
    try:
        parse_mission(text, "fuzz.yaml")
    except MissionError as exc:
        assert "\n" not in str(exc) and str(exc).startswith("fuzz.yaml")


@settings(max_examples=150, deadline=None)
@given(values)
def test_any_yaml_document_never_crashes(doc):
    _check(yaml.safe_dump(doc))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_mutated_paper_mission_never_crashes(data):
    doc = yaml.safe_load(_paper_text(MISSIONS))
    section = data.draw(st.sampled_from(sorted(doc)))
    if isinstance(doc[section], dict):
        key = data.draw(st.sampled_from([*sorted(doc[section]), "extra"]))
        doc[section][key] = data.draw(values)
    else:
        doc[section] = data.draw(values)
    _check(yaml.safe_dump(doc))


@settings(max_examples=100, deadline=None)
@given(st.text(max_size=200))
def test_arbitrary_text_never_crashes(text):
    _check(text)
