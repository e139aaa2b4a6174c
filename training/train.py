"""``slam-ann-train``: fit one range corrector, or sweep many with ``-m`` (Hydra multirun).

    slam-ann-train data.path=calib/calibration.csv model.hidden=20 optim=lm seed=0 out=runs/h20
    slam-ann-train -m data.path=calib/calibration.csv model.hidden='range(5,65,5)' \
        hydra/launcher=joblib out=runs/width

A run writes into its folder (``out``; under ``-m`` one subfolder per job named by its
overrides): ``model.ckpt`` (Lightning checkpoint with the best-validation weights, loadable
without Lightning by ``slam_ann.sensor.corrector.load_corrector``), ``config.yaml`` (resolved),
``metrics.json`` (written last: it marks the run finished), ``figures/*.png`` and
``tensorboard/``. Sweep safety: a job whose ``metrics.json`` was made by the same config and data
is skipped (``skip_finished``); under ``-m`` a job that fails writes ``failed.json`` (error and
traceback) and returns, so the other jobs go on and the summary lists it; a single run re-raises.
The work is ``slam_ann_training.run.run_training``; this app composes the config and runs it.
"""

from __future__ import annotations

import logging
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from slam_ann.cli.common import cli_entry, run_app, to_object
from slam_ann.cli.runs import record_failure
from slam_ann.errors import ConfigError
from slam_ann_training.config import TrainConfig, register_schemas
from slam_ann_training.run import quiet_lightning, run_training

log = logging.getLogger("slam_ann_training")


def _task(cfg: DictConfig) -> float | None:
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    quiet_lightning()  # here, not at import: importing the app changes no logging or warnings
    hc = HydraConfig.get()
    multirun = hc.mode == RunMode.MULTIRUN
    run_dir = Path(hc.runtime.output_dir)
    try:
        if OmegaConf.is_missing(cfg.data, "path"):
            raise ConfigError(
                "data.path is required: slam-ann-train data.path=<calibration.csv> (a table "
                "from slam-ann-calibrate or slam_ann.io.calibration)"
            )
        obj: TrainConfig = to_object(cfg)
        threads = (
            obj.trainer.threads if obj.trainer.threads is not None else (1 if multirun else None)
        )
        result = run_training(
            obj, run_dir, resolved_yaml=OmegaConf.to_yaml(cfg, resolve=True), threads=threads
        )
    except Exception as err:
        if not multirun:
            raise
        # One failing job must not take the sweep down: record it and let the others finish.
        record_failure(run_dir, err, hc.overrides.task, log)
        return None
    # The value a Hydra sweeper (e.g. Optuna) minimises: validation, never test, error.
    return (result.get("val") or result["test"])["corrected_mse"]


register_schemas()


@cli_entry
@hydra.main(version_base=None, config_path="pkg://slam_ann_configs", config_name="train")
@run_app
def main(cfg: DictConfig) -> float | None:
    """Hydra entry point of ``slam-ann-train`` (see the module docstring)."""
    return _task(cfg)


if __name__ == "__main__":
    main()
