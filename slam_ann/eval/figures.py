"""The report's figures (matplotlib Agg, no pyplot state) and its TensorBoard scalars.

Per condition: the ground truth beside the best and worst trial's map, their difference images
``m - n`` (``slam_ann.eval.map_score.difference_image``), and the per-trial MapScore plot. Maps are
read from disk and drawn on the truth grid through each trial's stored alignment.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from slam_ann.eval.map_score import (
    difference_image,
    estimate_values,
    resample_to_grid,
    truth_values,
)
from slam_ann.eval.markdown import render_markdown
from slam_ann.eval.results import MAPSCORE_KEYS, MapLoader, Report, default_load_map
from slam_ann.grid.spec import OccupancyMap
from slam_ann.io.atomic import atomic_path
from slam_ann.io.tensorboard import summary_writer


def _figure(ncols: int, nrows: int = 1, size=(4.0, 3.6)):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(size[0] * ncols, size[1] * nrows))
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path: Path, dpi: int) -> Path:
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, format="png", dpi=dpi, bbox_inches="tight")
    return path


def _map_image(values: np.ndarray) -> np.ndarray:
    # map_server colours: free white, occupied black, unknown grey (m values in [0, 1]).
    return 1.0 - np.where(np.isnan(values), 0.5, values)


def write_figures(
    report: Report, fig_dir, truth: OccupancyMap, load_map: MapLoader | None = None
) -> dict[str, Path]:
    """Figures: per condition GT | best | worst maps and their difference images, plus the
    per-trial score plot. Maps are read from disk and drawn on the truth grid through each
    trial's stored alignment. Returns ``{caption: path}``."""
    import matplotlib
    from matplotlib.ticker import MaxNLocator

    load_map = load_map or default_load_map
    cfg = report.eval_config()
    msc = cfg.map_score
    dpi = cfg.report.dpi
    fig_dir = Path(fig_dir)
    n = truth_values(truth, msc)
    extent = truth.grid.extent
    out: dict[str, Path] = {}
    for name in report.ordered_names():
        ranked = [t for t in report.conditions[name].ranked() if t.map_yaml is not None]
        if not ranked:
            continue
        picks = [("best", ranked[0]), ("worst", ranked[-1])]
        fig = _figure(3)
        ax = fig.add_subplot(1, 3, 1)
        ax.imshow(_map_image(n), cmap="gray", vmin=0, vmax=1, origin="lower", extent=extent)
        ax.set_title("ground truth")
        diffs = []
        for k, (label, t) in enumerate(picks):
            est = load_map(Path(t.map_yaml))
            pose = t.alignment.pose if t.alignment is not None else (0.0, 0.0, 0.0)
            m = estimate_values(resample_to_grid(est, truth.grid, pose), msc)
            diffs.append((label, t, difference_image(est, truth, msc, pose)))
            ax = fig.add_subplot(1, 3, k + 2)
            ax.imshow(_map_image(m), cmap="gray", vmin=0, vmax=1, origin="lower", extent=extent)
            ax.set_title(f"{label}: {t.name} (MapScore {t.mapscore.overall:.4f})")
        for ax in fig.axes:
            ax.set_xlabel("x (m)")
            ax.set_ylabel("y (m)")
        fig.suptitle(f"{name}: ground truth, best and worst map")
        out[f"{name}: maps"] = _save(fig, fig_dir / f"maps_{name}.png", dpi)

        fig = _figure(2)
        cmap = matplotlib.colormaps["RdBu_r"].with_extremes(bad="0.85")
        for k, (label, t, d) in enumerate(diffs):
            ax = fig.add_subplot(1, 2, k + 1)
            im = ax.imshow(d, cmap=cmap, vmin=-1, vmax=1, origin="lower", extent=extent)
            ax.set_title(f"{label}: m - n ({t.name})")
            ax.set_xlabel("x (m)")
            ax.set_ylabel("y (m)")
        fig.colorbar(im, ax=fig.axes, shrink=0.8, label="m - n (grey: truth unknown)")
        out[f"{name}: difference"] = _save(fig, fig_dir / f"difference_{name}.png", dpi)

    fig = _figure(3, size=(4.0, 3.2))
    for k, key in enumerate(MAPSCORE_KEYS):
        ax = fig.add_subplot(1, 3, k + 1)
        for name in report.ordered_names():
            vals = [getattr(t.mapscore, key) for t in report.conditions[name].trials]
            ax.plot(np.arange(len(vals)), vals, "o", label=name)
        ax.set_title(f"MapScore {key}")
        ax.set_xlabel("trial")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(True, alpha=0.3)
    fig.axes[0].legend(fontsize="small")
    out["per-trial MapScore"] = _save(fig, fig_dir / "scores.png", dpi)
    return out


def write_tensorboard(report: Report, log_dir) -> Path:
    """Log per-trial scores as TensorBoard scalars (``<condition>/<metric>``, step = trial index)
    and report.md as text. Needs the ``tensorboard`` package (a slam-ann dependency)."""
    with summary_writer(log_dir) as writer:
        for name in report.ordered_names():
            for k, t in enumerate(report.conditions[name].trials):
                for key in MAPSCORE_KEYS:
                    v = getattr(t.mapscore, key)
                    if not math.isnan(v):
                        writer.add_scalar(f"{name}/mapscore_{key}", v, k)
                if t.ate is not None:
                    writer.add_scalar(f"{name}/ate_rmse", t.ate.rmse, k)
                if t.occupancy is not None and not math.isnan(t.occupancy.f1):
                    writer.add_scalar(f"{name}/occupied_f1", t.occupancy.f1, k)
        writer.add_text("report", render_markdown(report))
    return Path(log_dir)
