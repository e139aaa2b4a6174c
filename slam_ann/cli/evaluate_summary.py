"""``slam-ann-evaluate-summary <folder>``: every evaluation under a folder as one table.

Finds each ``report.json`` below the folder (the jobs of a ``slam-ann-evaluate -m`` multirun, or
any set of evaluation folders), and each job that left ``failed.json``, and writes into the folder:

- ``summary.md``: one row per job and condition: trials, mean ± std MapScore overall / free /
  occupied, the ground-truth mode and the mean coverage next to them (MapScore depends on both),
  loop closures k/K, ATE RMSE, occupied F1 and the job's objective; failed jobs after it;
- ``summary.csv`` (the same numbers, means and stds in their own columns) and ``summary.json``.

It runs by itself at the end of a multirun (``EvaluateSummaryCallback`` in
``configs/evaluate.yaml``); an Optuna sweep's ``optimization_results.yaml`` is left as written.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import logging
import sys
from pathlib import Path
from typing import Any

from slam_ann.cli.common import report_errors
from slam_ann.errors import DataError, LogFormatError
from slam_ann.io.atomic import write_text_atomic

log = logging.getLogger("slam_ann.evaluate")

REPORT, FAILED, EVALUATE = "report.json", "failed.json", "evaluate.json"
METRICS = ("overall", "free", "occupied")
COLUMNS = (
    "job", "input", "condition", "trials",
    "mapscore_overall_mean", "mapscore_overall_std",
    "mapscore_free_mean", "mapscore_free_std",
    "mapscore_occupied_mean", "mapscore_occupied_std", "gt_mode", "coverage_overall_mean",
    "loop_closed", "loop_total", "ate_rmse_mean", "ate_rmse_std",
    "occupied_f1_mean", "objective", "status", "error",
)  # fmt: skip


def _read_json(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):  # ValueError: bad JSON, or bytes that are not UTF-8
        return None


def _report_rows(data: dict, base: dict[str, Any], ev: Any) -> list[dict[str, Any]]:
    # One row per condition of one report.json; raises KeyError/TypeError on a malformed one.
    obj = (ev.get("objective") if isinstance(ev, dict) else None) or {}
    meta = data.get("metadata") or {}
    rows = []
    for name, c in data["conditions"].items():
        row = dict(
            base,
            input=meta.get("input"),
            condition=name,
            trials=c.get("n_trials"),
            status="finished",
        )
        for m in METRICS:
            s = c["mapscore"][m]
            row[f"mapscore_{m}_mean"], row[f"mapscore_{m}_std"] = s["mean"], s["std"]
        row["gt_mode"] = (data.get("ground_truth") or {}).get("mode")
        row["coverage_overall_mean"] = ((c.get("coverage") or {}).get("overall") or {}).get("mean")
        lc = c.get("loop_closures") or {}
        row["loop_closed"], row["loop_total"] = lc.get("closed"), lc.get("total")
        ate = c.get("ate_rmse") or {}
        row["ate_rmse_mean"], row["ate_rmse_std"] = ate.get("mean"), ate.get("std")
        row["occupied_f1_mean"] = (c.get("occupied_f1") or {}).get("mean")
        if obj.get("condition") == name:
            row["objective"] = obj.get("value")
        rows.append(row)
    return rows


def collect(folder: str | Path) -> list[dict[str, Any]]:
    """One row per (job, condition) of every report below ``folder``, plus one per failed job.

    ``job`` is the report folder relative to ``folder`` (``.`` for the folder itself)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise LogFormatError(f"{folder}: folder not found")
    rows: list[dict[str, Any]] = []
    for path in sorted(folder.rglob(REPORT)):
        job = str(path.parent.relative_to(folder))
        data = _read_json(path)
        base = {c: None for c in COLUMNS} | {"job": job}
        if not isinstance(data, dict) or "conditions" not in data:
            rows.append(base | {"status": "failed", "error": f"unreadable {REPORT}"})
            continue
        try:
            rows += _report_rows(data, base, _read_json(path.parent / EVALUATE))
        except (KeyError, TypeError, AttributeError, IndexError) as err:
            # A report of the wrong shape is one failed job, as an unreadable one is.
            rows.append(
                base
                | {"status": "failed", "error": f"malformed {REPORT} ({type(err).__name__}: {err})"}
            )
    for path in sorted(folder.rglob(FAILED)):
        if (path.parent / REPORT).is_file():
            continue
        doc = _read_json(path)
        err = doc.get("error") if isinstance(doc, dict) else None
        err = err or f"unreadable {FAILED}"
        job = str(path.parent.relative_to(folder))
        rows.append({c: None for c in COLUMNS} | {"job": job, "status": "failed", "error": err})
    return rows


