"""Acceptance on small simulated tables: the corrector removes the bias, never the noise.

lds01: the corrected MSE on the random test split and on held-out distances between the grid
points is at most 1.10 x the noise variance the sensor model knows, and well below the raw MSE.
gazebo (no bias): corrected and raw MSE agree within 5 % (the paper's simulation finding).
"""

import json

import numpy as np
import pytest
import torch

from slam_ann.sensor.corrector import load_corrector
from slam_ann_training.config import ModelConfig, OptimConfig, TrainConfig, TrainerConfig
from slam_ann_training.run import run_training
from slam_ann_training.synthetic import grid, load_sensor_profile, wall_table

PER_DISTANCE = 600  # 35 stands x 600 = 21,000 readings; ~2,900 test rows: MSE s.e. ~2.6 %
QUIET = TrainerConfig(tensorboard=False, figures=False, progress=False)


def _tables(profile, per=PER_DISTANCE, seed=0):
    sensor = load_sensor_profile(profile)
    g = torch.Generator().manual_seed(seed)
    table = wall_table(sensor, grid(0.1, 3.5, 0.1), per, g)
    heldout = wall_table(sensor, grid(0.15, 3.45, 0.1), per // 4, g)
    return table, heldout


def _fit(tmp_path, profile, hidden=10, optim=None, per=PER_DISTANCE, seed=0, trainer=QUIET):
    table, heldout = _tables(profile, per, seed)
    cfg = TrainConfig(
        model=ModelConfig(hidden=hidden), optim=optim or OptimConfig(), trainer=trainer, seed=seed
    )
    return run_training(cfg, tmp_path, table=table, heldout=heldout)


def test_lds01_corrected_mse_reaches_the_noise_floor(tmp_path):
    m = _fit(tmp_path, "lds01", hidden=10)
    floor = m["noise_floor"]
    assert floor["test"] == pytest.approx(9.7e-5, rel=0.05)  # the profile's ~1 cm noise
    for split in ("test", "heldout"):
        corrected, raw = m[split]["corrected_mse"], m[split]["raw_mse"]
        assert corrected <= 1.10 * floor[split], (split, corrected / floor[split])
        assert corrected < 0.5 * raw, (split, corrected, raw)
    # the bias is gone at every distance: |mean error| within 3 standard errors + 1 mm
    for row in m["per_distance"]:
        se = row["corrected_std"] / np.sqrt(row["n"])
        assert abs(row["corrected_bias"]) < 3 * se + 1e-3, row
    assert m["stop_reason"] in ("max_fail", "min_grad", "mu_max")
    assert m["epochs"] < 200 and m["cleaning"]["outliers"] > 0
    # the checkpoint holds the best-validation weights and loads without Lightning
    net = load_corrector(tmp_path / "model.ckpt")
    test_mse = net.info.test_mse
    assert test_mse == pytest.approx(m["test"]["corrected_mse"])
    assert net.info.range_min == 0.12 and net.info.profile == "lds01"
    ckpt = torch.load(tmp_path / "model.ckpt", weights_only=True)
    assert ckpt["hyper_parameters"]["hidden"] == 10 and "state_dict" in ckpt
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved["test"] == m["test"] and saved["heldout"] == m["heldout"]


def test_gazebo_corrected_equals_raw_within_5_percent(tmp_path):
    m = _fit(tmp_path, "gazebo", hidden=10)
    for split in ("test", "heldout"):
        ratio = m[split]["corrected_mse"] / m[split]["raw_mse"]
        assert abs(ratio - 1.0) <= 0.05, (split, ratio)
    assert m["test"]["raw_mse"] == pytest.approx(1e-4, rel=0.1)  # model.sdf stddev 0.01


def test_same_seed_same_result_and_best_validation_weights_kept(tmp_path):
    a = _fit(tmp_path / "a", "lds01", hidden=5, per=60)
    b = _fit(tmp_path / "b", "lds01", hidden=5, per=60)
    assert a["test"] == b["test"] and a["epochs"] == b["epochs"]
    net = load_corrector(tmp_path / "a" / "model.ckpt")
    assert net.info.val_mse == pytest.approx(a["val"]["corrected_mse"])
    assert a["best_epoch"] <= a["epochs"]


def test_adam_baseline_runs_and_stops_on_its_time_budget(tmp_path):
    m = _fit(
        tmp_path,
        "lds01",
        hidden=5,
        per=60,
        optim=OptimConfig(name="adam", lr=1e-2, batch_size=256, time=0.5, max_fail=1000),
    )
    assert m["optim"] == "adam" and m["stop_reason"] == "time"
    assert m["fit_time_s"] < 2.0
    first, best = m["history"][0]["val/mse"], min(h["val/mse"] for h in m["history"])
    assert m["val"]["corrected_mse"] == pytest.approx(best) and best < first / 5
    assert load_corrector(tmp_path / "model.ckpt").hidden_size == 5


def test_figures_and_tensorboard_are_written(tmp_path):
    _fit(
        tmp_path,
        "lds01",
        hidden=5,
        per=60,
        trainer=TrainerConfig(tensorboard=True, figures=True, progress=False),
    )
    names = {p.name for p in (tmp_path / "figures").iterdir()}
    assert names == {
        "error_vs_distance.png",
        "std_vs_distance.png",
        "histograms.png",
        "training.png",
    }
    events = list((tmp_path / "tensorboard").glob("events.out.tfevents.*"))
    assert events and sum(p.stat().st_size for p in events) > 10_000  # scalars + images + hparams


def test_lightning_validate_and_test_loops_report_the_same_mse():
    import lightning as L

    from slam_ann_training.config import DataConfig
    from slam_ann_training.data import prepare_data
    from slam_ann_training.datamodule import CalibrationDataModule
    from slam_ann_training.module import RangeCorrectorModule
    from slam_ann_training.run import quiet_lightning

    quiet_lightning()
    table, heldout = _tables("lds01", per=40)
    data = prepare_data(DataConfig(), ModelConfig(hidden=5), 0, table=table, heldout=heldout)
    module = RangeCorrectorModule(5, seed=0)
    module.set_normalisation(*data.train.tensors())
    dm = CalibrationDataModule(data)
    trainer = L.Trainer(logger=False, enable_progress_bar=False, enable_model_summary=False)
    (val, test) = trainer.validate(module, datamodule=dm, verbose=False)
    assert val["val/mse"] == pytest.approx(module.mse(*data.val.tensors()), rel=1e-6)
    assert test["test/mse"] == pytest.approx(module.mse(*data.test.tensors()), rel=1e-6)
    (t, h) = trainer.test(module, datamodule=dm, verbose=False)
    assert h["heldout/mse"] == pytest.approx(module.mse(*data.heldout.tensors()), rel=1e-6)


def test_beam_angle_input_removes_an_angle_dependent_bias(tmp_path):
    import dataclasses

    from slam_ann.io.calibration import CalibrationTable
    from slam_ann.sensor.lds01 import RangeErrorModel

    base = load_sensor_profile("lds01")
    sensor = dataclasses.replace(base, noise=dataclasses.replace(base.noise, angle_bias_amp=0.02))
    g = torch.Generator().manual_seed(0)
    d = np.repeat(grid(0.3, 3.0, 0.1), 100)
    angle = (torch.rand(d.size, generator=g, dtype=torch.float64) * 2 - 1) * np.pi  # a turn
    r = RangeErrorModel(sensor).sample(torch.from_numpy(d)[None], g, angles=angle)[0]
    table = CalibrationTable(
        d, r.double().numpy(), angle.numpy(), "lds01", 0, {"sensor": dataclasses.asdict(sensor)}
    )
    results = {}
    for feats, jac in ((("reading",), "closed_form"), (("reading", "beam_angle"), "autograd")):
        cfg = TrainConfig(
            model=ModelConfig(hidden=8, features=feats),
            optim=OptimConfig(jacobian=jac),
            trainer=QUIET,
        )
        results[feats] = run_training(cfg, tmp_path / "_".join(feats), table=table)
    one, two = results[("reading",)], results[("reading", "beam_angle")]
    # the 2 cm * cos(angle) term is noise to a reading-only net, removable with the angle
    assert two["test"]["corrected_mse"] < 0.5 * one["test"]["corrected_mse"]
    assert two["noise_floor"]["test_ratio"] <= 1.10
    assert load_corrector(tmp_path / "reading_beam_angle" / "model.ckpt").features == (
        "reading",
        "beam_angle",
    )


def test_closed_form_and_autograd_jacobians_train_the_same_net(tmp_path):
    runs = [
        _fit(tmp_path / jac, "lds01", hidden=6, per=40, optim=OptimConfig(jacobian=jac))
        for jac in ("closed_form", "autograd")
    ]
    assert runs[0]["epochs"] == runs[1]["epochs"]
    assert runs[0]["test"]["corrected_mse"] == pytest.approx(
        runs[1]["test"]["corrected_mse"], rel=1e-6
    )
