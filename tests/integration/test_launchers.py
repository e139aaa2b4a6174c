"""The cluster launchers run a sweep: a two-width, one-epoch slam-ann-train multirun under
submitit's local launcher (the local twin of configs/hydra/launcher/slurm.yaml) and under
configs/hydra/launcher/ray_cluster.yaml (``address: null`` starts a local Ray). Each job must
leave its ``metrics.json`` and ``model.ckpt`` and the sweep callback its summary.

Needs the ``cluster`` extra (``pip install "slam-ann[cluster]"``); skipped without it. Each case
takes about a minute on two shared cores (every job is a fresh Python importing torch and
Lightning); Ray also starts a local head node and its workers, so that case is ``slow``.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from slam_ann.io.calibration import write_calibration_table
from slam_ann_training.synthetic import grid, load_sensor_profile, wall_table

BIN = Path(sys.executable).parent
ENV = {
    **os.environ,
    "OMP_NUM_THREADS": "1",
    "PYTHONWARNINGS": "ignore",
    "RAY_USAGE_STATS_ENABLED": "0",  # no telemetry prompt or upload from a test
}
WIDTHS = (2, 3)


@pytest.fixture(scope="module")
def table(tmp_path_factory):
    """A tiny lds01 calibration table (18 stands x 6 readings) and held-out table beside it."""
    folder = tmp_path_factory.mktemp("calib")
    sensor = load_sensor_profile("lds01")
    g = torch.Generator().manual_seed(0)
    write_calibration_table(
        wall_table(sensor, grid(0.1, 3.5, 0.2), 6, g), folder / "calibration.csv"
    )
    write_calibration_table(wall_table(sensor, grid(0.2, 3.4, 0.4), 3, g), folder / "heldout.csv")
    return folder / "calibration.csv"


def _sweep(table: Path, out: Path, *launcher: str, timeout: int = 300):
    args = [
        str(BIN / "slam-ann-train"),
        "-m",
        f"data.path={table}",
        f"model.hidden={','.join(map(str, WIDTHS))}",
        "optim.epochs=1",
        "trainer=quiet",
        f"out={out}",
        *launcher,
    ]
    return subprocess.run(args, capture_output=True, text=True, env=ENV, timeout=timeout)


def _check_outputs(out: Path, r: subprocess.CompletedProcess) -> None:
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
    for h in WIDTHS:
        run = out / f"model.hidden={h},optim.epochs=1"  # the run folder names its overrides
        metrics = json.loads((run / "metrics.json").read_text())
        assert (run / "model.ckpt").is_file(), sorted(p.name for p in run.iterdir())
        assert (metrics["hidden"], metrics["epochs"]) == (h, 1)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["finished"] == len(WIDTHS)
    assert sorted(row["hidden"] for row in summary["rows"]) == list(WIDTHS)


def test_submitit_local_runs_a_sweep(table, tmp_path):
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher")
    out = tmp_path / "submitit"
    r = _sweep(table, out, "hydra/launcher=submitit_local", "hydra.launcher.timeout_min=5")
    _check_outputs(out, r)


@pytest.mark.slow
def test_ray_launcher_runs_a_sweep_on_a_local_ray(table, tmp_path):
    pytest.importorskip("ray")
    pytest.importorskip("hydra_plugins.hydra_ray_launcher")
    out = tmp_path / "ray"
    r = _sweep(
        table,
        out,
        "hydra/launcher=ray_cluster",
        "+hydra.launcher.ray.init.num_cpus=2",
        "+hydra.launcher.ray.init.include_dashboard=false",
    )
    _check_outputs(out, r)
