"""open_log dispatch by path kind, and the input_opts config group against its schema."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf

from slam_ann.errors import ConfigError, LogFormatError
from slam_ann.io.config import CarmenOptions, InputConfig
from slam_ann.io.log import LaserInfo, ScanLog
from slam_ann.io.open import log_kind, open_log
from slam_ann.io.rosbag import BagTopics, write_bag

CONFIG_DIR = Path(__file__).resolve().parents[3] / "configs" / "input_opts"


def tiny_log() -> ScanLog:
    rng = np.random.default_rng(0)
    T, B = 6, 8
    return ScanLog(
        1.7e9 + np.arange(T) * 0.2,
        rng.uniform(0.2, 3, (T, B)).astype(np.float32),
        np.linspace(0, 2 * np.pi, B, endpoint=False),
        rng.normal(0, 1, (T, 3)),
        LaserInfo(0.12, 3.5),
        gt_poses=rng.normal(0, 1, (T, 3)),
    )


def test_dispatch_by_kind(tmp_path, data_dir):
    log = tiny_log()
    ros2 = write_bag(tmp_path / "r2", log)
    ros1 = write_bag(tmp_path / "r1.bag", log, "ros1")
    mcap = write_bag(tmp_path / "m", log, storage="mcap")
    assert log_kind(ros2) == "ros2" and log_kind(ros1) == "ros1"
    assert log_kind(ros2 / "r2_0.db3") == "ros2" and log_kind(mcap / "m_0.mcap") == "ros2"
    assert log_kind(data_dir / "mit-csail-300.clf.gz") == "carmen"
    for p in (ros2, ros1, ros2 / "r2_0.db3", mcap, mcap / "m_0.mcap"):
        back = open_log(p)
        np.testing.assert_array_equal(back.ranges, log.ranges)
        assert back.gt_poses is not None
    carmen = open_log(data_dir / "mit-csail-300.clf.gz")
    assert carmen.num_scans == 300 and carmen.num_beams == 361
    # options reach the readers
    opts = InputConfig(topics=BagTopics(ground_truth=None), time_offset=0.0)
    assert open_log(ros2, opts).gt_poses is None
    c = open_log(
        data_dir / "intel-corrected-40.log.gz", InputConfig(carmen=CarmenOptions(max_range=5.0))
    )
    assert c.laser.range_max == 5.0 and c.ranges.max() <= 5.0


def test_unknown_and_missing(tmp_path):
    with pytest.raises(LogFormatError, match="not found"):
        open_log(tmp_path / "nothing.bag")
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(LogFormatError, match="unknown log kind"):
        open_log(tmp_path / "notes.txt")
    (tmp_path / "folder").mkdir()
    with pytest.raises(LogFormatError, match="not a ROS 2 bag"):
        open_log(tmp_path / "folder")


@pytest.mark.parametrize("option", sorted(p.stem for p in CONFIG_DIR.glob("*.yaml")))
def test_input_opts_yaml_matches_schema(option):
    from slam_ann.typed_config import frozen_object, mutable_schema

    schema = OmegaConf.structured(mutable_schema(InputConfig))
    merged = OmegaConf.merge(schema, OmegaConf.load(CONFIG_DIR / f"{option}.yaml"))
    cfg = frozen_object(OmegaConf.to_object(merged))
    assert isinstance(cfg, InputConfig) and isinstance(cfg.topics, BagTopics)
    if option == "default":
        assert cfg == InputConfig()  # the YAML spells out the defaults
    if option == "carmen":
        assert cfg.format == "carmen" and cfg.carmen == CarmenOptions()


def test_config_checks():
    with pytest.raises(ConfigError, match="input_opts.nonfinite"):
        InputConfig(nonfinite="ignore")
    with pytest.raises(ConfigError, match="input_opts.format"):
        InputConfig(format="csv")
    with pytest.raises(ConfigError, match="input_opts.carmen.odometry"):
        CarmenOptions(odometry="wheels")
    with pytest.raises(ConfigError, match="max_range"):
        CarmenOptions(max_range=0)
    assert asdict(InputConfig())["topics"]["scan"] == "/scan"
