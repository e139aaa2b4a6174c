"""A width sweep as a table, a plot and ``best.ckpt`` (what ``slam-ann-sweep-summary`` runs).

``summarise(folder)`` reads every run's ``metrics.json`` under the folder (and lists runs that
left ``failed.json``, or a ``.hydra`` folder and nothing else: interrupted), then writes into it
``summary.csv`` / ``.md`` / ``.json``, ``mse_vs_hidden.png``, ``best.ckpt`` and ``best.json``
(see ``slam_ann_training.sweep_summary`` for what each holds). A library module: the sweep
callback and the pipeline call it without importing the app.
"""

from __future__ import annotations

import csv
import io
import json
import math
import shutil
from pathlib import Path
from typing import Any

from slam_ann.errors import DataError, LogFormatError
from slam_ann.io.atomic import atomic_path, write_text_atomic

COLUMNS = (
    "run",
    "status",
    "hidden",
    "optim",
    "seed",
    "test_raw_mse",
    "test_corrected_mse",
    "heldout_raw_mse",
    "heldout_corrected_mse",
    "val_corrected_mse",
    "noise_ratio",
    "epochs",
    "stop_reason",
    "fit_time_s",
    "error",
)
SELECT = {
    "test": "test_corrected_mse",
    "heldout": "heldout_corrected_mse",
    "val": "val_corrected_mse",
}


def _get(d: dict | None, *keys: str) -> Any:
    for k in keys:
        if not isinstance(d, dict):
            return None
        d = d.get(k)
    return d


def collect(folder: str | Path) -> list[dict[str, Any]]:
    """One row per run folder below ``folder`` (``status``: finished, failed or incomplete)."""
    folder = Path(folder)
    rows = []
    run_dirs = set()
    for name in ("metrics.json", "failed.json", ".hydra"):
        run_dirs.update(p.parent for p in folder.rglob(name) if p.parent != folder)
    for run in sorted(run_dirs):
        row: dict[str, Any] = {c: None for c in COLUMNS}
        row["run"] = str(run.relative_to(folder))
        m_path, f_path = run / "metrics.json", run / "failed.json"
        if m_path.is_file():
            try:
                m = json.loads(m_path.read_text())
            except (OSError, ValueError) as err:  # ValueError: bad JSON, or not UTF-8
                row.update(status="failed", error=f"unreadable metrics.json: {err}")
                rows.append(row)
                continue
            if not isinstance(m, dict):
                row.update(status="failed", error="metrics.json is not a JSON object")
                rows.append(row)
                continue
            row.update(
                status="finished",
                hidden=m.get("hidden"),
                optim=m.get("optim"),
                seed=m.get("seed"),
                test_raw_mse=_get(m, "test", "raw_mse"),
                test_corrected_mse=_get(m, "test", "corrected_mse"),
                heldout_raw_mse=_get(m, "heldout", "raw_mse"),
                heldout_corrected_mse=_get(m, "heldout", "corrected_mse"),
                val_corrected_mse=_get(m, "val", "corrected_mse"),
                noise_ratio=_get(m, "noise_floor", "test_ratio"),
                epochs=m.get("epochs"),
                stop_reason=m.get("stop_reason"),
                fit_time_s=m.get("fit_time_s"),
                _noise=_get(m, "noise_floor", "test"),
            )
        elif f_path.is_file():
            try:
                doc = json.loads(f_path.read_text())
            except (OSError, ValueError):
                doc = None
            err = (doc.get("error") if isinstance(doc, dict) else None) or "unreadable failed.json"
            row.update(status="failed", error=err)
        else:
            row.update(status="incomplete")
        if row["hidden"] is None:
            row["hidden"] = _hidden_from_name(run.name)
        rows.append(row)
    rows.sort(key=lambda r: (r["hidden"] is None, r["hidden"] or 0, r["run"]))
    return rows


def _hidden_from_name(name: str) -> int | None:
    for part in name.split(","):
        k, _, v = part.partition("=")
        if k == "model.hidden":
            try:
                return int(v)
            except ValueError:
                return None
    return None


def _fmt(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.4e}" if abs(v) < 1e-2 or abs(v) >= 1e4 else f"{v:.4g}"
    return str(v)


