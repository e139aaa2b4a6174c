"""Calibration data: cleaning, dividerand split, and clear errors on bad tables before training."""

import numpy as np
import pytest
import torch

from slam_ann.errors import DataError, LogFormatError
from slam_ann.io.calibration import CalibrationTable, write_calibration_table
from slam_ann_training.config import CleaningConfig, DataConfig, ModelConfig
from slam_ann_training.data import clean_mask, prepare_data, split_rows
from slam_ann_training.datamodule import CalibrationDataModule
from slam_ann_training.synthetic import grid, load_sensor_profile, wall_table


def _table(d, r, source="<memory>", meta=None):
    d = np.asarray(d, float)
    return CalibrationTable(
        d, np.asarray(r, float), np.zeros_like(d), "lds01", 0, meta or {}, source
    )


def test_cleaning_drops_invalid_band_censored_and_outliers():
    rng = np.random.default_rng(0)
    d = np.repeat([0.1, 1.0, 2.0], 200)
    r = d + rng.normal(0, 0.01, d.size)
    r[:190] = 0.0  # 0.1 m: the band cut most of them (censored distance) ...
    r[190:200] = 0.125 + 0.001 * np.arange(10)  # ... and only the high tail survived
    r[200:205] = 0.0  # five dropouts at 1 m
    r[205] = 3.9  # above the band
    r[400] = 2.5  # an outlier 50 sigma off at 2 m
    keep, rep = clean_mask(_table(d, r), CleaningConfig(), (0.12, 3.5))
    assert rep["invalid_zero"] == 195 and rep["out_of_band"] == 1
    assert rep["censored_distances"] == [0.1] and rep["censored_rows"] == 10
    assert rep["outliers"] >= 1 and not keep[400]
    assert rep["kept"] == int(keep.sum()) == 600 - 195 - 1 - 10 - rep["outliers"]
    # Gaussian readings are not thrown away: 5 sigma drops ~6e-7 of them
    assert rep["outliers"] <= 2
    keep_all, rep0 = clean_mask(
        _table(d, r), CleaningConfig(drop_invalid=False, outlier_k=0), (0.12, 3.5)
    )
    assert keep_all.all() and rep0["kept"] == 600


def test_split_is_dividerand_seeded_and_disjoint():
    tr, va, te = split_rows(1000, (0.7, 0.15, 0.15), seed=3)
    assert (len(tr), len(va), len(te)) == (700, 150, 150)
    assert len(np.unique(np.concatenate([tr, va, te]))) == 1000
    again = split_rows(1000, (0.7, 0.15, 0.15), seed=3)
    assert all(np.array_equal(a, b) for a, b in zip((tr, va, te), again, strict=True))
    assert not np.array_equal(tr, split_rows(1000, (0.7, 0.15, 0.15), seed=4)[0])


def test_prepare_reads_band_from_sidecar_and_finds_heldout_next_to_it(tmp_path):
    sensor = load_sensor_profile("lds01")
    g = torch.Generator().manual_seed(0)
    write_calibration_table(
        wall_table(sensor, grid(0.1, 3.5, 0.1), 40, g), tmp_path / "calibration.csv"
    )
    write_calibration_table(
        wall_table(sensor, grid(0.15, 3.45, 0.1), 10, g), tmp_path / "heldout.csv"
    )
    data = prepare_data(
        DataConfig(path=str(tmp_path / "calibration.csv")), ModelConfig(hidden=5), seed=0
    )
    assert data.band == (0.12, 3.5) and data.sensor is not None
    assert 0.1 in data.cleaning["censored_distances"]
    assert data.heldout is not None and data.heldout_source.endswith("heldout.csv")
    # held-out distances outside the trained span (0.15, 3.45 here) are dropped
    span = (data.train.d.min(), data.train.d.max())
    assert data.heldout.d.min() > span[0] and data.heldout.d.max() < span[1]
    assert data.heldout_cleaning["outside_span"] > 0
    n = len(data.train) + len(data.val) + len(data.test)
    assert n == data.cleaning["kept"] and len(data.test) == pytest.approx(0.15 * n, abs=1)
    none = prepare_data(
        DataConfig(path=str(tmp_path / "calibration.csv"), heldout_path=""),
        ModelConfig(hidden=5),
        seed=0,
    )
    assert none.heldout is None and "held-out metrics skipped" in none.notes[0]
    dm = CalibrationDataModule(data, batch_size=None)
    ((x, d),) = list(dm.train_dataloader())
    assert x.shape == (len(data.train), 1) and x.dtype == torch.float64
    batches = list(CalibrationDataModule(data, batch_size=64, seed=1).train_dataloader())
    assert sum(b[1].shape[0] for b in batches) == len(data.train)
    assert max(b[1].shape[0] for b in batches) == 64


