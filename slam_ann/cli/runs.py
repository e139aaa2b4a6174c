"""What the apps share about their runs: command-line world paths, failed runs and failed jobs.

Not an app: every console app (and the training and pipeline apps) imports these; no app imports
another app.
"""

from __future__ import annotations

import hashlib
import logging
import re
import shutil
import traceback
from pathlib import Path

from omegaconf import OmegaConf

from slam_ann.jsonio import write_json
from slam_ann.sim.config import MAP_WORLD

log = logging.getLogger("slam_ann")

#: What Hydra itself writes into a run folder before the task starts.
HYDRA_LEFTOVERS = (".hydra", "simulate.log", "calibrate.log")
#: The record a failed multirun job leaves in its folder (the summaries list it).
FAILED = "failed.json"
# Input folder/file names that say nothing about the run (write_run's "bag" and "run.bag"): the
# job name takes the parent folder's name instead.
GENERIC_NAMES = ("bag", "run", "rosbag", "input", "log")
# Longest multirun folder name from overrides (file systems allow 255 bytes).
MAX_JOB_NAME = 120
LOG_SUFFIXES = (".gz", ".bag", ".db3", ".mcap", ".clf", ".log", ".carmen")


def _is_map_path(value: str) -> bool:
    return value.endswith((".yaml", ".yml")) or "/" in value


def normalise_overrides(overrides: list[str]) -> list[str]:
    """Rewrite ``world=<path/to/map.yaml>`` into ``world.name=map world.map=<absolute path>``.

    Hydra reads ``world=<x>`` as "option x of the config group world" and would fail on a path;
    every other override passes through unchanged. Use it with the Compose API too.
    """
    out = []
    for item in overrides:
        key, sep, value = item.partition("=")
        if sep and key == "world" and _is_map_path(value):
            if len(value) > 1 and value[0] == value[-1] and value[0] in "'\"":
                value = value[1:-1]
            path = str(Path(value).expanduser().resolve())
            # Quoted, so that spaces or Hydra's special characters in the path survive parsing.
            quoted = "'" + path.replace("\\", "\\\\").replace("'", "\\'") + "'"
            out += [f"world.name={MAP_WORLD}", f"world.map={quoted}"]
        else:
            out.append(item)
    return out


def remove_failed_run(out: Path) -> None:
    """After a failed run, remove what Hydra left in ``out`` (its ``.hydra`` folder and job log),
    and ``out`` itself if that empties it; anything else stays untouched."""
    if not out.is_dir():
        return
    entries = {p.name for p in out.iterdir()}
    if not entries <= set(HYDRA_LEFTOVERS):
        return
    for name in entries:
        p = out / name
        if p.is_dir():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)
    try:
        out.rmdir()
    except OSError:
        pass


def record_failure(
    run_dir: Path, err: BaseException, overrides: list[str], logger: logging.Logger | None = None
) -> Path:
    """Under ``-m``, one failing job must not stop the others: write ``run_dir/failed.json``
    (``error``, ``traceback``, the job's ``overrides``) and log one line on ``logger``. Call it
    inside the ``except`` block (the traceback is the one being handled). Returns its path."""
    path = write_json(
        Path(run_dir) / FAILED,
        {
            "error": f"{type(err).__name__}: {err}",
            "traceback": traceback.format_exc(),
            "overrides": list(overrides),
        },
    )
    (logger or log).error("%s: failed: %s: %s (see %s)", run_dir, type(err).__name__, err, FAILED)
    return path


def launcher_threads(hydra_config, cfg_threads: int | None) -> int | None:
    """Torch threads for a multirun job: ``cfg_threads`` if set, else 1 under a launcher that runs
    several jobs per node (joblib, Ray, submitit: one core each), else None (torch's default)."""
    if cfg_threads is not None:
        return cfg_threads
    target = str(OmegaConf.select(hydra_config, "launcher._target_", default="") or "")
    parallel = any(k in target.lower() for k in ("joblib", "ray", "submitit"))
    return 1 if parallel else None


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
