"""The picture of a run, as the paper's Figure 4 shows it (path, gates, trajectory, wind
arrow), with the cross-track error over time under it; a course of gates and marks drawn as
such (marks as buoys with their side and clearance, the legs' straight lines, the turns that
go wide); for a boat that tacks, the beats, the
tacks and the recoveries from irons marked on it. And the wind rose of a sweep. Draws to PNG
files, headless.

A live run's picture is drawn from its record file (:func:`plot_record`), read a row at a
time for the columns drawn only: a run of any length keeps no rows in memory while it flies,
and its picture costs at most :data:`MAX_POINTS` samples.
"""

from __future__ import annotations

import csv
import math
from array import array
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, cast

import numpy as np

from companion.app import records
from companion.core.fields import LineField, SineSlalomField, VanDerPolField
from companion.core.frames import Wind
from companion.core.gate_path import GatePathField
from companion.core.gates import Gate
from companion.core.marks import PORT, STARBOARD, Mark
from companion.core.metrics import tacks as eye_crossings
from companion.core.race import RaceCourse
from companion.core.tacking import BEAT, RECOVER  # the record's ``mode`` column
from companion.mission import Mission
from companion.mission.fence_file import laid_fence

if TYPE_CHECKING:
    from matplotlib.axes import Axes

__all__ = ["MAX_POINTS", "Track", "plot_record", "plot_run", "plot_sweep", "read_track"]

# samples drawn at most: 5.5 hours at 10 Hz in full; a longer record is thinned evenly (every
# change of the guidance's mode or tack kept), so its picture costs a few MB whatever its length
MAX_POINTS = 200_000
_DRAWN = ("t_s", "x1_m", "x2_m", "mode", "tack", "cross_track_m", "heading_rad",
          "wind_toward_rad")


@dataclass(frozen=True)
class Track:
    """What a picture draws of a record: its columns (NaN where blank), thinned to
    :data:`MAX_POINTS` at most."""

    mission_path: str
    t: np.ndarray  # [s]
    x1: np.ndarray  # [m]
    x2: np.ndarray  # [m]
    mode: np.ndarray
    tack: np.ndarray
    cross_track: np.ndarray  # [m]
    heading: np.ndarray  # [rad]
    wind_toward: np.ndarray  # [rad]


def _count_lines(path: str | Path) -> int:
    with open(path, "rb") as src:
        return sum(chunk.count(b"\n") for chunk in iter(lambda: src.read(1 << 16), b""))


def read_track(path: str | Path, max_points: int = MAX_POINTS) -> Track:
    """The drawn columns of the record ``path`` (as :func:`companion.app.records.read_record`
    reads it), a row at a time; raises ValueError with a one-line reason if it is not one."""
    stride = max(1, math.ceil((_count_lines(path) - 2) / max_points))
    with open(path, encoding="utf-8", newline="") as src:
        first = src.readline()
        if not first.startswith(records._HEADER):  # records.py's own first line
            raise ValueError(f"{path}: not a slalom-companion record (no "
                             f"'{records._HEADER.strip()}' first line)")
        reader = csv.reader(src)
        names = next(reader, [])
        missing = [c for c in _DRAWN[:3] if c not in names]
        if missing:
            raise ValueError(f"{path}: missing columns {', '.join(missing)}")
        where = [names.index(c) if c in names else None for c in _DRAWN]
        cols = [array("d") for _ in _DRAWN]
        kept: tuple[float | None, ...] | None = None  # the last kept row's mode and tack
        for line, row in enumerate(reader, start=3):
            values = [_number(path, line, row, i) for i in where]
            turn = tuple(None if math.isnan(v) else v for v in values[3:5])
            if (line - 3) % stride and turn == kept:
                continue
            kept = turn
            for col, v in zip(cols, values, strict=True):
                col.append(v)
    if not cols[0]:
        raise ValueError(f"{path}: no samples: the run ended before its first control cycle "
                         "was written")
    return Track(first[len(records._HEADER):].strip(), *(np.frombuffer(c) for c in cols))


def _number(path: str | Path, line: int, row: list[str], i: int | None) -> float:
    value = row[i] if i is not None and i < len(row) else ""
    try:
        return float(value) if value else math.nan
    except ValueError:
        raise ValueError(f"{path}:{line}: column {_DRAWN[i or 0]}: not a number: "
                         f"{value!r}") from None


