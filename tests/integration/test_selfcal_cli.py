"""``slam-ann-selfcal`` end to end on a tiny simulated run, as a user runs it.

The run: 60 s of turtlebot3_world with the lds01 unit 0 (seed 1); SLAM with 5 particles; two
iterations of a 5-neuron corrector with a capped LM; a small wall table of the same unit for the
comparison. The test checks the outputs and their contracts (schema, metadata, report), not the
accuracy, which needs a long drive (docs/benchmarks.md "Self-calibration" says what it reaches and
how it was measured).
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from slam_ann.io.calibration import read_calibration_table, write_calibration_table
from slam_ann.sensor.spec import SensorConfig
from slam_ann.sim.calibration import simulate_calibration
from slam_ann.sim.config import CalibrationConfig, DriveConfig, builtin_config
from slam_ann.sim.record import simulate_run, write_run

ENV = {**os.environ, "OMP_NUM_THREADS": "2", "PYTHONWARNINGS": "ignore"}
TINY = [
    "slam.particles=5",
    "train.model.hidden=5",
    "train.optim.epochs=40",
    "export.parity_readings=2000",
    "progress=false",
    "previews=false",
]


def _console(name: str) -> str:
    exe = Path(sys.executable).with_name(name)
    return str(exe) if exe.is_file() else name


@pytest.fixture(scope="module")
def run_and_wall(tmp_path_factory) -> tuple[Path, Path]:
    sensor = builtin_config(SensorConfig, "sensor", "lds01")
    run = simulate_run(
        "turtlebot3_world",
        None,
        sensor,
        builtin_config(DriveConfig, "drive", "turtlebot3_burger"),
        60.0,
        1,
    )
    folder = tmp_path_factory.mktemp("selfcal")
    bag = write_run(run, folder / "run")["bag"]
    cal = replace(
        builtin_config(CalibrationConfig, "calibration", "default"), readings_per_distance=60
    )
    wall = write_calibration_table(
        simulate_calibration(sensor, cal, 0, "main"), folder / "wall" / "calibration.csv"
    )
    write_calibration_table(
        simulate_calibration(sensor, cal, 0, "heldout"), folder / "wall" / "heldout.csv"
    )
    return bag, wall


def _selfcal(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [_console("slam-ann-selfcal"), *args],
        capture_output=True,
        text=True,
        timeout=300,
        env=ENV,
    )


def test_selfcal_writes_every_output_with_its_contract(run_and_wall, tmp_path):
    bag, wall = run_and_wall
    out = tmp_path / "sc"
    proc = _selfcal(
        f"input={bag}", f"out={out}", f"wall={wall}", "sensor=lds01", "iterations=2", *TINY
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    for name in ("calibration.csv", "calibration.json", "model.onnx", "model.json", "selfcal.png"):
        assert (out / name).is_file(), name
    for i in (1, 2):
        for name in ("calibration.csv", "model.onnx", "slam/map.yaml", "train/model.ckpt"):
            assert (out / f"iter_{i}" / name).is_file(), (i, name)
    assert (out / "model.onnx").read_bytes() == (out / "iter_2" / "model.onnx").read_bytes()

    # The table: the wall protocol's columns first, then the extra ones; the reader takes it.
    with open(out / "calibration.csv", newline="") as f:
        header = next(csv.reader(f))
    assert header[:5] == ["true_distance", "reading", "beam_angle", "profile", "unit"]
    assert header[5:] == ["used_reading", "incidence", "frame", "beam", "scans_seen"]
    table = read_calibration_table(out / "calibration.csv")
    assert len(table) > 200 and table.profile == "lds01"
    assert np.all(table.true_distance > 0.1) and np.all(table.true_distance < 3.6)
    assert np.abs(table.reading - table.true_distance).max() <= 0.2 + 1e-3  # the gross gate
    side = json.loads((out / "calibration.json").read_text())
    assert side["method"] == "selfcal" and side["iteration"] == 2

    # The model: the export's metadata, the method and iteration in its info.
    from slam_ann.runtime import OnnxRangeCorrector

    rc = OnnxRangeCorrector.from_onnx(out / "model.onnx")
    info = rc.info["info"]  # the CorrectorInfo as JSON text (decode keeps unknown types as str)
    extra = (info if isinstance(info, dict) else json.loads(info))["extra"]
    assert extra["method"] == "selfcal" and extra["iteration"] == 2
    assert rc.range_min >= 0.12 and rc.range_max <= 3.5
    r = np.linspace(0.3, 3.0, 50, dtype=np.float32)
    assert np.all(np.abs(rc.correct(r) - r) < 0.2)  # a correction, not a different sensor

    report = json.loads((out / "report.json").read_text())
    assert [it["iteration"] for it in report["iterations"]] == [1, 2]
    # Two iterations are the cap here: the stopping rule may not end before min_iterations (2).
    assert report["stopped"] == {"after": 2, "of": 2, "reason": "cap"}
    for it in report["iterations"]:
        conv = it["convergence"]
        assert conv["curve_change_rms_m"] >= 0 and it["mean_match_score"] > 0
        assert (conv["score_gain"] is None) == (it["iteration"] == 1)
        # scale=auto: the reference chosen by evidence, and the reason, per iteration.
        assert it["scale"]["setting"] == "auto"
        assert it["scale"]["reference"] in ("map", "odometry") and it["scale"]["why"]
        assert it["scale"]["applied"] == (it["scale"]["reference"] == "odometry")
        pairs = it["pairs"]
        named = sum(v for k, v in pairs.items() if k != "beams")
        assert named == pairs["beams"] and pairs["kept"] > 0
        assert set(report["reasons"]) <= set(pairs)
    curves = report["curves"]
    assert curves["true_bias"]["profile"] == "lds01"
    assert {"iteration_1", "iteration_2", "wall"} <= set(curves)
    assert set(curves["iteration_2"]["components"]) == {"offset", "slope", "wave"}
    # The wall-trained model on its own unit's held-out data beats the raw readings.
    mse = report["wall"]["mse"]["span"]
    assert mse["wall_mse"] < mse["raw_mse"]
    assert mse["ratio_selfcal_to_wall"] == pytest.approx(mse["iteration_2_mse"] / mse["wall_mse"])
    assert report["wall"]["data"].endswith("heldout.csv")
    assert "RMSE vs true bias" in proc.stdout and "wall data MSE" in proc.stdout


def test_selfcal_casts_into_local_maps_that_widen(run_and_wall, tmp_path):
    bag, _ = run_and_wall
    out = tmp_path / "sub"
    proc = _selfcal(
        f"input={bag}", f"out={out}", "iterations=2", "submaps.travel=2", "stop.rule=cap", *TINY
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads((out / "report.json").read_text())
    its = report["iterations"]
    assert [it["submap_travel_m"] for it in its] == [2.0, 4.0]  # growth 2 per iteration
    for it in its:
        pairs = it["pairs"]
        assert pairs["kept"] >= 200  # min_pairs, or the run would have failed
        assert sum(v for k, v in pairs.items() if k != "beams") == pairs["beams"]
    assert (out / "model.onnx").is_file()


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["input=/nonexistent/bag"], "input log not found"),
        (["wall=notes.txt"], "wall: expected a wall-calibration table"),
        (["corrector=/nonexistent/m.onnx"], "m.onnx"),
        (["iterations=0"], "iterations must be >= 1"),
        (["stop.rule=sometimes"], "stop.rule must be converged or cap"),
        (["scale_z=0"], "scale_z must be > 0"),
        (["submaps.growth=0.5"], "submaps.growth must be >= 1"),
    ],
)
def test_bad_input_is_one_error_line(run_and_wall, tmp_path, args, needle):
    bag, _ = run_and_wall
    base = [f"input={bag}", f"out={tmp_path / 'bad'}", *TINY]
    proc = _selfcal(*base, *args)
    assert proc.returncode != 0
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1 and needle in lines[0], proc.stderr[-2000:]


@pytest.mark.parametrize(
    "overrides",
    [
        [],
        ["sensor=lds01", "sensor.noise.bias_gain=4"],
        ["sensor=gazebo", "slam=gmapping_carmen", "input_opts=carmen"],
        ["scale=odometry", "scale_step=0.5", "train.model.hidden=10", "optim@train.optim=adam"],
        ["scale=map", "stop.rule=cap", "stop.curve_rms=0.002", "iterations=3"],
        ["submaps.travel=8", "submaps.growth=1.5", "submaps.min_scans=5"],
        ["device=cpu"],
        ["device=cuda:1"],
    ],
)
def test_the_config_composes_into_its_schema(overrides):
    """The app's config with its groups' options (tests/integration/test_configs_compose.py
    covers the apps it lists; this one composes here), and ``device`` as every computing app."""
    from hydra import compose, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra

    import slam_ann_training.selfcal  # noqa: F401 - registers the schema
    from slam_ann.cli.common import to_object

    GlobalHydra.instance().clear()
    with initialize_config_module(config_module="slam_ann_configs", version_base=None):
        cfg = compose(config_name="selfcal", overrides=["input=x.bag", *overrides])
        obj = to_object(cfg)
    GlobalHydra.instance().clear()
    assert type(obj).__name__ == "SelfcalConfig"
    assert obj.train.data.heldout_path == ""
    if "sensor=lds01" in overrides:
        assert obj.sensor.noise.bias_gain == 4.0
    if not any(o.startswith("sensor=") for o in overrides):
        assert obj.sensor is None
    for o in overrides:
        if o.startswith("device="):
            assert obj.device == o.split("=", 1)[1]
