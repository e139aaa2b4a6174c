"""Coverage next to MapScore (issue 12): hand-counted cells, and every report states its
ground-truth mode and coverage (report.md and report.json, checked by ``verify_report``)."""

from __future__ import annotations

import json
import math

import numpy as np

from slam_ann.eval.config import EvalConfig, MapScoreConfig, ReportConfig
from slam_ann.eval.coverage import Coverage, coverage
from slam_ann.eval.markdown import render_markdown
from slam_ann.eval.report import write_report
from slam_ann.eval.results import GT_NOT_RECORDED, Report, make_report
from slam_ann.eval.trial import evaluate_trial
from slam_ann.eval.verify import parse_summary_table, parse_trial_tables, verify_report
from slam_ann.grid.spec import GridSpec, OccupancyMap
from slam_ann.io.map_server import write_map

GRID = GridSpec(0.0, 0.0, 0.1, 6, 4)


def truth() -> OccupancyMap:
    # 4 x 6 cells: row 0 unknown; rows 1-3: 15 free cells and 3 occupied (column 5).
    a = np.full(GRID.shape, np.nan, np.float32)
    a[1:, :5] = 0.0
    a[1:, 5] = 1.0
    return OccupancyMap(a, GRID)


def estimate() -> OccupancyMap:
    # Knows 10 of the 15 free cells (rows 1-2, columns 0-4; one of them read as occupied: still
    # known), 1 of the 3 occupied (row 1), and the truth's unknown row (not counted). Row 3 and
    # the other occupied cells: unknown (NaN) or in between the thresholds (0.5).
    p = np.full(GRID.shape, np.nan, np.float32)
    p[0, :] = 0.0
    p[1:3, :5] = 0.05
    p[2, 4] = 0.9
    p[1, 5] = 0.9
    p[2, 5] = 0.5
    return OccupancyMap(p, GRID)


def test_coverage_counts_known_cells_per_truth_class():
    c = coverage(estimate(), truth(), MapScoreConfig())
    assert (c.n_overall, c.n_free, c.n_occupied) == (18, 15, 3)
    assert (c.known_overall, c.known_free, c.known_occupied) == (11, 10, 1)
    assert math.isclose(c.overall, 11 / 18) and math.isclose(c.free, 10 / 15)
    assert math.isclose(c.occupied, 1 / 3)
    assert Coverage.from_json(json.loads(json.dumps(c.to_json()))) == c
    # A shifted alignment moves the estimate one column right: the occupied column is then known.
    shifted = coverage(estimate(), truth(), MapScoreConfig(), (0.1, 0.0, 0.0))
    assert shifted.known_occupied == 2


def test_empty_truth_class_is_nan():
    t = OccupancyMap(np.where(truth().occupancy == 1.0, np.nan, truth().occupancy), GRID)
    c = coverage(estimate(), t)
    assert c.n_occupied == 0 and math.isnan(c.occupied)
    assert c.to_json()["occupied"] is None


def test_every_report_states_its_ground_truth_mode_and_coverage(tmp_path):
    cfg = EvalConfig(report=ReportConfig(figures=False))
    gt_yaml = write_map(truth(), tmp_path / "gt_map.yaml", mode="trinary")
    est_yaml = write_map(estimate(), tmp_path / "est" / "map.yaml", mode="trinary")
    trial = evaluate_trial("trial_0", est_yaml, truth(), cfg, estimate_to_truth=(0, 0, 0))
    assert trial.coverage.known_overall == 11
    gt = {
        "mode": "observed_processed",
        "source": "hand",
        "cells": {"known": 18, "free": 15, "occupied": 3},
    }
    rep = make_report({"without_corrector": [trial]}, cfg, gt_yaml, ground_truth=gt)
    write_report(rep, tmp_path, truth=truth())
    md = (tmp_path / "report.md").read_text()
    raw = json.loads((tmp_path / "report.json").read_text())
    assert "Ground-truth mode: `observed_processed` (18 known cells: 15 free, 3 occupied)" in md
    assert raw["ground_truth"]["mode"] == "observed_processed"
    cov = raw["conditions"]["without_corrector"]["coverage"]["overall"]["mean"]
    assert math.isclose(cov, 11 / 18)
    row = parse_summary_table(md)["without_corrector"]
    assert row["coverage overall"].startswith(f"{11 / 18:.4f}")
    assert row["coverage occupied"].startswith(f"{1 / 3:.4f}")
    assert parse_trial_tables(md)["without_corrector"]["trial_0"]["coverage"] == f"{11 / 18:.4f}"
    assert verify_report(tmp_path) == []
    assert Report.read(tmp_path).ground_truth_info()["mode"] == "observed_processed"
    # A report made without a ground-truth description still says so, in both files.
    bare = make_report({"without_corrector": [trial]}, cfg, gt_yaml)
    assert f"Ground-truth mode: `{GT_NOT_RECORDED}`" in render_markdown(bare)
    assert bare.to_json()["ground_truth"]["mode"] == GT_NOT_RECORDED


def test_verify_report_catches_a_wrong_coverage(tmp_path):
    cfg = EvalConfig(report=ReportConfig(figures=False))
    gt_yaml = write_map(truth(), tmp_path / "gt_map.yaml", mode="trinary")
    est_yaml = write_map(estimate(), tmp_path / "est" / "map.yaml", mode="trinary")
    trial = evaluate_trial("trial_0", est_yaml, truth(), cfg, estimate_to_truth=(0, 0, 0))
    write_report(make_report({"without_corrector": [trial]}, cfg, gt_yaml), tmp_path, truth=truth())
    raw = json.loads((tmp_path / "report.json").read_text())
    raw["conditions"]["without_corrector"]["trials"][0]["coverage"]["known_free"] = 12
    (tmp_path / "report.json").write_text(json.dumps(raw))
    assert any("coverage" in p for p in verify_report(tmp_path))
