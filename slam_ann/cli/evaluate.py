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
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import math
import re
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from slam_ann.cli.common import cli_entry, register_schema, run_app, to_object
from slam_ann.cli.runs import record_failure
from slam_ann.errors import ConfigError
from slam_ann.eval.comparison import EvaluateAppConfig, run_evaluate

log = logging.getLogger("slam_ann.evaluate")

# Input folder/file names that say nothing about the run (write_run's "bag" and "run.bag"): the
# job name takes the parent folder's name instead.
GENERIC_NAMES = ("bag", "run", "rosbag", "input", "log")
# Longest multirun folder name from overrides (file systems allow 255 bytes).
MAX_JOB_NAME = 120
LOG_SUFFIXES = (".gz", ".bag", ".db3", ".mcap", ".clf", ".log", ".carmen")


register_schema("evaluate_schema", EvaluateAppConfig)


def job_name(input_path: str, overrides: str = "") -> str:
    """A readable multirun folder name: the input's name (its parent's for generic names such as
    write_run's ``bag``), then the job's overrides (``hydra.job.override_dirname``) if any."""
    p = Path(str(input_path).rstrip("/"))
    name = p.name
    while name.lower().endswith(LOG_SUFFIXES):
        name = name[: name.rfind(".")]
    if name.lower() in GENERIC_NAMES and p.parent.name:
        name = p.parent.name
    name = re.sub(r"[^A-Za-z0-9._=+-]+", "_", name) or "input"
    if not overrides:
        return name
    if len(name) + 1 + len(overrides) > MAX_JOB_NAME:
        # An Optuna trial's ten floats do not fit a file name: a hash stands for them (the job's
        # .hydra/overrides.yaml and report.json keep the values).
        overrides = "overrides-" + hashlib.sha256(overrides.encode()).hexdigest()[:12]
    return f"{name},{overrides}"


OmegaConf.register_new_resolver("slam_ann.job_name", job_name, replace=True)


# ---------------------------------------------------------------------------------------------
# Hydra app


def _threads_for(hc, cfg_threads: int | None) -> int | None:
    # A parallel launcher runs several jobs per node: one torch thread each unless told.
    if cfg_threads is not None:
        return cfg_threads
    target = str(OmegaConf.select(hc, "launcher._target_", default="") or "")
    parallel = any(k in target.lower() for k in ("joblib", "ray", "submitit"))
    return 1 if parallel else None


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
            app = dataclasses.replace(app, threads=_threads_for(hc, app.threads))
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
