"""slam-ann-correct-bag as a user runs it: ROS 2 and ROS 1 bags, keep_raw, overwrite, refusals."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from slam_ann.geometry import wrap_angle
from slam_ann.io.log import LaserInfo, ScanLog
from slam_ann.io.rosbag import bag_topics, read_bag, write_bag
from slam_ann.runtime import OnnxRangeCorrector
from slam_ann.sensor.corrector import CorrectorInfo
from slam_ann.sensor.corrector import RangeCorrector as TorchCorrector
from slam_ann_export.onnx_export import export_corrector

ENV = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"}
BIN = Path(sys.executable).parent
B = 360


def _log(T=25, seed=0):
    rng = np.random.default_rng(seed)
    ranges = rng.uniform(0.0, 4.0, (T, B)).astype(np.float32)
    ranges[rng.random((T, B)) < 0.1] = 0.0
    odom = np.cumsum(rng.normal(0, 0.05, (T, 3)), axis=0)
    odom[:, 2] = wrap_angle(odom[:, 2])
    laser = LaserInfo(range_min=0.12, range_max=3.5, scan_time=0.2, profile="lds01")
    return ScanLog(
        1.7e9 + 0.2 * np.arange(T), ranges, np.deg2rad(np.arange(B, dtype=float)), odom, laser
    )


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    g = torch.Generator().manual_seed(1)
    m = TorchCorrector(
        8,
        info=CorrectorInfo(
            hidden=8, profile="lds01", range_min=0.12, range_max=3.5, train_mse=1e-4, test_mse=1e-4
        ),
    )
    with torch.no_grad():
        for p in m.parameters():
            p.copy_(torch.randn(p.shape, generator=g) * 1e-3)
        m.hidden.weight[0, 0], m.output.weight[0, 0] = 0.1, 10.0  # ~identity, mm off
        m.set_normalisation(torch.tensor([[0.2], [3.4]]), torch.tensor([0.2, 3.4]))
    return export_corrector(m, tmp_path_factory.mktemp("m") / "model.onnx").path


def _run(*args, cwd, env=ENV):
    return subprocess.run(
        [str(BIN / "slam-ann-correct-bag"), *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
        cwd=cwd,
    )


def test_ros2_bag_is_corrected_and_an_existing_output_refused(model, tmp_path):
    log = _log()
    src = write_bag(tmp_path / "in", log)
    work = tmp_path / "work"
    work.mkdir()
    args = [f"input={src}", f"output={tmp_path / 'out'}", f"corrector={model}"]
    r = _run(*args, cwd=work)
    assert r.returncode == 0, r.stderr[-2000:]
    line = r.stdout.strip().splitlines()[-1]
    assert line.startswith(f"wrote {tmp_path / 'out'} (ros2/sqlite3): 25 scans on /scan corrected")
    assert "scans/s" in line and list(work.iterdir()) == []  # no run folder, no log
    expect = OnnxRangeCorrector.from_onnx(model).correct(log.ranges)
    assert np.array_equal(read_bag(tmp_path / "out").ranges, expect)

    r = _run(*args, cwd=work)
    assert r.returncode == 1 and "exists; pass overwrite=true" in r.stderr
    assert r.stderr.strip().splitlines()[-1].startswith("error: ")


def test_ros1_bag_with_raw_scans_kept(model, tmp_path):
    log = _log(seed=1)
    src = write_bag(tmp_path / "in.bag", log, fmt="ros1")
    out = tmp_path / "out.bag"
    r = _run(f"input={src}", f"output={out}", f"corrector={model}", "keep_raw=true", cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "originals kept on /scan_raw" in r.stdout
    topics = bag_topics(out)
    assert topics["/scan_raw"] == topics["/scan"] == "sensor_msgs/msg/LaserScan"
    assert set(topics) == set(bag_topics(src)) | {"/scan_raw"}
    assert np.array_equal(
        read_bag(out).ranges, OnnxRangeCorrector.from_onnx(model).correct(log.ranges)
    )


def test_bad_input_is_one_error_line(model, tmp_path):
    src = write_bag(tmp_path / "in", _log(T=3))
    cases = [
        (
            [f"input={src}", f"output={tmp_path / 'o'}", f"corrector={tmp_path / 'none.onnx'}"],
            "ONNX model file not found",
        ),
        (
            [f"input={src}", f"output={tmp_path / 'o'}", f"corrector={model}", "scan_topic=/laser"],
            "scan topic /laser",
        ),
    ]
    for args, match in cases:
        r = _run(*args, cwd=tmp_path)
        assert r.returncode == 1, r.stdout
        last = r.stderr.strip().splitlines()[-1]
        assert last.startswith("error: ") and match in last and "Traceback" not in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in"]


def test_device_and_the_deprecated_names(model, tmp_path):
    src = write_bag(tmp_path / "in", _log(T=3))
    expect = OnnxRangeCorrector.from_onnx(model).correct(read_bag(src).ranges)
    # the old names: the same run, one warning line each on stderr
    env = {k: v for k, v in ENV.items() if k != "PYTHONWARNINGS"}
    r = _run(
        f"input={src}", f"output={tmp_path / 'old'}", f"model={model}", "providers=cpu",
        "progress=false", cwd=tmp_path, env=env,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stderr.splitlines() == [
        "slam-ann-correct-bag:0: FutureWarning: model= is deprecated, use corrector= (same value)",
        "slam-ann-correct-bag:0: FutureWarning: providers= is deprecated, use device= (same value)",
    ]
    assert np.array_equal(read_bag(tmp_path / "old").ranges, expect)
    # device=auto: CUDA when this onnxruntime has it, else CPU; same readings to float32 rounding
    r = _run(f"input={src}", f"output={tmp_path / 'auto'}", f"corrector={model}", "device=auto",
             cwd=tmp_path)  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    assert np.allclose(read_bag(tmp_path / "auto").ranges, expect, atol=1e-5)
    for args, match in (
        (["device=gpu"], "error: device: must be auto, cpu or cuda[:i] (gpu)"),
        ([f"model={tmp_path / 'other.onnx'}"], "error: model: the deprecated name of corrector"),
    ):
        r = _run(f"input={src}", f"output={tmp_path / 'o'}", f"corrector={model}", *args,
                 cwd=tmp_path)  # fmt: skip
        assert r.returncode == 1 and r.stderr.strip().splitlines()[-1].startswith(match), r.stderr
    assert not (tmp_path / "o").exists()
