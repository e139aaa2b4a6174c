"""Checking a written report: report.md == report.json == a recomputation from the saved maps.

``verify_report`` re-parses report.md's tables (``parse_summary_table``, ``parse_trial_tables``),
recomputes every trial's MapScore and coverage from its saved map with the stored alignment and
config, and lists every disagreement.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

from slam_ann.errors import DataError
from slam_ann.eval.coverage import coverage
from slam_ann.eval.map_score import map_score
from slam_ann.eval.markdown import format_stats, format_value
from slam_ann.eval.results import MAPSCORE_KEYS, MapLoader, Report, default_load_map
from slam_ann.grid.spec import OccupancyMap

# Absolute tolerance when verify_report compares a recomputed MapScore with report.json: the same
# arithmetic on the same files, so only float summation order may differ.
VERIFY_ATOL = 1e-9
_ROW = re.compile(r"^\|(.*)\|\s*$")


def parse_trial_tables(markdown: str) -> dict[str, dict[str, dict[str, str]]]:
    """``{condition: {trial: {column: cell}}}`` from report.md's per-trial tables."""
    out: dict[str, dict[str, dict[str, str]]] = {}
    section = condition = None
    header: list[str] | None = None
    for line in markdown.splitlines():
        if line.startswith("## "):
            section, condition, header = line[3:].strip(), None, None
            continue
        if section != "Per-trial scores":
            continue
        if line.startswith("### "):
            condition, header = line[4:].strip(), None
            out[condition] = {}
            continue
        m = _ROW.match(line)
        if condition is None or m is None:
            continue
        cells = [c.strip() for c in m.group(1).split("|")]
        if header is None:
            header = cells
        elif not set(cells[0]) <= set("-:"):
            out[condition][cells[0]] = dict(zip(header, cells, strict=False))
    return out


def parse_summary_table(markdown: str) -> dict[str, dict[str, str]]:
    """``{condition: {column: cell}}`` from report.md's summary table."""
    out: dict[str, dict[str, str]] = {}
    section = None
    header: list[str] | None = None
    for line in markdown.splitlines():
        if line.startswith("## "):
            section, header = line[3:].strip(), None
            continue
        m = _ROW.match(line)
        if section != "Summary" or m is None:
            continue
        cells = [c.strip() for c in m.group(1).split("|")]
        if header is None:
            header = cells
        elif not set(cells[0]) <= set("-:"):
            out[cells[0]] = dict(zip(header, cells, strict=False))
    return out


def verify_report(
    report_dir, truth: OccupancyMap | None = None, load_map: MapLoader | None = None
) -> list[str]:
    """Check a written report: each trial's MapScore and coverage recomputed from its saved map
    (with the stored alignment and config) equal report.json, and report.md prints report.json's
    values.

    Returns the mismatches as readable lines (empty when the report is consistent).
    """
    report_dir = Path(report_dir)
    report = Report.read(report_dir)
    raw = json.loads((report_dir / "report.json").read_text())
    load_map = load_map or default_load_map
    cfg = report.eval_config()
    dec = cfg.report.decimals
    problems: list[str] = []
    if truth is None:
        if report.truth_map is None:
            raise DataError(f"{report_dir}/report.json: no truth_map stored and none given")
        truth = load_map(Path(report.truth_map))
    md_path = report_dir / "report.md"
    markdown = md_path.read_text() if md_path.exists() else ""
    tables = parse_trial_tables(markdown)
    summary = parse_summary_table(markdown)
    if not md_path.exists():
        problems.append(f"{md_path}: missing")
    for name in report.ordered_names():
        stats = report.conditions[name].mapscore_stats()
        row = summary.get(name)
        if md_path.exists() and row is None:
            problems.append(f"{name}: no summary row in report.md")
            continue
        for key in MAPSCORE_KEYS:
            stored = raw["conditions"][name]["mapscore"][key]
            for part in ("mean", "std"):
                a, b = stored.get(part), stats[key][part]
                if (a is None) != (b is None) or (a is not None and abs(a - b) > VERIFY_ATOL):
                    problems.append(
                        f"{name}: mapscore.{key}.{part} {a!r} in report.json, {b!r} from its trials"
                    )
            want = format_stats(stats[key], dec)
            if row is not None and row.get(f"MapScore {key}") != want:
                problems.append(
                    f"{name}: summary MapScore {key} {row.get(f'MapScore {key}')!r} in report.md, "
                    f"{want!r} from report.json"
                )
    for name in report.ordered_names():
        for t in report.conditions[name].trials:
            where = f"{name}/{t.name}"
            if t.map_yaml is None:
                problems.append(f"{where}: no saved map recorded")
                continue
            est = load_map(Path(t.map_yaml))
            pose = t.alignment.pose if t.alignment is not None else (0.0, 0.0, 0.0)
            again = map_score(est, truth, cfg.map_score, pose)
            row = tables.get(name, {}).get(t.name)
            if md_path.exists() and row is None:
                problems.append(f"{where}: no row in report.md")
            for key in MAPSCORE_KEYS:
                stored, redo = getattr(t.mapscore, key), getattr(again, key)
                same = (math.isnan(stored) and math.isnan(redo)) or abs(
                    stored - redo
                ) <= VERIFY_ATOL
                if not same:
                    problems.append(
                        f"{where}: mapscore.{key} {stored!r} in report.json, {redo!r} from the map"
                    )
                if row is not None and row.get(key) != format_value(stored, dec):
                    problems.append(
                        f"{where}: mapscore.{key} {row.get(key)!r} in report.md, "
                        f"{format_value(stored, dec)!r} in report.json"
                    )
            if t.coverage is None:
                problems.append(f"{where}: no coverage in report.json")
                continue
            cov = coverage(est, truth, cfg.map_score, pose)
            if cov != t.coverage:
                problems.append(
                    f"{where}: coverage {t.coverage.to_json()} in report.json, {cov.to_json()} "
                    "from the map"
                )
            if row is not None and row.get("coverage") != format_value(t.coverage.overall, dec):
                problems.append(
                    f"{where}: coverage {row.get('coverage')!r} in report.md, "
                    f"{format_value(t.coverage.overall, dec)!r} in report.json"
                )
    return problems
