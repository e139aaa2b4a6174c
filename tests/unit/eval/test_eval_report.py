"""Report: JSON round trip, report.md numbers equal report.json's, and both equal a
recomputation from the maps saved on disk."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from slam_ann.eval.config import EvalConfig, ReportConfig
from slam_ann.eval.markdown import render_markdown
from slam_ann.eval.report import write_report
from slam_ann.eval.results import Report, make_report
from slam_ann.eval.trial import evaluate_trial
from slam_ann.eval.verify import parse_summary_table, parse_trial_tables, verify_report
from slam_ann.grid.spec import GridSpec, OccupancyMap
from slam_ann.io import map_server
from slam_ann.trajectory import Trajectory

GRID = GridSpec(-1.0, -1.0, 0.1, 40, 30)


def _truth() -> OccupancyMap:
    a = np.full(GRID.shape, np.nan, np.float32)
    a[2:28, 2:38] = 0.0
    a[2, 2:38] = a[27, 2:38] = a[2:28, 2] = a[2:28, 37] = 1.0
    a[10:20, 15] = 1.0
    return OccupancyMap(a, GRID)


def _estimate(rng: np.random.Generator, flips: int) -> OccupancyMap:
    # The truth seen as probabilities, with `flips` random known cells turned to the opposite.
    p = np.where(
        np.isnan(_truth().occupancy), np.nan, np.where(_truth().occupancy > 0.5, 0.9, 0.05)
    )
    known = np.argwhere(~np.isnan(p))
    for iy, ix in known[rng.choice(len(known), size=flips, replace=False)]:
        p[iy, ix] = 0.05 if p[iy, ix] > 0.5 else 0.9
    return OccupancyMap(p.astype(np.float32), GRID)


def save_npz(occ_map: OccupancyMap, path: Path) -> Path:
    g = occ_map.grid
    np.savez(
        path, occ=occ_map.occupancy, grid=[g.origin_x, g.origin_y, g.resolution, g.width, g.height]
    )
    return path


def load_npz(path: Path) -> OccupancyMap:
    d = np.load(path)
    ox, oy, res, w, h = d["grid"]
    return OccupancyMap(d["occ"], GridSpec(float(ox), float(oy), float(res), int(w), int(h)))


def _trials(tmp_path: Path, config: EvalConfig, save=save_npz, suffix=".npz", load=load_npz):
    rng = np.random.default_rng(3)
    truth = _truth()
    gt = Trajectory(np.arange(5.0), np.c_[np.arange(5.0), np.zeros(5), np.zeros(5)])
    out = {}
    for cond, flips in (("without_corrector", 40), ("with_corrector", 5)):
        trials = []
        for k in range(3):
            path = save(_estimate(rng, flips + 10 * k), tmp_path / "maps" / f"{cond}_{k}{suffix}")
            est = Trajectory(gt.stamps, gt.poses + [0.0, 0.01 * k, 0.0])
            trials.append(
                evaluate_trial(
                    f"seed_{k}",
                    path,
                    truth,
                    config,
                    seed=k,
                    initial_pose=(0.0, 0.0, 0.0),
                    estimate=est,
                    reference=gt,
                    load_map=load,
                )
            )
        out[cond] = trials
    return truth, out


def test_report_json_round_trip_and_contract(tmp_path):
    (tmp_path / "maps").mkdir()
    config = EvalConfig(report=ReportConfig(figures=False))
    truth, conds = _trials(tmp_path, config)
    rep = make_report(conds, config, metadata={"world": "toy"})
    d = rep.to_json()
    back = Report.from_json(json.loads(json.dumps(d)))
    assert back.to_json() == d
    c = d["conditions"]
    assert list(c) == ["without_corrector", "with_corrector"]
    t0 = c["with_corrector"]["trials"][0]
    assert set(t0["mapscore"]) >= {"overall", "free", "occupied"}
    ms = [t["mapscore"]["overall"] for t in c["with_corrector"]["trials"]]
    assert c["with_corrector"]["mapscore"]["overall"]["mean"] == pytest.approx(np.mean(ms))
    assert c["with_corrector"]["mapscore"]["overall"]["std"] == pytest.approx(np.std(ms, ddof=1))
    assert c["with_corrector"]["loop_closures"] == {"closed": 0, "total": 0, "not_applicable": 3}
    assert c["with_corrector"]["ate_rmse"]["n"] == 3
    # fewer flipped cells score higher
    assert (
        c["with_corrector"]["mapscore"]["overall"]["mean"]
        > c["without_corrector"]["mapscore"]["overall"]["mean"]
    )


def test_report_md_numbers_equal_json_and_maps(tmp_path):
    (tmp_path / "maps").mkdir()
    config = EvalConfig(report=ReportConfig(figures=True, dpi=30))
    truth, conds = _trials(tmp_path, config)
    rep = make_report(conds, config)
    out = tmp_path / "report"
    paths = write_report(rep, out, truth=truth, load_map=load_npz)
    for p in paths.values():
        assert p.exists() and p.stat().st_size > 0
    assert (out / "figures" / "maps_with_corrector.png").exists()
    assert (out / "figures" / "scores.png").exists()
    assert verify_report(out, truth=truth, load_map=load_npz) == []

    md = (out / "report.md").read_text()
    js = json.loads((out / "report.json").read_text())
    rows = parse_trial_tables(md)
    for cond, c in js["conditions"].items():
        for t in c["trials"]:
            for key in ("overall", "free", "occupied"):
                assert rows[cond][t["name"]][key] == f"{t['mapscore'][key]:.4f}"
        s = parse_summary_table(md)[cond]["MapScore overall"]
        m = c["mapscore"]["overall"]
        assert s == f"{m['mean']:.4f} ± {m['std']:.4f}"
    assert "## Conventions" in md and "unknown_value" in md
    # The map paths in report.json are relative to the report folder.
    assert js["conditions"]["with_corrector"]["trials"][0]["map_yaml"].startswith("../maps/")
    assert rows["with_corrector"]["seed_0"]["map"] == "`../maps/with_corrector_0.npz`"
    assert parse_summary_table(md)["with_corrector"]["loop closures"] == "n/a"

    # Tampering with a saved map or with report.md is caught.
    t = js["conditions"]["with_corrector"]["trials"][1]
    m = load_npz(out / t["map_yaml"])
    occ = m.occupancy.copy()
    occ[5, 5:20] = 0.9
    save_npz(OccupancyMap(occ, m.grid), out / t["map_yaml"])
    problems = verify_report(out, truth=truth, load_map=load_npz)
    assert any(
        "with_corrector/seed_1: mapscore.overall" in p and "from the map" in p for p in problems
    )
    (out / "report.md").write_text(
        md.replace(rows["without_corrector"]["seed_0"]["free"], "0.1234", 1)
    )
    assert any("in report.md" in p for p in verify_report(out, truth=truth, load_map=load_npz))


def test_report_single_trial_std_is_na(tmp_path):
    (tmp_path / "maps").mkdir()
    config = EvalConfig(report=ReportConfig(figures=False))
    _, conds = _trials(tmp_path, config)
    rep = make_report({"with_corrector": conds["with_corrector"][:1]}, config)
    d = rep.to_json()
    assert d["conditions"]["with_corrector"]["mapscore"]["overall"]["std"] is None
    assert "± n/a" in render_markdown(rep)
    assert math.isfinite(d["conditions"]["with_corrector"]["mapscore"]["overall"]["mean"])


def test_report_through_map_server_files(tmp_path):
    (tmp_path / "maps").mkdir()
    config = EvalConfig(report=ReportConfig(figures=False))
    truth_yaml = map_server.write_map(_truth(), tmp_path / "truth.yaml")
    truth = map_server.read_map(truth_yaml)

    def save(occ_map, path):
        return map_server.write_map(occ_map, path.with_suffix(".yaml"))

    _, conds = _trials(tmp_path, config, save=save, suffix=".yaml", load=map_server.read_map)
    rep = make_report(conds, config, truth_map=truth_yaml)
    write_report(rep, tmp_path / "report")
    assert verify_report(tmp_path / "report") == []
    del truth


def test_condition_counts_loop_closures():
    from slam_ann.eval.loop_closure import LoopClosureResult
    from slam_ann.eval.map_score import MapScore
    from slam_ann.eval.results import ConditionResult, TrialResult

    def trial(k, closed, applicable=True):
        lc = LoopClosureResult(closed, applicable, int(applicable), int(closed), 0.1, 1.0)
        return TrialResult(f"t{k}", MapScore(0.9, 0.9, 0.9, 1, 1, 0), loop_closure=lc)

    c = ConditionResult(
        "with_corrector",
        (trial(0, True), trial(1, False), trial(2, True), trial(3, False, applicable=False)),
    )
    assert c.loop_closures() == {"closed": 2, "total": 3, "not_applicable": 1}
    rep = make_report({"with_corrector": list(c.trials)})
    assert parse_summary_table(render_markdown(rep))["with_corrector"]["loop closures"] == "2/3"


def test_library_import_is_light():
    import subprocess
    import sys

    code = (
        "import sys; import slam_ann.eval.report, slam_ann.eval.align, slam_ann.eval.loop_closure;"
        "heavy = ('matplotlib', 'lightning', 'onnxruntime', 'hydra');"
        "bad = [m for m in heavy if m in sys.modules];"
        "print(bad); sys.exit(1 if bad else 0)"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
