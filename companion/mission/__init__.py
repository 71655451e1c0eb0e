"""The mission: what it is (:mod:`.model`), how a file says it (:mod:`.loader`), and the
missions that ship with the package (:mod:`.shipped`)."""

from companion.mission.loader import (
    BOAT_MODELS,
    END_MODES,
    SAILBOATS,
    MissionError,
    load_mission,
    parse_mission,
    placed,
)
from companion.mission.model import (
    BoatSpec,
    Channel,
    CompanionSpec,
    EndSpec,
    Mission,
    Origin,
    Start,
)

__all__ = ["BOAT_MODELS", "END_MODES", "SAILBOATS", "BoatSpec", "Channel", "CompanionSpec",
           "EndSpec", "Mission", "MissionError", "Origin", "Start", "load_mission",
           "parse_mission", "placed"]
