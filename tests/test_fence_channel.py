"""The beating corridor clipped to the fence (issue 22, item 4), and the issue's must-show: a
windward-leeward of two laps in a channel 60 m wide with the wind along it, ``corridor_max_m``
(80 m) wider than the channel. Without the fence the long beats tack 60 m past the channel's
side; with it every tack is inside, the boat never within the margin, every item passed,
offline and against the built-in SITL."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from companion.core.fence import Fence, Zone
from companion.core.fence_guard import TACK_ROOM, tack_off
from companion.core.frames import Wind
from companion.core.guidance import Mode, TackState
from companion.core.law import BoatState
from companion.mission import load_mission
from companion.mission.fence_file import _buoys, _labels, laid_fence
from tests.e2e import fly as fly_e2e
from tests.test_fence_rule import _min_clearance, _sailed

CHANNEL = """\
name: channel
path: {kind: through_gates, laps: 2}
origin: {latitude_deg: 48.3904, longitude_deg: -4.48583}
gates:
  - {center: [0, 0], width_m: 6}                     # the start line, crossed upwind
  - {center: [0, 120], round: port, clearance_m: 6}  # the windward mark
  - {center: [-25, 20], width_m: 6}                  # the leeward gate
wind: {speed_mps: 3, from_compass_deg: 0}            # along the channel
boat: {model: realistic}
sailing: {no_go_deg: 45, corridor_max_m: 80}         # wider than the channel
start: {x1_m: 0, x2_m: -15, heading_deg: 0}
end: {after_last_gate: true, linger_s: 5, duration_s: 1500}
fence:
  margin_m: 2
  polygons:
    - inclusion: true                                # the channel: 60 m wide, x1 -42 .. 18
      vertices_m: [[-42, -60], [18, -60], [18, 200], [-42, 200]]
"""


def _channel(tmp_path: Path) -> Path:
    path = tmp_path / "channel.yaml"
    path.write_text(CHANNEL)
    return path


def test_a_beat_closing_on_a_fence_line_tacks_off_it_within_the_margin_and_room():
    bank = Fence((Zone.polygon([(-30, -100), (30, -100), (30, 100), (-30, 100)], True),))
    north = Wind(3.0, -math.pi / 2)  # from the north: beating toward +x2
    zeta_b = math.radians(55.0)
    beat = TackState(float(Mode.BEAT), -1.0, 0.0)  # q = -1: clockwise of the eye, north-east
    near = BoatState(30.0 - bank.margin - TACK_ROOM + 0.5, 0.0, math.radians(35.0), 1.0)
    assert tack_off(bank, near, north, beat, zeta_b).tack == 1.0
    far = near._replace(x1=near.x1 - 1.0)
    assert tack_off(bank, far, north, beat, zeta_b) == beat
    opening = TackState(float(Mode.BEAT), 1.0, 0.0)  # north-west: away from the east bank
    assert tack_off(bank, near, north, opening, zeta_b) == opening
    following = TackState(float(Mode.FOLLOW), -1.0, 0.0)
    assert tack_off(bank, near, north, following, zeta_b) == following


def test_a_run_closing_on_a_fence_line_gybes_off_it_within_the_margin_and_room():
    """Running at the best downwind angle (RUN, 151 deg off the eye) on a gybe whose course
    closes on a fence line: gybed off it within the margin and room, as a beat tacks; a
    gybe opening from the line, a boat farther off, and a run with no running angle are
    left as they are."""
    bank = Fence((Zone.polygon([(-30, -100), (30, -100), (30, 100), (-30, 100)], True),))
    north = Wind(1.0, -math.pi / 2)  # from the north: running toward -x2
    run_angle = math.radians(151.0)
    # q = -1: eye - 151 deg, south-east (the eye north, +x2): toward the east bank
    run = TackState(float(Mode.RUN), -1.0, 0.0)
    near = BoatState(30.0 - bank.margin - TACK_ROOM + 0.5, 0.0, math.radians(-61.0), 1.0)
    assert math.cos(north.toward + math.pi - run_angle) > 0.0  # that gybe heads east
    assert tack_off(bank, near, north, run, math.radians(55.0), run_angle).tack == 1.0
    assert tack_off(bank, near._replace(x1=near.x1 - 1.0), north, run, math.radians(55.0),
                    run_angle) == run
    opening = TackState(float(Mode.RUN), 1.0, 0.0)  # south-west: away from the east bank
    assert tack_off(bank, near, north, opening, math.radians(55.0), run_angle) == opening
    assert tack_off(bank, near, north, run, math.radians(55.0)) == run  # no running angle


def test_the_channels_items_are_10_m_inside_its_sides(tmp_path):
    mission = load_mission(_channel(tmp_path))
    fence = laid_fence(mission)
    side = fence.zones[0]
    buoys = _buoys(mission, _labels(mission))
    assert min(float(side.clearance(*at)) for _, at in buoys) >= 10.0
    assert all(float(side.clearance(*mark.center)) - mark.clearance >= 10.0
               for mark in mission.race.items if hasattr(mark, "side"))


def test_the_windward_leeward_in_the_channel_tacks_inside_it_offline(tmp_path):
    run = _sailed(load_mission(_channel(tmp_path)))
    assert run.traj.summary().all_gates
    assert run.clearance.min() > run.fence.margin
    assert len(run.at_tacks) >= 8 and run.at_tacks.min() > run.fence.margin  # every tack inside
    assert not run.traj.fence_notes  # the beats kept off the sides: the rule never had to act
    assert run.alone < -10.0  # without the fence, the corridor as wide as it is


@pytest.mark.e2e
def test_the_windward_leeward_in_the_channel_against_the_sitl(tmp_path):
    path = _channel(tmp_path)
    flight = fly_e2e(str(path), tmp_path, timeout=600.0)
    assert flight.returncode == 0, flight.stdout
    assert flight.gates() == (6, 6)
    fence = laid_fence(load_mission(path))
    assert _min_clearance(tmp_path / "run.csv", fence) > fence.margin
