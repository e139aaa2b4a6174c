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
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import hydra
import numpy as np
from omegaconf import DictConfig

from slam_ann.cli.common import cli_entry, progress, register_schema, run_app, to_object
from slam_ann.errors import ConfigError, DataError, ModelFileError
from slam_ann.io.config import InputConfig
from slam_ann.jsonio import plain
from slam_ann.rbpf.config import GMappingConfig
from slam_ann.selfcal.pairs import REASONS, PairConfig
from slam_ann.sensor.spec import SensorConfig
from slam_ann.typed_config import require_choice
from slam_ann_export.config import ExportOptions
from slam_ann_training.config import TrainConfig, register_schemas

log = logging.getLogger("slam_ann_training.selfcal")

TABLE_SUFFIXES = (".csv", ".parquet")
MODEL_SUFFIXES = (".onnx", ".ckpt", ".pt")
#: The extra columns of a self-calibration table (numeric; the reader skips them).
EXTRA_COLUMNS = ("used_reading", "incidence", "frame", "beam", "scans_seen")
SCALES = ("odometry", "map")


@dataclass(frozen=True)
class CurveOptions:
    """Where the learned correction is compared with the true bias (m): true distances
    ``d_min..d_max`` every ``step``; ``pivot`` of the offset + slope split (the sensor model's
    ``bias_pivot``); ``target_rmse`` the acceptance bound; ``tolerance`` the RMS error below which
    one part (offset, slope, wave) counts as recovered."""

    d_min: float = 0.2
    d_max: float = 3.3
    step: float = 0.01
    pivot: float = 1.5
    target_rmse: float = 0.01
    tolerance: float = 0.005

    def __post_init__(self) -> None:
        if not 0 < self.d_min < self.d_max or not 0 < self.step < self.d_max - self.d_min:
            raise ConfigError(
                f"curve: need 0 < d_min < d_max and 0 < step < d_max - d_min, got d_min="
                f"{self.d_min}, d_max={self.d_max}, step={self.step}"
            )
        if not (self.target_rmse > 0 and self.tolerance > 0):
            raise ConfigError(
                f"curve: target_rmse and tolerance must be > 0, got {self.target_rmse}, "
                f"{self.tolerance}"
            )


