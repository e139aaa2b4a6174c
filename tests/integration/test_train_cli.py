"""slam-ann-train and slam-ann-sweep-summary as a user runs them (subprocesses, tiny tables)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from slam_ann.io.calibration import write_calibration_table
from slam_ann.sensor.corrector import load_corrector
from slam_ann_training.synthetic import grid, load_sensor_profile, wall_table

ENV = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"}
BIN = Path(sys.executable).parent


@pytest.fixture(scope="module")
def tables(tmp_path_factory):
    """calibration.csv (35 stands x 30 readings) + heldout.csv next to it, lds01."""
    folder = tmp_path_factory.mktemp("calib")
    sensor = load_sensor_profile("lds01")
    g = torch.Generator().manual_seed(0)
    write_calibration_table(
        wall_table(sensor, grid(0.1, 3.5, 0.1), 30, g), folder / "calibration.csv"
    )
    write_calibration_table(
        wall_table(sensor, grid(0.15, 3.45, 0.1), 10, g), folder / "heldout.csv"
    )
    return folder


def _train(*args, timeout=240):
    return subprocess.run(
        [str(BIN / "slam-ann-train"), *args],
        capture_output=True,
        text=True,
        env=ENV,
        timeout=timeout,
    )


def test_single_run_contract_skip_and_bad_input(tables, tmp_path):
    out = tmp_path / "h8"
    args = [
        f"data.path={tables / 'calibration.csv'}",
        "model.hidden=8",
        "optim=lm",
        "seed=0",
        f"out={out}",
        "trainer=quiet",
    ]
    r = _train(*args)
    assert r.returncode == 0, r.stderr[-2000:]
    m = json.loads((out / "metrics.json").read_text())
    for split in ("test", "heldout"):
        assert set(m[split]) >= {"raw_mse", "corrected_mse", "n"}
        assert 0 < m[split]["corrected_mse"] < m[split]["raw_mse"]
    assert m["hidden"] == 8 and m["optim"] == "lm" and m["stop_reason"]
    assert {"per_distance", "cleaning", "epochs", "wall_time_s", "noise_floor"} <= set(m)
    net = load_corrector(out / "model.ckpt")
    assert net.hidden_size == 8 and net.info.test_mse == pytest.approx(m["test"]["corrected_mse"])
    assert "model:" in (out / "config.yaml").read_text()
    stamp = (out / "metrics.json").stat().st_mtime_ns
    r = _train(*args)  # same config, same data: nothing to redo
    assert r.returncode == 0 and "skipped: finished" in r.stdout + r.stderr
    assert (out / "metrics.json").stat().st_mtime_ns == stamp

    one = tmp_path / "one.csv"
    one.write_text("true_distance,reading\n" + "1.0,1.01\n" * 50)
    r = _train(f"data.path={one}", f"out={tmp_path / 'bad'}", "trainer=quiet")
    assert r.returncode == 1
    assert r.stderr.strip().splitlines()[-1].startswith("error: ")
    assert "single distinct value" in r.stderr and "Traceback" not in r.stderr


def test_reduced_sweep_under_joblib_survives_a_failing_job(tables, tmp_path):
    out = tmp_path / "sweep"
    args = [
        "-m",
        f"data.path={tables / 'calibration.csv'}",
        "sweep=width_reduced",
        "model.hidden=5,20,0",
        "hydra.launcher.n_jobs=2",
        "trainer=quiet",
        f"out={out}",
    ]
    r = _train(*args)
    assert r.returncode == 0, r.stderr[-2000:]
    assert (out / "model.hidden=0" / "failed.json").is_file()
    for h in (5, 20):
        assert (out / f"model.hidden={h}" / "metrics.json").is_file()
    summary = json.loads((out / "summary.json").read_text())
    assert (summary["finished"], summary["failed"]) == (2, 1)
    assert (out / "summary.csv").is_file() and (out / "mse_vs_hidden.png").is_file()
    assert load_corrector(out / "best.ckpt").hidden_size == summary["best"]["hidden"]
    assert "INFO: GPU available" not in r.stdout + r.stderr  # Lightning kept quiet in workers


def test_full_width_sweep_5_to_60_and_its_resume(tables, tmp_path):
    # The acceptance: the whole 5..60 grid under the joblib launcher (reduced data).
    out = tmp_path / "width"
    args = [
        "-m",
        f"data.path={tables / 'calibration.csv'}",
        "sweep=width",
        "hydra.launcher.n_jobs=2",
        "trainer=quiet",
        f"out={out}",
    ]
    r = _train(*args, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["finished"] == 12
    assert sorted(row["hidden"] for row in summary["rows"]) == list(range(5, 61, 5))
    assert (out / "mse_vs_hidden.png").is_file() and (out / "best.ckpt").is_file()
    test_best = min(row["test_corrected_mse"] for row in summary["rows"])
    assert summary["best"]["test_corrected_mse"] == test_best
    # Re-running the same sweep redoes nothing: every job finds its finished metrics.json.
    stamps = {p: p.stat().st_mtime_ns for p in out.glob("*/metrics.json")}
    r = _train(*args, timeout=600)
    assert r.returncode == 0 and (r.stdout + r.stderr).count("skipped: finished") == 12
    assert stamps == {p: p.stat().st_mtime_ns for p in out.glob("*/metrics.json")}


def test_importing_the_apps_changes_no_logging_or_warnings():
    # quiet_lightning runs inside the task, never at import (issue 14).
    code = (
        "import logging, warnings;"
        "import slam_ann_training.train, slam_ann_training.pipeline;"
        "from slam_ann_training.run import QUIET_WARNINGS;"
        "ours = [f for f in warnings.filters if f[1] and f[1].pattern in QUIET_WARNINGS];"
        "assert not ours, ours;"
        "assert logging.getLogger('lightning').level == logging.NOTSET, 'lightning level set';"
        "print('ok')"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stdout + r.stderr
