"""slam-ann-evaluate and slam-ann-evaluate-summary end to end on a tiny simulated bag.

The bag: 60 s of turtlebot3_world with the Gazebo laser (seed 1); SLAM with 5 particles and 2
trials per condition; the corrector a near-identity net exported to ONNX in the test (its largest
change is a few mm), so both conditions run through the real corrector path.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_module

from slam_ann.cli.common import to_object
from slam_ann.cli.evaluate_summary import main as summary_main
from slam_ann.cli.runs import job_name
from slam_ann.errors import DataError
from slam_ann.eval.comparison import (
    EvaluateAppConfig,
    objective_value,
    odometry_to_truth,
    run_evaluate,
)
from slam_ann.eval.groundtruth import resolve_ground_truth
from slam_ann.eval.results import Report
from slam_ann.eval.verify import verify_report
from slam_ann.io.map_server import read_map
from slam_ann.io.open import open_log
from slam_ann.sensor.corrector import CorrectorInfo, RangeCorrector
from slam_ann.sensor.spec import SensorConfig
from slam_ann.sim.config import DriveConfig, builtin_config
from slam_ann.sim.record import simulate_run, write_run

ENV = {**os.environ, "OMP_NUM_THREADS": "2", "PYTHONWARNINGS": "ignore"}
BIN = Path(sys.executable).parent
TINY = ["slam.particles=5", "progress=false", "previews=false", "tensorboard=false"]
CONDITIONS = ("without_corrector", "with_corrector")


def _run_bag(folder: Path, duration: float, seed: int) -> Path:
    run = simulate_run(
        "turtlebot3_world",
        None,
        builtin_config(SensorConfig, "sensor", "gazebo"),
        builtin_config(DriveConfig, "drive", "turtlebot3_burger"),
        duration,
        seed,
    )
    return write_run(run, folder)["bag"]


@pytest.fixture(scope="module")
def bag(tmp_path_factory) -> Path:
    """A 60 s turtlebot3_world run (gazebo laser) as a ROS 2 bag."""
    return _run_bag(tmp_path_factory.mktemp("bags") / "tb60", 60.0, 1)


@pytest.fixture(scope="module")
def corrector(tmp_path_factory) -> Path:
    """A near-identity corrector (one tanh neuron in its linear range) exported to ONNX."""
    from slam_ann_export.onnx_export import export_corrector

    info = CorrectorInfo(hidden=1, profile="gazebo", range_min=0.12, range_max=3.5)
    model = RangeCorrector(1, info=info)
    band = torch.tensor([[0.12], [3.5]])
    model.set_normalisation(band, band[:, 0])
    with torch.no_grad():
        model.hidden.weight.fill_(0.1)
        model.hidden.bias.zero_()
        model.output.weight.fill_(1.0 / math.tanh(0.1))
        model.output.bias.zero_()
    path = tmp_path_factory.mktemp("model") / "model.onnx"
    export_corrector(model, path, parity_readings=2000)
    return path


def _config(overrides: list[str]) -> EvaluateAppConfig:
    with initialize_config_module(config_module="slam_ann_configs", version_base=None):
        return to_object(compose("evaluate", overrides=overrides))


def _cli(*args: str, timeout: int = 240, prog: str = "slam-ann-evaluate"):
    return subprocess.run(
        [str(BIN / prog), *args], capture_output=True, text=True, env=ENV, timeout=timeout
    )


def test_evaluate_writes_the_contract_and_a_consistent_report(bag, corrector, tmp_path):
    out = tmp_path / "eval"
    r = _cli(f"input={bag}", "gt=turtlebot3_world", f"corrector={corrector}", "trials=2",
             f"out={out}", "slam.particles=5", "progress=false")  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    # The summary table is printed, both conditions in it.
    assert "| condition | trials | MapScore overall" in r.stdout
    assert all(f"| {c} | 2 |" in r.stdout for c in CONDITIONS)

    for name in ("report.md", "report.json", "gt_map.yaml", "gt_map.pgm", "evaluate.json"):
        assert (out / name).is_file(), name
    data = json.loads((out / "report.json").read_text())
    assert list(data["conditions"]) == list(CONDITIONS)
    truth = read_map(out / "gt_map.yaml")
    for cond in CONDITIONS:
        c = data["conditions"][cond]
        assert c["n_trials"] == 2
        assert [t["seed"] for t in c["trials"]] == [0, 1]  # paired seeds in both conditions
        for k, t in enumerate(c["trials"]):
            map_yaml = out / cond / f"trial_{k}" / "map.yaml"
            assert map_yaml.is_file() and (map_yaml.parent / "trajectory.tum").is_file()
            assert t["map_yaml"] == f"{cond}/trial_{k}/map.yaml"
            ms = t["mapscore"]
            assert all(0.5 < ms[key] <= 1.0 for key in ("overall", "free", "occupied"))
            assert t["alignment"]["method"] == "given"  # simulated: odometry starts at the truth
            assert t["ate"]["rmse"] < 0.1  # m: 60 s of a well-behaved run
        stats = c["mapscore"]["overall"]
        vals = [t["mapscore"]["overall"] for t in c["trials"]]
        assert stats["mean"] == pytest.approx(np.mean(vals), abs=1e-12)
        assert stats["std"] == pytest.approx(np.std(vals, ddof=1), abs=1e-12)
        assert set(c["loop_closures"]) == {"closed", "total", "not_applicable"}
        assert c["ate_rmse"]["n"] == 2
    assert len(list((out / "figures").glob("*.png"))) == 5
    assert list((out / "tensorboard").iterdir())
    # Every report states its ground-truth mode and the coverage next to each MapScore.
    md = (out / "report.md").read_text()
    assert data["ground_truth"]["mode"] == "observed_processed"
    assert data["ground_truth"]["cells"]["known"] == int(np.isfinite(truth.occupancy).sum())
    assert "Ground-truth mode: `observed_processed`" in md
    for cond in CONDITIONS:
        cov = data["conditions"][cond]["coverage"]["overall"]["mean"]
        assert 0.5 < cov <= 1.0
        assert all(t["coverage"]["n_overall"] == data["ground_truth"]["cells"]["known"]
                   for t in data["conditions"][cond]["trials"])  # fmt: skip
    # The acceptance check: report.md == report.json == recomputation from the saved maps.
    assert verify_report(out) == []
    assert verify_report(out, truth=truth) == []
    ev = json.loads((out / "evaluate.json").read_text())
    assert ev["objective"]["condition"] == "with_corrector"
    want = data["conditions"]["with_corrector"]["mapscore"]["overall"]["mean"]
    assert ev["objective"]["value"] == pytest.approx(want, abs=1e-12)
    # The truth is what the run's noise-free laser saw: far fewer known cells than the raster.
    known = int(np.isfinite(truth.occupancy).sum())
    assert 2000 < known < 14480


def test_same_bag_config_and_seed_give_the_same_maps_bit_for_bit(bag, tmp_path):
    cfg = _config([f"input={bag}", "gt=turtlebot3_world", "trials=1", *TINY,
                   "eval.report.figures=false"])  # fmt: skip
    a = run_evaluate(cfg, tmp_path / "a")
    b = run_evaluate(cfg, tmp_path / "b")
    # K = 1 lands in trial_0 as well, and there is no with_corrector condition without a model.
    pa = tmp_path / "a" / "without_corrector" / "trial_0" / "map.pgm"
    pb = tmp_path / "b" / "without_corrector" / "trial_0" / "map.pgm"
    assert pa.read_bytes() == pb.read_bytes()
    tum = "trajectory.tum"
    assert (pa.parent / tum).read_bytes() == (pb.parent / tum).read_bytes()
    assert not (tmp_path / "a" / "with_corrector").exists()
    assert list(a.report.conditions) == ["without_corrector"]
    assert a.objective == b.objective
    stats = a.report.conditions["without_corrector"].mapscore_stats()
    assert a.objective == stats["overall"]["mean"]
    assert objective_value(a.report, "free", "without_corrector") == stats["free"]["mean"]
    ate = a.report.conditions["without_corrector"].trials[0].ate.rmse
    assert objective_value(a.report, "ate", "without_corrector") == ate
    # A different seed is a different filter run.
    c = run_evaluate(replace(cfg, seed=7), tmp_path / "c")
    assert c.report.conditions["without_corrector"].trials[0].seed == 7
    assert verify_report(tmp_path / "c") == []


def test_ground_truth_modes_and_alignment(bag, tmp_path):
    log = open_log(bag)
    cfg = _config([f"input={bag}", "gt=turtlebot3_world", *TINY])
    observed, info = resolve_ground_truth(cfg, log)
    raster, info_r = resolve_ground_truth(replace(cfg, gt_mode="raster"), log)
    assert info["mode"] == "observed_processed" and info_r["mode"] == "raster"
    assert info["cells"]["known"] == int(np.isfinite(observed.occupancy).sum())
    every, info_o = resolve_ground_truth(replace(cfg, gt_mode="observed"), log)
    assert info_o["mode"] == "observed"
    # The processed scans' returns see a subset of what every scan saw.
    sub = np.isfinite(observed.occupancy)
    assert (
        np.isfinite(every.occupancy)[sub].all() and sub.sum() < np.isfinite(every.occupancy).sum()
    )
    assert observed.grid == raster.grid
    known = np.isfinite(observed.occupancy)
    # Observed cells keep the raster's value; the raster knows every cell.
    np.testing.assert_array_equal(observed.occupancy[known], raster.occupancy[known])
    assert known.sum() < np.isfinite(raster.occupancy).sum()
    # Without true poses a world name falls back to the raster, and observed is refused.
    blind = replace(log, gt_poses=None)
    _, info_b = resolve_ground_truth(cfg, blind)
    assert info_b["mode"] == "raster"
    with pytest.raises(DataError, match="ground-truth poses"):
        resolve_ground_truth(replace(cfg, gt_mode="observed"), blind)
    # A map YAML is read as it is.
    truth, info_m = resolve_ground_truth(replace(cfg, gt=str(bag.parent / "gt_map.yaml")), log)
    assert info_m["mode"] == "map" and truth.grid == raster.grid
    # The simulated odometry starts at the true pose: the odometry -> truth transform is identity
    # (read at the scan stamps: time_offset=auto finds no significant lag in a simulated bag,
    # -0.012 s raw against a standard error of 0.013 s, and applies 0.0).
    assert log.meta["time_offset"]["applied"] is False
    np.testing.assert_allclose(odometry_to_truth(log), [0.0, 0.0, 0.0], atol=1e-9)
    shifted = replace(log, odom=log.odom + np.array([1.0, -2.0, 0.0]))
    np.testing.assert_allclose(odometry_to_truth(shifted)[:2], [-1.0, 2.0], atol=1e-9)


def test_job_names_are_readable_and_bounded():
    assert job_name("runs/corridor/bag") == "corridor"  # write_run's generic "bag" folder
    assert job_name("runs/corridor/bag/") == "corridor"
    assert job_name("data/intel.clf.gz", "trials=3") == "intel,trials=3"
    assert job_name("x/run.bag") == "x"
    assert job_name("b/my run.db3") == "my_run"
    long = ",".join(f"slam.p{i}=0.123456789012345" for i in range(10))
    name = job_name("a/b.bag", long)
    assert len(name) < 64 and name.startswith("b,overrides-")
    assert job_name("a/b.bag", long) == name and job_name("a/b.bag", long + "1") != name


def test_multirun_over_inputs_with_a_failing_job_and_the_summary(bag, tmp_path):
    other = _run_bag(tmp_path / "tb25", 25.0, 2)
    out = tmp_path / "multi"
    missing = tmp_path / "missing" / "bag"
    r = _cli("-m", f"input={bag},{other},{missing}", "gt=turtlebot3_world", "trials=1",
             "slam.particles=3", f"out={out}", "progress=false", "previews=false",
             "tensorboard=false")  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    jobs = sorted(p.name for p in out.iterdir() if p.is_dir())
    assert jobs == [
        "0_tb60,slam.particles=3,trials=1",
        "1_tb25,slam.particles=3,trials=1",
        "2_missing,slam.particles=3,trials=1",
    ]
    # The job whose input does not exist failed alone, and says why; the others finished.
    failed = json.loads((out / jobs[2] / "failed.json").read_text())
    assert "input log not found" in failed["error"]
    jobs = jobs[:2]
    for j in jobs:
        assert verify_report(out / j) == []
    # The callback wrote the summary; the CLI rewrites it the same way.
    md = (out / "summary.md").read_text()
    assert all(f"| {j} | without_corrector | 1 |" in md for j in jobs)
    assert "- `2_missing,slam.particles=3,trials=1`: LogFormatError" in md
    rows = json.loads((out / "summary.json").read_text())["rows"]
    assert [r["status"] for r in rows] == ["finished", "finished", "failed"]
    for row in rows[:2]:
        rep = Report.read(out / row["job"])
        mean = rep.conditions["without_corrector"].mapscore_stats()["overall"]["mean"]
        assert row["mapscore_overall_mean"] == pytest.approx(mean, abs=1e-12)
        assert row["objective"] == pytest.approx(mean, abs=1e-12)
        # the ground-truth mode and the coverage stand next to every MapScore
        assert row["gt_mode"] == rep.ground_truth["mode"]
        cov = json.loads((out / row["job"] / "report.json").read_text())
        want = cov["conditions"]["without_corrector"]["coverage"]["overall"]["mean"]
        assert row["coverage_overall_mean"] == pytest.approx(want, abs=1e-12) and 0 < want <= 1
    assert "| ground truth | coverage |" in md
    (out / "summary.md").unlink()
    assert summary_main([str(out)]) == 0
    assert (out / "summary.md").read_text() == md
    assert summary_main([str(tmp_path / "nowhere")]) == 1


def test_missing_ground_truth_is_a_one_line_error(bag, tmp_path):
    r = _cli(f"input={bag}", f"out={tmp_path / 'e'}")
    assert r.returncode == 1
    assert r.stderr.strip().splitlines()[-1].startswith("error: gt is required")


def test_named_correctors_make_one_report(bag, corrector, tmp_path):
    # corrector= plus correctors=[twin:<the same model>]: three conditions in one report, the
    # twin's trials equal with_corrector's (same model, same paired seeds), and the objective can
    # name the twin.
    out = tmp_path / "three"
    r = _cli(f"input={bag}", "gt=turtlebot3_world", f"corrector={corrector}",
             f"correctors=[twin:{corrector}]", "objective_condition=with_twin", "trials=1",
             f"out={out}", *TINY)  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    data = json.loads((out / "report.json").read_text())
    assert list(data["conditions"]) == [*CONDITIONS, "with_twin"]
    a, b = data["conditions"]["with_corrector"], data["conditions"]["with_twin"]
    assert a["trials"][0]["mapscore"] == b["trials"][0]["mapscore"]
    assert (out / "with_twin" / "trial_0" / "map.yaml").is_file()
    summary = json.loads((out / "evaluate.json").read_text())
    assert summary["objective"]["condition"] == "with_twin"
    assert "| with_twin | 1 |" in r.stdout
    bad = _cli(f"input={bag}", "gt=turtlebot3_world", "correctors=[9lives:x.onnx]", f"out={out}2")
    assert bad.returncode != 0 and "correctors" in bad.stderr.strip().splitlines()[-1]
    # nothing beyond Hydra's own files (written before the task runs)
    assert sorted(p.name for p in (tmp_path / "three2").iterdir()) == [".hydra", "evaluate.log"]


def test_a_rerun_removes_the_earlier_report_before_it_writes_anything(bag, tmp_path, monkeypatch):
    """A rerun into a folder that holds a report, stopped right after its inputs were read:
    the old report is gone, so it can never be read as describing the new run's maps."""
    import slam_ann.cli.evaluate  # noqa: F401 - registers the config schema _config composes
    import slam_ann.eval.comparison as comparison

    out = tmp_path / "eval"
    out.mkdir()
    for name in ("report.json", "report.md"):
        (out / name).write_text("an earlier run's report\n")

    def killed(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(comparison, "write_truth", killed)
    cfg = _config([f"input={bag}", "gt=turtlebot3_world", f"out={out}", *TINY, "trials=1"])
    with pytest.raises(KeyboardInterrupt):
        run_evaluate(cfg)
    assert not (out / "report.json").exists() and not (out / "report.md").exists()
