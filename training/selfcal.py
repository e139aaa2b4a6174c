"""``slam-ann-selfcal``: calibrate the range corrector from any recorded run, without a wall.

    slam-ann-selfcal input=<bag|clf> out=<dir> [iterations=2] [corrector=<start.onnx>]
        [wall=<calibration.csv|model.onnx>] [wall_data=<table.csv>] [sensor=lds01 sensor.unit=0]

Per iteration ``i`` (``<out>/iter_<i>/``): run the RBPF on the log, corrected by the previous
iteration's model (the first: by ``corrector=``, or raw); take the best particle's map and path;
cast every usable beam into the map to get its expected range and keep the pairs whose range is
well defined (``slam_ann.selfcal.pairs``: every rejection counted by name); write them as a
calibration table in the wall protocol's schema (``calibration.csv``: ``true_distance`` = the
expected range, ``reading`` = the raw reading, plus ``incidence``, ``frame``, ``beam``,
``scans_seen``); train the pipeline's LM corrector on it (one width, ``train.model.hidden``);
export it to ONNX with the export's metadata (``info.extra``: ``method: selfcal``, the
iteration). The last iteration's ``calibration.csv`` and ``model.onnx`` (+ sidecars) are copied to
``<out>``, with ``selfcal.png`` (the learned correction vs reading per iteration; the
wall-calibrated curve with ``wall=``; with ``sensor=`` the true curve of that simulated unit) and
``report.json`` (pairs kept and rejected by reason, training and SLAM figures, wall times and,
when known, the correction's error against the true bias, part by part, and the MSE on the wall
data against the wall-trained model's).

``wall=``: a wall-calibration table (a model is trained on it with the same LM and width, and
its MSE compared on ``wall_data``, default ``heldout.csv`` next to the table, else the table) or a
wall-trained model (``.onnx``/``.ckpt``; MSEs only with ``wall_data=``). ``sensor=``: the
simulated sensor the log was recorded with (profile, ``sensor.unit``,
``sensor.noise.bias_gain``), for the true bias curve; never used to calibrate.
"""

from __future__ import annotations

import dataclasses
import logging
import shutil
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import hydra
import numpy as np
from omegaconf import DictConfig

from slam_ann.cli.common import cli_entry, progress, register_schema, run_app, to_object
from slam_ann.errors import ConfigError, DataError, ModelFileError
from slam_ann.jsonio import plain
from slam_ann.selfcal.pairs import REASONS
from slam_ann_training.config import TrainConfig, register_schemas
from slam_ann_training.selfcal_analysis import curve_report, observability, wall_mse
from slam_ann_training.selfcal_config import (
    MODEL_SUFFIXES,
    TABLE_SUFFIXES,
    SelfcalConfig,
    band_cleaning,
)
from slam_ann_training.selfcal_report import summary_lines, write_figure

log = logging.getLogger("slam_ann_training.selfcal")

register_schemas()
register_schema("selfcal_schema", SelfcalConfig)


# ---------------------------------------------------------------------------------------------
# One iteration


def _rbpf_options(cfg: SelfcalConfig) -> SimpleNamespace:
    # build_rbpf reads slam, trials, seed, device and backend: one trial, its best particle.
    return SimpleNamespace(
        slam=cfg.slam, trials=1, seed=cfg.seed, device=cfg.device, backend=cfg.backend
    )


def pairs_table(pairs, profile: str, unit: int, distance_step: float, meta: dict):
    """The kept pairs as a ``CalibrationTable`` (``true_distance`` = expected range rounded to
    ``distance_step`` m, ``reading`` = raw reading) and its extra columns ``{name: (M,)}``."""
    from slam_ann.io.calibration import CalibrationTable

    d = pairs.expected
    if distance_step > 0:
        d = np.round(d / distance_step) * distance_step
    table = CalibrationTable(d, pairs.reading, pairs.beam_angle, profile, unit, meta)
    extra = {
        "used_reading": pairs.used,
        "incidence": pairs.incidence,
        "frame": pairs.frame,
        "beam": pairs.beam,
        "scans_seen": pairs.scans_seen,
    }
    return table, extra


def reading_span(readings: np.ndarray, q: float) -> tuple[float, float] | None:
    """The ``[q, 1 - q]`` quantiles (m) of ``readings (M,)``; None for ``q = 0`` (no limit)."""
    if q <= 0:
        return None
    lo, hi = np.quantile(readings, [q, 1.0 - q])
    return float(lo), float(hi)


