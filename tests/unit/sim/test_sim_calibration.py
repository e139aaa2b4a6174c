"""The simulated wall-calibration protocol and its table."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from slam_ann.errors import ConfigError
from slam_ann.io.calibration import read_calibration_table, write_calibration_table
from slam_ann.sensor.lds01 import RangeErrorModel
from slam_ann.sensor.spec import NoiseConfig, SensorConfig
from slam_ann.sim.calibration import simulate_calibration
from slam_ann.sim.config import CalibrationConfig

LDS = SensorConfig(
    name="lds01",
    unit=3,
    noise=NoiseConfig(
        std0=0.007,
        std_slope=0.0015,
        dropout_prob=0.01,
        bias_enabled=True,
        bias_offset_range=(0.0, 0.01),
        bias_scale_range=(0.005, 0.01),
        bias_amp_range=(0.005, 0.01),
        bias_period_range=(1, 2),
    ),
)


def test_distance_sets():
    cfg = CalibrationConfig(extra_distances=(0.05,))
    grid = cfg.grid_distances()
    assert grid[0] == 0.05 and grid[1] == 0.1 and grid[-1] == 3.5 and len(grid) == 36
    np.testing.assert_allclose(np.diff(grid[1:]), 0.1, atol=1e-9)
    held = cfg.heldout_distances()
    assert held[0] == 0.15 and held[-1] == 3.45 and len(held) == 34
    assert not set(np.round(held, 6)) & set(np.round(grid, 6))  # strictly between grid points
    both = dataclasses.replace(cfg, distances="both").selected_distances()
    assert len(both) == 70
    with pytest.raises(ConfigError, match="distances must be grid, heldout or both"):
        CalibrationConfig(distances="all")


def test_table_contents():
    cfg = CalibrationConfig(readings_per_distance=300)
    t = simulate_calibration(LDS, cfg, seed=5)
    assert len(t) == 35 * 300 and t.profile == "lds01" and t.unit == 3
    np.testing.assert_allclose(t.distances, cfg.grid_distances())
    assert np.all(t.beam_angle == 0.0)
    # Rows grouped by distance, 300 each; every reading is 0.0 or inside the valid band.
    np.testing.assert_array_equal(
        t.true_distance.reshape(35, 300), np.repeat(cfg.grid_distances()[:, None], 300, axis=1)
    )
    r = t.reading
    assert np.all((r == 0) | ((r >= 0.12) & (r <= 3.5)))
    near = t.true_distance < 0.12 - 0.05
    assert np.all(r[near] == 0.0)  # below range_min: never a reading
    # Inside the band only dropouts give 0.0; at 3.5 m a positive bias pushes readings out.
    mid = (t.true_distance > 0.25) & (t.true_distance < 3.0)
    assert (r[mid] == 0).mean() == pytest.approx(0.01, abs=0.003)
    # The held-out stream differs from the main one, and both are deterministic.
    h1 = simulate_calibration(LDS, cfg, seed=5, which="heldout")
    h2 = simulate_calibration(LDS, cfg, seed=5, which="heldout")
    np.testing.assert_array_equal(h1.reading, h2.reading)
    np.testing.assert_allclose(h1.distances, cfg.heldout_distances())
    assert h1.meta["which"] == "heldout" and t.meta["seed"] == 5
    assert t.meta["sensor"]["unit"] == 3 and t.meta["distances"][0] == 0.1


def test_beams_around_beam_zero_see_the_wall_along_the_beam():
    cfg = CalibrationConfig(readings_per_distance=50, beam_half_width_deg=3.0, start=1.0, stop=1.0)
    t = simulate_calibration(dataclasses.replace(LDS, noise=NoiseConfig(std0=0.0)), cfg, 0)
    angles = np.unique(t.beam_angle)
    np.testing.assert_allclose(angles, np.deg2rad([-3, -2, -1, 0, 1, 2, 3]), atol=1e-12)
    np.testing.assert_allclose(t.true_distance, 1.0 / np.cos(t.beam_angle), atol=1e-12)
    np.testing.assert_allclose(t.reading, t.true_distance, atol=1e-6)  # noiseless: r = d


def test_bias_follows_the_unit_curve():
    cfg = CalibrationConfig(readings_per_distance=4000, start=0.5, stop=3.0, step=0.5)
    t = simulate_calibration(
        dataclasses.replace(LDS, noise=dataclasses.replace(LDS.noise, dropout_prob=0.0)),
        cfg,
        seed=2,
    )
    model = RangeErrorModel(LDS)
    for d in cfg.grid_distances():
        r = t.reading[np.isclose(t.true_distance, d)]
        se = model.std(d) / np.sqrt(len(r))
        assert abs((r - d).mean() - model.bias(d)) < 3 * se


def test_round_trip_through_csv(tmp_path):
    t = simulate_calibration(LDS, CalibrationConfig(readings_per_distance=20), seed=1)
    path = write_calibration_table(t, tmp_path / "calibration.csv")
    back = read_calibration_table(path)
    np.testing.assert_allclose(back.reading, t.reading, atol=1e-6)
    assert back.meta["protocol"].startswith("laser faces a flat wall")
    assert back.meta["readings_per_distance"] == 20
