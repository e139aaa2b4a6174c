"""Calibration tables -> clean, validated, split arrays for the corrector (Lightning-free).

Order of work, all before a ``Trainer`` starts: read the table (missing columns, non-finite rows
raise there), screen it (``CleaningConfig``: dropouts, the valid band, censored distances,
per-distance MAD outliers), validate what is left (at least two distinct distances and at least
as many readings as the net has parameters), split it as MATLAB's ``dividerand`` (seeded random
permutation, 70/15/15 by default). ``training.datamodule`` hands the splits to Lightning.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch

from slam_ann.errors import DataError, LogFormatError
from slam_ann.io.calibration import (
    CalibrationTable,
    read_calibration_table,
    read_csv_column,
    read_csv_header,
)
from slam_ann.sensor.spec import NoiseConfig, SensorConfig
from slam_ann_training.config import CleaningConfig, DataConfig, ModelConfig

log = logging.getLogger("slam_ann_training")

#: Distances closer than this (m) count as the same calibration stand (the table's rounding).
DISTANCE_DECIMALS = 6
#: Consistency constant of the MAD for Gaussian noise: 1.4826 * MAD estimates the std.
MAD_TO_STD = 1.4826


@dataclass(frozen=True, eq=False)
class Split:
    """``M`` rows: ``x (M, F)`` float64 features (reading in m first), ``d (M,)`` true distance."""

    x: np.ndarray
    d: np.ndarray

    def __len__(self) -> int:
        return int(self.d.shape[0])

    @property
    def reading(self) -> np.ndarray:
        """``(M,)`` raw readings (m)."""
        return self.x[:, 0]

    def tensors(self, device: torch.device | str = "cpu") -> tuple[torch.Tensor, torch.Tensor]:
        """``(x (M, F), d (M,))`` float64 tensors."""
        return (
            torch.as_tensor(self.x, dtype=torch.float64, device=device),
            torch.as_tensor(self.d, dtype=torch.float64, device=device),
        )


@dataclass(eq=False)
class PreparedData:
    """Everything training needs from the tables, and what was done to them."""

    train: Split
    val: Split
    test: Split
    heldout: Split | None
    features: tuple[str, ...]
    profile: str
    unit: int
    band: tuple[float, float]
    sensor: SensorConfig | None
    cleaning: dict[str, Any]
    heldout_cleaning: dict[str, Any] | None
    source: str
    heldout_source: str | None
    notes: list[str] = field(default_factory=list)


def feature_matrix(table: CalibrationTable, features: tuple[str, ...]) -> np.ndarray:
    """``(M, F)`` float64 inputs of ``table`` in ``features`` order.

    Raises ``LogFormatError`` when a file-backed table lacks a feature's column (the reader fills
    a missing ``beam_angle`` with zeros, which would silently train on a constant).
    """
    path = Path(table.source)
    header = read_csv_header(path)
    cols = []
    for name in features:
        if name == "reading":
            cols.append(table.reading)
            continue
        if header is not None and name not in header:
            raise LogFormatError(
                f"{path}: model.features needs column {name!r}, which the table lacks; "
                f"found {header}"
            )
        if name == "beam_angle":
            cols.append(table.beam_angle)
        elif header is None:
            raise LogFormatError(
                f"{table.source}: feature {name!r} needs a CSV table with an {name!r} column"
            )
        else:
            cols.append(read_csv_column(path, name))
    x = np.stack(cols, axis=1)
    if x.shape[0] != len(table):
        raise DataError(
            f"{table.source}: feature columns have {x.shape[0]} rows, expected {len(table)}"
        )
    return x


def sensor_from_meta(meta: dict[str, Any]) -> SensorConfig | None:
    """The ``SensorConfig`` a table's sidecar records under ``sensor`` (None if absent/unusable)."""
    s = meta.get("sensor") if isinstance(meta, dict) else None
    if not isinstance(s, dict):
        return None

    def pick(cls, d):
        names = {f.name for f in fields(cls)}
        return {k: tuple(v) if isinstance(v, list) else v for k, v in d.items() if k in names}

    try:
        noise = NoiseConfig(**pick(NoiseConfig, s.get("noise") or {}))
        kw = pick(SensorConfig, s)
        kw.pop("noise", None)
        return SensorConfig(**kw, noise=noise)
    except (TypeError, ValueError) as err:
        log.warning("sidecar sensor config unusable (%s): no noise floor", err)
        return None


