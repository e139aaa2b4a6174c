"""slam-ann-pipeline end to end: a tiny configuration (seconds), its resume logic, and the full
default pipeline (``@pytest.mark.slow``: minutes)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_module

from slam_ann.cli.common import to_object
from slam_ann.eval.verify import verify_report
from slam_ann_training.pipeline import STAGES, run_pipeline

CONDITIONS = ("without_corrector", "with_corrector")
# Everything tiny: 30 readings per calibration distance, two widths, 50 LM epochs at most,
# 40 s of turtlebot3_world, 2 trials of 5 particles, a 2000-reading parity check.
TINY = [
    "calibration.readings_per_distance=30",
    "widths=[2,4]",
    "train.optim.epochs=50",
    "world=turtlebot3_world",
    "duration_s=40",
    "trials=2",
    "slam.particles=5",
    "export.parity_readings=2000",
    "previews=false",
    "tensorboard=false",
    "progress=false",
]


def _config(out: Path, overrides: list[str]):
    with initialize_config_module(config_module="slam_ann_configs", version_base=None):
        return to_object(compose("pipeline", overrides=[f"out={out}", *overrides]))


def _check_contract(out: Path, trials: int) -> dict:
    for name in ("report.md", "report.json", "gt_map.yaml", "model.onnx", "pipeline.json"):
        assert (out / name).is_file(), name
    data = json.loads((out / "report.json").read_text())
    assert list(data["conditions"]) == list(CONDITIONS)
    for cond in CONDITIONS:
        c = data["conditions"][cond]
        assert c["n_trials"] == trials
        assert sorted(p.name for p in (out / cond).glob("trial_*")) == [
            f"trial_{k}" for k in range(trials)
        ]
        for k, t in enumerate(c["trials"]):
            assert (out / cond / f"trial_{k}" / "map.yaml").is_file()
            assert set(t["mapscore"]) >= {"overall", "free", "occupied"}
        for key in ("overall", "free", "occupied"):
            assert set(c["mapscore"][key]) == {"mean", "std", "n"}
        assert set(c["loop_closures"]) >= {"closed", "total"}
        assert c["ate_rmse"]["n"] == trials
    # Acceptance 3: the numbers in report.md equal those recomputed from the saved maps.
    assert verify_report(out) == []
    return data


def test_tiny_pipeline_runs_resumes_and_recomputes_what_changed(tmp_path):
    out = tmp_path / "run"
    res = run_pipeline(_config(out, TINY))
    assert list(res.stages) == list(STAGES)
    assert not any(r.skipped for r in res.stages.values())
    data = _check_contract(out, 2)
    assert "| with_corrector | 2 |" in res.table
    doc = json.loads((out / "pipeline.json").read_text())
    assert set(doc["stages"]) == set(STAGES)
    assert doc["total_wall_s"] > 0
    assert doc["stages"]["sweep"]["outputs"]["best_hidden"] in (2, 4)
    assert doc["stages"]["export"]["outputs"]["parity_max_abs_diff_m"] <= 1e-5
    # The corrector was trained on the same unit that drove the run.
    side = json.loads((out / "calibration" / "calibration.json").read_text())
    assert side["sensor"]["unit"] == doc["config"]["sensor"]["unit"]
    report_before = (out / "report.json").read_text()

    # Same config: every stage is skipped and nothing changes.
    again = run_pipeline(_config(out, TINY))
    assert all(r.skipped for r in again.stages.values())
    assert (out / "report.json").read_text() == report_before

    # More trials: only the evaluate stage runs again.
    more = run_pipeline(_config(out, [*TINY, "trials=3"]))
    assert [n for n, r in more.stages.items() if not r.skipped] == ["evaluate"]
    _check_contract(out, 3)
    # Back to 2: the third trial of the previous evaluation is gone, not left behind.
    back = run_pipeline(_config(out, TINY))
    assert [n for n, r in back.stages.items() if not r.skipped] == ["evaluate"]
    again_data = _check_contract(out, 2)
    assert again_data["conditions"] == data["conditions"]  # deterministic under the seed

    # A different route length re-simulates and re-evaluates, but keeps calibration and sweep.
    other = run_pipeline(_config(out, [*TINY, "duration_s=30"]))
    assert [n for n, r in other.stages.items() if not r.skipped] == ["simulate", "evaluate"]


def test_pipeline_cli_prints_the_table(tmp_path):
    out = tmp_path / "cli"
    env = {**os.environ, "OMP_NUM_THREADS": "2", "PYTHONWARNINGS": "ignore"}
    r = subprocess.run(
        [str(Path(sys.executable).parent / "slam-ann-pipeline"), f"out={out}", *TINY,
         "trials=1"],
        capture_output=True, text=True, env=env, timeout=300,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    assert "| without_corrector | 1 |" in r.stdout and "| with_corrector | 1 |" in r.stdout
    assert "pipeline: " in r.stdout
    assert verify_report(out) == []


@pytest.mark.slow
def test_default_pipeline(tmp_path):
    """The README's first command: lds01, reduced sweep, corridor_loop, 10 + 10 trials."""
    out = tmp_path / "default"
    res = run_pipeline(_config(out, ["progress=false"]))
    data = _check_contract(out, 10)
    assert res.total_s < 900, res.total_s  # s; the target is 600 on 2 cores (benchmarks/)
    for cond in CONDITIONS:
        assert data["conditions"][cond]["loop_closures"]["total"] == 10  # the loop is revisited
