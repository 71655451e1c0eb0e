"""Shared by the race-course tests: a shipped course as another boat, wind or start would sail
it, written as a mission file."""

from __future__ import annotations

from pathlib import Path

import yaml

from tests.sitl_process import ROOT

MISSIONS = ROOT / "missions"
BOATS = ("realistic", "ardupilot")


def variant(name: str, tmp: Path, *, model: str | None = None, wind_from: float | None = None,
            start: tuple[float, float, float] | None = None, **changes: object) -> Path:
    """``missions/NAME.yaml`` with its boat ``model``, its wind's ``from_compass_deg`` or its
    ``start`` (x1 [m], x2 [m], heading [deg]) changed, and any top-level section replaced by
    ``changes``; written under ``tmp``."""
    doc = yaml.safe_load((MISSIONS / f"{name}.yaml").read_text())
    if model is not None:
        doc["boat"] = {"model": model}
    if wind_from is not None:
        doc["wind"]["from_compass_deg"] = wind_from
    if start is not None:
        doc["start"] = {"x1_m": start[0], "x2_m": start[1], "heading_deg": start[2]}
    doc.update(changes)
    tag = "-".join(str(v) for v in (model, wind_from, start) if v is not None) or "same"
    path = tmp / f"{name}-{tag}.yaml".replace(" ", "").replace("(", "").replace(")", "")
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path