def _train(train: TrainConfig, table_path: Path, run_dir: Path, threads, heldout="") -> dict:
    from slam_ann_training.run import run_training

    cfg = dataclasses.replace(
        train,
        data=dataclasses.replace(train.data, path=str(table_path), heldout_path=heldout),
        out=str(run_dir),
        skip_finished=False,
    )
    return run_training(cfg, run_dir, threads=threads)


def _export(cfg: SelfcalConfig, ckpt: Path, path: Path, extra: dict) -> dict:
    from slam_ann.sensor.corrector import load_corrector
    from slam_ann_export.onnx_export import export_corrector

    model = load_corrector(ckpt)
    # The metadata's key set is fixed (slam_ann.runtime.metadata): how the model was made goes
    # into the corrector info's "extra", which the file's "info" key carries as JSON.
    model.info = dataclasses.replace(model.info, extra={**model.info.extra, **extra})
    e = cfg.export
    res = export_corrector(
        model,
        path,
        checkpoint=ckpt,
        opset=e.opset,
        tolerance=e.tolerance,
        fold=e.fold,
        parity_readings=e.parity_readings,
        parity_margin=e.parity_margin,
        seed=cfg.seed,
    )
    return {"path": str(res.path), "parity_max_abs_diff_m": res.parity.max_abs_diff}


def _trajectory_error(result, log) -> dict | None:
    if log.gt_poses is None:
        return None
    from slam_ann.eval.trajectory_metrics import ate
    from slam_ann.trajectory import Trajectory

    a = ate(result.trajectories[0], Trajectory(log.stamps, log.gt_poses))
    return {"ate_rmse_m": a.rmse, "rot_rmse_deg": a.rot_rmse_deg, "matched": a.n_matched}


def _scale(cfg: SelfcalConfig, log, result) -> dict:
    """The SLAM path's scale against odometry (and against the truth when the log has it), the
    length reference chosen (``scale``: set, or by evidence with ``auto``) and why, and whether
    the expected ranges are divided by the path's scale (reference ``odometry``)."""
    from slam_ann.selfcal.scale import choose_scale, path_scale

    frames = np.array([r.frame for r in result.records], dtype=np.int64)
    poses = result.trajectories[0].poses
    est = path_scale(poses, log.odom[frames])
    if cfg.scale == "auto":
        choice = choose_scale(est, cfg.odometry_scale_std, cfg.scale_z)
        reference, why, z = choice.reference, choice.why, choice.z
    else:
        reference, why, z = cfg.scale, f"set: scale={cfg.scale}", None
    applied = reference == "odometry"
    out = {"setting": cfg.scale, "reference": reference, "why": why, "z": z, "applied": applied}
    out.update(est.to_dict())
    # A damped step: the path's scale also answers the wave's slope at the matched ranges, which
    # the pairs capture too, so dividing by the whole ratio overshoots (see scale_step).
    out["divisor"] = float(est.ratio**cfg.scale_step) if applied else 1.0
    if log.gt_poses is not None:
        out["slam_over_truth"] = path_scale(poses, log.gt_poses[frames]).ratio
    return out


