"""``slam-ann-evaluate``: K SLAM trials without and K with a range corrector, scored against a
ground-truth map.

    slam-ann-evaluate input=<bag|log> gt=<gt_map.yaml|world name> corrector=<model.onnx> \\
        trials=10 out=<dir> [slam=lds01] [seed=0] [objective=mapscore]
    slam-ann-evaluate -m input=a/bag,b/bag gt=corridor_loop corrector=model.onnx out=<dir> \\
        [hydra/launcher=joblib]
    slam-ann-evaluate -m experiment=tune_gmapping input=<bag> gt=<gt> out=<dir>   (Optuna)

Each condition's K trials run as one batch in the RBPF with seeds ``seed .. seed+K-1`` (the same
seeds in both conditions, so the comparison is paired). Writes into ``out``:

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
import enum
import hashlib
import json
import logging
import math
import re
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig, OmegaConf

from slam_ann.cli.common import cli_entry, register_schema, run_app, to_object
from slam_ann.errors import ConfigError, DataError
from slam_ann.eval.config import EvalConfig
from slam_ann.grid.spec import OccupancyMap
from slam_ann.io.config import InputConfig
from slam_ann.rbpf.config import GMappingConfig

log = logging.getLogger("slam_ann.evaluate")

WITHOUT, WITH = "without_corrector", "with_corrector"
GT_MODES = ("auto", "observed", "observed_processed", "raster", "map")
# What gt_mode=auto picks for a world and a log with true poses. observed_processed: measured on
# the pipeline's corridor_loop run (lds01 unit 0, 5004 scans, 411 processed, 3 trials x 30
# particles), 18 % of `observed`'s known cells are cells no map of the run can hold (seen only
# along no-return beams or between processed scans): coverage 0.781 vs 0.927, and the unknown
# penalty was 2/3 of the free-cell MapScore error (README "Ground truth").
AUTO_OBSERVED_MODE = "observed_processed"
ALIGNMENTS = ("auto", "poses", "identity", "automatic")
OBJECTIVES = ("mapscore", "free", "occupied", "f1", "ate")
GT_MAP = "gt_map.yaml"
FAILED = "failed.json"
# Input folder/file names that say nothing about the run (write_run's "bag" and "run.bag"): the
# job name takes the parent folder's name instead.
GENERIC_NAMES = ("bag", "run", "rosbag", "input", "log")
# Longest multirun folder name from overrides (file systems allow 255 bytes).
MAX_JOB_NAME = 120
LOG_SUFFIXES = (".gz", ".bag", ".db3", ".mcap", ".clf", ".log", ".carmen")
GT_NOTE = (
    "a simulator world's raw raster marks solid interiors and unseen rooms occupied/free, which "
    "no map can observe; 'observed' keeps only cells a noise-free laser saw along the true "
    "trajectory (every scan), 'observed_processed' only those seen from the scans the filter "
    "processes under this run's slam gate"
)


@dataclass(frozen=True)
class EvaluateAppConfig:
    """``slam-ann-evaluate``'s configuration (``configs/evaluate.yaml``).

    ``input``: the log (ROS 1/2 bag, CARMEN); ``gt``: a map_server YAML or a world (built-in name
    or map YAML) to score against; ``gt_mode``: ``auto`` (a world name: ``observed_processed``
    when the log has ground-truth poses, else ``raster``; a YAML: ``map``), ``observed`` (the
    world restricted to what a noise-free laser saw along the log's true poses, every scan, a
    no-return beam clearing to ``range_max``), ``observed_processed``
    (the same from only the scans the RBPF processes under ``slam``'s update gate:
    ``slam_ann.rbpf.gate.processed_frames``), ``raster`` (the world's full raster) or ``map``
    (read the YAML as the truth); ``gt_resolution`` / ``gt_margin`` (m): the grid of a
    world's truth. ``corrector``: ``.onnx`` or ``.ckpt`` applied to every beam for the
    ``with_corrector`` condition (null: only ``without_corrector``). ``trials``: K per condition,
    seeds ``seed .. seed+K-1`` in both. ``alignment``: estimate -> truth frame; ``auto``
    (``poses`` when the log has ground-truth poses, else ``automatic``), ``poses`` (exact from the
    first odometry and true pose), ``identity`` or ``automatic`` (map search). ``objective``: what
    the app returns (``mapscore`` overall / ``free`` / ``occupied`` mean MapScore, ``f1``, ``ate``
    mean RMSE in m) for ``objective_condition`` (null: ``with_corrector`` if a corrector is given,
    else ``without_corrector``). ``device`` / ``backend`` / ``threads``: as ``slam-ann-slam``
    (threads null: torch's default; 1 per job under a parallel launcher). ``previews``: a
    ``map.png`` per trial; ``tensorboard``: TensorBoard scalars of the scores.
    """

    input: str = "???"
    gt: str = "???"
    gt_mode: str = "auto"
    gt_resolution: float = 0.05
    gt_margin: float = 0.5
    corrector: str | None = None
    trials: int = 10
    seed: int = 0
    out: str = "outputs/evaluate/${now:%Y-%m-%d_%H-%M-%S}"
    slam: GMappingConfig = field(default_factory=GMappingConfig)
    input_opts: InputConfig = field(default_factory=InputConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    alignment: str = "auto"
    objective: str = "mapscore"
    objective_condition: str | None = None
    device: str = "auto"
    backend: str = "auto"
    threads: int | None = None
    progress: bool = True
    previews: bool = True
    tensorboard: bool = True

    def __post_init__(self) -> None:
        if self.trials < 1:
            raise ConfigError(f"trials must be >= 1, got {self.trials}")
        if self.gt_mode not in GT_MODES:
            raise ConfigError(f"gt_mode must be one of {list(GT_MODES)}, got {self.gt_mode!r}")
        if self.alignment not in ALIGNMENTS:
            raise ConfigError(
                f"alignment must be one of {list(ALIGNMENTS)}, got {self.alignment!r}"
            )
        if self.objective not in OBJECTIVES:
            raise ConfigError(
                f"objective must be one of {list(OBJECTIVES)}, got {self.objective!r}"
            )
        if self.objective_condition not in (None, WITHOUT, WITH):
            raise ConfigError(
                f"objective_condition must be null, {WITHOUT} or {WITH}, got "
                f"{self.objective_condition!r}"
            )
        if self.objective_condition == WITH and not self.corrector:
            raise ConfigError(f"objective_condition={WITH} needs corrector=<model.onnx>")
        if not (self.gt_resolution > 0 and self.gt_margin >= 0):
            raise ConfigError(
                f"gt_resolution must be > 0 and gt_margin >= 0, got {self.gt_resolution} / "
                f"{self.gt_margin}"
            )
        if self.threads is not None and self.threads < 1:
            raise ConfigError(f"threads must be >= 1 or null, got {self.threads}")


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
# Ground truth


def _is_map_yaml(text: str) -> bool:
    return text.endswith((".yaml", ".yml"))


def resolve_ground_truth(cfg: EvaluateAppConfig, scan_log, world=None) -> tuple[OccupancyMap, dict]:
    """The truth map ``(H, W)`` (0 free, 1 occupied, NaN unknown) and a description of it
    (``mode``, ``source``, ``cells``: known / free / occupied counts, and for
    ``observed_processed`` the ``scans`` cast).

    ``world`` (a ``slam_ann.sim.world.World``) replaces loading ``cfg.gt`` as a world."""
    truth, info = _resolve_ground_truth(cfg, scan_log, world)
    info["cells"] = truth_cells(truth)
    return truth, info


def truth_cells(truth: OccupancyMap) -> dict[str, int]:
    """``{"known", "free", "occupied"}`` cell counts of a 0 / 1 / NaN truth map."""
    import numpy as np

    occ = truth.occupancy
    return {
        "known": int(np.isfinite(occ).sum()),
        "free": int((occ == 0.0).sum()),
        "occupied": int((occ == 1.0).sum()),
    }


def _resolve_ground_truth(cfg: EvaluateAppConfig, scan_log, world) -> tuple[OccupancyMap, dict]:
    from slam_ann.eval.groundtruth import observed_ground_truth, observed_processed_ground_truth
    from slam_ann.io.map_server import read_map
    from slam_ann.sim.world import load_world

    mode = cfg.gt_mode
    is_yaml = world is None and _is_map_yaml(cfg.gt)
    if mode == "auto":
        if is_yaml:
            mode = "map"
        else:
            mode = AUTO_OBSERVED_MODE if scan_log.gt_poses is not None else "raster"
    if mode == "map":
        if world is not None or not is_yaml:
            raise ConfigError(f"gt_mode=map needs gt=<map.yaml>, got gt={cfg.gt!r}")
        truth = read_map(cfg.gt)
        return truth, {"mode": "map", "source": str(cfg.gt)}
    w = world if world is not None else load_world(cfg.gt)
    info = {"mode": mode, "source": f"world {w.name} ({w.source})", "note": GT_NOTE}
    if mode in ("observed", "observed_processed") and scan_log.gt_poses is None:
        raise DataError(
            f"{scan_log.source}: gt_mode={mode} needs ground-truth poses in the log "
            f"(topic input_opts.topics.ground_truth), found none; use gt_mode=raster"
        )
    if mode == "observed":
        truth = observed_ground_truth(w, scan_log, cfg.gt_resolution, cfg.gt_margin)
        info["scans"] = f"all {scan_log.num_scans}"
    elif mode == "observed_processed":
        truth, frames = observed_processed_ground_truth(
            w, scan_log, cfg.slam, cfg.gt_resolution, cfg.gt_margin
        )
        info["scans"] = f"{len(frames)} processed of {scan_log.num_scans}"
    else:
        truth = w.rasterise(cfg.gt_resolution, cfg.gt_margin)
    return truth, info


def write_truth(truth: OccupancyMap, path: Path, cfg: EvalConfig) -> OccupancyMap:
    """Write the truth as a trinary map_server map under the eval thresholds (which is how the
    truth is read for scoring, so nothing changes) and return it as read back from disk."""
    from slam_ann.io.map_server import read_map, write_map

    msc = cfg.map_score
    tri = OccupancyMap(truth.trinary(msc.occupied_thresh, msc.free_thresh), truth.grid)
    write_map(tri, path, "trinary", msc.occupied_thresh, msc.free_thresh)
    return read_map(path)


# ---------------------------------------------------------------------------------------------
# Trials


def save_trials(result, folder: Path, previews: bool = True) -> list[Path]:
    """Write ``folder/trial_<k>/`` (``map.pgm`` + ``map.yaml``, ``trajectory.tum``, ``scans.csv``,
    ``map.png`` with ``previews``) for every trial k of a ``SlamResult`` (K = 1 included) and
    ``folder/slam.json`` (the run summary). Returns the map YAML paths ``(K,)``."""
    from slam_ann.io.atomic import write_text_atomic
    from slam_ann.io.map_server import save_map_png, write_map
    from slam_ann.io.tum import write_tum

    folder.mkdir(parents=True, exist_ok=True)
    maps = []
    for k in range(result.trials):
        sub = folder / f"trial_{k}"
        sub.mkdir(parents=True, exist_ok=True)
        trinary = result.trinary_map(k)
        maps.append(write_map(trinary, sub / "map.yaml", mode="trinary"))
        write_tum(sub / "trajectory.tum", result.trajectories[k])
        write_text_atomic(sub / "scans.csv", result.scan_log_csv(k))
        if previews:
            save_map_png(trinary, sub / "map.png", result.trajectories[k])
    write_text_atomic(folder / "slam.json", json.dumps(result.summary(), indent=2) + "\n")
    return maps


def odometry_to_truth(scan_log) -> tuple[float, float, float]:
    """``(x, y, yaw)`` taking the odometry frame (the SLAM map's frame: the filter starts at the
    first odometry pose) to the truth's frame: ``gt[0] ∘ odom[0]⁻¹``. Identity for simulated runs,
    whose odometry starts at the true start pose."""
    from slam_ann.geometry import compose, inverse

    pose = compose(scan_log.gt_poses[0], inverse(scan_log.odom[0]))
    return tuple(float(v) for v in pose)


def _alignment_kwargs(cfg: EvaluateAppConfig, scan_log) -> tuple[dict, str]:
    mode = cfg.alignment
    if mode == "auto":
        mode = "poses" if scan_log.gt_poses is not None else "automatic"
    if mode == "poses":
        if scan_log.gt_poses is None:
            raise DataError(
                f"{scan_log.source}: alignment=poses needs ground-truth poses in the log; use "
                "alignment=automatic"
            )
        return {"estimate_to_truth": odometry_to_truth(scan_log)}, mode
    if mode == "identity":
        return {"estimate_to_truth": (0.0, 0.0, 0.0)}, mode
    return {}, mode


def objective_value(report, objective: str, condition: str) -> float:
    """The number a sweeper optimises: mean MapScore (``mapscore`` = overall, ``free``,
    ``occupied``), mean occupied-cell F1 (``f1``) or mean ATE RMSE in m (``ate``) of
    ``condition``; NaN when not measured."""
    c = report.conditions[condition]
    if objective == "ate":
        stats = c.ate_stats()
    elif objective == "f1":
        stats = c.f1_stats()
    else:
        stats = c.mapscore_stats()["overall" if objective == "mapscore" else objective]
    return math.nan if stats["mean"] is None else float(stats["mean"])


def summary_table(markdown: str) -> str:
    """The ``## Summary`` table of a report.md text (its lines, without the heading)."""
    lines, inside = [], False
    for line in markdown.splitlines():
        if line.startswith("## "):
            if inside:
                break
            inside = line[3:].strip() == "Summary"
            continue
        if inside and line.startswith("|"):
            lines.append(line)
    return "\n".join(lines)


def plain(obj: Any) -> Any:
    """A dataclass / Enum / tuple tree as JSON-ready plain types."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, enum.Enum):
        return obj.value
    if isinstance(obj, dict):
        return {str(k): plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [plain(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


@dataclass(frozen=True)
class EvaluateResult:
    """What ``run_evaluate`` produced: the ``report``, the ``objective`` value, the run folder
    ``out`` and ``timings`` (s per step)."""

    report: Any
    objective: float
    out: Path
    timings: dict[str, float]


def run_evaluate(
    cfg: EvaluateAppConfig,
    out_dir: str | Path | None = None,
    *,
    scan_log=None,
    world=None,
) -> EvaluateResult:
    """Run both conditions' trials, score them, write everything into ``out_dir`` (default
    ``cfg.out``; module doc) and return the report and objective.

    ``scan_log`` replaces reading ``cfg.input``; ``world`` replaces loading ``cfg.gt`` as a world.
    """
    import torch

    from slam_ann.cli.slam import build_rbpf
    from slam_ann.eval.report import evaluate_trial, make_report, write_tensorboard
    from slam_ann.io.atomic import write_text_atomic
    from slam_ann.io.open import open_log
    from slam_ann.sensor.apply import correct_log
    from slam_ann.trajectory import Trajectory

    t_all = time.perf_counter()
    timings: dict[str, float] = {}
    out = Path(out_dir if out_dir is not None else cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    if cfg.threads is not None:
        torch.set_num_threads(cfg.threads)

    # Every input (log, ground truth, corrector) is read and checked before anything is
    # written into out: a bad corrector must not leave a gt_map behind.
    t0 = time.perf_counter()
    base = scan_log if scan_log is not None else open_log(cfg.input, cfg.input_opts)
    truth, gt_info = resolve_ground_truth(cfg, base, world)
    timings["ground_truth"] = time.perf_counter() - t0
    align_kwargs, align_mode = _alignment_kwargs(cfg, base)
    reference = None if base.gt_poses is None else Trajectory(base.stamps, base.gt_poses)

    logs = {WITHOUT: base}
    if cfg.corrector:
        t0 = time.perf_counter()
        logs[WITH] = correct_log(base, cfg.corrector)
        timings["correct"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    truth = write_truth(truth, out / GT_MAP, cfg.eval)
    gt_info["cells"] = truth_cells(truth)  # as scored: the truth read back under the thresholds
    timings["ground_truth"] += time.perf_counter() - t0
    results: dict[str, list] = {}
    slam_info: dict[str, dict] = {}
    for name, clog in logs.items():
        t0 = time.perf_counter()
        rbpf = build_rbpf(cfg, clog, name)
        result = rbpf.run(clog, progress=cfg.progress)
        result.input_meta = clog.meta  # slam.json's "input" (time offset etc.)
        timings[f"slam_{name}"] = time.perf_counter() - t0
        maps = save_trials(result, out / name, cfg.previews)
        t0 = time.perf_counter()
        trials = []
        for k, map_yaml in enumerate(maps):
            trials.append(
                evaluate_trial(
                    f"trial_{k}",
                    map_yaml,
                    truth,
                    cfg.eval,
                    seed=cfg.seed + k,
                    estimate=result.trajectories[k],
                    reference=reference,
                    extra={
                        "best_particle": int(result.best_particles[k]),
                        "processed_scans": int(result.processed),
                    },
                    **align_kwargs,
                )
            )
        timings[f"score_{name}"] = time.perf_counter() - t0
        results[name] = trials
        slam_info[name] = {
            "wall_time_s": result.wall_time,
            "processed": result.processed,
            "readings": result.readings,
            "backend": rbpf.backend,
        }

    condition = cfg.objective_condition or (WITH if cfg.corrector else WITHOUT)
    metadata = {
        "input": str(cfg.input) if scan_log is None else scan_log.source,
        "ground truth": f"{gt_info['mode']}: {gt_info['source']}"
        + (f" ({gt_info['scans']} scans)" if "scans" in gt_info else ""),
        "corrector": cfg.corrector or "none",
        "trials per condition": cfg.trials,
        "seeds": f"{cfg.seed}..{cfg.seed + cfg.trials - 1} (paired across conditions)",
        "particles": cfg.slam.particles,
        "scans": f"{base.num_scans} read, {slam_info[WITHOUT]['processed']} processed",
        "alignment": align_mode,
        "objective": f"{cfg.objective} of {condition}",
    }
    if "note" in gt_info:
        metadata["ground-truth note"] = gt_info["note"]
    t0 = time.perf_counter()
    report = make_report(results, cfg.eval, out / GT_MAP, metadata, ground_truth=gt_info)
    report.write(out, truth=truth)
    if cfg.tensorboard:
        write_tensorboard(report, out / "tensorboard")
    timings["report"] = time.perf_counter() - t0
    objective = objective_value(report, cfg.objective, condition)
    timings["total"] = time.perf_counter() - t_all
    summary = {
        "objective": {"name": cfg.objective, "condition": condition, "value": objective},
        "timings_s": timings,
        "slam": slam_info,
        "ground_truth": gt_info,
        "config": plain(cfg),
    }
    write_text_atomic(out / "evaluate.json", json.dumps(plain(summary), indent=2) + "\n")
    return EvaluateResult(report, objective, out, timings)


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

    from slam_ann.io.atomic import write_text_atomic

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
        write_text_atomic(
            out / FAILED,
            json.dumps(
                {
                    "error": f"{type(err).__name__}: {err}",
                    "traceback": traceback.format_exc(),
                    "overrides": list(hc.overrides.task),
                },
                indent=2,
            )
            + "\n",
        )
        log.error("%s: failed: %s: %s (see %s)", out, type(err).__name__, err, FAILED)
        return math.nan
    print(summary_table(res.report.render_markdown()))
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