def _num(v: Any, decimals: int = 4) -> str:
    return "" if v is None else f"{v:.{decimals}f}"


def _pm(mean: Any, std: Any, decimals: int = 4) -> str:
    if mean is None:
        return "n/a"
    return f"{mean:.{decimals}f} ± {'n/a' if std is None else f'{std:.{decimals}f}'}"


def render_markdown(rows: list[dict[str, Any]], decimals: int = 4) -> str:
    """The summary table (and the failed jobs) as Markdown."""
    out = [
        "| job | condition | trials | MapScore overall | MapScore free | MapScore occupied "
        "| ground truth | coverage | loop closures | ATE RMSE (m) | occupied F1 | objective |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if r["status"] != "finished":
            continue
        loops = f"{r['loop_closed']}/{r['loop_total']}" if r["loop_total"] else "n/a"
        cells = [
            r["job"], r["condition"], str(r["trials"]),
            *(_pm(r[f"mapscore_{m}_mean"], r[f"mapscore_{m}_std"], decimals) for m in METRICS),
            r["gt_mode"] or "n/a", _num(r["coverage_overall_mean"], 3) or "n/a",
            loops, _pm(r["ate_rmse_mean"], r["ate_rmse_std"], decimals),
            _num(r["occupied_f1_mean"], decimals) or "n/a", _num(r["objective"], decimals),
        ]  # fmt: skip
        out.append("| " + " | ".join(cells) + " |")
    failed = [r for r in rows if r["status"] != "finished"]
    if failed:
        out += ["", "Failed jobs:", ""]
        out += [f"- `{r['job']}`: {r['error']}" for r in failed]
    return "\n".join(out) + "\n"


def summarise(folder: str | Path, decimals: int = 4) -> dict[str, Any]:
    """Write ``summary.md`` / ``.csv`` / ``.json`` into ``folder``; returns the summary dict.

    Raises ``DataError`` when the folder holds no report and no failed job."""
    folder = Path(folder)
    rows = collect(folder)
    if not rows:
        raise DataError(f"{folder}: no {REPORT} (and no {FAILED}) found below it")
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(COLUMNS)
    for r in rows:
        w.writerow(["" if r[c] is None else r[c] for c in COLUMNS])
    write_text_atomic(folder / "summary.csv", buf.getvalue())
    md = render_markdown(rows, decimals)
    write_text_atomic(folder / "summary.md", md)
    summary = {
        "folder": str(folder),
        "rows": rows,
        "jobs": len({r["job"] for r in rows}),
        "failed": sum(r["status"] != "finished" for r in rows),
        "markdown": md,
    }
    write_text_atomic(folder / "summary.json", json.dumps(summary, indent=2) + "\n")
    return summary


try:  # the callback is only needed (and hydra only imported) inside a Hydra app
    from hydra.experimental.callback import Callback as _HydraCallback
except ImportError:  # pragma: no cover - hydra-core is a dependency
    _HydraCallback = object


class EvaluateSummaryCallback(_HydraCallback):
    """Hydra callback: summarise the sweep folder when a ``slam-ann-evaluate`` multirun ends."""

    def on_multirun_end(self, config, **kwargs: Any) -> None:
        """Write the summary; a failure is logged, never raised (the runs matter more)."""
        folder = Path(config.hydra.sweep.dir)
        try:
            summary = summarise(folder)
        except Exception as err:  # noqa: BLE001 - a summary failure must not hide the runs
            log.error("evaluation summary of %s failed: %s", folder, err)
            return
        log.info(
            "evaluation summary: %s/summary.md (%d jobs, %d failed)",
            folder,
            summary["jobs"],
            summary["failed"],
        )
        print(summary["markdown"])


def main(argv: list[str] | None = None) -> int:
    """Console entry point of ``slam-ann-evaluate-summary``."""
    p = argparse.ArgumentParser(
        prog="slam-ann-evaluate-summary", description=__doc__.split("\n")[0]
    )
    p.add_argument("folder", help="a multirun folder (slam-ann-evaluate -m ... out=<folder>)")
    p.add_argument("--decimals", type=int, default=4, help="decimals in summary.md (default 4)")
    args = p.parse_args(argv)

    def body() -> int:
        summary = summarise(args.folder, args.decimals)
        print(summary["markdown"], end="")
        print(f"wrote {args.folder}/summary.md, summary.csv, summary.json")
        return 0

    return report_errors(body)


if __name__ == "__main__":
    sys.exit(main())
