"""``slam-ann-slam`` as a user runs it: outputs, memory accounting, and a lean import."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from slam_ann.sensor.spec import SensorConfig
from slam_ann.sim.config import DriveConfig, builtin_config
from slam_ann.sim.record import simulate_run, write_run
from slam_ann.sim.world import load_world


@pytest.fixture(scope="module")
def bag(tmp_path_factory) -> Path:
    run = simulate_run(
        load_world("turtlebot3_world"),
        None,
        builtin_config(SensorConfig, "sensor", "gazebo"),
        builtin_config(DriveConfig, "drive", "turtlebot3_burger"),
        40.0,
        seed=0,
    )
    folder = tmp_path_factory.mktemp("sim")
    paths = write_run(run, folder)
    return Path(paths.get("bag", folder / "bag"))


def _console(name: str) -> str:
    exe = Path(sys.executable).with_name(name)
    return str(exe) if exe.is_file() else name


def test_slam_cli_writes_every_output_and_memory_accounting(bag, tmp_path):
    out = tmp_path / "run"
    proc = subprocess.run(
        [
            _console("slam-ann-slam"),
            f"input={bag}",
            f"out={out}",
            "trials=2",
            "slam.particles=6",
            "slam.linear_update=0.2",
            "slam.resample_threshold=0.99",  # resample often: survivors then share tiles
            "progress=false",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    for folder in (out, out / "trial_0", out / "trial_1"):
        for name in ("map.pgm", "map.yaml", "map.png", "trajectory.tum", "scans.csv"):
            assert (folder / name).is_file(), folder / name
    (events,) = (out / "tensorboard").iterdir()
    summary = json.loads((out / "slam.json").read_text())
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(events), size_guidance={"scalars": 0, "images": 0})
    acc.Reload()
    assert len(acc.Scalars("slam/neff")) == summary["processed"]
    assert {t for t in acc.Tags()["images"]} == {"map/trial_0", "map/trial_1"}
    mem = summary["memory"]
    assert mem["maps"] == 12 and summary["processed"] > 5
    assert 0 < mem["live_tiles"] <= mem["pool_tiles_used"] <= mem["pool_capacity_tiles"]
    assert mem["peak_bytes"] >= mem["pool_tiles_used"] * mem["tile_bytes"]
    # Maps share tiles: the pool holds fewer tiles than the maps' tables name.
    assert mem["live_tiles"] < mem["table_entries_written"]


def test_importing_the_slam_app_loads_neither_matplotlib_nor_tensorboard():
    code = (
        "import sys, slam_ann.cli.slam, slam_ann.rbpf.filter, slam_ann.io.open; "
        "bad = [m for m in ('matplotlib', 'tensorboard', 'lightning', 'onnxruntime') "
        "if m in sys.modules]; print(bad); sys.exit(1 if bad else 0)"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_slam_multirun_writes_each_job_into_its_own_folder(bag, tmp_path):
    out = tmp_path / "sweep"
    proc = subprocess.run(
        [
            _console("slam-ann-slam"),
            "-m",
            f"input={bag}",
            "seed=0,5",
            f"out={out}",
            "slam.particles=4",
            "slam.linear_update=0.2",
            "progress=false",
            "tensorboard=false",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    jobs = sorted(p for p in out.iterdir() if p.is_dir())
    assert [p.name.split("_")[0] for p in jobs] == ["0", "1"]
    assert all("seed=" in p.name for p in jobs)  # named by the input and the job's overrides
    paths = [(job / "trajectory.tum").read_text() for job in jobs]
    assert all((job / "slam.json").is_file() and (job / "map.yaml").is_file() for job in jobs)
    assert paths[0] != paths[1]  # two seeds, two results: neither job overwrote the other
    assert not (out / "trajectory.tum").exists()


def test_the_app_also_runs_as_a_module(bag, tmp_path):
    # python -m slam_ann.cli.slam defines the schema in __main__; its Hydra mirror must still
    # be named after an importable module.
    out = tmp_path / "as_module"
    proc = subprocess.run(
        [sys.executable, "-m", "slam_ann.cli.slam", f"input={bag}", f"out={out}",
         "slam.particles=4", "progress=false", "tensorboard=false"],
        capture_output=True,
        text=True,
        timeout=600,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (out / "trajectory.tum").is_file()