def plot_record(mission: Mission, path: str | Path, out: str | Path,
                title: str | None = None) -> None:
    """Draw the run recorded in ``path`` (a live run's or a simulation's record) to the PNG
    ``out``, from the file: the rows are never all in memory."""
    track = read_track(path)
    plot_run(mission, track.t, track.x1, track.x2, out, title=title, mode=track.mode,
             tack=track.tack, cross_track=track.cross_track, heading=track.heading,
             wind_toward=(track.wind_toward if np.isfinite(track.wind_toward).any()
                          else mission.wind.toward if mission.wind is not None else None))



def plot_run(
    mission: Mission,
    t: np.ndarray,
    x1: np.ndarray,
    x2: np.ndarray,
    out: str | Path,
    title: str | None = None,
    mode: np.ndarray | None = None,
    tack: np.ndarray | None = None,
    cross_track: np.ndarray | None = None,
    heading: np.ndarray | None = None,
    wind_toward: np.ndarray | float | None = None,
) -> None:
    """Draw one boat's run of ``mission`` to the PNG ``out``; ``mode`` and ``tack`` (the
    guidance's, per sample; None or all NaN for a boat that does not tack) mark the beats,
    the tacks and the recoveries from irons; ``cross_track`` (a record's, per sample; NaN
    where not known) saves working it out again; ``heading`` and ``wind_toward`` (per sample,
    or the wind a float) place the tacks, the bow through the wind's eye in any mode
    (:func:`companion.core.metrics.tacks`). Samples without a position (a live record's
    stale cycles) are left out."""
    import matplotlib

    known = np.isfinite(np.asarray(x1, float)) & np.isfinite(np.asarray(x2, float))
    if not known.all():
        t, x1, x2 = np.asarray(t)[known], np.asarray(x1)[known], np.asarray(x2)[known]
        mode = None if mode is None else np.asarray(mode)[known]
        tack = None if tack is None else np.asarray(tack)[known]
        cross_track = None if cross_track is None else np.asarray(cross_track)[known]
        heading = None if heading is None else np.asarray(heading)[known]
        if isinstance(wind_toward, np.ndarray):
            wind_toward = wind_toward[known]
    if cross_track is None or not np.isfinite(cross_track).all():
        cross_track = np.asarray(mission.field.cross_track(x1, x2), dtype=float)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, ax_err) = plt.subplots(
        2, 1, figsize=(11, 7.5), gridspec_kw={"height_ratios": [3, 1.2]}, constrained_layout=True
    )
    tacking = mode is not None and tack is not None and bool(np.isfinite(mode).any())
    _draw_course(ax, mission, x1, x2, title)
    if mode is not None and tack is not None and tacking:
        _mark_tacking(ax, x1, x2, np.asarray(mode, float))
    if heading is not None and wind_toward is not None:
        _mark_tacks(ax, x1, x2, heading, wind_toward)
    ax.legend(loc="upper right", fontsize=8)
    _draw_error(ax_err, t, cross_track, np.asarray(mode, float) if tacking else None)
    fig.savefig(out, dpi=110)
    plt.close(fig)


def _draw_course(ax: Axes, mission: Mission, x1: np.ndarray, x2: np.ndarray,
                 title: str | None) -> None:
    """The path, the gates, the boat's track and the wind, as in the paper's Figure 4."""
    lo, hi = float(np.min(x1)), float(np.max(x1))
    for g in mission.gates:
        lo, hi = min(lo, g.center[0]), max(hi, g.center[0])
    margin = 0.05 * (hi - lo + 1.0)
    _draw_path(ax, mission, lo - margin, hi + margin, x2)
    _draw_fence(ax, mission)
    if mission.race is not None:
        _draw_items(ax, mission.race)
    else:
        for i, gate in enumerate(mission.gates):
            _draw_gate(ax, gate, str(i + 1))
    ax.plot(x1, x2, color="black", lw=1.2, label="boat")
    ax.plot(x1[0], x2[0], "o", color="black", ms=4)
    if mission.wind is not None:
        _wind_arrow(ax, mission.wind)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x1 [m]")
    ax.set_ylabel("x2 [m]")
    ax.set_title(title or mission.name)
    ax.grid(alpha=0.3)


