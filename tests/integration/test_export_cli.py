"""slam-ann-export as a user runs it: a real training run and a sweep's best.ckpt to ONNX."""

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from slam_ann.runtime import OnnxRangeCorrector
from slam_ann.sensor.corrector import load_corrector
from slam_ann_training.config import DataConfig, ModelConfig, TrainConfig, TrainerConfig
from slam_ann_training.run import run_training
from slam_ann_training.sweep_summary import summarise
from slam_ann_training.synthetic import grid, load_sensor_profile, wall_table

ENV = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"}
BIN = Path(sys.executable).parent
TOL = 1e-5  # m


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """A one-run "sweep" folder: <sweep>/model.hidden=8/{model.ckpt, config.yaml, metrics.json},
    summarised into <sweep>/best.ckpt + best.json as slam-ann-sweep-summary does."""
    folder = tmp_path_factory.mktemp("sweep")
    table = wall_table(
        load_sensor_profile("lds01"), grid(0.1, 3.5, 0.1), 20, torch.Generator().manual_seed(0)
    )
    quiet = TrainerConfig(tensorboard=False, figures=False, progress=False, threads=1)
    cfg = TrainConfig(model=ModelConfig(hidden=8), trainer=quiet, data=DataConfig(path="<mem>"))
    run = folder / "model.hidden=8"
    metrics = run_training(cfg, run, table=table, resolved_yaml="model:\n  hidden: 8\n")
    summarise(folder)
    return folder, run, metrics


def _export(*args, cwd):
    return subprocess.run(
        [str(BIN / "slam-ann-export"), *args],
        capture_output=True,
        text=True,
        env=ENV,
        timeout=120,
        cwd=cwd,
    )


def test_export_a_run_and_a_sweep(sweep, tmp_path):
    folder, run, metrics = sweep
    # a run folder of a sweep has '=' in its name: Hydra needs the value quoted
    r = _export(f"checkpoint='{run / 'model.ckpt'}'", "out=model.onnx", "device=cpu", cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "parity max |onnxruntime - torch|" in r.stdout
    assert r.stdout.rstrip().endswith("on cpu / CPUExecutionProvider")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.json", "model.onnx"]  # no .hydra

    rc = OnnxRangeCorrector.from_onnx(tmp_path / "model.onnx")
    sha = hashlib.sha256((run / "config.yaml").read_bytes()).hexdigest()
    assert (rc.info["config_hash"], rc.info["config_source"]) == (sha, "config.yaml")
    assert rc.hidden == 8 and rc.info["profile"] == "lds01"
    assert rc.info["test_mse"] == metrics["test"]["corrected_mse"]
    assert rc.info["parity_max_abs_diff"] <= TOL and rc.info["parity_readings"] == 100_000
    torch_model = load_corrector(run / "model.ckpt")
    r_m = np.random.default_rng(0).uniform(0.0, 4.5, (50, 360)).astype(np.float32)
    ref = torch_model.correct(torch.from_numpy(r_m)).numpy()
    assert np.abs(rc.correct(r_m) - ref).max() <= TOL

    out = tmp_path / "best.onnx"
    r = _export(f"checkpoint={folder / 'best.ckpt'}", f"out={out}", cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    info = OnnxRangeCorrector.from_onnx(out).info
    assert (info["config_hash"], info["config_source"]) == (sha, f"{run.name}/config.yaml")
    assert info["checkpoint"] == "best.ckpt"
    side = json.loads(out.with_suffix(".json").read_text())
    assert side["parity"]["passed"] and side["nodes"] == ["Gemm", "Gemm", "Gemm", "Tanh", "Gemm"]
    from slam_ann_export.cli import resolve_checkpoint

    assert resolve_checkpoint(folder) == folder / "best.ckpt"  # checkpoint=<sweep dir> works too


def test_refusals_print_one_line_and_write_nothing(tmp_path):
    bad = tmp_path / "bad.ckpt"
    torch.save({"state_dict": {"w": torch.zeros(2)}}, bad)
    work = tmp_path / "work"
    work.mkdir()
    r = _export(f"checkpoint={bad}", "out=model.onnx", cwd=work)
    assert r.returncode == 1
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith("error: ") and str(bad) in last and "Traceback" not in r.stderr
    r = _export("out=model.onnx", cwd=work)
    assert r.returncode == 1 and "checkpoint is required" in r.stderr
    assert list(work.iterdir()) == []


def test_folder_without_checkpoint_is_refused(tmp_path):
    from slam_ann.errors import ModelFileError
    from slam_ann_export.cli import resolve_checkpoint

    with pytest.raises(ModelFileError, match=r"holds none of \['best.ckpt', 'model.ckpt'\]"):
        resolve_checkpoint(tmp_path)
    shutil.copyfile(__file__, tmp_path / "model.ckpt")
    assert resolve_checkpoint(tmp_path) == tmp_path / "model.ckpt"