def _csv(path, header, rows):
    path.write_text(",".join(header) + "\n" + "".join(",".join(map(str, r)) + "\n" for r in rows))
    return str(path)


def test_bad_tables_fail_before_training(tmp_path):
    model = ModelConfig(hidden=5)  # 16 parameters
    p = _csv(tmp_path / "nocol.csv", ["true_distance", "beam_angle"], [[1.0, 0.0]])
    with pytest.raises(LogFormatError, match=r"nocol.csv.*lacks column.*'reading'"):
        prepare_data(DataConfig(path=p), model, 0)
    rows = [[1.0, 1.01, 0.0], [1.0, "nan", 0.0]]
    p = _csv(tmp_path / "nan.csv", ["true_distance", "reading", "beam_angle"], rows)
    with pytest.raises(DataError, match=r"nan.csv.*non-finite 'reading'.*row 3"):
        prepare_data(DataConfig(path=p), model, 0)
    rows = [[1.0, 1.0 + 0.001 * i, 0.0] for i in range(100)]
    p = _csv(tmp_path / "one.csv", ["true_distance", "reading", "beam_angle"], rows)
    with pytest.raises(DataError, match=r"one.csv.*'true_distance' has a single distinct value"):
        prepare_data(DataConfig(path=p), model, 0)
    rows = [[d, d + 0.001 * i, 0.0] for d in (1.0, 2.0) for i in range(7)]
    p = _csv(tmp_path / "few.csv", ["true_distance", "reading", "beam_angle"], rows)
    with pytest.raises(DataError, match=r"few.csv: 14 clean readings .* fewer than the net's 16"):
        prepare_data(DataConfig(path=p), model, 0)
    rows = [[d, d + 0.001 * i] for d in (1.0, 2.0) for i in range(30)]
    p = _csv(tmp_path / "noangle.csv", ["true_distance", "reading"], rows)
    with pytest.raises(LogFormatError, match=r"noangle.csv.*needs column 'beam_angle'"):
        prepare_data(
            DataConfig(path=p), ModelConfig(hidden=5, features=("reading", "beam_angle")), 0
        )
    with pytest.raises(LogFormatError, match="not found"):
        prepare_data(DataConfig(path=str(tmp_path / "missing.csv")), model, 0)
    rows = [[d, 0.0, 0.0] for d in (1.0, 2.0) for _ in range(30)]
    p = _csv(tmp_path / "zeros.csv", ["true_distance", "reading", "beam_angle"], rows)
    with pytest.raises(DataError, match=r"no readings left after cleaning .*60 zero"):
        prepare_data(DataConfig(path=p), model, 0)


def test_in_memory_nan_and_intensity_column(tmp_path):
    d = np.repeat([1.0, 2.0], 20)
    r = d + 0.01
    r[3] = np.nan
    with pytest.raises(DataError, match="non-finite"):
        prepare_data(DataConfig(), ModelConfig(hidden=2), 0, table=_table(d, r), heldout=None)
    rows = [[dd, dd + 0.001 * i, 0.0, 100 + i] for dd in (1.0, 2.0, 3.0) for i in range(20)]
    p = _csv(tmp_path / "int.csv", ["true_distance", "reading", "beam_angle", "intensity"], rows)
    data = prepare_data(
        DataConfig(path=p, heldout_path=""),
        ModelConfig(hidden=2, features=("reading", "intensity")),
        0,
    )
    assert data.train.x.shape[1] == 2 and data.train.x[:, 1].min() >= 100
