import os
import sys
from pathlib import Path

# MAVLink 2 before anything imports pymavlink (it picks its dialect once, at its first import):
# a test module collected early that imports mavutil would otherwise fix MAVLink 1 for all
os.environ.setdefault("MAVLINK20", "1")

import pytest

ROOT = Path(__file__).resolve().parents[1]
MISSIONS = ROOT / "missions"


@pytest.fixture
def missions_dir() -> Path:
    return MISSIONS


@pytest.fixture(autouse=True)
def _no_companion_outlives_its_test():
    """A companion started with tests.e2e.start and left running by a failed test is killed
    here, so it cannot steer a later test's SITL or hold the CPU."""
    yield
    e2e = sys.modules.get("tests.e2e")
    if e2e is not None:
        e2e.kill_leftovers()