def _plot(rows: list[dict[str, Any]], best: dict[str, Any], path: Path) -> None:
    # A Figure on its own Agg canvas, not pyplot: the process's backend is left as it was.
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    done = [r for r in rows if r["status"] == "finished"]
    fig = Figure(figsize=(7, 4))
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    for optim in sorted({r["optim"] for r in done}):
        rs = sorted((r for r in done if r["optim"] == optim), key=lambda r: r["hidden"])
        hs = sorted({r["hidden"] for r in rs})

        def mean(key, h, rs=rs):
            v = [r[key] for r in rs if r["hidden"] == h and r[key] is not None]
            return sum(v) / len(v) if v else math.nan

        ax.semilogy(
            hs,
            [mean("test_corrected_mse", h) for h in hs],
            "o-",
            label=f"corrected, test ({optim})",
        )
        if any(r["heldout_corrected_mse"] is not None for r in rs):
            ax.semilogy(
                hs,
                [mean("heldout_corrected_mse", h) for h in hs],
                "s--",
                label=f"corrected, held-out distances ({optim})",
            )
    raw = [r["test_raw_mse"] for r in done if r["test_raw_mse"] is not None]
    if raw:
        ax.axhline(sum(raw) / len(raw), color="tab:red", lw=1, label="raw readings, test")
    noise = [r["_noise"] for r in done if r.get("_noise")]
    if noise:
        ax.axhline(sum(noise) / len(noise), color="gray", ls=":", label="noise floor")
    ax.semilogy(
        [best["hidden"]],
        [best["test_corrected_mse"]],
        "*",
        ms=14,
        color="gold",
        mec="k",
        label=f"best: H={best['hidden']}",
    )
    ax.set(xlabel="hidden neurons H", ylabel="MSE (m²)", title="Corrector MSE vs width")
    ax.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=100, format="png")


def summarise(folder: str | Path, select: str = "test") -> dict[str, Any]:
    """Write the table, plot, ``best.ckpt`` and ``best.json`` into ``folder``; returns the
    summary (``rows``, ``best``, ``best_by_heldout``, ``message``). Raises ``DataError`` when no
    run finished and ``LogFormatError`` when ``folder`` does not exist."""
    folder = Path(folder)
    if not folder.is_dir():
        raise LogFormatError(f"{folder}: sweep folder not found")
    if select not in SELECT:
        raise DataError(f"--select must be one of {list(SELECT)}, got {select!r}")
    rows = collect(folder)
    done = [r for r in rows if r["status"] == "finished" and r[SELECT[select]] is not None]
    if not done:
        states = {s: sum(r["status"] == s for r in rows) for s in ("failed", "incomplete")}
        raise DataError(
            f"{folder}: no finished run with a {SELECT[select]} among {len(rows)} run folder(s) "
            f"({states['failed']} failed, {states['incomplete']} incomplete)"
        )
    best = min(done, key=lambda r: r[SELECT[select]])
    held = [r for r in done if r["heldout_corrected_mse"] is not None]
    best_held = min(held, key=lambda r: r["heldout_corrected_mse"]) if held else None

    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(COLUMNS)
    for r in rows:
        w.writerow([_fmt(r[c]) for c in COLUMNS])
    write_text_atomic(folder / "summary.csv", buf.getvalue())
    md = ["| " + " | ".join(COLUMNS[:-1]) + " |", "|" + "---|" * (len(COLUMNS) - 1)]
    md += ["| " + " | ".join(_fmt(r[c]) for c in COLUMNS[:-1]) + " |" for r in rows]
    msg = (
        f"best by {select} error: {best['run']} (H={best['hidden']}, test corrected MSE "
        f"{best['test_corrected_mse']:.3e} m², raw {best['test_raw_mse']:.3e})"
    )
    if best_held is not None and best_held["run"] != best["run"]:
        msg += (
            f"; by held-out distances the best is {best_held['run']} (H={best_held['hidden']}, "
            f"{best_held['heldout_corrected_mse']:.3e} vs {best['heldout_corrected_mse']:.3e} m²)"
            ": the test pick may have memorised the calibration grid"
        )
    md += ["", msg]
    write_text_atomic(folder / "summary.md", "\n".join(md) + "\n")
    clean_rows = [{k: v for k, v in r.items() if not k.startswith("_")} for r in rows]
    summary = {
        "folder": str(folder),
        "select": select,
        "rows": clean_rows,
        "best": {k: v for k, v in best.items() if not k.startswith("_")},
        "best_by_heldout": best_held["run"] if best_held else None,
        "finished": len(done),
        "failed": sum(r["status"] == "failed" for r in rows),
        "incomplete": sum(r["status"] == "incomplete" for r in rows),
        "message": msg,
    }
    write_text_atomic(folder / "summary.json", json.dumps(summary, indent=2) + "\n")
    _plot(rows, best, folder / "mse_vs_hidden.png")
    ckpt = folder / best["run"] / "model.ckpt"
    best_ckpt, best_json = folder / "best.ckpt", folder / "best.json"
    # best.ckpt and best.json must name the same run: the old best.json goes first, so that an
    # interruption leaves no claim rather than a wrong one, and a best run without a checkpoint
    # removes an earlier summary's best.ckpt instead of leaving it beside the new best.json.
    best_json.unlink(missing_ok=True)
    if ckpt.is_file():
        with atomic_path(best_ckpt, suffix=".ckpt") as tmp:
            shutil.copyfile(ckpt, tmp)
        summary["best"]["checkpoint"] = str(ckpt.relative_to(folder))
    else:
        best_ckpt.unlink(missing_ok=True)
        summary["best"]["checkpoint"] = None
        summary["message"] = msg + f"; no best.ckpt: {ckpt} is missing"
    write_text_atomic(best_json, json.dumps(summary["best"], indent=2) + "\n")
    return summary
