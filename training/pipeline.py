"""``slam-ann-pipeline``: the paper's experiment end to end, in one run folder, resumable.

    slam-ann-pipeline out=runs/default                   (the built-in default, minutes on 2 cores)
    slam-ann-pipeline out=runs/full widths='[5,10,15,20,25,30,35,40,45,50,55,60]'
    slam-ann-pipeline out=runs/gazebo experiment=finding_gazebo_world

Stages, each skipped on a re-run when its marker ``<out>/stages/<stage>.json`` holds the same
fingerprint (its configuration and its inputs' fingerprints) and its outputs still exist:

1. ``calibrate``: the wall-calibration protocol with ``sensor`` (default the ``lds01`` profile,
   unit ``sensor.unit``) -> ``<out>/calibration/calibration.csv`` + ``heldout.csv``;
2. ``sweep``: one corrector per hidden width in ``widths`` -> ``<out>/sweep/model.hidden=<H>/``,
   then ``summary.md`` and ``best.ckpt`` (picked by ``select``, the test error as in the paper);
3. ``export``: ``best.ckpt`` -> ``<out>/model.onnx`` (+ ``model.json``), parity-checked;
4. ``simulate``: a ``world`` run (default ``corridor_loop``) with the *same* sensor unit ->
   ``<out>/run/`` (bag, ``gt_map``, ``gt_trajectory.tum``);
5. ``evaluate``: ``trials`` SLAM trials without and ``trials`` with the corrector
   (``slam-ann-evaluate``'s contract) -> ``<out>/report.md``, ``report.json``, ``gt_map.yaml``,
   ``<out>/<condition>/trial_<k>/map.yaml``, figures.

``<out>/pipeline.json`` records every stage's wall time and whether it was skipped; the report's
summary table is printed at the end. ``force=true`` recomputes every stage.

A run stopped by SIGINT or SIGTERM prints one line naming the stage (exit status 130 / 143); one
killed outright (SIGKILL, a power cut) leaves at most temporaries, which the next run removes.
Either way, rerunning the same command resumes from the finished stages and ends with the same
report, bit for bit (``tests/integration/test_killed_runs.py``).
"""

from __future__ import annotations

import dataclasses
import logging
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig

from slam_ann.cli.common import cli_entry, progress, register_schema, run_app, to_object
from slam_ann.errors import ConfigError
from slam_ann.eval.comparison import (
    ALIGNMENTS,
    GT_MODES,
    OBJECTIVES,
    WITH,
    WITHOUT,
    EvaluateAppConfig,
)
from slam_ann.eval.config import EvalConfig
from slam_ann.io.atomic import remove_leftovers
from slam_ann.jsonio import plain, write_json
from slam_ann.rbpf.config import GMappingConfig
from slam_ann.sensor.spec import SensorConfig
from slam_ann.sim.config import CalibrationConfig, DriveConfig, WorldConfig
from slam_ann.typed_config import require_choice
from slam_ann_export.config import ExportOptions
from slam_ann_training.config import TrainConfig, register_schemas
from slam_ann_training.stages import RESUME, StageRecord, StageRunner, file_digest

log = logging.getLogger("slam_ann_training.pipeline")

STAGES = ("calibrate", "sweep", "export", "simulate", "evaluate")
#: Outputs a later stage reads from a stage's marker (each a relative path).
STAGE_OUTPUTS = {"simulate": ("bag",)}
#: Bumped when a stage's outputs change meaning, so old markers no longer match.
SELECT = ("test", "heldout", "val")
#: What the evaluate stage writes into the run folder (removed before it runs again).
EVALUATE_OUTPUTS = (
    WITHOUT,
    WITH,
    "figures",
    "tensorboard",
    "report.md",
    "report.json",
    "evaluate.json",
    "gt_map.yaml",
    "gt_map.pgm",
)


