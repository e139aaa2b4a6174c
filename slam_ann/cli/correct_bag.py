"""``slam-ann-correct-bag``: a copy of a ROS bag with every scan corrected by an ONNX model.

    slam-ann-correct-bag input=run.bag output=run_corrected.bag corrector=model.onnx
    slam-ann-correct-bag input=bag_dir output=bag_corrected corrector=model.onnx keep_raw=true
    slam-ann-correct-bag input=run.bag output=out.bag corrector=model.onnx device=auto

Feed the output to any ROS SLAM (gmapping, slam_toolbox, cartographer). Only the scan ranges
change; everything else is copied byte for byte (see ``slam_ann.io.bag_rewrite``). Prints one
summary line; a bad input prints one ``error:`` line and exits 1.

``corrector=`` names the ONNX file, as in ``slam-ann-slam`` and ``slam-ann-evaluate``; the old
``model=`` (which also reads like training's ``model`` config group) and ``providers=`` (now
``device=``) still work, with a one-line ``FutureWarning`` on stderr.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from slam_ann.cli.common import (
    cli_entry,
    deprecated_key,
    progress,
    register_schema,
    run_app,
    to_object,
)
from slam_ann.device import check_device
from slam_ann.errors import ConfigError
from slam_ann.io.bag_rewrite import NONFINITE_POLICIES, BagRewriteResult


@dataclass(frozen=True)
class CorrectBagAppConfig:
    """``slam-ann-correct-bag input=<bag> output=<bag> corrector=<model.onnx>`` (``configs/
    correct_bag.yaml``).

    ``input``: a ROS 1 ``.bag`` or a ROS 2 bag (folder, ``.db3``, ``.mcap``); ``output``: a
    ``.bag`` for ROS 1, a bag folder for ROS 2; ``corrector``: an exported ``.onnx`` corrector.
    ``scan_topic``: the LaserScan topic to correct; ``keep_raw``: also keep the original scans
    on ``raw_topic``; ``overwrite``: replace an existing ``output`` (refused otherwise);
    ``nonfinite``: ``keep`` | ``invalid`` (see ``slam_ann.io.bag_rewrite``); ``threads``:
    onnxruntime intra-op threads; ``device``: ``cpu`` | ``cuda[:i]`` | ``auto``, onnxruntime's
    execution providers (``slam_ann.device.resolve_providers``); ``progress``: a progress bar on
    stderr. ``model`` and ``providers``: the deprecated names of ``corrector`` and ``device``
    (null unless given).
    """

    input: str = "???"
    output: str = "???"
    corrector: str = "???"
    scan_topic: str = "/scan"
    keep_raw: bool = False
    raw_topic: str = "/scan_raw"
    overwrite: bool = False
    nonfinite: str = "keep"
    threads: int = 1
    device: str = "cpu"
    progress: bool = True
    model: str | None = None
    providers: str | None = None

    def __post_init__(self) -> None:
        if self.nonfinite not in NONFINITE_POLICIES:
            raise ConfigError(
                f"nonfinite must be one of {list(NONFINITE_POLICIES)}, got {self.nonfinite!r}"
            )
        if self.threads < 1:
            raise ConfigError(f"threads must be >= 1, got {self.threads}")
        check_device(self.device)
        if self.keep_raw and self.raw_topic == self.scan_topic:
            raise ConfigError(f"raw_topic must differ from scan_topic ({self.scan_topic})")


register_schema("correct_bag_schema", CorrectBagAppConfig)
#: The ConfigStore name the app composes from (not "correct_bag": that would shadow the YAML).
APP_CONFIG = "correct_bag_app"


def _store_primary_config() -> None:
    # `model` is also training's config group in configs/, so under config_path=pkg://slam_ann_configs
    # Hydra would read the deprecated `model=<file>` as a group choice and fail. The app composes
    # from the ConfigStore alone, with configs/correct_bag.yaml (the values) stored there as
    # APP_CONFIG.
    from importlib.resources import files

    from hydra.core.config_store import ConfigStore

    text = files("slam_ann_configs").joinpath("correct_bag.yaml").read_text()
    ConfigStore.instance().store(name=APP_CONFIG, node=OmegaConf.create(text))


_store_primary_config()


def _take_deprecated(cfg: DictConfig) -> None:
    # model= -> corrector=, providers= -> device= (one notice each); both names at once: refused.
    for old, new in (("model", "corrector"), ("providers", "device")):
        value = cfg.get(old)
        if value is None:
            continue
        deprecated_key(old, new, "slam-ann-correct-bag")
        if new == "corrector" and not OmegaConf.is_missing(cfg, new) and cfg[new] != value:
            raise ConfigError(
                f"{old}: the deprecated name of {new}; give one of them ({old}={value}, "
                f"{new}={cfg[new]})"
            )
        cfg[new], cfg[old] = value, None


def correct_bag_app(cfg: DictConfig) -> BagRewriteResult:
    """The app's body: load the corrector, rewrite the bag, print the summary."""
    _take_deprecated(cfg)
    missing = [k for k in ("input", "output", "corrector") if OmegaConf.is_missing(cfg, k)]
    if missing:
        raise ConfigError(
            f"{', '.join(missing)} required: slam-ann-correct-bag input=<bag> output=<bag> "
            "corrector=<model.onnx>"
        )
    c: CorrectBagAppConfig = to_object(cfg)
    from slam_ann.device import resolve_providers
    from slam_ann.io.bag_rewrite import correct_bag
    from slam_ann.runtime import OnnxRangeCorrector

    providers = resolve_providers(c.device)
    model = OnnxRangeCorrector.from_onnx(c.corrector, providers=providers, threads=c.threads)
    bar = progress(desc="correct bag", unit="msg", disable=None if c.progress else True)

    def on_progress(done: int, total: int) -> None:
        bar.total = total
        bar.update(done - bar.n)

    try:
        res = correct_bag(
            c.input,
            c.output,
            model,
            scan_topic=c.scan_topic,
            keep_raw=c.keep_raw,
            raw_topic=c.raw_topic,
            overwrite=c.overwrite,
            nonfinite=c.nonfinite,
            provenance={
                "model": Path(c.corrector).name,
                "model_config_hash": model.info.get("config_hash"),
                "profile": model.info.get("profile"),
            },
            on_progress=on_progress,
        )
    finally:
        bar.close()
    raw = f", originals kept on {c.raw_topic}" if c.keep_raw else ""
    print(
        f"wrote {res.output} ({res.format}{'/' + res.storage if res.storage else ''}): "
        f"{res.scans} scans on {res.scan_topic} corrected ({res.readings_changed} readings "
        f"changed){raw}, {res.messages - res.scans} other messages copied; "
        f"{res.scans_per_s:.0f} scans/s ({res.seconds:.2f} s)"
    )
    return res


_task = run_app(correct_bag_app)


@cli_entry
@hydra.main(version_base=None, config_path=None, config_name=APP_CONFIG)
def main(cfg: DictConfig) -> None:
    """Console entry point (``slam-ann-correct-bag``)."""
    _task(cfg)


if __name__ == "__main__":
    main()
