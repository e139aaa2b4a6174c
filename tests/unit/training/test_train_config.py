"""slam-ann-train's configs: every group option composes into TrainConfig; bad values fail early."""

import pytest
from hydra import compose, initialize_config_module
from hydra.core.global_hydra import GlobalHydra
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.errors import ConfigCompositionException

from slam_ann.cli.common import to_object
from slam_ann.errors import ConfigError
from slam_ann_training.config import TrainConfig, register_schemas


@pytest.fixture
def compose_train():
    register_schemas()
    GlobalHydra.instance().clear()
    with initialize_config_module(config_module="slam_ann_configs", version_base=None):
        yield lambda *o, **kw: compose(config_name="train", overrides=["data.path=x.csv", *o], **kw)
    GlobalHydra.instance().clear()


@pytest.mark.parametrize(
    "overrides",
    [
        [],
        ["model=corrector_angle"],
        ["optim=adam"],
        ["optim=lm"],
        ["trainer=quiet"],
        ["sweep=width"],
        ["sweep=width_reduced"],
        ["data=calibration"],
    ],
)
def test_every_option_composes(compose_train, overrides):
    cfg = to_object(compose_train(*overrides))
    assert isinstance(cfg, TrainConfig)
    assert cfg.data.path == "x.csv" and cfg.optim.name in ("lm", "adam")


def test_defaults_are_trainlm_and_the_paper_net(compose_train):
    cfg = to_object(compose_train())
    o = cfg.optim
    assert (o.name, o.mu, o.mu_dec, o.mu_inc, o.mu_max, o.max_fail, o.min_grad, o.epochs) == (
        "lm",
        1e-3,
        0.1,
        10.0,
        1e10,
        6,
        1e-7,
        1000,
    )
    assert cfg.model.features == ("reading",) and cfg.model.num_parameters == 3 * 20 + 1
    assert (cfg.data.train_ratio, cfg.data.val_ratio, cfg.data.test_ratio) == (0.7, 0.15, 0.15)
    assert to_object(compose_train("optim=adam")).optim.name == "adam"


def test_width_sweep_is_5_to_60_under_joblib(compose_train):
    cfg = compose_train("sweep=width", return_hydra_config=True)
    spec = cfg.hydra.sweeper.params["model.hidden"]
    assert spec == "range(5,65,5)"
    values = list(OverridesParser.create().parse_override(f"model.hidden={spec}").sweep_iterator())
    assert values == list(range(5, 61, 5)) and len(values) == 12
    assert "joblib" in cfg.hydra.launcher._target_.lower()
    assert str(cfg.hydra.mode) == "RunMode.MULTIRUN"
    assert "slam_ann_training.callbacks.SweepSummaryCallback" in str(cfg.hydra.callbacks)


@pytest.mark.parametrize(
    ("override", "match"),
    [
        ("model.hidden=0", "model.hidden"),
        ("optim.name=sgd", "optim.name"),
        ("data.train_ratio=0.9", "sum to 1"),
        ("optim.mu_dec=2", "mu_dec"),
        ("model.features=[beam_angle]", "start with 'reading'"),
        ("device=tpu", "device"),
        ("data.cleaning.outlier_k=-1", "outlier_k"),
    ],
)
def test_bad_values_are_config_errors(compose_train, override, match):
    with pytest.raises(ConfigError, match=match):
        to_object(compose_train(override))


def test_type_errors_fail_at_compose_time(compose_train):
    with pytest.raises(ConfigCompositionException, match="model.hidden=wide"):
        compose_train("model.hidden=wide")
    with pytest.raises(ConfigCompositionException, match="hiden"):
        compose_train("model.hiden=3")


@pytest.mark.parametrize(
    ("launcher", "plugin"),
    [
        ("joblib", "hydra_plugins.hydra_joblib_launcher"),
        ("slurm", "hydra_plugins.hydra_submitit_launcher"),
        ("ray_cluster", "hydra_plugins.hydra_ray_launcher"),
    ],
)
def test_launcher_configs_compose_where_their_plugin_is_installed(compose_train, launcher, plugin):
    pytest.importorskip(plugin, reason='cluster launchers need pip install "slam-ann[cluster]"')
    cfg = compose_train(f"hydra/launcher={launcher}", return_hydra_config=True)
    assert cfg.hydra.launcher._target_
