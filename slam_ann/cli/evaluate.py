"""``slam-ann-evaluate``: K SLAM trials without and K with a range corrector, scored against a
ground-truth map.

    slam-ann-evaluate input=<bag|log> gt=<gt_map.yaml|world name> corrector=<model.onnx> \\
        trials=10 out=<dir> [slam=lds01] [seed=0] [objective=mapscore]
    slam-ann-evaluate -m input=a/bag,b/bag gt=corridor_loop corrector=model.onnx out=<dir> \\
        [hydra/launcher=joblib]
    slam-ann-evaluate -m experiment=tune_gmapping input=<bag> gt=<gt> out=<dir>   (Optuna)

The work is ``slam_ann.eval.comparison.run_evaluate`` (what it writes, how trials pair up); this
app composes the config, names the multirun jobs and records failed ones. Writes into ``out``:

- ``gt_map.pgm`` + ``gt_map.yaml``: the ground truth scored against;
- ``<condition>/trial_<k>/``: ``map.pgm`` + ``map.yaml`` (map_server trinary), ``trajectory.tum``,
  ``scans.csv`` and ``map.png`` of trial k's best particle; ``<condition>/slam.json``;
  conditions ``without_corrector`` and (with a corrector) ``with_corrector``;
- ``report.md``, ``report.json`` and ``figures/`` (``slam_ann.eval.report``); ``tensorboard/``;
- ``evaluate.json``: the objective, timings and the resolved configuration.

The task returns its objective (``objective``: mean MapScore overall / free / occupied, occupied
F1, or ATE) so a Hydra sweeper (``hydra/sweeper=optuna``) can tune against it. Under ``-m`` each
job writes into ``<out>/<job number>_<input name>[,<overrides>]``; a job that fails writes
``failed.json`` and returns NaN, and the others go on. ``slam-ann-evaluate-summary <out>``
gathers the jobs into one table (run automatically at the end of a multirun).

A stopped run (SIGINT or SIGTERM: one line, exit status 130 / 143; or SIGKILL) leaves only
whole files, each renamed into place when complete (SIGKILL may leave a temporary
``.<name>.<random>.tmp`` beside one, which nothing reads); rerunning the same command computes it
again from the start (it reuses nothing) and writes the same report.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from slam_ann.cli.common import cli_entry, register_schema, run_app, to_object
from slam_ann.cli.runs import launcher_threads, record_failure
from slam_ann.errors import ConfigError
from slam_ann.eval.comparison import EvaluateAppConfig, run_evaluate

log = logging.getLogger("slam_ann.evaluate")


register_schema("evaluate_schema", EvaluateAppConfig)


# ---------------------------------------------------------------------------------------------
# Hydra app


def _task(cfg: DictConfig) -> float:
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    from slam_ann.eval.markdown import render_markdown, summary_table

    hc = HydraConfig.get()
    multirun = hc.mode == RunMode.MULTIRUN
    out = Path(hc.runtime.output_dir)
    try:
        for key in ("input", "gt"):
            if OmegaConf.is_missing(cfg, key):
                raise ConfigError(
                    f"{key} is required: slam-ann-evaluate input=<bag|log> "
                    "gt=<gt_map.yaml|world name> [corrector=<model.onnx>] trials=<K> out=<dir>"
                )
        app: EvaluateAppConfig = to_object(cfg)
        if multirun:
            app = dataclasses.replace(app, threads=launcher_threads(hc, app.threads))
        res = run_evaluate(app, out)
    except Exception as err:
        if not multirun:
            raise
        # One failing job must not stop the others: record it; NaN tells a sweeper it failed.
        record_failure(out, err, hc.overrides.task, log)
        return math.nan
    print(summary_table(render_markdown(res.report)))
    print(f"objective ({app.objective}): {res.objective:.6g}; wrote {out}/report.md, report.json")
    return res.objective


@cli_entry
@hydra.main(version_base=None, config_path="pkg://slam_ann_configs", config_name="evaluate")
@run_app
def main(cfg: DictConfig) -> float:
    """Console entry point ``slam-ann-evaluate`` (see the module docstring)."""
    return _task(cfg)


if __name__ == "__main__":
    main()
