"""The paired evaluation: K SLAM trials without and K with a range corrector, scored against a
ground-truth map (the work of ``slam-ann-evaluate`` and the pipeline's evaluate stage).

Each condition's K trials run in the RBPF (in batches of ``trial_batch`` trials) with seeds
``seed .. seed+K-1`` (the same seeds in both conditions, so the comparison is paired).
``run_evaluate`` writes into its folder:

- ``gt_map.pgm`` + ``gt_map.yaml``: the ground truth scored against
  (``slam_ann.eval.groundtruth.resolve_ground_truth``);
- ``<condition>/trial_<k>/``: ``map.pgm`` + ``map.yaml`` (map_server trinary), ``trajectory.tum``,
  ``scans.csv`` and ``map.png`` of trial k's best particle; ``<condition>/slam.json``;
  conditions ``without_corrector`` and (with a corrector) ``with_corrector``;
- ``report.md``, ``report.json`` and ``figures/`` (``slam_ann.eval.results``); ``tensorboard/``;
- ``evaluate.json``: the objective, timings and the resolved configuration.

The objective (``objective``: mean MapScore overall / free / occupied, occupied F1, or ATE) is
what a Hydra sweeper tunes against.
"""

from __future__ import annotations

import math
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from slam_ann.errors import ConfigError, DataError
from slam_ann.eval.config import EvalConfig
from slam_ann.eval.groundtruth import resolve_ground_truth, truth_cells, write_truth
from slam_ann.io.config import InputConfig
from slam_ann.jsonio import plain, write_json
from slam_ann.rbpf.batches import check_batch_pool, check_trial_batch
from slam_ann.rbpf.config import GMappingConfig
from slam_ann.typed_config import require_choice