def resolve_band(cleaning: CleaningConfig, sensor: SensorConfig | None) -> tuple[float, float]:
    """The valid reading band (m): config bounds, else the sidecar sensor's, else open."""
    lo = cleaning.range_min
    hi = cleaning.range_max
    if lo is None:
        lo = sensor.range_min if sensor is not None else 0.0
    if hi is None:
        hi = sensor.range_max if sensor is not None else float("inf")
    return float(lo), float(hi)


def _groups(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    key = np.round(d, DISTANCE_DECIMALS)
    values, inverse = np.unique(key, return_inverse=True)
    return values, inverse


def clean_mask(
    table: CalibrationTable, cleaning: CleaningConfig, band: tuple[float, float]
) -> tuple[np.ndarray, dict[str, Any]]:
    """Rows to keep ``(M,)`` bool and a report of what was dropped and why (counts, distances)."""
    r, d = table.reading, table.true_distance
    M = len(table)
    values, inv = _groups(d)
    keep = np.ones(M, dtype=bool)
    invalid = np.zeros(M, dtype=bool)
    out_of_band = np.zeros(M, dtype=bool)
    censored: list[float] = []
    if cleaning.drop_invalid:
        invalid = r == 0.0
        out_of_band = ~invalid & ((r < band[0]) | (r > band[1]))
        keep &= ~(invalid | out_of_band)
        valid_share = np.bincount(inv, weights=keep, minlength=len(values)) / np.bincount(
            inv, minlength=len(values)
        )
        bad = valid_share < cleaning.min_valid_fraction
        censored = [float(v) for v in values[bad]]
        censored_rows = keep & bad[inv]
        keep &= ~bad[inv]
    else:
        censored_rows = np.zeros(M, dtype=bool)
    outliers = np.zeros(M, dtype=bool)
    if cleaning.outlier_k > 0:
        order = np.argsort(inv, kind="stable")
        bounds = np.searchsorted(inv[order], np.arange(len(values) + 1))
        for g in range(len(values)):
            rows = order[bounds[g] : bounds[g + 1]]
            rows = rows[keep[rows]]
            if rows.size < 3:
                continue
            med = np.median(r[rows])
            mad = np.median(np.abs(r[rows] - med))
            outliers[rows] = np.abs(r[rows] - med) > cleaning.outlier_k * MAD_TO_STD * mad
        keep &= ~outliers
    report = {
        "rows": int(M),
        "kept": int(keep.sum()),
        "invalid_zero": int(invalid.sum()),
        "out_of_band": int(out_of_band.sum()),
        "censored_rows": int(censored_rows.sum()),
        "censored_distances": censored,
        "outliers": int(outliers.sum()),
        "band": [band[0], band[1]],
        "outlier_k": cleaning.outlier_k,
        "min_valid_fraction": cleaning.min_valid_fraction,
    }
    return keep, report


def split_rows(
    m: int, ratios: tuple[float, float, float], seed: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """MATLAB ``dividerand``: a seeded random permutation of ``m`` rows cut into train/val/test.

    Returns three index arrays ``(M_train,), (M_val,), (M_test,)``; same seed, same split.
    """
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5D11]))
    perm = rng.permutation(m)
    n_train = int(round(ratios[0] * m))
    n_val = int(round(ratios[1] * m))
    return perm[:n_train], perm[n_train : n_train + n_val], perm[n_train + n_val :]


