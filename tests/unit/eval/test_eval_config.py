"""configs/eval/default.yaml maps onto EvalConfig; bad values fail loudly."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from slam_ann.errors import ConfigError
from slam_ann.eval.config import (
    AlignConfig,
    EvalConfig,
    LoopClosureConfig,
    MapScoreConfig,
    TrajectoryConfig,
)

YAML = Path(__file__).resolve().parents[3] / "configs" / "eval" / "default.yaml"


def test_default_yaml_equals_schema_defaults():
    cfg = EvalConfig.from_dict(yaml.safe_load(YAML.read_text()))
    assert cfg == EvalConfig()
    assert EvalConfig.from_dict(cfg.to_dict()) == cfg
    # The numbers.
    assert (cfg.loop_closure.revisit_radius, cfg.loop_closure.min_travel) == (1.0, 20.0)
    assert (cfg.loop_closure.max_trans_err, cfg.loop_closure.max_rot_err_deg) == (0.2, 5.0)
    assert (cfg.map_score.occupied_thresh, cfg.map_score.free_thresh) == (0.65, 0.196)
    assert cfg.occupancy.tolerance_cells == 1 and cfg.trajectory.max_dt == 0.05


def test_default_yaml_composes_with_the_structured_schema():
    from omegaconf import OmegaConf

    from slam_ann.typed_config import frozen_object, mutable_schema

    schema = OmegaConf.structured(mutable_schema(EvalConfig))
    merged = OmegaConf.merge(schema, OmegaConf.create(yaml.safe_load(YAML.read_text())))
    assert frozen_object(OmegaConf.to_object(merged)) == EvalConfig()


@pytest.mark.parametrize(
    "make",
    [
        lambda: MapScoreConfig(unknown_value=1.5),
        lambda: AlignConfig(fine_step_deg=3.0),
        lambda: AlignConfig(yaw_range_deg=200.0),
        lambda: TrajectoryConfig(align="sim3"),
        lambda: TrajectoryConfig(rpe_unit="km"),
        lambda: LoopClosureConfig(max_trans_err=0.0),
        lambda: EvalConfig.from_dict({"map_score": {"mode": "trinary", "bogus": 1}}),
        lambda: EvalConfig.from_dict({"mapscore": {}}),
    ],
)
def test_bad_config_raises(make):
    with pytest.raises(ConfigError):
        make()
