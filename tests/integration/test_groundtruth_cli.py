"""slam-ann-groundtruth: every method on a tiny simulated run, and the CLI's map-path handling."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_module

from slam_ann.cli.common import to_object
from slam_ann.cli.groundtruth import groundtruth, normalise_world_overrides
from slam_ann.errors import ConfigError, DataError
from slam_ann.eval.groundtruth import map_from_poses, observed_ground_truth
from slam_ann.io.map_server import read_map
from slam_ann.io.open import open_log
from slam_ann.io.tum import read_tum, write_tum
from slam_ann.sensor.spec import SensorConfig
from slam_ann.sim.config import DriveConfig, builtin_config
from slam_ann.sim.record import simulate_run, write_run
from slam_ann.sim.world import load_world
from slam_ann.trajectory import Trajectory

BIN = Path(sys.executable).parent


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    """20 s of turtlebot3_world with the lds01 laser (a spinning head), recorded."""
    run = simulate_run(
        "turtlebot3_world",
        None,
        builtin_config(SensorConfig, "sensor", "lds01"),
        builtin_config(DriveConfig, "drive", "turtlebot3_burger"),
        20.0,
        3,
    )
    folder = tmp_path_factory.mktemp("gt") / "run"
    write_run(run, folder)
    return folder


def _groundtruth(overrides: list[str]):
    with initialize_config_module(config_module="slam_ann_configs", version_base=None):
        cfg = compose("groundtruth", overrides=normalise_world_overrides(overrides))
    return groundtruth(cfg)


def _doc(out: Path) -> dict:
    return json.loads((out / "groundtruth.json").read_text())


def test_world_raster_and_observed(run_dir, tmp_path):
    world = load_world("turtlebot3_world")
    paths = _groundtruth(["method=world", "world=turtlebot3_world", f"out={tmp_path / 'w'}"])
    raster = read_map(paths["gt_map"])
    want = world.rasterise(0.05, 0.5)
    assert raster.grid == want.grid
    np.testing.assert_array_equal(raster.occupancy, want.occupancy)
    assert (tmp_path / "w" / "gt_map.png").is_file()
    assert _doc(tmp_path / "w")["cells"]["occupied"] == int((want.occupancy == 1).sum())

    # auto with a world and a log with true poses: observed
    out = tmp_path / "o"
    _groundtruth(["world=turtlebot3_world", f"input={run_dir / 'bag'}", f"out={out}"])
    assert _doc(out)["method"] == "observed"
    got = read_map(out / "gt_map.yaml")
    exact = observed_ground_truth(world, open_log(run_dir / "bag"), 0.05, 0.5)
    np.testing.assert_array_equal(got.occupancy, exact.occupancy)
    known = np.isfinite(got.occupancy)
    np.testing.assert_array_equal(got.occupancy[known], want.occupancy[known])
    assert 500 < known.sum() < np.isfinite(want.occupancy).sum()


def test_observed_processed_uses_the_slam_gate(run_dir, tmp_path):
    from slam_ann.eval.groundtruth import observed_processed_ground_truth
    from slam_ann.rbpf.presets import slam_config

    out = tmp_path / "op"
    _groundtruth(
        [
            "method=observed_processed",
            "world=turtlebot3_world",
            f"input={run_dir / 'bag'}",
            f"out={out}",
        ]
    )
    doc = _doc(out)
    log = open_log(run_dir / "bag")
    assert doc["method"] == "observed_processed"
    assert 1 < doc["processed_scans"] < log.num_scans
    world = load_world("turtlebot3_world")
    exact, frames = observed_processed_ground_truth(world, log, slam_config("lds01"), 0.05, 0.5)
    assert len(frames) == doc["processed_scans"]
    got = read_map(out / "gt_map.yaml")
    np.testing.assert_array_equal(got.occupancy, exact.occupancy)
    every = observed_ground_truth(world, log, 0.05, 0.5)
    assert np.isfinite(got.occupancy).sum() < np.isfinite(every.occupancy).sum()


def test_poses_from_the_log_and_from_a_tum_file(run_dir, tmp_path):
    log = open_log(run_dir / "bag")
    out = tmp_path / "p"
    _groundtruth([f"input={run_dir / 'bag'}", f"out={out}", "progress=false"])  # auto: poses
    assert _doc(out)["method"] == "poses"
    got = read_map(out / "gt_map.yaml")
    with initialize_config_module(config_module="slam_ann_configs", version_base=None):
        slam = to_object(compose("groundtruth", overrides=["input=x"])).slam
    want = map_from_poses(log, log.gt_poses, slam)
    assert got.grid == want.grid
    np.testing.assert_array_equal(got.occupancy, want.occupancy)
    # The same poses from a TUM file give the same map.
    tum = write_tum(tmp_path / "truth.tum", Trajectory(log.stamps, log.gt_poses))
    out2 = tmp_path / "p2"
    _groundtruth(["method=poses", f"input={run_dir / 'bag'}", f"poses={tum}", f"out={out2}"])
    np.testing.assert_array_equal(read_map(out2 / "gt_map.yaml").occupancy, got.occupancy)
    # A trajectory that does not cover the scans is refused.
    short = write_tum(tmp_path / "short.tum", Trajectory(log.stamps[:5], log.gt_poses[:5]))
    with pytest.raises(DataError, match="outside it"):
        _groundtruth(["method=poses", f"input={run_dir / 'bag'}", f"poses={short}",
                      f"out={tmp_path / 'p3'}"])  # fmt: skip


def test_slam_built_reference_map(run_dir, tmp_path):
    out = tmp_path / "s"
    _groundtruth(["method=slam", f"input={run_dir / 'bag'}", "slam.particles=4",
                  f"out={out}", "progress=false"])  # fmt: skip
    doc = _doc(out)
    assert doc["method"] == "slam" and doc["processed_scans"] > 5
    gt = read_map(out / "gt_map.yaml")
    assert set(np.unique(gt.occupancy[np.isfinite(gt.occupancy)])) <= {0.0, 1.0}
    assert doc["cells"]["occupied"] > 100
    traj = read_tum(out / "trajectory.tum")
    assert len(traj) == doc["processed_scans"]


def test_missing_inputs_are_config_errors(tmp_path):
    never = tmp_path / "never"
    with pytest.raises(ConfigError, match="needs input"):
        _groundtruth(["method=observed", "world=turtlebot3_world", f"out={never}"])
    with pytest.raises(ConfigError, match="needs world"):
        _groundtruth(["method=world", f"out={never}"])
    assert not never.exists()


def test_cli_reads_a_map_world_by_path(run_dir, tmp_path):
    # world=<map.yaml> is a map world; the null group first gets a carrier option.
    ov = normalise_world_overrides([f"world={run_dir / 'gt_map.yaml'}", "method=world"])
    assert ov[0] == "world=turtlebot3_world" and ov[1] == "world.name=map"
    out = tmp_path / "cli"
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    r = subprocess.run(
        [str(BIN / "slam-ann-groundtruth"), "method=world", f"world={run_dir / 'gt_map.yaml'}",
         f"out={out}"],
        capture_output=True, text=True, env=env, timeout=120,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    assert "world: world gt_map" in r.stdout
    src = read_map(run_dir / "gt_map.yaml")
    got = read_map(out / "gt_map.yaml")
    # The map world re-rasterised on its own lattice is the map again, cell for cell.
    assert got.grid == src.grid
    np.testing.assert_array_equal(got.occupancy, src.occupancy)
    r2 = subprocess.run(
        [str(BIN / "slam-ann-groundtruth"), "method=observed", "world=turtlebot3_world",
         f"out={out}"],
        capture_output=True, text=True, env=env, timeout=120,
    )  # fmt: skip
    assert r2.returncode == 1 and "error: method=observed needs input" in r2.stderr
