"""Every primary config composes with every option of every group it uses, into its schema."""

from __future__ import annotations

import importlib
import importlib.util
import re
from importlib import resources

import pytest
from hydra import compose, initialize_config_module
from hydra.core.global_hydra import GlobalHydra
from omegaconf import open_dict

from slam_ann.cli.common import to_object

# app config -> (module that registers its schema, overrides filling its required values)
APPS = {
    "simulate": ("slam_ann.cli.simulate", []),
    "calibrate": ("slam_ann.cli.calibrate", []),
    "train": ("slam_ann_training.train", ["data.path=x.csv"]),
    "export": ("slam_ann_export.cli", ["checkpoint=x.ckpt"]),
    "slam_app": ("slam_ann.cli.slam", ["input=x.bag"]),
    "evaluate": ("slam_ann.cli.evaluate", ["input=x.bag", "gt=turtlebot3_world"]),
    "pipeline": ("slam_ann_training.pipeline", []),
    "groundtruth": ("slam_ann.cli.groundtruth", ["input=x.bag"]),
    "selfcal": ("slam_ann_training.selfcal", ["input=x.bag"]),
    "import_calibration": (
        "slam_ann.cli.import_calibration",
        ["bag=x.bag", "spans=s.csv", "out=o"],
    ),
}
# Which app an experiment option is written for (the `# slam-ann-<app>` line of its header).
EXPERIMENT_APPS = {}
for _name in (
    "finding_gazebo_world",
    "finding_lds01_corridor",
    "pipeline_full_grid",
    "tune_gmapping",
):
    _head = resources.files("slam_ann_configs").joinpath("experiment", f"{_name}.yaml").read_text()
    EXPERIMENT_APPS[_name] = "pipeline" if "slam-ann-pipeline" in _head else "evaluate"
# hydra/launcher options -> the plugin each needs (installed by the `cluster` extra).
PLUGINS = {
    "slurm": "hydra_plugins.hydra_submitit_launcher",
    "ray_cluster": "hydra_plugins.hydra_ray_launcher",
}
#: The apps that fan a sweep out through hydra/launcher.
LAUNCHER_APPS = ("train",)


def group_options(group: str) -> list[str]:
    """The YAML option names of a config group in the package."""
    folder = resources.files("slam_ann_configs").joinpath(*group.split("/"))
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".yaml"))


def groups_of(app: str) -> list[tuple[str, str]]:
    """``(override key, group folder)`` for every group in an app's defaults list."""
    text = resources.files("slam_ann_configs").joinpath(f"{app}.yaml").read_text()
    block = text.split("defaults:", 1)[1].split("\n\n", 1)[0]
    out = []
    for line in block.splitlines():
        m = re.match(r"\s*-\s*(?:optional\s+)?([\w/]+)(@[\w.]+)?\s*:\s*([\w${}]+)", line)
        if not m or m.group(1) in ("override", "hydra") or m.group(1).startswith("hydra"):
            continue
        group, package = m.group(1), m.group(2)
        if group in ("run_dir", "calibration_profile"):
            continue
        key = group + (package or "")
        out.append((key, group))
    return out


CASES = [
    (app, key, option)
    for app in APPS
    for key, group in groups_of(app)
    for option in group_options(group)
    # an experiment option is composed with the app it is written for (its header says which)
    if not (key.startswith("experiment") and EXPERIMENT_APPS.get(option, app) != app)
]


@pytest.fixture(scope="module")
def hydra_configs():
    for module, _ in APPS.values():
        importlib.import_module(module)
    GlobalHydra.instance().clear()
    # Hydra's compose API outside an app entry, on the schemas the apps register.
    with initialize_config_module(config_module="slam_ann_configs", version_base=None):
        yield
    GlobalHydra.instance().clear()


def _has_plugin(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except ModuleNotFoundError:  # the hydra_plugins namespace itself is absent
        return False


def test_the_matrix_is_not_empty():
    groups = {key for _, key, _ in CASES}
    assert {"sensor", "world", "slam", "input_opts", "optim", "model", "eval"} <= {
        g.split("@")[0] for g in groups
    }
    assert len(CASES) > 40


@pytest.mark.parametrize("app", sorted(APPS))
def test_each_app_composes_with_its_defaults(hydra_configs, app):
    module, required = APPS[app]
    cfg = compose(config_name=app, overrides=required)
    obj = to_object(cfg)
    assert type(obj).__name__.endswith("Config")


@pytest.mark.parametrize(("app", "key", "option"), CASES)
def test_every_group_option_composes(hydra_configs, app, key, option):
    _, required = APPS[app]
    if option == "tune_gmapping" and not _has_plugin("hydra_plugins.hydra_optuna_sweeper"):
        pytest.skip("tune_gmapping needs the Optuna sweeper (pip install 'slam-ann[tune]')")
    cfg = compose(config_name=app, overrides=[*required, f"{key}={option}"])
    to_object(cfg)


def test_every_launcher_option_is_checked():
    assert sorted(PLUGINS) == group_options("hydra/launcher")


@pytest.mark.parametrize("app", LAUNCHER_APPS)
@pytest.mark.parametrize("option", sorted(PLUGINS))
def test_launcher_options_compose_into_their_plugin(hydra_configs, app, option):
    # groups_of() leaves the hydra/ groups out (Hydra's own config): their options are here.
    if not _has_plugin(PLUGINS[option]):
        pytest.skip(f"{option} needs the launcher plugin (pip install 'slam-ann[cluster]')")
    from hydra.utils import get_class

    _, required = APPS[app]
    cfg = compose(
        config_name=app,
        overrides=[*required, f"hydra/launcher={option}"],
        return_hydra_config=True,
    )
    launcher = get_class(cfg.hydra.launcher._target_)
    assert launcher.__module__.startswith(PLUGINS[option]), cfg.hydra.launcher._target_
    with open_dict(cfg):
        del cfg["hydra"]
    to_object(cfg)


#: The apps that compute (docs/usage.md: "Every app that computes ... takes device=...").
COMPUTING_APPS = {
    **APPS,
    "calibrate": ("slam_ann.cli.calibrate", []),
    "correct_bag": ("slam_ann.cli.correct_bag", ["input=a.bag", "output=b.bag", "corrector=m"]),
}
COMPUTING_APPS.pop("import_calibration")


@pytest.mark.parametrize("app", sorted(COMPUTING_APPS))
def test_every_computing_app_takes_device(hydra_configs, app):
    module, required = COMPUTING_APPS[app]
    importlib.import_module(module)
    for value in ("auto", "cpu", "cuda:1"):
        cfg = compose(config_name=app, overrides=[*required, f"device={value}"])
        assert cfg.device == value
