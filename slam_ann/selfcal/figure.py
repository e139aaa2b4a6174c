"""``selfcal.png``: the correction each self-calibration iteration learned, against the
wall-calibrated and the true curve (matplotlib Agg, no pyplot state)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from slam_ann.io.atomic import atomic_path


@dataclass(frozen=True, eq=False)
class Curve:
    """One line of the figure: ``reading (G,)`` m and ``correction (G,)`` m (corrected - reading);
    ``label`` names it in the legend."""

    label: str
    reading: np.ndarray
    correction: np.ndarray


def plot_corrections(
    learned: list[Curve],
    path: str | Path,
    wall: Curve | None = None,
    true: Curve | None = None,
    span: tuple[float, float] | None = None,
    pair_density: tuple[np.ndarray, np.ndarray] | None = None,
) -> Path:
    """Write the figure to ``path`` (PNG, atomically): every ``learned`` curve (one per
    iteration), ``wall`` dashed, ``true`` black; ``span`` shades the distances the comparison
    covers; ``pair_density = (bin_edges (E,), counts (E-1,))`` of the kept pairs' readings is drawn
    below, so the reader sees where the curve is data and where extrapolation."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.5, 5.5))
    FigureCanvasAgg(fig)
    if pair_density is not None:
        ax, axd = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    else:
        ax, axd = fig.subplots(1, 1), None
    for i, c in enumerate(learned):
        ax.plot(c.reading, 1000 * c.correction, color=f"C{i}", lw=1.6, label=c.label)
    if wall is not None:
        ax.plot(wall.reading, 1000 * wall.correction, "k--", lw=1.4, label=wall.label)
    if true is not None:
        ax.plot(
            true.reading, 1000 * true.correction, color="k", lw=2.2, alpha=0.6, label=true.label
        )
    if span is not None:
        ax.axvspan(*span, color="0.92", zorder=0)
    ax.axhline(0.0, color="0.6", lw=0.8)
    ax.set_ylabel("correction = corrected - reading (mm)")
    ax.set_title("self-calibrated range correction")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    if axd is not None:
        edges, counts = pair_density
        axd.stairs(counts, edges, fill=True, color="0.5")
        axd.set_ylabel("pairs")
        axd.set_xlabel("reading (m)")
    else:
        ax.set_xlabel("reading (m)")
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")
    return Path(path)
