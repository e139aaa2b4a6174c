"""report.md: the report's summary table, per-trial tables, figures and conventions as Markdown.

Numbers print with ``eval.report.decimals`` decimals (report.json keeps full precision), a value
not measured as ``n/a`` and a statistic as ``mean ± std``; ``slam_ann.eval.verify`` parses the
tables back and checks them against report.json.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import TYPE_CHECKING

from slam_ann.eval.results import MAPSCORE_KEYS

if TYPE_CHECKING:
    from slam_ann.eval.results import Report


def format_value(v, decimals: int) -> str:
    """``v`` with ``decimals`` decimals; ``n/a`` for None or NaN."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "n/a"
    return f"{v:.{decimals}f}"


def format_stats(stats: dict, decimals: int) -> str:
    """``{"mean", "std", ...}`` as ``mean ± std`` (``n/a`` for no mean; std ``n/a`` for n = 1)."""
    if stats["mean"] is None:
        return "n/a"
    return f"{format_value(stats['mean'], decimals)} ± {format_value(stats['std'], decimals)}"


def render_markdown(
    report: Report, figures: dict[str, str] | None = None, relative_to: Path | None = None
) -> str:
    """report.md of ``report``: summary table, per-trial tables, figures and the conventions.

    ``figures``: ``{caption: path relative to the report}``; map paths are printed relative to
    ``relative_to`` when given (as in report.json).
    """
    cfg = report.eval_config()

    def shown(path: str | None) -> str | None:
        if path is None or relative_to is None:
            return path
        return os.path.relpath(Path(path).resolve(), Path(relative_to).resolve())

    dec = cfg.report.decimals
    out = ["# SLAM evaluation report", ""]
    if report.truth_map:
        out += [f"Ground-truth map: `{shown(report.truth_map)}`", ""]
    gt = report.ground_truth_info()
    cells = gt.get("cells") or {}
    line = f"Ground-truth mode: `{gt['mode']}`"
    if cells:
        line += (
            f" ({cells.get('known', 0)} known cells: {cells.get('free', 0)} free, "
            f"{cells.get('occupied', 0)} occupied)"
        )
    out += [line, ""]
    for k, v in report.metadata.items():
        out.append(f"- {k}: {v}")
    if report.metadata:
        out.append("")
    out += [
        "## Summary",
        "",
        "| condition | trials | MapScore overall | MapScore free | MapScore occupied "
        "| coverage overall | coverage free | coverage occupied "
        "| loop closures | ATE RMSE (m) | occupied F1 |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name in report.ordered_names():
        c = report.conditions[name]
        ms = c.mapscore_stats()
        lc = c.loop_closures()
        cov = c.coverage_stats()
        cells = [name, str(len(c.trials)), *(format_stats(ms[k], dec) for k in MAPSCORE_KEYS)]
        cells += [format_stats(cov[k], dec) for k in MAPSCORE_KEYS]
        cells += [
            f"{lc['closed']}/{lc['total']}" if lc["total"] else "n/a",
            format_stats(c.ate_stats(), dec),
            format_stats(c.f1_stats(), dec),
        ]
        out.append("| " + " | ".join(cells) + " |")
    out += ["", "## Per-trial scores", ""]
    for name in report.ordered_names():
        out += [
            f"### {name}",
            "",
            "| trial | seed | overall | free | occupied | coverage | coverage free "
            "| coverage occupied | F1 | ATE RMSE (m) | loop closed "
            "| align x (m) | align y (m) | align yaw (deg) | align method | align score "
            "| map |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for t in report.conditions[name].trials:
            a = t.alignment
            lc = t.loop_closure
            loop = (
                "n/a"
                if lc is None or not lc.applicable
                else (f"{'yes' if lc.closed else 'no'} ({lc.n_closed_pairs}/{lc.n_pairs})")
            )
            cells = [
                t.name,
                "" if t.seed is None else str(t.seed),
                *(format_value(getattr(t.mapscore, k), dec) for k in MAPSCORE_KEYS),
                *(
                    format_value(None if t.coverage is None else getattr(t.coverage, k), dec)
                    for k in MAPSCORE_KEYS
                ),
                format_value(None if t.occupancy is None else t.occupancy.f1, dec),
                format_value(None if t.ate is None else t.ate.rmse, dec),
                loop,
                format_value(None if a is None else a.pose[0], dec),
                format_value(None if a is None else a.pose[1], dec),
                format_value(None if a is None else a.yaw_deg, dec),
                "n/a" if a is None else a.method,
                format_value(None if a is None else a.score, dec),
                "" if t.map_yaml is None else f"`{shown(t.map_yaml)}`",
            ]
            out.append("| " + " | ".join(cells) + " |")
        out.append("")
    if figures:
        out += ["## Figures", ""]
        for caption, rel in figures.items():
            out += [f"### {caption}", "", f"![{caption}]({rel})", ""]
    out += ["## Conventions", ""]
    for k, v in report.conventions.items():
        out.append(f"- **{k}**: {v}")
    out.append("")
    return "\n".join(out)


def summary_table(markdown: str) -> str:
    """The ``## Summary`` table of a report.md text (its lines, without the heading)."""
    lines, inside = [], False
    for line in markdown.splitlines():
        if line.startswith("## "):
            if inside:
                break
            inside = line[3:].strip() == "Summary"
            continue
        if inside and line.startswith("|"):
            lines.append(line)
    return "\n".join(lines)
