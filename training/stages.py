"""A resumable run of stages: each runs once per fingerprint, recorded in a marker file.

``StageRunner(out, force, show_progress).run(name, parts, fn)`` runs ``fn`` unless
``<out>/stages/<name>.json`` holds the same fingerprint (a hash of ``parts`` and of every earlier
stage's fingerprint) and the paths it lists still exist. A marker that cannot be trusted means
"not done": the stage runs again and rewrites it. ``slam-ann-pipeline`` runs its stages through it.

What makes a kill (even SIGKILL) safe: a stage's marker is removed before the stage runs and
written after it returns, atomically (``slam_ann.jsonio.write_json``), and every path a marker
lists is itself written atomically (``slam_ann.io.atomic``), so a listed path that exists is
whole. A stage that was running when the run was killed has no marker and runs again; an
interrupt's line names it (``slam_ann.cli.common.activity``).
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from slam_ann.cli.common import activity, progress
from slam_ann.jsonio import plain, write_json

log = logging.getLogger("slam_ann_training.stages")

#: Bumped when a marker's meaning changes, so old markers read as "not done".
MARKER_VERSION = 1
#: What rerunning an interrupted run of stages does (the interrupt line says it).
RESUME = "rerun the same command to resume (finished stages are kept)"


def digest(obj: Any) -> str:
    """A 16-hex-digit hash of ``obj``'s plain JSON form (sorted keys)."""
    blob = json.dumps(plain(obj), sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def file_digest(path: str | Path | None) -> str | None:
    """A 16-hex-digit hash of a file's bytes; None for no path or no file."""
    if not path or not Path(path).is_file():
        return None
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


#: What a stage marker must hold, with the JSON types each key may have.
MARKER_KEYS = {
    "version": (int,),
    "fingerprint": (str,),
    "paths": (list,),
    "outputs": (dict,),
    "compute_s": (int, float),
}


def _marker_problem(path: Path, required: tuple[str, ...] = ()) -> dict | str:
    """The marker at ``path`` as a dict, or what is wrong with it (one line); ``required``: keys
    its ``outputs`` must hold as strings (what a later stage reads from it)."""
    try:
        m = json.loads(path.read_bytes().decode("utf-8"))
    except UnicodeDecodeError as err:
        return f"not UTF-8 text (byte {err.start})"
    except json.JSONDecodeError as err:
        return f"not JSON ({err.msg} at line {err.lineno})"
    except OSError as err:
        return f"unreadable ({err.strerror or err})"
    if not isinstance(m, dict):
        return f"not a stage marker: a JSON {type(m).__name__}, not an object"
    if m.get("stage") != path.stem:
        return f"not the marker of stage {path.stem}: 'stage' is {m.get('stage')!r}"
    for key, types in MARKER_KEYS.items():
        if key not in m:
            return f"not a stage marker: no {key!r}"
        if isinstance(m[key], bool) or not isinstance(m[key], types):
            return f"not a stage marker: {key!r} is a {type(m[key]).__name__}"
    if not all(isinstance(p, str) for p in m["paths"]):
        return "not a stage marker: 'paths' must be a list of strings"
    for key in required:
        if not isinstance(m["outputs"].get(key), str):
            return f"not a stage marker: outputs has no {key!r}"
    return m


@dataclass
class StageRecord:
    """One stage's outcome: ``fingerprint``, ``outputs`` (paths and figures), ``wall_s`` (this
    run's seconds; ~0 when ``skipped``) and ``compute_s`` (the seconds it took when computed)."""

    name: str
    fingerprint: str
    outputs: dict[str, Any]
    wall_s: float
    compute_s: float
    skipped: bool


class StageRunner:
    """Runs stages in order, each once per fingerprint (markers under ``<out>/stages/``).
    ``total``: stages expected (the progress bar's length); ``required_outputs``: per stage, the
    ``outputs`` keys a later stage reads, without which its marker is not trusted."""

    def __init__(
        self,
        out: Path,
        force: bool,
        show_progress: bool,
        total: int | None = None,
        required_outputs: dict[str, tuple[str, ...]] | None = None,
    ):
        self.out = out
        self.force = force
        self.required_outputs = required_outputs or {}
        self.records: dict[str, StageRecord] = {}
        self.bar = progress(
            total=total,
            desc="pipeline",
            unit="stage",
            disable=None if show_progress else True,
            position=0,
        )

    def marker(self, name: str) -> Path:
        """``<out>/stages/<name>.json``."""
        return self.out / "stages" / f"{name}.json"

    def _done(self, name: str, fp: str) -> dict | None:
        path = self.marker(name)
        if self.force or not path.is_file():
            return None
        problem = _marker_problem(path, self.required_outputs.get(name, ()))
        if isinstance(problem, str):
            # A marker only saves work: one we cannot trust means "not done", so the stage runs
            # again and rewrites it (the user sees why), rather than failing the whole run.
            log.warning("%s: %s; running stage %s again", path, problem, name)
            return None
        m = problem
        if m["fingerprint"] != fp or m["version"] != MARKER_VERSION:
            return None
        missing = [p for p in m["paths"] if not (self.out / p).exists()]
        return None if missing else m

    def run(self, name: str, parts: dict, fn: Callable[[], dict]) -> StageRecord:
        """Run ``fn`` (returning ``{"paths": [relative paths], ...}``) unless the marker for
        ``parts`` (with the previous stages' fingerprints) says it is done."""
        parts = {
            "stage": name,
            "upstream": {k: r.fingerprint for k, r in self.records.items()},
            **parts,
        }
        fp = digest(parts)
        self.bar.set_description(f"pipeline: {name}")
        with activity(f"stage {name}", rerun=RESUME):
            rec = self._run(name, fp, fn)
        self.records[name] = rec
        self.bar.update(1)
        return rec

    def _run(self, name: str, fp: str, fn: Callable[[], dict]) -> StageRecord:
        t0 = time.perf_counter()
        done = self._done(name, fp)
        if done is not None:
            rec = StageRecord(
                name,
                fp,
                done["outputs"],
                time.perf_counter() - t0,
                float(done.get("compute_s", 0.0)),
                True,
            )
            log.info(
                "stage %s: skipped, done before in %.1f s (same fingerprint %s)",
                name,
                rec.compute_s,
                fp,
            )
        else:
            self.marker(name).unlink(missing_ok=True)
            outputs = fn()
            wall = time.perf_counter() - t0
            rec = StageRecord(name, fp, outputs, wall, wall, False)
            marker = {
                "version": MARKER_VERSION,
                "stage": name,
                "fingerprint": fp,
                "compute_s": wall,
                "paths": outputs.get("paths", []),
                "outputs": outputs,
                "finished": time.strftime("%Y-%m-%dT%H:%M:%S"),
            }
            # Last, and atomically: a marker exists only for a stage whose outputs are complete.
            write_json(self.marker(name), marker)
            log.info("stage %s: done in %.1f s", name, wall)
        return rec

    def close(self) -> None:
        """Close the stage bar."""
        self.bar.close()