def _validate(
    table: CalibrationTable, x: np.ndarray, keep: np.ndarray, n_params: int, report: dict[str, Any]
) -> None:
    src = table.source
    if not np.isfinite(x).all() or not np.isfinite(table.true_distance).all():
        bad = int(np.argmax(~(np.isfinite(x).all(1) & np.isfinite(table.true_distance))))
        raise DataError(f"{src}: row {bad + 2} holds a non-finite value; drop or fix it")
    kept = int(keep.sum())
    if kept == 0:
        raise DataError(
            f"{src}: no readings left after cleaning ({report['rows']} rows: "
            f"{report['invalid_zero']} zero, {report['out_of_band']} outside band "
            f"{report['band']}, {report['censored_rows']} at censored distances, "
            f"{report['outliers']} outliers)"
        )
    distinct = np.unique(np.round(table.true_distance[keep], DISTANCE_DECIMALS))
    if distinct.size < 2:
        raise DataError(
            f"{src}: column 'true_distance' has a single distinct value ({distinct[0]:g} m) "
            "among the clean readings; a corrector needs readings at 2 or more distances"
        )
    if kept < n_params:
        raise DataError(
            f"{src}: {kept} clean readings (of {report['rows']}) are fewer than the net's "
            f"{n_params} parameters; record more readings or lower model.hidden"
        )


def prepare_data(
    cfg: DataConfig,
    model: ModelConfig,
    seed: int,
    table: CalibrationTable | None = None,
    heldout: CalibrationTable | None = None,
) -> PreparedData:
    """Read (unless ``table`` is given), clean, validate and split; see the module docstring.

    ``heldout`` overrides ``cfg.heldout_path``. Raises ``LogFormatError`` / ``DataError`` naming
    the file, column and value before any training starts.
    """
    notes: list[str] = []
    if table is None:
        table = read_calibration_table(cfg.path)
    heldout_source = None
    if heldout is None:
        hpath = cfg.heldout_path
        if hpath is None and Path(cfg.path).name != "???":
            cand = Path(cfg.path).with_name("heldout.csv")
            hpath = (
                str(cand) if cand.is_file() and cand.resolve() != Path(cfg.path).resolve() else ""
            )
        if hpath:
            heldout = read_calibration_table(hpath)
        else:
            notes.append("no held-out table (data.heldout_path): held-out metrics skipped")
    if heldout is not None:
        heldout_source = heldout.source
    sensor = sensor_from_meta(table.meta)
    band = resolve_band(cfg.cleaning, sensor)
    x = feature_matrix(table, model.features)
    keep, report = clean_mask(table, cfg.cleaning, band)
    _validate(table, x, keep, model.num_parameters, report)
    x, d = x[keep], table.true_distance[keep]
    tr, va, te = split_rows(d.shape[0], (cfg.train_ratio, cfg.val_ratio, cfg.test_ratio), seed)
    if tr.size < model.num_parameters:
        raise DataError(
            f"{table.source}: the train split has {tr.size} readings (of {d.shape[0]} clean), "
            f"fewer than the net's {model.num_parameters} parameters; record more readings, "
            "raise data.train_ratio or lower model.hidden"
        )
    if te.size == 0:
        raise DataError(f"{table.source}: the test split is empty ({d.shape[0]} clean readings)")
    held_split, held_report = None, None
    if heldout is not None:
        hx = feature_matrix(heldout, model.features)
        hkeep, held_report = clean_mask(heldout, cfg.cleaning, band)
        if cfg.heldout_within_span:
            lo, hi = d.min(), d.max()
            hd = heldout.true_distance
            outside = hkeep & ((hd <= lo) | (hd >= hi))
            held_report["outside_span"] = int(outside.sum())
            hkeep &= ~outside
        if hkeep.sum() == 0:
            notes.append(f"{heldout.source}: no usable held-out readings; held-out metrics skipped")
            held_report["kept"] = 0
        else:
            held_report["kept"] = int(hkeep.sum())
            held_split = Split(hx[hkeep], heldout.true_distance[hkeep])
    for n in notes:
        log.info(n)
    return PreparedData(
        train=Split(x[tr], d[tr]),
        val=Split(x[va], d[va]),
        test=Split(x[te], d[te]),
        heldout=held_split,
        features=tuple(model.features),
        profile=table.profile,
        unit=table.unit,
        band=band,
        sensor=sensor,
        cleaning=report,
        heldout_cleaning=held_report,
        source=table.source,
        heldout_source=heldout_source,
        notes=notes,
    )
