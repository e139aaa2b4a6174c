"""The paper's figures for one trained corrector (matplotlib ``Figure`` objects on an Agg canvas).

- ``error_vs_distance``: mean error (bias) per true distance without and with the corrector,
  with +-1 std bands (test split; held-out distances as separate markers).
- ``std_vs_distance``: the error's std per distance, before and after.
- ``histograms``: error histograms at the test distances nearest 1 m and 3 m, before and after.
- ``training``: train / val / test MSE (and μ for LM) per epoch.

The figures are drawn without pyplot (``matplotlib.figure.Figure`` with a ``FigureCanvasAgg``),
so making them neither switches the process's matplotlib backend nor registers them with pyplot:
a caller's interactive session is left as it was, and a figure is freed with its last reference.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from slam_ann.io.atomic import atomic_path
from slam_ann.sensor.corrector import RangeCorrector
from slam_ann_training.data import DISTANCE_DECIMALS, PreparedData
from slam_ann_training.metrics import corrected

#: Distances (m) of the paper's histograms.
HISTOGRAM_DISTANCES = (1.0, 3.0)
HISTOGRAM_BINS = 40
MM = 1000.0  # figures show errors in millimetres


def _subplots(nrows: int = 1, ncols: int = 1, figsize: tuple[float, float] = (7, 4)):
    # pyplot.subplots without pyplot: a Figure on its own Agg canvas (no global backend).
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    return fig, fig.subplots(nrows, ncols)


def make_figures(
    model: RangeCorrector,
    data: PreparedData,
    metrics: dict[str, Any],
    history: list[dict[str, float]],
) -> dict[str, Any]:
    """``{name: matplotlib Figure}`` (see the module docstring); the caller closes them."""
    figs: dict[str, Any] = {}
    pd = metrics["per_distance"]
    dist = np.array([r["distance"] for r in pd])

    fig, ax = _subplots()
    for key, label, color in (
        ("raw", "without corrector", "tab:red"),
        ("corrected", "with corrector", "tab:blue"),
    ):
        bias = np.array([r[f"{key}_bias"] for r in pd]) * MM
        std = np.array([r[f"{key}_std"] for r in pd]) * MM
        ax.plot(dist, bias, "o-", ms=3, color=color, label=f"{label} (test)")
        ax.fill_between(dist, bias - std, bias + std, color=color, alpha=0.15)
    hpd = metrics.get("heldout_per_distance")
    if hpd:
        hd = np.array([r["distance"] for r in hpd])
        ax.plot(
            hd,
            np.array([r["raw_bias"] for r in hpd]) * MM,
            "x",
            color="tab:red",
            label="without, held-out distances",
        )
        ax.plot(
            hd,
            np.array([r["corrected_bias"] for r in hpd]) * MM,
            "x",
            color="tab:blue",
            label="with, held-out distances",
        )
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set(
        xlabel="true distance (m)",
        ylabel="error (mm), mean ± std",
        title=f"Range error vs distance (H={model.hidden_size})",
    )
    ax.legend(fontsize=8)
    fig.tight_layout()
    figs["error_vs_distance"] = fig

    fig, ax = _subplots()
    ax.plot(
        dist,
        np.array([r["raw_std"] for r in pd]) * MM,
        "o-",
        ms=3,
        color="tab:red",
        label="without corrector",
    )
    ax.plot(
        dist,
        np.array([r["corrected_std"] for r in pd]) * MM,
        "o-",
        ms=3,
        color="tab:blue",
        label="with corrector",
    )
    ax.set(xlabel="true distance (m)", ylabel="error std (mm)", title="Error std vs distance")
    ax.legend(fontsize=8)
    fig.tight_layout()
    figs["std_vs_distance"] = fig

    test = data.test
    cor = corrected(model, test)
    key = np.round(test.d, DISTANCE_DECIMALS)
    values = np.unique(key)
    fig, axes = _subplots(1, len(HISTOGRAM_DISTANCES), figsize=(9, 3.5))
    for ax, target in zip(np.atleast_1d(axes), HISTOGRAM_DISTANCES, strict=True):
        v = values[np.argmin(np.abs(values - target))]
        s = key == v
        raw_e, cor_e = (test.reading[s] - test.d[s]) * MM, (cor[s] - test.d[s]) * MM
        bins = np.histogram_bin_edges(np.concatenate([raw_e, cor_e]), bins=HISTOGRAM_BINS)
        ax.hist(raw_e, bins=bins, alpha=0.5, color="tab:red", label="without")
        ax.hist(cor_e, bins=bins, alpha=0.5, color="tab:blue", label="with")
        ax.axvline(0.0, color="k", lw=0.5)
        ax.set(xlabel="error (mm)", ylabel="readings", title=f"d = {v:g} m (n={int(s.sum())})")
        ax.legend(fontsize=8)
    fig.tight_layout()
    figs["histograms"] = fig

    if history:
        fig, ax = _subplots()
        ep = [h["epoch"] for h in history]
        for k, c in (("train/mse", "k"), ("val/mse", "tab:orange"), ("test/mse", "tab:green")):
            ys = [h.get(k, np.nan) for h in history]
            if np.isfinite(ys).any():
                ax.semilogy(ep, ys, color=c, label=k.split("/")[0])
        ax.set(xlabel="epoch", ylabel="MSE (m²)", title="Training")
        if any("lm/mu" in h for h in history):
            ax2 = ax.twinx()
            ax2.semilogy(ep, [h.get("lm/mu", np.nan) for h in history], ":", color="gray")
            ax2.set_ylabel("μ", color="gray")
        ax.legend(fontsize=8)
        fig.tight_layout()
        figs["training"] = fig
    return figs


def save_figures(figs: dict[str, Any], folder: str | Path) -> list[Path]:
    """Write each figure as ``<folder>/<name>.png`` atomically; returns the paths."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, fig in figs.items():
        path = folder / f"{name}.png"
        with atomic_path(path, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=100, format="png")
        paths.append(path)
    return paths


def close_figures(figs: dict[str, Any]) -> None:
    """Release the figures' memory (pyplot never held them: clearing them is enough)."""
    for fig in figs.values():
        fig.clear()
