"""``slam-ann-correct-bag``: a copy of a ROS bag with every scan corrected by an ONNX model.

    slam-ann-correct-bag input=run.bag output=run_corrected.bag model=model.onnx
    slam-ann-correct-bag input=bag_dir output=bag_corrected model=model.onnx keep_raw=true

Feed the output to any ROS SLAM (gmapping, slam_toolbox, cartographer). Only the scan ranges
change; everything else is copied byte for byte (see ``slam_ann.io.bag_rewrite``). Prints one
summary line; a bad input prints one ``error:`` line and exits 1.
"""

from __future__ import annotations

from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from slam_ann.cli.common import cli_entry, progress, register_schema, run_app, to_object
from slam_ann.errors import ConfigError
from slam_ann.io.bag_rewrite import BagRewriteResult, CorrectBagConfig

register_schema("correct_bag_schema", CorrectBagConfig)
#: The ConfigStore name the app composes from (not "correct_bag": that would shadow the YAML).
APP_CONFIG = "correct_bag_app"


def _store_primary_config() -> None:
    # `model` is also training's config group in configs/, so under config_path=pkg://slam_ann_configs
    # Hydra reads `model=<file>` as a group choice and fails. The app composes from the
    # ConfigStore alone, with configs/correct_bag.yaml (the values) stored there as APP_CONFIG.
    from importlib.resources import files

    from hydra.core.config_store import ConfigStore

    text = files("slam_ann_configs").joinpath("correct_bag.yaml").read_text()
    ConfigStore.instance().store(name=APP_CONFIG, node=OmegaConf.create(text))


_store_primary_config()


def correct_bag_app(cfg: DictConfig) -> BagRewriteResult:
    """The app's body: load the model, rewrite the bag, print the summary."""
    missing = [k for k in ("input", "output", "model") if OmegaConf.is_missing(cfg, k)]
    if missing:
        raise ConfigError(
            f"{', '.join(missing)} required: slam-ann-correct-bag input=<bag> output=<bag> "
            "model=<model.onnx>"
        )
    c: CorrectBagConfig = to_object(cfg)
    from slam_ann.io.bag_rewrite import correct_bag
    from slam_ann.runtime import RangeCorrector

    model = RangeCorrector.from_onnx(c.model, providers=c.providers, threads=c.threads)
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
                "model": Path(c.model).name,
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