def _draw_fence(ax: Axes, mission: Mission) -> None:
    """The fence (issue 22): each inclusion zone's line in dark green, each exclusion zone
    shaded brown; the margin the course keeps from each, dotted; and each leg routed round
    the exclusion zones as the straight segments over the vertices it turns at (purple)."""
    import matplotlib.patches as patches

    fence = laid_fence(mission)
    for k, zone in enumerate(fence.zones):
        colour = "darkgreen" if zone.inclusion else "saddlebrown"
        label = "fence" if k == 0 else None
        for shape, style in ((zone, "-"), (zone.kept_clear(fence.margin), ":")):
            patch = (patches.Circle(shape.center, shape.radius) if shape.center is not None
                     else patches.Polygon(shape.vertices, closed=True))
            patch.set(fill=not zone.inclusion and style == "-", alpha=0.35 if style == "-" and
                      not zone.inclusion else 0.9, ec=colour, fc=colour, ls=style, lw=1.2,
                      label=label if style == "-" else None)
            ax.add_patch(patch)
    race = mission.race
    for k, leg in enumerate(race.routes if race is not None else ()):
        pts = np.array([leg.ends[0], *leg.via, leg.ends[1]], dtype=float)
        ax.plot(pts[:, 0], pts[:, 1], "--", color="purple", lw=1.0, marker=".",
                label="routed round the fence" if k == 0 else None)
        ax.annotate(f"routed +{leg.extra_m:.1f} m", (float(pts[1, 0]), float(pts[1, 1])),
                    textcoords="offset points", xytext=(4, -10), color="purple", fontsize=7)


def _draw_gate(ax: Axes, gate: Gate, label: str) -> None:
    (l1, l2), (r1, r2) = gate.ends
    ax.plot([l1, r1], [l2, r2], color="tab:blue", lw=3, solid_capstyle="round")
    ax.annotate(label, gate.center, textcoords="offset points", xytext=(4, 6),
                color="tab:blue", fontsize=8)


# a mark left to port is drawn red, to starboard green: the colours of a boat's side lights
_SIDE_COLOURS = {PORT: "tab:red", STARBOARD: "tab:green"}