@dataclass(frozen=True)
class SelfcalConfig:
    """``slam-ann-selfcal``'s configuration (``configs/selfcal.yaml``; see the module doc).

    ``input``: the log; ``iterations``: SLAM -> pairs -> train rounds; ``corrector``: the model
    the first SLAM run uses (null: raw readings); ``wall`` / ``wall_data``: the wall-calibrated
    comparison; ``sensor``: the simulated sensor for the true curve (null: unknown).
    ``slam``, ``input_opts``: as ``slam-ann-slam``; ``pairs``: which pairs count
    (``slam_ann.selfcal.pairs.PairConfig``); ``train``: one ``slam-ann-train`` run per
    iteration (``data.path`` is set per iteration); ``distance_step`` (m): the expected range is
    written rounded to it, so training's per-distance statistics and outlier screen have groups
    to work on (1 mm: an RMS rounding error of 0.3 mm against ~1 cm of noise);
    ``band_quantile``: the corrector's valid band is the ``[q, 1 - q]`` quantiles of the kept
    pairs' readings, so readings outside the distances the run saw walls at pass unchanged
    rather than through the net's extrapolation (0: the laser's band); ``scale``: the length
    reference of the expected ranges, ``odometry`` (divided by the SLAM path's length over the
    odometry's, ``slam_ann.selfcal.scale``, raised to ``scale_step``) or ``map`` (the map's own
    scale, the default: stable, but blind to the bias's slope); ``scale_step`` in (0, 1]: how much
    of the measured scale one iteration removes (the fixed point, a path as long as the
    odometry's, is the same for every step). Measured on corridor_loop, lds01 unit 0 (README):
    at bias_gain 4 ``odometry`` recovers most of the slope (RMSE 8.5 vs 26 mm where the run saw
    walls); at bias_gain 1 the ratio swings between runs (0.992, 1.0075, 0.989, 1.007 with step
    1; damping to 0.5 does not settle it) and the result is worse than ``map``'s;
    ``min_pairs``:
    fewer kept pairs is an error. ``seed`` seeds SLAM (and the training split via
    ``train.seed``); ``device``/``backend``/``threads``: SLAM's (training runs on
    ``train.device``); ``previews``: ``map.png`` per iteration; ``progress``: bars.
    """

    input: str = "???"
    out: str = "outputs/selfcal/${now:%Y-%m-%d_%H-%M-%S}"
    iterations: int = 2
    corrector: str | None = None
    wall: str | None = None
    wall_data: str | None = None
    sensor: SensorConfig | None = None
    slam: GMappingConfig = field(default_factory=GMappingConfig)
    input_opts: InputConfig = field(default_factory=InputConfig)
    pairs: PairConfig = field(default_factory=PairConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    export: ExportOptions = field(default_factory=ExportOptions)
    curve: CurveOptions = field(default_factory=CurveOptions)
    distance_step: float = 0.001
    band_quantile: float = 0.001
    scale: str = "map"
    scale_step: float = 1.0
    min_pairs: int = 200
    seed: int = 0
    device: str = "auto"
    backend: str = "auto"
    threads: int | None = None
    previews: bool = True
    progress: bool = True

    def __post_init__(self) -> None:
        if self.iterations < 1:
            raise ConfigError(f"iterations must be >= 1, got {self.iterations}")
        require_choice("scale", self.scale, SCALES)
        if not 0 < self.scale_step <= 1:
            raise ConfigError(f"scale_step must be in (0, 1], got {self.scale_step}")
        if not 0 <= self.band_quantile < 0.5:
            raise ConfigError(f"band_quantile must be in [0, 0.5), got {self.band_quantile}")
        if not self.distance_step >= 0:
            raise ConfigError(f"distance_step must be >= 0 m, got {self.distance_step}")
        if self.min_pairs < 1:
            raise ConfigError(f"min_pairs must be >= 1, got {self.min_pairs}")
        if self.threads is not None and self.threads < 1:
            raise ConfigError(f"threads must be >= 1 or null, got {self.threads}")
        for key, suffixes in (("corrector", MODEL_SUFFIXES), ("wall_data", TABLE_SUFFIXES)):
            value = getattr(self, key)
            if value is not None and Path(value).suffix.lower() not in suffixes:
                raise ConfigError(f"{key}: expected a {'/'.join(suffixes)} file, got {value!r}")
        if self.wall is not None and Path(self.wall).suffix.lower() not in (
            *TABLE_SUFFIXES,
            *MODEL_SUFFIXES,
        ):
            raise ConfigError(
                f"wall: expected a wall-calibration table ({'/'.join(TABLE_SUFFIXES)}) or a "
                f"wall-trained model ({'/'.join(MODEL_SUFFIXES)}), got {self.wall!r}"
            )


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


def _band_cleaning(cfg: SelfcalConfig, laser, span: tuple[float, float] | None = None):
    """``cfg.train`` with the valid band set: the config's, else the laser's, narrowed to
    ``span`` (m) when given. The band becomes the corrector's (readings outside it pass
    unchanged), and a self-calibration table has no simulated sensor block to take it from."""
    c = cfg.train.data.cleaning
    lo = c.range_min if c.range_min is not None else float(laser.range_min)
    hi = c.range_max if c.range_max is not None else float(laser.range_max)
    if span is not None:
        lo, hi = max(lo, span[0]), min(hi, span[1])
    c = dataclasses.replace(c, range_min=lo, range_max=hi)
    return dataclasses.replace(cfg.train, data=dataclasses.replace(cfg.train.data, cleaning=c))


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
    """The SLAM path's scale against odometry (and against the truth when the log has it), and
    whether the expected ranges are divided by it (``scale=odometry``)."""
    from slam_ann.selfcal.scale import path_scale

    frames = np.array([r.frame for r in result.records], dtype=np.int64)
    poses = result.trajectories[0].poses
    est = path_scale(poses, log.odom[frames])
    applied = cfg.scale == "odometry"
    out = {"reference": cfg.scale, "applied": applied, **est.to_dict()}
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
    pairs = pairs_from_result(raw, used, result, cfg.slam, cfg.pairs)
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
    train = _band_cleaning(cfg, raw.laser, span)
    metrics = _train(train, csv, folder / "train", cfg.threads)
    t["train_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    extra_info = {
        "method": "selfcal",
        "iteration": i,
        "iterations": cfg.iterations,
        "input": str(cfg.input),
        "start_corrector": str(start) if start else None,
    }
    exported = _export(cfg, folder / "train" / "model.ckpt", folder / "model.onnx", extra_info)
    t["export_s"] = time.perf_counter() - t0
    return {
        "iteration": i,
        "map_built_with": meta["map_built_with"],
        "model": exported["path"],
        "table": str(csv),
        "pairs": {"beams": pairs.beams, **pairs.counts},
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


# ---------------------------------------------------------------------------------------------
# Comparisons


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
        metrics = _train(_band_cleaning(cfg, laser), wall, out / "wall", cfg.threads, None)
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


def wall_mse(
    cfg: SelfcalConfig,
    data: str,
    models: dict[str, str],
    laser,
    spans: dict[str, tuple[float, float]],
) -> dict:
    """MSE (m^2) of the raw readings and of each model in ``models`` (name -> path) on the wall
    table ``data``, screened as training screens (dropouts, band, per-distance 5-MAD), over the
    rows whose true distance lies in each of ``spans`` (name -> (lo, hi) m). Per span: ``rows``,
    ``raw_mse``, ``<model>_mse`` and ``ratio_selfcal_to_wall`` (the last iteration's over the
    wall model's, when both are in ``models``)."""
    from slam_ann.io.calibration import read_calibration_table
    from slam_ann.selfcal.curves import corrected_readings
    from slam_ann_training.data import clean_mask

    table = read_calibration_table(data)
    cleaning = _band_cleaning(cfg, laser).data.cleaning
    keep, _ = clean_mask(table, cleaning, (cleaning.range_min, cleaning.range_max))
    r, d = table.reading[keep], table.true_distance[keep]
    corrected = {name: corrected_readings(path, r) for name, path in models.items()}
    last = f"iteration_{cfg.iterations}"
    out: dict[str, Any] = {"table": data}
    for span_name, (lo, hi) in spans.items():
        s = (d >= lo - 1e-9) & (d <= hi + 1e-9)
        entry: dict[str, Any] = {"span_m": [lo, hi], "rows": int(s.sum())}
        if not s.any():
            out[span_name] = entry
            continue
        entry["raw_mse"] = float(np.mean((r[s] - d[s]) ** 2))
        for name, c in corrected.items():
            entry[f"{name}_mse"] = float(np.mean((c[s] - d[s]) ** 2))
        if "wall" in corrected and last in corrected:
            entry["ratio_selfcal_to_wall"] = entry[f"{last}_mse"] / entry["wall_mse"]
            entry["within_1_3x"] = bool(entry["ratio_selfcal_to_wall"] <= 1.3)
        out[span_name] = entry
    return out


def curve_report(cfg: SelfcalConfig, models: dict[str, str], supported: tuple[float, float]):
    """Per model (name -> path) the learned bias against the true one over the curve's
    distances, part by part (``slam_ann.selfcal.components.compare_curves``), also restricted to
    the ``supported`` span of expected ranges the pairs covered; without ``sensor`` the learned
    curve's own parts. Returns ``(report, true_curve or None)``."""
    from slam_ann.selfcal.components import compare_curves, decompose
    from slam_ann.selfcal.curves import learned_bias, true_curve

    c = cfg.curve
    d = np.arange(c.d_min, c.d_max + c.step / 2, c.step)
    report: dict[str, Any] = {"span_m": [c.d_min, c.d_max], "supported_span_m": list(supported)}
    if cfg.sensor is None:
        report["true_bias"] = None
        for name, path in models.items():
            report[name] = {"learned": decompose(d, learned_bias(path, d), c.pivot)[0].to_dict()}
        return report, None
    from slam_ann.sensor.lds01 import RangeErrorModel

    em = RangeErrorModel(cfg.sensor)
    tc = true_curve(em, d)
    inside = (d >= supported[0]) & (d <= supported[1])
    for name, path in models.items():
        lb = learned_bias(path, tc.reading)
        entry = compare_curves(d, lb, tc.bias, c.pivot, c.tolerance)
        entry["within_target"] = bool(entry["rmse_m"] <= c.target_rmse)
        if inside.sum() >= 3:
            entry["supported"] = compare_curves(
                d[inside], lb[inside], tc.bias[inside], c.pivot, c.tolerance
            )
        report[name] = entry
    report["true_bias"] = {
        "profile": cfg.sensor.name,
        "unit": cfg.sensor.unit,
        "bias_gain": em.bias_gain,
    }
    return report, tc


def observability(curves: dict, last: str) -> dict | None:
    """What the last iteration recovered of the true bias, in words and numbers."""
    entry = curves.get(last)
    if not entry or "components" not in entry:
        return None
    # Judged where the run observed walls (the corrector's band); outside it nothing is learned.
    judged = entry.get("supported") or entry
    parts = judged["components"]
    return {
        "judged_over_m": curves["supported_span_m"] if "supported" in entry else curves["span_m"],
        "recovered": [k for k, v in parts.items() if v["recovered"]],
        "not_recovered": [k for k, v in parts.items() if not v["recovered"]],
        "rmse_m": judged["rmse_m"],
        "rmse_up_to_offset_m": judged["rmse_up_to_offset_m"],
        "rmse_up_to_line_m": judged["rmse_up_to_line_m"],
        "full_span_rmse_m": entry["rmse_m"],
        "note": (
            "a constant offset moves every wall of the map by the same amount, so SLAM cannot "
            "see it; a range scale factor scales the map and only odometry contradicts it; the "
            "wave bends walls seen from different distances, which the map exposes; outside "
            "the distances the run saw walls at, nothing is observable"
        ),
    }


def _figure(cfg, iterations, models, wall_model, tc, out: Path) -> Path:
    from slam_ann.selfcal.curves import corrected_readings
    from slam_ann.selfcal.figure import Curve, plot_corrections

    c = cfg.curve
    lo = max(0.05, c.d_min - 0.1)
    r = np.arange(lo, c.d_max + 0.15, c.step)
    learned = [
        Curve(f"self-calibrated, iteration {it['iteration']}", r, corrected_readings(p, r) - r)
        for it, p in zip(iterations, models, strict=True)
    ]
    wall = None
    if wall_model is not None:
        wall = Curve("wall-calibrated", r, corrected_readings(wall_model, r) - r)
    true = None
    if tc is not None:
        g = cfg.sensor.noise.bias_gain
        true = Curve(f"true (unit {cfg.sensor.unit}, bias_gain {g:g})", tc.reading, -tc.bias)
    readings = iterations[-1]["pair_readings"]
    edges = np.arange(lo, c.d_max + 0.2, 0.05)
    counts, _ = np.histogram(readings, edges)
    return plot_corrections(
        learned, out / "selfcal.png", wall, true, (c.d_min, c.d_max), (edges, counts)
    )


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
    for i in bar:
        it = run_iteration(cfg, raw, i, start, out)
        iterations.append(it)
        models.append(it["model"])
        start = it["model"]
        log.info(
            "iteration %d: %d pairs kept of %d beams; test MSE %.3e (raw %.3e) m^2",
            i,
            it["pairs"]["kept"],
            it["pairs"]["beams"],
            it["train"]["test_corrected_mse"],
            it["train"]["test_raw_mse"],
        )
    last = out / f"iter_{cfg.iterations}"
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
        wall["mse"] = wall_mse(cfg, wall["data"], named_all, raw.laser, spans)
    figure = _figure(cfg, iterations, models, wall["model"] if wall else None, tc, out)
    for it in iterations:
        it.pop("pair_readings")
    report = {
        "method": "selfcal",
        "input": str(cfg.input),
        "iterations": iterations,
        "reasons": list(REASONS),
        "curves": curves,
        "observability": observability(curves, f"iteration_{cfg.iterations}"),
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


def summary_lines(report: dict) -> list[str]:
    """What the app prints at the end: pairs and error per iteration, the wall comparison."""
    lines = []
    curves = report["curves"]
    for it in report["iterations"]:
        name = f"iteration_{it['iteration']}"
        p = it["pairs"]
        line = f"{name}: {p['kept']} of {p['beams']} beams kept"
        entry = curves.get(name) or {}
        if "rmse_m" in entry:
            line += (
                f"; RMSE vs true bias {1000 * entry['rmse_m']:.1f} mm over "
                f"{curves['span_m'][0]:g}-{curves['span_m'][1]:g} m "
                f"({1000 * entry['rmse_up_to_offset_m']:.1f} mm up to an offset)"
            )
        lines.append(line)
    for it in report["iterations"]:
        entry = (curves.get(f"iteration_{it['iteration']}") or {}).get("supported")
        if entry:
            lo, hi = curves["supported_span_m"]
            lines.append(
                f"iteration_{it['iteration']} within the pairs' span {lo:.2f}-{hi:.2f} m: RMSE "
                f"{1000 * entry['rmse_m']:.1f} mm ({1000 * entry['rmse_up_to_offset_m']:.1f} mm "
                "up to an offset)"
            )
    obs = report.get("observability")
    if obs:
        lines.append(
            f"recovered: {', '.join(obs['recovered']) or 'none'}; not recovered: "
            f"{', '.join(obs['not_recovered']) or 'none'}"
        )
    wall = report.get("wall") or {}
    last = f"iteration_{len(report['iterations'])}_mse"
    for span_name, m in (wall.get("mse") or {}).items():
        if not isinstance(m, dict) or "ratio_selfcal_to_wall" not in m:
            continue
        lo, hi = m["span_m"]
        lines.append(
            f"wall data MSE over {lo:.2f}-{hi:.2f} m ({span_name}): raw {m['raw_mse']:.3e}, "
            f"wall-trained {m['wall_mse']:.3e}, self-calibrated {m[last]:.3e} m^2 "
            f"(ratio {m['ratio_selfcal_to_wall']:.2f})"
        )
    lines.append(
        f"wrote {report['outputs']['calibration']}, {report['outputs']['model']}, "
        f"{report['outputs']['figure']}, report.json in {report['wall_time_s']:.1f} s"
    )
    return lines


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
