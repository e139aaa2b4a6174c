"""The evaluation report as files: ``write_report`` writes report.json, figures and report.md.

The report's parts live in the modules that do each job (and are importable from here too):

- ``slam_ann.eval.results``: ``TrialResult``, ``ConditionResult``, ``Report`` and report.json
  (its layout is documented there), ``make_report``, ``report_conventions``;
- ``slam_ann.eval.trial``: ``evaluate_trial``, scoring one trial from its saved map;
- ``slam_ann.eval.markdown``: report.md (``render_markdown``, ``summary_table``);
- ``slam_ann.eval.figures``: ``write_figures`` and ``write_tensorboard``;
- ``slam_ann.eval.verify``: ``verify_report`` and the report.md table parsers.
"""

from __future__ import annotations

import os
from pathlib import Path

from slam_ann.eval.figures import write_figures, write_tensorboard
from slam_ann.eval.markdown import format_stats, format_value, render_markdown, summary_table
from slam_ann.eval.results import (
    CONDITION_ORDER,
    GT_NOT_RECORDED,
    MAPSCORE_KEYS,
    SCHEMA,
    ConditionResult,
    MapLoader,
    Report,
    TrialResult,
    default_load_map,
    make_report,
    report_conventions,
)
from slam_ann.eval.trial import evaluate_trial
from slam_ann.eval.verify import (
    VERIFY_ATOL,
    parse_summary_table,
    parse_trial_tables,
    verify_report,
)
from slam_ann.grid.spec import OccupancyMap
from slam_ann.io.atomic import write_text_atomic
from slam_ann.jsonio import dumps

__all__ = [
    "CONDITION_ORDER",
    "GT_NOT_RECORDED",
    "MAPSCORE_KEYS",
    "SCHEMA",
    "VERIFY_ATOL",
    "ConditionResult",
    "MapLoader",
    "Report",
    "TrialResult",
    "default_load_map",
    "evaluate_trial",
    "format_stats",
    "format_value",
    "make_report",
    "parse_summary_table",
    "parse_trial_tables",
    "render_markdown",
    "report_conventions",
    "summary_table",
    "verify_report",
    "write_figures",
    "write_report",
    "write_tensorboard",
]


def write_report(
    report: Report,
    out_dir,
    truth: OccupancyMap | None = None,
    load_map: MapLoader | None = None,
) -> dict[str, Path]:
    """Write ``report``'s report.json, figures (if enabled) and report.md into ``out_dir``, each
    atomically.

    Figures need the truth map (``truth`` or the stored ``truth_map``) and the saved estimate
    maps (read with ``load_map``, map_server's reader by default). Returns the written paths.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    cfg = report.eval_config()
    paths: dict[str, Path] = {}
    paths["json"] = write_text_atomic(out_dir / "report.json", dumps(report.to_json(out_dir)))
    figures: dict[str, str] = {}
    if cfg.report.figures:
        load_map = load_map or default_load_map
        if truth is None and report.truth_map is not None:
            truth = load_map(Path(report.truth_map))
        if truth is not None:
            for caption, p in write_figures(report, out_dir / "figures", truth, load_map).items():
                figures[caption] = os.path.relpath(p, out_dir)
                paths[caption] = p
    paths["md"] = write_text_atomic(
        out_dir / "report.md", render_markdown(report, figures, relative_to=out_dir)
    )
    return paths
