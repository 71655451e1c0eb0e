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

__all__ = ["COLUMNS", "Record", "RecordWriter", "read_record", "write_record"]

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


class RecordWriter:
    """Writes rows as they come, flushed every ``flush_every`` rows, so a run that is killed
    still leaves a readable record of all but its last moments."""

    def __init__(self, path: str | Path, mission_path: str, flush_every: int = 10):
        self._out = open(path, "w", newline="", encoding="utf-8")  # noqa: SIM115 - close()
        self._out.write(f"{_HEADER}{mission_path}\n")
        self._writer = csv.DictWriter(self._out, fieldnames=COLUMNS, extrasaction="ignore")
        self._writer.writeheader()
        self._flush_every, self.rows = flush_every, 0

    def write(self, row: Mapping[str, float]) -> None:
        self._writer.writerow({k: _fmt(row.get(k)) for k in COLUMNS})
        self.rows += 1
        if self.rows % self._flush_every == 0:
            self._out.flush()

    def close(self) -> None:
        self._out.close()

    def __enter__(self) -> RecordWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def write_record(path: str | Path, mission_path: str, rows: Iterable[Mapping[str, float]]) -> int:
    """Write rows (mappings over :data:`COLUMNS`; missing values blank); returns the count."""
    with RecordWriter(path, mission_path, flush_every=1000) as writer:
        for row in rows:
            writer.write(row)
        return writer.rows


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
    if not data["t_s"]:
        raise ValueError(f"{path}: no samples: the run ended before its first control cycle "
                         "was written")
    return Record(first[len(_HEADER):].strip(), {c: np.array(v) for c, v in data.items()})