@dataclass(frozen=True)
class PipelineConfig:
    """``slam-ann-pipeline``'s configuration (``configs/pipeline.yaml``).

    ``seed`` seeds every stage (calibration readings, training split and init, the run's noise,
    SLAM trial k = seed + k). ``sensor``: the unit calibrated *and* driven (its ``unit`` seeds its
    bias curve); ``calibration``: the protocol. ``train``: one training run's configuration
    (``data.path`` points at the calibrate stage's table); ``widths``: the hidden widths swept;
    ``select``: the error that picks the best (``test`` as the paper, ``heldout``, ``val``);
    ``n_jobs``: widths trained in parallel (joblib processes, one torch thread each).
    ``export``: the ONNX export. ``world`` / ``drive`` / ``route`` (null: the world's default) /
    ``duration_s`` (null: the whole route) / ``bag_format`` / ``start_stamp``: the SLAM run.
    ``trials``, ``slam``, ``eval``, ``gt_mode``, ``alignment``, ``objective``, ``device``,
    ``backend``, ``threads``, ``previews``, ``tensorboard``: the evaluate stage
    (``slam-ann-evaluate``'s keys). ``force``: recompute every stage; ``progress``: bars.
    """

    out: str = "outputs/pipeline/${now:%Y-%m-%d_%H-%M-%S}"
    seed: int = 0
    sensor: SensorConfig = field(default_factory=SensorConfig)
    calibration: CalibrationConfig = field(default_factory=CalibrationConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    widths: tuple[int, ...] = (5, 10, 20, 30)
    select: str = "test"
    n_jobs: int = 1
    export: ExportOptions = field(default_factory=ExportOptions)
    world: WorldConfig = field(default_factory=WorldConfig)
    drive: DriveConfig = field(default_factory=DriveConfig)
    route: str | None = None
    duration_s: float | None = None
    bag_format: str = "ros2"
    start_stamp: float = 1.0
    trials: int = 10
    slam: GMappingConfig = field(default_factory=GMappingConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    gt_mode: str = "observed"
    alignment: str = "auto"
    objective: str = "mapscore"
    device: str = "auto"
    backend: str = "auto"
    threads: int | None = None
    previews: bool = True
    tensorboard: bool = True
    force: bool = False
    progress: bool = True

    def __post_init__(self) -> None:
        widths = tuple(int(h) for h in self.widths)
        object.__setattr__(self, "widths", widths)
        if not widths or min(widths) < 1 or len(set(widths)) != len(widths):
            raise ConfigError(f"widths must be distinct positive integers, got {list(widths)}")
        require_choice("select", self.select, SELECT)
        if self.n_jobs < 1:
            raise ConfigError(f"n_jobs must be >= 1, got {self.n_jobs}")
        if self.trials < 1:
            raise ConfigError(f"trials must be >= 1, got {self.trials}")
        if self.gt_mode not in GT_MODES or self.gt_mode == "map":
            raise ConfigError(
                f"gt_mode must be auto, observed or raster (the truth of the simulated world), "
                f"got {self.gt_mode!r}"
            )
        require_choice("alignment", self.alignment, ALIGNMENTS)
        require_choice("objective", self.objective, OBJECTIVES)
        if self.duration_s is not None and not self.duration_s > 0:
            raise ConfigError(f"duration_s must be > 0 or null, got {self.duration_s}")


register_schemas()
register_schema("pipeline_schema", PipelineConfig)


# ---------------------------------------------------------------------------------------------
# Stages


def calibrate_stage(cfg: PipelineConfig, out: Path) -> dict:
    """Simulate the calibration table and its held-out table (``out/calibration/``)."""
    from slam_ann.io.calibration import write_calibration_table
    from slam_ann.sim.calibration import simulate_calibration

    folder = out / "calibration"
    table = simulate_calibration(cfg.sensor, cfg.calibration, cfg.seed, "main")
    main = write_calibration_table(table, folder / "calibration.csv")
    held = simulate_calibration(cfg.sensor, cfg.calibration, cfg.seed, "heldout")
    heldout = write_calibration_table(held, folder / "heldout.csv")
    return {
        "paths": [str(p.relative_to(out)) for p in (main, heldout)],
        "rows": len(table),
        "heldout_rows": len(held),
        "profile": cfg.sensor.name,
        "unit": cfg.sensor.unit,
    }


def train_width(train: TrainConfig, hidden: int, run_dir: str, threads: int | None) -> dict:
    """Train one width into ``run_dir`` (a module-level function, so joblib can ship it)."""
    from slam_ann_training.run import run_training

    cfg = dataclasses.replace(
        train, model=dataclasses.replace(train.model, hidden=hidden), out=run_dir
    )
    m = run_training(cfg, run_dir, threads=threads)
    return {
        "hidden": hidden,
        "test_corrected_mse": m["test"]["corrected_mse"],
        "skipped": bool(m.get("skipped", False)),
    }


def sweep_stage(cfg: PipelineConfig, out: Path, show_progress: bool) -> dict:
    """Train every width of ``cfg.widths`` (resuming finished ones), then summarise the sweep."""
    from slam_ann_training.sweep import summarise

    folder = out / "sweep"
    folder.mkdir(parents=True, exist_ok=True)
    wanted = {f"model.hidden={h}" for h in cfg.widths}
    for stale in sorted(p for p in folder.glob("model.hidden=*") if p.name not in wanted):
        # A width of an earlier grid must not win this sweep's selection.
        log.info("sweep: removing %s (not in widths %s)", stale, list(cfg.widths))
        shutil.rmtree(stale)
    jobs = [(h, str(folder / f"model.hidden={h}")) for h in cfg.widths]
    if cfg.n_jobs > 1:
        from joblib import Parallel, delayed

        results = Parallel(n_jobs=cfg.n_jobs)(
            delayed(train_width)(cfg.train, h, d, 1) for h, d in jobs
        )
    else:
        results = [
            train_width(cfg.train, h, d, cfg.train.trainer.threads)
            for h, d in progress(
                jobs,
                desc="sweep",
                unit="width",
                disable=None if show_progress else True,
                leave=False,
            )
        ]
    summary = summarise(folder, cfg.select)
    best = summary["best"]
    log.info("sweep: %s", summary["message"])
    return {
        "paths": ["sweep/best.ckpt", "sweep/summary.md"],
        "best_hidden": best["hidden"],
        "best_run": best["run"],
        "best_test_corrected_mse": best["test_corrected_mse"],
        "message": summary["message"],
        "widths": results,
    }


def export_stage(cfg: PipelineConfig, out: Path) -> dict:
    """Export ``sweep/best.ckpt`` to ``model.onnx``; the exporter checks parity before writing."""
    from slam_ann.sensor.corrector import load_corrector
    from slam_ann_export.onnx_export import export_corrector

    ckpt = out / "sweep" / "best.ckpt"
    e = cfg.export
    res = export_corrector(
        load_corrector(ckpt),
        out / "model.onnx",
        checkpoint=ckpt,
        opset=e.opset,
        tolerance=e.tolerance,
        fold=e.fold,
        parity_readings=e.parity_readings,
        parity_margin=e.parity_margin,
        seed=cfg.seed,
    )
    paths = [str(res.path.relative_to(out))]
    if res.sidecar is not None:
        paths.append(str(res.sidecar.relative_to(out)))
    return {
        "paths": paths,
        "parity_max_abs_diff_m": res.parity.max_abs_diff,
        "parity_readings": res.parity.n,
        "tolerance_m": res.parity.tolerance,
        "sha256": res.sha256,
        "hidden": res.metadata.get("hidden"),
    }


def simulate_stage(cfg: PipelineConfig, out: Path, show_progress: bool) -> dict:
    """Drive ``cfg.world`` with the calibrated sensor unit and record the run (``out/run/``)."""
    from slam_ann.sim.record import simulate_run, write_run

    bars: dict[str, Any] = {}

    def on_progress(stage: str, done: float, total: float) -> None:
        if not show_progress:
            return
        if stage not in bars:
            bars[stage] = progress(
                total=None if total != total else round(total, 1),
                desc=f"simulate: {stage}",
                unit="sim s",
                leave=False,
            )
        bars[stage].n = round(done, 1)
        bars[stage].refresh()

    try:
        run = simulate_run(
            cfg.world,
            cfg.route,
            cfg.sensor,
            cfg.drive,
            cfg.duration_s,
            cfg.seed,
            cfg.start_stamp,
            "cpu",
            on_progress,
        )
    finally:
        for bar in bars.values():
            bar.close()
    paths = write_run(run, out / "run", cfg.bag_format, cfg.world.resolution, cfg.world.margin)
    return {
        "paths": [str(paths[k].relative_to(out)) for k in ("bag", "gt_map", "gt_trajectory")],
        "bag": str(paths["bag"].relative_to(out)),
        "scans": int(run.log.num_scans),
        "duration_s": float(run.drive.duration),
        "distance_m": float(run.truth.path_length()[-1]),
        "route_completed": bool(run.completed),
        "world": run.world.name,
    }


def evaluate_config(cfg: PipelineConfig, out: Path, bag: Path) -> EvaluateAppConfig:
    """The evaluate stage's ``slam-ann-evaluate`` configuration."""
    return EvaluateAppConfig(
        input=str(bag), gt=cfg.world.name, gt_mode=cfg.gt_mode,
        gt_resolution=cfg.world.resolution, gt_margin=cfg.world.margin,
        corrector=str(out / "model.onnx"), trials=cfg.trials, seed=cfg.seed, out=str(out),
        slam=cfg.slam, eval=cfg.eval, alignment=cfg.alignment, objective=cfg.objective,
        device=cfg.device, backend=cfg.backend, threads=cfg.threads, progress=cfg.progress,
        previews=cfg.previews, tensorboard=cfg.tensorboard,
    )  # fmt: skip


def evaluate_stage(cfg: PipelineConfig, out: Path, bag: Path) -> dict:
    """Both conditions' trials on the simulated run, scored against what its laser observed."""
    from slam_ann.eval.comparison import run_evaluate
    from slam_ann.sim.world import load_world

    for name in EVALUATE_OUTPUTS:  # a smaller K must not leave an earlier run's trials behind
        p = out / name
        if p.is_dir():
            shutil.rmtree(p)
        else:
            p.unlink(missing_ok=True)
    res = run_evaluate(evaluate_config(cfg, out, bag), out, world=load_world(cfg.world))
    report = res.report
    conditions = {}
    for name in report.ordered_names():
        c = report.conditions[name]
        conditions[name] = {
            "mapscore": c.mapscore_stats(),
            "loop_closures": c.loop_closures(),
            "ate_rmse": c.ate_stats(),
            "occupied_f1": c.f1_stats(),
        }
    return {
        "paths": ["report.md", "report.json", "gt_map.yaml"],
        "objective": res.objective,
        "timings_s": res.timings,
        "conditions": conditions,
    }


# ---------------------------------------------------------------------------------------------
# The pipeline


def stage_parts(cfg: PipelineConfig) -> dict[str, dict]:
    """What each stage's fingerprint covers (besides the previous stages' fingerprints)."""
    train = dataclasses.asdict(cfg.train)
    for k in ("out", "trainer", "skip_finished"):
        train.pop(k, None)
    route_digest = file_digest(cfg.route)
    return {
        "calibrate": {"sensor": cfg.sensor, "calibration": cfg.calibration, "seed": cfg.seed},
        "sweep": {"train": train, "widths": cfg.widths, "select": cfg.select},
        "export": {"export": cfg.export, "seed": cfg.seed},
        "simulate": {"sensor": cfg.sensor, "world": cfg.world, "drive": cfg.drive,
                     "route": cfg.route, "route_digest": route_digest,
                     "duration_s": cfg.duration_s, "seed": cfg.seed,
                     "bag_format": cfg.bag_format, "start_stamp": cfg.start_stamp},
        "evaluate": {"trials": cfg.trials, "slam": cfg.slam, "eval": cfg.eval, "seed": cfg.seed,
                     "gt_mode": cfg.gt_mode, "alignment": cfg.alignment,
                     "objective": cfg.objective, "device": cfg.device, "backend": cfg.backend},
    }  # fmt: skip


@dataclass(frozen=True)
class PipelineResult:
    """The finished pipeline: ``out``, its ``stages`` records, ``total_s`` and the report's
    summary table as Markdown (``table``)."""

    out: Path
    stages: dict[str, StageRecord]
    total_s: float
    table: str
    objective: float


def run_pipeline(cfg: PipelineConfig, out_dir: str | Path | None = None) -> PipelineResult:
    """Run (or resume) every stage into ``out_dir`` (default ``cfg.out``); see the module doc."""
    from slam_ann.eval.markdown import render_markdown, summary_table
    from slam_ann.eval.results import Report

    t0 = time.perf_counter()
    out = Path(out_dir if out_dir is not None else cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    leftovers = remove_leftovers(out)  # a killed run's temporaries: never outputs, maybe large
    if leftovers:
        log.info("removed %d temporary file(s) a killed run left in %s", len(leftovers), out)
    parts = stage_parts(cfg)
    runner = StageRunner(
        out, cfg.force, cfg.progress, total=len(STAGES), required_outputs=STAGE_OUTPUTS
    )
    try:
        runner.run("calibrate", parts["calibrate"], lambda: calibrate_stage(cfg, out))
        runner.run("sweep", parts["sweep"], lambda: sweep_stage(cfg, out, cfg.progress))
        runner.run("export", parts["export"], lambda: export_stage(cfg, out))
        sim = runner.run(
            "simulate", parts["simulate"], lambda: simulate_stage(cfg, out, cfg.progress)
        )
        bag = out / sim.outputs["bag"]
        ev = runner.run("evaluate", parts["evaluate"], lambda: evaluate_stage(cfg, out, bag))
    finally:
        runner.close()
    total = time.perf_counter() - t0
    table = summary_table(render_markdown(Report.read(out)))
    doc = {
        "out": str(out),
        "total_wall_s": total,
        "stages": {
            n: {
                "wall_s": r.wall_s,
                "compute_s": r.compute_s,
                "skipped": r.skipped,
                "fingerprint": r.fingerprint,
                "outputs": r.outputs,
            }
            for n, r in runner.records.items()
        },
        "objective": ev.outputs.get("objective"),
        "config": plain(cfg),
    }
    write_json(out / "pipeline.json", doc)
    return PipelineResult(out, dict(runner.records), total, table, ev.outputs.get("objective"))


@cli_entry(rerun=RESUME)
@hydra.main(version_base=None, config_path="pkg://slam_ann_configs", config_name="pipeline")
@run_app
def main(cfg: DictConfig) -> float:
    """Console entry point ``slam-ann-pipeline`` (see the module docstring)."""
    from slam_ann_training.run import quiet_lightning

    quiet_lightning()
    app: PipelineConfig = to_object(cfg)
    res = run_pipeline(app)
    print(res.table)
    timing = ", ".join(
        f"{n} {r.wall_s:.1f} s{' (skipped)' if r.skipped else ''}" for n, r in res.stages.items()
    )
    print(f"pipeline: {res.total_s:.1f} s ({timing}); wrote {res.out}/report.md, report.json")
    return res.objective


if __name__ == "__main__":
    main()
