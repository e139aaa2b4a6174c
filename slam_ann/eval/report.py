"""The evaluation report, one name for its parts (each lives in the module that does its job).

- ``slam_ann.eval.results``: ``TrialResult``, ``ConditionResult``, ``Report`` and report.json
  (its layout is documented there), ``make_report``, ``report_conventions``;
- ``slam_ann.eval.trial``: ``evaluate_trial``, scoring one trial from its saved map;
- ``slam_ann.eval.markdown``: report.md (``render_markdown``, ``summary_table``);
- ``slam_ann.eval.figures``: ``write_figures`` and ``write_tensorboard``;
- ``slam_ann.eval.verify``: ``verify_report`` and the report.md table parsers.
"""

from __future__ import annotations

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
    "write_tensorboard",
]
