"""What the apps share about their runs: command-line world paths, failed runs and failed jobs.

Not an app: every console app (and the training and pipeline apps) imports these; no app imports
another app.
"""

from __future__ import annotations

import logging
import shutil
import traceback
from pathlib import Path

from slam_ann.jsonio import write_json
from slam_ann.sim.config import MAP_WORLD

log = logging.getLogger("slam_ann")

#: What Hydra itself writes into a run folder before the task starts.
HYDRA_LEFTOVERS = (".hydra", "simulate.log", "calibrate.log")
#: The record a failed multirun job leaves in its folder (the summaries list it).
FAILED = "failed.json"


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
