"""The per-cycle CSV record shared by offline simulations and live runs, so that ``slalom plot``
draws either one. One row per sample; SI units and mission-frame radians throughout.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["COLUMNS", "Record", "read_record", "write_record"]

COLUMNS = (
    "t_s", "x1_m", "x2_m", "heading_rad", "speed_mps", "wind_speed_mps", "wind_toward_rad",
    "omega_hat_radps", "rudder_rad", "sail_rad", "rudder_pwm", "sail_pwm", "next_gate",
    "cross_track_m",
)
_HEADER = "# slalom-companion record; mission: "


@dataclass(frozen=True)
class Record:
    mission_path: str
    columns: Mapping[str, np.ndarray]


def write_record(path: str | Path, mission_path: str, rows: Iterable[Mapping[str, float]]) -> int:
    """Write rows (mappings over :data:`COLUMNS`; missing values blank); returns the count."""
    n = 0
    with open(path, "w", newline="", encoding="utf-8") as out:
        out.write(f"{_HEADER}{mission_path}\n")
        writer = csv.DictWriter(out, fieldnames=COLUMNS, extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _fmt(row.get(k)) for k in COLUMNS})
            n += 1
    return n


def _fmt(value: float | None) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    if isinstance(value, int | np.integer):
        return str(int(value))
    return f"{float(value):.6g}"


def read_record(path: str | Path) -> Record:
    """Read a record back; raises ValueError with a one-line reason if it is not one."""
    with open(path, encoding="utf-8") as src:
        first = src.readline()
        if not first.startswith(_HEADER):
            raise ValueError(f"{path}: not a slalom-companion record (no '{_HEADER.strip()}' "
                             "first line)")
        reader = csv.DictReader(src)
        missing = [c for c in ("t_s", "x1_m", "x2_m") if c not in (reader.fieldnames or ())]
        if missing:
            raise ValueError(f"{path}: missing columns {', '.join(missing)}")
        data: dict[str, list[float]] = {c: [] for c in reader.fieldnames or ()}
        for line, row in enumerate(reader, start=3):
            for c, v in row.items():
                try:
                    data[c].append(float(v) if v not in ("", None) else math.nan)
                except (ValueError, KeyError):
                    raise ValueError(f"{path}:{line}: column {c}: not a number: {v!r}") from None
    return Record(first[len(_HEADER):].strip(), {c: np.array(v) for c, v in data.items()})
