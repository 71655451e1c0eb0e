"""The picture of a run, as the paper's Figure 4 shows it (path, gates, trajectory, wind
arrow), with the cross-track error over time under it. Draws to a PNG file, headless."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from companion.mission import Mission

__all__ = ["plot_run"]


def plot_run(
    mission: Mission,
    t: np.ndarray,
    x1: np.ndarray,
    x2: np.ndarray,
    out: str | Path,
    title: str | None = None,
) -> None:
    """Draw one boat's run of ``mission`` to the PNG ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, ax_err) = plt.subplots(
        2, 1, figsize=(11, 7.5), gridspec_kw={"height_ratios": [3, 1.2]}, constrained_layout=True
    )
    lo, hi = float(np.min(x1)), float(np.max(x1))
    for g in mission.gates:
        lo, hi = min(lo, g.center[0]), max(hi, g.center[0])
    margin = 0.05 * (hi - lo + 1.0)
    _draw_path(ax, mission, lo - margin, hi + margin, x2)
    for i, gate in enumerate(mission.gates):
        (l1, l2), (r1, r2) = gate.ends
        ax.plot([l1, r1], [l2, r2], color="tab:blue", lw=3, solid_capstyle="round")
        ax.annotate(str(i), gate.center, textcoords="offset points", xytext=(4, 6),
                    color="tab:blue", fontsize=8)
    ax.plot(x1, x2, color="black", lw=1.2, label="boat")
    ax.plot(x1[0], x2[0], "o", color="black", ms=4)
    if mission.wind is not None:
        _wind_arrow(ax, mission)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x1 [m]")
    ax.set_ylabel("x2 [m]")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(title or mission.name)
    ax.grid(alpha=0.3)

    ax_err.plot(t, mission.field.cross_track(x1, x2), color="tab:red", lw=1)
    ax_err.set_xlabel("t [s]")
    ax_err.set_ylabel("cross-track [m]")
    ax_err.grid(alpha=0.3)
    fig.savefig(out, dpi=110)
    plt.close(fig)


def _draw_path(ax, mission: Mission, lo: float, hi: float, x2: np.ndarray) -> None:
    field = mission.field
    if mission.path_kind == "sine":
        s = np.linspace(lo, hi, 2000)
        ax.plot(s, field.path_x2(s), color="magenta", lw=1.5, label="path")
    elif mission.path_kind == "line":
        (a1, a2), (b1, b2) = field.start, field.end
        ax.plot([a1, b1], [a2, b2], color="magenta", lw=1.5, label="path")
    elif mission.path_kind == "through_gates":
        pts = field.points(lead_m=max(0.0, field.gates[0].center[0] - lo))
        ax.plot(pts[:, 0], pts[:, 1], color="magenta", lw=1.5, label="path")
    else:
        cycle = field.limit_cycle()
        closed = np.vstack([cycle, cycle[:1]])
        ax.plot(closed[:, 0], closed[:, 1], color="magenta", lw=1.5, label="limit cycle")


def _wind_arrow(ax, mission: Mission) -> None:
    wind = mission.wind
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    length = 0.08 * max(x1 - x0, y1 - y0)
    cx, cy = x0 + 0.08 * (x1 - x0), y1 - 0.15 * (y1 - y0)
    dx, dy = length * math.cos(wind.toward), length * math.sin(wind.toward)
    ax.annotate("", xy=(cx + dx / 2, cy + dy / 2), xytext=(cx - dx / 2, cy - dy / 2),
                arrowprops={"arrowstyle": "-|>", "color": "tab:cyan", "lw": 2})
    ax.text(cx, cy + 0.6 * length, f"wind {wind.speed:g} m/s", color="tab:cyan",
            ha="center", fontsize=8)
