"""Race courses over MAVLink (issue 14): the companion against the built-in SITL, lockstep, on
the realistic and the ArduPilot-like boats. The SITL places the boat at the mission's start;
the companion does not read it: it lays the course from where the boat is."""

from __future__ import annotations

import re

import numpy as np
import pytest

from companion.app.records import read_record
from tests.e2e import fly
from tests.race import variant

pytestmark = pytest.mark.e2e


def _items(flight) -> list[str]:
    """The items as the run said them, in order: 'lap 2/2, mark 2/3 (port) rounded'."""
    return re.findall(r"\[companion\] (.+?) (?:passed|rounded) at t = ", flight.stdout)


def _all(flight, total: int) -> None:
    assert flight.returncode == 0, flight.stdout[-3000:]
    assert flight.gates() == (total, total), flight.stdout[-3000:]
    assert "missed" not in flight.passed_line()


@pytest.mark.parametrize(("model", "wind_from"), [("realistic", 180), ("realistic", 0),
                                                  ("ardupilot", 0)])
def test_a_loop_started_beside_its_lead_out(model, wind_from, tmp_path):
    flight = fly(str(variant("loop", tmp_path, model=model, wind_from=wind_from)),
                 tmp_path / "out")
    _all(flight, 6)
    assert _items(flight) == [f"gate {i}/6" for i in range(1, 7)]


@pytest.mark.parametrize("model", ["realistic", "ardupilot"])
def test_a_figure_eight_passes_its_start_line_twice_in_order(model, tmp_path):
    flight = fly(str(variant("figure-eight", tmp_path, model=model)), tmp_path / "out")
    _all(flight, 8)
    assert _items(flight) == [f"gate {i}/8" for i in range(1, 9)]


@pytest.mark.parametrize(("model", "wind_from"), [("realistic", 0), ("ardupilot", 270),
                                                  ("realistic", 135), ("realistic", 240)])
def test_a_windward_leeward_of_two_laps(model, wind_from, tmp_path):
    flight = fly(str(variant("windward-leeward", tmp_path, model=model, wind_from=wind_from)),
                 tmp_path / "out")
    _all(flight, 6)
    assert _items(flight) == [f"lap {lap}/2, {what}" for lap in (1, 2) for what in
                              ("gate 1/3", "mark 2/3 (port)", "gate 3/3")]


@pytest.mark.parametrize(("model", "start"), [("ardupilot", (3.0, 12.0, 90.0)),
                                              ("realistic", (150.0, -130.0, 180.0))],
                         ids=["ahead of the first gate", "200 m away"])
def test_a_boat_that_starts_anywhere(model, start, tmp_path):
    flight = fly(str(variant("windward-leeward", tmp_path, model=model, start=start)),
                 tmp_path / "out")
    _all(flight, 6)
    # the record's distances are to the course the boat sails, its approach included: on the
    # way to the first gate it stays near it, within the tacking corridor's 10 m and a tack's
    # overshoot when it beats (measured to the course as written, the boat 200 m away would
    # have been 150 m and more off)
    record = read_record(tmp_path / "out" / "run.csv").columns
    approach = record["next_gate"] == 0
    assert approach.sum() > 50
    assert float(np.nanmax(record["cross_track_m"][approach])) < 15.0