WITHOUT, WITH = "without_corrector", "with_corrector"
CORRECTOR_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*")  # correctors=[<name>:<file>]: with_<name>
GT_MODES = ("auto", "observed", "observed_processed", "raster", "map")
ALIGNMENTS = ("auto", "poses", "identity", "automatic")
OBJECTIVES = ("mapscore", "free", "occupied", "f1", "ate")
GT_MAP = "gt_map.yaml"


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
    ``with_corrector`` condition (null: only ``without_corrector``); ``correctors``: more named
    correctors as ``name:path`` entries, one condition each, named ``with_<name>``
    (``correctors=[wall:a.onnx,self:b.onnx]``: a three-way comparison in one report).
    ``trials``: K per condition, seeds ``seed .. seed+K-1`` in each; ``trial_batch``: trials
    per RBPF batch, and ``batch_pool_mib`` (MiB of map tiles an auto batch stays within on CPU),
    as ``slam-ann-slam``. ``alignment``: estimate ->
    truth frame; ``auto``
    (``poses`` when the log has ground-truth poses, else ``automatic``), ``poses`` (exact from the
    first odometry and true pose), ``identity`` or ``automatic`` (map search). ``objective``: what
    the app returns (``mapscore`` overall / ``free`` / ``occupied`` mean MapScore, ``f1``, ``ate``
    mean RMSE in m) for ``objective_condition`` (any condition's name; null: ``with_corrector`` if
    a corrector is given, else the first named one, else ``without_corrector``). ``device`` /
    ``backend`` / ``threads``: as ``slam-ann-slam``
    (threads null: torch's default; 1 per job under a parallel launcher). ``previews``: a
    ``map.png`` per trial; ``tensorboard``: TensorBoard scalars of the scores.
    """

    input: str = "???"
    gt: str = "???"
    gt_mode: str = "auto"
    gt_resolution: float = 0.05
    gt_margin: float = 0.5
    corrector: str | None = None
    correctors: list[str] = field(default_factory=list)
    trials: int = 10
    trial_batch: int | None = None
    batch_pool_mib: float | None = 512.0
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
        check_trial_batch(self.trial_batch)
        check_batch_pool(self.batch_pool_mib)
        require_choice("gt_mode", self.gt_mode, GT_MODES)
        require_choice("alignment", self.alignment, ALIGNMENTS)
        require_choice("objective", self.objective, OBJECTIVES)
        self.named_correctors()  # raises on a malformed entry
        names = self.condition_names()
        if self.objective_condition is not None and self.objective_condition not in names:
            raise ConfigError(
                f"objective_condition must be null or one of {names}, got "
                f"{self.objective_condition!r}"
                + (f" ({WITH} needs corrector=<model.onnx>)" if self.objective_condition == WITH
                   else "")
            )  # fmt: skip
        if not (self.gt_resolution > 0 and self.gt_margin >= 0):
            raise ConfigError(
                f"gt_resolution must be > 0 and gt_margin >= 0, got {self.gt_resolution} / "
                f"{self.gt_margin}"
            )
        if self.threads is not None and self.threads < 1:
            raise ConfigError(f"threads must be >= 1 or null, got {self.threads}")

    def named_correctors(self) -> dict[str, str]:
        """``correctors`` as name -> model file; raises ``ConfigError`` naming a bad entry."""
        out: dict[str, str] = {}
        for entry in self.correctors:
            name, sep, path = str(entry).partition(":")
            if not sep or not CORRECTOR_NAME.fullmatch(name) or not path or name in out:
                raise ConfigError(
                    "correctors: each entry is name:model.onnx with a unique name of letters, "
                    f"digits and _ (starting with a letter), got {entry!r}"
                )
            if name == "corrector":
                raise ConfigError("correctors: the name 'corrector' is corrector=<model>'s")
            out[name] = path
        return out

    def condition_models(self) -> dict[str, str | None]:
        """Condition name -> corrector file (None: the raw scans), in report order."""
        out: dict[str, str | None] = {WITHOUT: None}
        if self.corrector:
            out[WITH] = self.corrector
        for name, path in self.named_correctors().items():
            out[f"with_{name}"] = path
        return out

    def condition_names(self) -> list[str]:
        """The conditions this configuration evaluates (``condition_models``' keys)."""
        return list(self.condition_models())

    def default_condition(self) -> str:
        """``objective_condition``, else the first corrected condition, else the raw one."""
        names = self.condition_names()
        return self.objective_condition or (names[1] if len(names) > 1 else WITHOUT)


def odometry_to_truth(scan_log) -> tuple[float, float, float]:
    """``(x, y, yaw)`` taking the odometry frame (the SLAM map's frame: the filter starts at the
    first odometry pose) to the truth's frame: ``gt[0] ∘ odom[0]⁻¹``. Identity for simulated runs,
    whose odometry starts at the true start pose."""
    from slam_ann.geometry import compose, inverse

    pose = compose(scan_log.gt_poses[0], inverse(scan_log.odom[0]))
    return tuple(float(v) for v in pose)


def alignment_kwargs(cfg: EvaluateAppConfig, scan_log) -> tuple[dict, str]:
    """``evaluate_trial``'s alignment keywords for ``cfg.alignment`` on ``scan_log`` and the
    mode it resolved to (``auto``: ``poses`` with ground-truth poses, else ``automatic``)."""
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

    from slam_ann.eval.figures import write_tensorboard
    from slam_ann.eval.report import write_report
    from slam_ann.eval.results import make_report
    from slam_ann.eval.trial import evaluate_trial
    from slam_ann.gc_scope import frozen_survivors
    from slam_ann.io.open import open_log
    from slam_ann.rbpf.batches import run_trials
    from slam_ann.rbpf.output import save_trials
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
    align_kwargs, align_mode = alignment_kwargs(cfg, base)
    reference = None if base.gt_poses is None else Trajectory(base.stamps, base.gt_poses)

    logs = {}
    t0 = time.perf_counter()
    for name, model in cfg.condition_models().items():
        logs[name] = base if model is None else correct_log(base, model)
    if len(logs) > 1:
        timings["correct"] = time.perf_counter() - t0
    # An earlier run's report goes before anything of this run is written: a run killed
    # midway must not leave that report beside maps it does not describe.
    for name in ("report.json", "report.md"):
        (out / name).unlink(missing_ok=True)
    t0 = time.perf_counter()
    truth = write_truth(truth, out / GT_MAP, cfg.eval)
    gt_info["cells"] = truth_cells(truth)  # as scored: the truth read back under the thresholds
    timings["ground_truth"] += time.perf_counter() - t0
    results: dict[str, list] = {}
    slam_info: dict[str, dict] = {}
    # the collector skips the log, the truth and the modules during the runs (slam_ann.gc_scope)
    with frozen_survivors():
        for name, clog in logs.items():
            t0 = time.perf_counter()
            result, backend = run_trials(cfg, clog, name, progress=cfg.progress)
            result.input_meta = clog.meta  # slam.json's "input" (time offset etc.)
            timings[f"slam_{name}"] = time.perf_counter() - t0
            maps = save_trials(result, out / name, cfg.previews, every_trial_in_folder=True).maps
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
                "backend": backend,
            }

    condition = cfg.default_condition()
    metadata = {
        "input": str(cfg.input) if scan_log is None else scan_log.source,
        "ground truth": f"{gt_info['mode']}: {gt_info['source']}"
        + (f" ({gt_info['scans']} scans)" if "scans" in gt_info else ""),
        "corrector": cfg.corrector or "none",
        **({"correctors": ", ".join(cfg.correctors)} if cfg.correctors else {}),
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
    write_report(report, out, truth=truth)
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
    write_json(out / "evaluate.json", summary)
    return EvaluateResult(report, objective, out, timings)