def run_iteration(cfg: SelfcalConfig, raw, i: int, start: str | None, out: Path) -> dict:
    """Iteration ``i`` (1-based) into ``out/iter_<i>/``: SLAM on ``raw`` corrected by ``start``
    (a model path, or None), pairs, table, training, export. Returns its report entry."""
    from slam_ann.io.calibration import write_calibration_table
    from slam_ann.rbpf.build import build_rbpf
    from slam_ann.rbpf.output import save_trials
    from slam_ann.selfcal.pairs import pairs_from_result
    from slam_ann.sensor.apply import correct_log

    folder = out / f"iter_{i}"
    t: dict[str, float] = {}
    t0 = time.perf_counter()
    used = correct_log(raw, start) if start else raw
    rbpf = build_rbpf(_rbpf_options(cfg), used, f"selfcal iteration {i}")
    result = rbpf.run(used, progress=cfg.progress)
    del rbpf
    t["slam_s"] = time.perf_counter() - t0
    save_trials(result, folder / "slam", preview=cfg.previews)

    t0 = time.perf_counter()
    travel = cfg.submaps.travel_for(i)
    pairs = pairs_from_result(raw, used, result, cfg.slam, cfg.pairs, travel, cfg.submaps.min_scans)
    t["pairs_s"] = time.perf_counter() - t0
    if len(pairs) < cfg.min_pairs:
        why = ", ".join(f"{k} {v}" for k, v in pairs.counts.items() if v)
        raise DataError(
            f"{cfg.input}: iteration {i}: {len(pairs)} usable (reading, expected range) pairs of "
            f"{pairs.beams} beams, fewer than min_pairs={cfg.min_pairs} ({why}); a longer run "
            "with walls in range, or looser pairs.* limits, is needed"
        )
    scale = _scale(cfg, raw, result)
    if scale["applied"]:
        # In odometry's metres: the map cannot see its own scale (slam_ann.selfcal.scale).
        pairs = dataclasses.replace(pairs, expected=pairs.expected / scale["divisor"])
    unit = cfg.sensor.unit if cfg.sensor is not None else 0
    meta = {
        "method": "selfcal",
        "iteration": i,
        "input": str(cfg.input),
        "map_built_with": str(start) if start else "raw readings",
        "pairs": pairs.counts,
        "beams": pairs.beams,
        "scale": scale,
        "distance_step_m": cfg.distance_step,
        "laser": raw.laser.to_dict(),
    }
    table, extra = pairs_table(pairs, raw.laser.profile, unit, cfg.distance_step, meta)
    csv = write_calibration_table(table, folder / "calibration.csv", extra)

    t0 = time.perf_counter()
    span = reading_span(pairs.reading, cfg.band_quantile)
    train = band_cleaning(cfg, raw.laser, span)
    metrics = _train(train, csv, folder / "train", cfg.threads)
    t["train_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    extra_info = {
        "method": "selfcal",
        "iteration": i,
        "max_iterations": cfg.iterations,
        "input": str(cfg.input),
        "start_corrector": str(start) if start else None,
    }
    exported = _export(cfg, folder / "train" / "model.ckpt", folder / "model.onnx", extra_info)
    t["export_s"] = time.perf_counter() - t0
    # The first processed scan is mapped, not matched: its score is 0 by construction.
    scores = [float(r.match_score[0]) for r in result.records[1:]]
    return {
        "iteration": i,
        "map_built_with": meta["map_built_with"],
        "mean_match_score": float(np.mean(scores)) if scores else 0.0,
        "model": exported["path"],
        "table": str(csv),
        "pairs": {"beams": pairs.beams, **pairs.counts},
        "submap_travel_m": travel if travel > 0 else None,
        "band_m": [train.data.cleaning.range_min, train.data.cleaning.range_max],
        "scale": scale,
        "pair_readings": pairs.reading,  # dropped from the JSON; the figure's density
        "slam": {
            "processed": result.processed,
            "readings": result.readings,
            "trajectory": _trajectory_error(result, raw),
        },
        "train": {
            "hidden": metrics["hidden"],
            "epochs": metrics["epochs"],
            "stop_reason": metrics["stop_reason"],
            "test_raw_mse": metrics["test"]["raw_mse"],
            "test_corrected_mse": metrics["test"]["corrected_mse"],
            "cleaning": metrics["cleaning"],
        },
        "parity_max_abs_diff_m": exported["parity_max_abs_diff_m"],
        "wall_times_s": t,
    }


def _judge(cfg: SelfcalConfig, it: dict, previous_model: str | None, previous: dict | None):
    """``slam_ann.selfcal.convergence.judge`` for iteration ``it``: its correction against the
    previous model's (none: the raw readings) over its band, and its SLAM run's mean match score
    against the previous iteration's."""
    from slam_ann.selfcal.convergence import curve_change, judge
    from slam_ann.selfcal.curves import corrected_readings

    lo, hi = it["band_m"]
    r = np.arange(lo, hi + cfg.curve.step / 2, cfg.curve.step)
    before = corrected_readings(previous_model, r) - r if previous_model else np.zeros_like(r)
    change = curve_change(before, corrected_readings(it["model"], r) - r)
    prev_score = previous["mean_match_score"] if previous else None
    return judge(
        cfg.stop, it["iteration"], cfg.iterations, change, it["mean_match_score"], prev_score
    )


# ---------------------------------------------------------------------------------------------
# The wall-calibrated reference


def wall_reference(cfg: SelfcalConfig, laser, out: Path) -> dict | None:
    """The wall-calibrated model (trained here from a wall table, or given) and the table its
    MSE is measured on; None without ``wall=``."""
    if cfg.wall is None:
        return None
    wall = Path(cfg.wall)
    if not wall.is_file():
        raise ConfigError(f"wall: {wall}: file not found")
    entry: dict[str, Any] = {"source": str(wall)}
    if wall.suffix.lower() in TABLE_SUFFIXES:
        t0 = time.perf_counter()
        metrics = _train(band_cleaning(cfg, laser), wall, out / "wall", cfg.threads, None)
        entry["model"] = str(out / "wall" / "model.ckpt")
        entry["train_s"] = time.perf_counter() - t0
        entry["test_corrected_mse"] = metrics["test"]["corrected_mse"]
        held = wall.with_name("heldout" + wall.suffix)
        data = cfg.wall_data or (str(held) if held.is_file() else str(wall))
    else:
        if wall.suffix.lower() not in MODEL_SUFFIXES:  # pragma: no cover - the schema checks
            raise ModelFileError(f"wall: {wall}: not a model file")
        entry["model"] = str(wall)
        data = cfg.wall_data
    entry["data"] = data
    return entry