def _draw_items(ax: Axes, race: RaceCourse) -> None:
    """A course's items as what they are (issue 20): the legs' straight lines from item to
    item (dashed), each gate as its line, each mark as a buoy with its clearance's circle in
    the colour of the side it is left on (port red, starboard green) and an arrow round it
    the way it is rounded; and the path of each turn that goes wide drawn over in gold."""
    items = race.items
    centres = np.array([it.center for it in items] + ([items[0].center] if race.laps > 1
                                                      else []), dtype=float)
    ax.plot(centres[:, 0], centres[:, 1], "--", color="gray", lw=0.9, label="legs")
    for i, item in enumerate(items):
        if isinstance(item, Mark):
            _draw_mark(ax, item, f"{i + 1} {item.side_name}")
        else:
            _draw_gate(ax, race.judges[i], str(i + 1))
    per = 60
    pts = race.field.points(per_segment=per)
    for k, wide in enumerate(race.wide):
        a = 0 if wide.after < 0 else race.keys[wide.after]
        b = race.keys[wide.before]
        part = pts[a * per:b * per + 1]
        ax.plot(part[:, 0], part[:, 1], color="goldenrod", lw=2.4, alpha=0.8,
                label="goes wide" if k == 0 else None)
        mid = part[len(part) // 2]
        ax.annotate(f"wide +{wide.extra_m:.0f} m", (float(mid[0]), float(mid[1])),
                    textcoords="offset points", xytext=(4, -10), color="goldenrod",
                    fontsize=7)


def _draw_mark(ax: Axes, mark: Mark, label: str) -> None:
    import matplotlib.patches as patches

    colour = _SIDE_COLOURS[mark.side]
    (cx, cy), r = mark.center, mark.clearance
    ax.add_patch(patches.Circle((cx, cy), r, fill=False, ls=":", color=colour, lw=1.2))
    ax.plot(cx, cy, "o", color=colour, mec="black", mew=0.6, ms=8, ls="none")
    # the way round: an arrow along the circle, counter-clockwise for port
    a0, a1 = 0.25 * math.pi, 0.25 * math.pi + mark.side * 0.6 * math.pi
    ax.annotate("", xy=(cx + r * math.cos(a1), cy + r * math.sin(a1)),
                xytext=(cx + r * math.cos(a0), cy + r * math.sin(a0)),
                arrowprops={"arrowstyle": "-|>", "color": colour, "lw": 1.2,
                            "connectionstyle": f"arc3,rad={0.4 * mark.side}"})
    ax.annotate(f"{label}, {r:g} m clear", (cx, cy), textcoords="offset points",
                xytext=(6, 6), color=colour, fontsize=8)


def _draw_error(ax: Axes, t: np.ndarray, cross_track: np.ndarray,
                mode: np.ndarray | None) -> None:
    """The cross-track error over time; for a boat that tacks, its beats and recoveries
    from irons shaded."""
    ax.plot(t, cross_track, color="tab:red", lw=1)
    if mode is not None:
        for lo_t, hi_t in _spans(t, mode == RECOVER):
            ax.axvspan(lo_t, hi_t, color="tab:purple", alpha=0.25, lw=0)
        for lo_t, hi_t in _spans(t, mode == BEAT):
            ax.axvspan(lo_t, hi_t, color="tab:orange", alpha=0.12, lw=0)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("cross-track [m]")
    ax.grid(alpha=0.3)


def _mark_tacks(ax: Axes, x1: np.ndarray, x2: np.ndarray, heading: np.ndarray,
               wind_toward: np.ndarray | float) -> None:
    """Each tack (the bow through the wind's eye) a triangle."""
    wind = np.asarray(wind_toward, dtype=float)
    known = np.isfinite(np.asarray(heading, float)) & np.isfinite(wind)
    done = np.flatnonzero(eye_crossings(np.where(known, heading, 0.0),
                                        np.where(known, wind, 0.0)) & known)
    if len(done):
        ax.plot(x1[done], x2[done], "^", color="tab:orange", mec="black", mew=0.5, ms=6,
                ls="none", label=f"tack ({len(done)})")


def _mark_tacking(ax: Axes, x1: np.ndarray, x2: np.ndarray, mode: np.ndarray) -> None:
    """Beats drawn over the track in orange, each recovery from irons purple with a cross
    where it began."""
    beat = np.where(mode == BEAT, x2, np.nan)
    if np.isfinite(beat).any():
        ax.plot(x1, beat, color="tab:orange", lw=1.6, label="beating")
    rec = np.where(mode == RECOVER, x2, np.nan)
    if np.isfinite(rec).any():
        starts = np.flatnonzero((mode[1:] == RECOVER) & (mode[:-1] != RECOVER)) + 1
        if mode[0] == RECOVER:
            starts = np.concatenate([[0], starts])
        ax.plot(x1, rec, color="tab:purple", lw=2.2, label="out of irons")
        ax.plot(x1[starts], x2[starts], "X", color="tab:purple", mec="black", mew=0.5, ms=7,
                ls="none", label=f"in irons ({len(starts)})")


def _spans(t: np.ndarray, on: np.ndarray) -> list[tuple[float, float]]:
    """The time intervals where ``on`` holds."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(int), [0]])))
    return [(float(t[a]), float(t[min(b, len(t) - 1)])) for a, b in zip(edges[::2],
                                                                          edges[1::2],
                                                                          strict=True)]


def plot_sweep(result, out: str | Path, title: str | None = None,
               course_deg: float | None = None, course_label: str = "course\nahead") -> None:
    """The wind rose of a :class:`companion.sim.sweep.Sweep`: for each direction the wind
    comes from (compass, north up, clockwise) and each speed, the gates passed (left) and the
    time to the last gate (right; a missed gate leaves a gap and a cross on the rim).
    ``course_deg``: the compass direction the course runs toward, drawn dashed (a wind from
    there is dead ahead) and labelled ``course_label``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_g, ax_t) = plt.subplots(1, 2, figsize=(12, 6.2),
                                     subplot_kw={"projection": "polar"},
                                     constrained_layout=True)
    theta = np.radians(np.append(result.directions, result.directions[0] + 360.0))
    colors = plt.cm.viridis(np.linspace(0.1, 0.85, len(result.speeds)))
    for j, (speed, color) in enumerate(zip(result.speeds, colors, strict=True)):
        passed = np.append(result.passed[:, j], result.passed[0, j])
        time = np.append(result.time[:, j], result.time[0, j])
        ax_g.plot(theta, passed, "o-", color=color, ms=4, lw=1.2, label=f"{speed:g} m/s")
        ax_t.plot(theta, time, "o-", color=color, ms=4, lw=1.2, label=f"{speed:g} m/s")
    noun = result.noun
    a_miss = "a gate missed" if noun == "gates" else "an item missed"
    finite = result.time[np.isfinite(result.time)]
    top = 1.08 * float(finite.max()) if finite.size else 1.0
    ax_t.set_ylim(0, top)
    for j, color in enumerate(colors):  # a gate missed: a cross on the rim, the speed's colour
        missed = np.flatnonzero(~np.isfinite(result.time[:, j]))
        if len(missed):
            ax_t.plot(np.radians(result.directions[missed]), np.full(len(missed), 0.97 * top),
                      "X", color=color, mec="tab:red", mew=1.2, ms=8, ls="none",
                      label=f"{result.speeds[j]:g} m/s: {a_miss}", clip_on=False)
    ax_g.set_ylim(0, result.gates + 0.5)
    ax_g.set_yticks(range(0, result.gates + 1, max(1, result.gates // 3)))
    for ax, what in ((ax_g, f"{noun} passed (of {result.gates})"),
                     (ax_t, f"time to the last {noun[:-1]} [s]")):
        if course_deg is not None:
            top = ax.get_ylim()[1]
            ax.plot([math.radians(course_deg)] * 2, [0, top], "--", color="gray", lw=1)
            ax.annotate(course_label, (math.radians(course_deg), 0.82 * top),
                        color="gray", fontsize=8, ha="center", va="center",
                        bbox={"fc": "white", "ec": "none", "alpha": 0.7, "pad": 1})
        ax.set_theta_zero_location("N")
        ax.set_theta_direction(-1)
        ax.set_title(what, fontsize=10)
        ax.grid(alpha=0.4)
    ax_t.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8, title="wind")
    ok = int((result.passed == result.gates).sum())
    fig.suptitle(title or f"{result.mission.name}: the wind from each direction (compass, "
                 f"where it comes from); all gates in {ok} of {result.passed.size} winds",
                 fontsize=11)
    fig.savefig(out, dpi=110)
    plt.close(fig)


def _draw_path(ax: Axes, mission: Mission, lo: float, hi: float, x2: np.ndarray) -> None:
    # the loader makes the field of each path kind (companion.mission.loader)
    if mission.path_kind == "sine":
        s = np.linspace(lo, hi, 2000)
        sine = cast(SineSlalomField, mission.field)
        ax.plot(s, sine.path_x2(s), color="magenta", lw=1.5, label="path")
    elif mission.path_kind == "line":
        line = cast(LineField, mission.field)
        (a1, a2), (b1, b2) = line.start, line.end
        ax.plot([a1, b1], [a2, b2], color="magenta", lw=1.5, label="path")
    elif mission.path_kind == "through_gates":
        course = cast(GatePathField, mission.field)
        pts = course.points(lead_m=max(0.0, course.gates[0].center[0] - lo))
        ax.plot(pts[:, 0], pts[:, 1], color="magenta", lw=1.5, label="path")
    else:
        cycle = cast(VanDerPolField, mission.field).limit_cycle()
        closed = np.vstack([cycle, cycle[:1]])
        ax.plot(closed[:, 0], closed[:, 1], color="magenta", lw=1.5, label="limit cycle")


def _wind_arrow(ax: Axes, wind: Wind) -> None:
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    length = 0.08 * max(x1 - x0, y1 - y0)
    cx, cy = x0 + 0.08 * (x1 - x0), y1 - 0.15 * (y1 - y0)
    dx, dy = length * math.cos(wind.toward), length * math.sin(wind.toward)
    ax.annotate("", xy=(cx + dx / 2, cy + dy / 2), xytext=(cx - dx / 2, cy - dy / 2),
                arrowprops={"arrowstyle": "-|>", "color": "tab:cyan", "lw": 2})
    ax.text(cx, cy + 0.6 * length, f"wind {wind.speed:g} m/s", color="tab:cyan",
            ha="center", fontsize=8)