def _copy_atomic(src: Path, dst: Path) -> Path:
    from slam_ann.io.atomic import atomic_path

    with atomic_path(dst, suffix=dst.suffix) as tmp:
        shutil.copyfile(src, tmp)
    return dst


# ---------------------------------------------------------------------------------------------
# The app


def run_selfcal(cfg: SelfcalConfig, out_dir: str | Path | None = None) -> dict:
    """Every iteration, the comparisons, the figure and ``report.json`` into ``out_dir``
    (default ``cfg.out``); returns the report (see the module doc)."""
    import torch

    from slam_ann.io.open import open_log
    from slam_ann.jsonio import write_json
    from slam_ann.sensor.apply import correct_ranges

    t_start = time.perf_counter()
    out = Path(out_dir if out_dir is not None else cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    if cfg.threads is not None:
        torch.set_num_threads(cfg.threads)
    raw = open_log(cfg.input, cfg.input_opts)
    if cfg.corrector is not None:
        # A bad start model fails here, in one line, before any SLAM runs.
        correct_ranges(raw.ranges[:1], raw.angles, cfg.corrector)
    wall = wall_reference(cfg, raw.laser, out)

    iterations: list[dict] = []
    models: list[str] = []
    start = cfg.corrector
    bar = progress(
        range(1, cfg.iterations + 1),
        desc="selfcal",
        unit="iteration",
        disable=None if cfg.progress else True,
    )
    verdict = None
    for i in bar:
        it = run_iteration(cfg, raw, i, start, out)
        verdict = _judge(cfg, it, start, iterations[-1] if iterations else None)
        it["convergence"] = verdict.to_dict()
        iterations.append(it)
        models.append(it["model"])
        start = it["model"]
        log.info(
            "iteration %d: %d pairs kept of %d beams; test MSE %.3e (raw %.3e) m^2; mean match "
            "score %.2f; correction moved %.2f mm RMS; %s",
            i,
            it["pairs"]["kept"],
            it["pairs"]["beams"],
            it["train"]["test_corrected_mse"],
            it["train"]["test_raw_mse"],
            it["mean_match_score"],
            1000 * verdict.curve_change_rms_m,
            verdict.reason,
        )
        if verdict.stop:
            break
    n_done = iterations[-1]["iteration"]
    last = out / f"iter_{n_done}"
    for name in ("calibration.csv", "calibration.json", "model.onnx", "model.json"):
        _copy_atomic(last / name, out / name)

    named = {f"iteration_{it['iteration']}": m for it, m in zip(iterations, models, strict=True)}
    if wall is not None:
        named_all = {**named, "wall": wall["model"]}
    else:
        named_all = dict(named)
    # Where the last model corrects: its band (the readings the pairs covered).
    supported = tuple(iterations[-1]["band_m"])
    curves, tc = curve_report(cfg, named_all, supported)
    if wall is not None and wall.get("data"):
        spans = {"span": (cfg.curve.d_min, cfg.curve.d_max), "supported": supported}
        wall["mse"] = wall_mse(cfg, wall["data"], named_all, raw.laser, spans, n_done)
    figure = write_figure(cfg, iterations, models, wall["model"] if wall else None, tc, out)
    for it in iterations:
        it.pop("pair_readings")
    report = {
        "method": "selfcal",
        "input": str(cfg.input),
        "iterations": iterations,
        "reasons": list(REASONS),
        "curves": curves,
        "observability": observability(curves, f"iteration_{n_done}"),
        "stopped": {"after": n_done, "of": cfg.iterations, "reason": verdict.reason},
        "wall": wall,
        "outputs": {
            "calibration": str(out / "calibration.csv"),
            "model": str(out / "model.onnx"),
            "figure": str(figure),
        },
        "wall_time_s": time.perf_counter() - t_start,
        "config": plain(cfg),
    }
    write_json(out / "report.json", report)
    return report


@cli_entry
@hydra.main(version_base=None, config_path="pkg://slam_ann_configs", config_name="selfcal")
@run_app
def main(cfg: DictConfig) -> None:
    """Console entry point ``slam-ann-selfcal`` (see the module docstring)."""
    from slam_ann_training.run import quiet_lightning

    quiet_lightning()
    app: SelfcalConfig = to_object(cfg)
    report = run_selfcal(app)
    for line in summary_lines(report):
        print(line)


if __name__ == "__main__":
    main()
