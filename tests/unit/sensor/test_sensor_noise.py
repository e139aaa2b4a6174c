"""Acceptance 2: simulated readings follow the profile's configured error curve.

Over 20,000 simulated wall readings per distance (the calibration protocol), the measured bias
and std match ``RangeErrorModel.bias`` / ``.std`` within 3 standard errors; the gazebo profile's
std is the same at 1 m and 3 m while the lds01 one grows; the lds01 bias stays inside the
datasheet accuracy (+-15 mm below 0.5 m, +-5 % from 0.5 to 3.5 m) for every unit.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from slam_ann.sensor.lds01 import RangeErrorModel
from slam_ann.sensor.spec import SensorConfig
from slam_ann.sim.calibration import simulate_calibration
from slam_ann.sim.config import CalibrationConfig, builtin_config

N = 20_000
DISTANCES = (0.15, 0.3, 0.5, 0.75, 1.0, 1.5, 2.0, 2.5, 3.0, 3.3)
MAD_K = 5.0  # outlier screen: |r - median| > 5 * 1.4826 * MAD (a 5-sigma cut for Gaussian noise)


def profile(name: str) -> SensorConfig:
    """A sensor profile exactly as configs/sensor/<name>.yaml defines it."""
    return builtin_config(SensorConfig, "sensor", name)


def band_stats(sensor: SensorConfig, seed: int) -> dict[float, tuple[float, float, int]]:
    """Per distance: mean error, std and count of the valid, outlier-screened readings."""
    cal = CalibrationConfig(
        start=DISTANCES[0], stop=DISTANCES[0], extra_distances=DISTANCES, readings_per_distance=N
    )
    table = simulate_calibration(sensor, cal, seed)
    out = {}
    for d in DISTANCES:
        r = table.reading[np.isclose(table.true_distance, d)]
        assert len(r) == N
        r = r[r > 0]  # dropouts and out-of-band readings are reported as 0.0
        med = np.median(r)
        mad = 1.4826 * np.median(np.abs(r - med))
        r = r[np.abs(r - med) <= MAD_K * mad]
        out[d] = (float(np.mean(r - d)), float(np.std(r, ddof=1)), len(r))
    return out


def usable(model: RangeErrorModel, d: float) -> bool:
    """Distances whose readings sit > 6 sigma inside the valid band (no truncation bias)."""
    s = model.sensor
    centre = d + float(model.bias(np.float64(d)))
    margin = 6.0 * float(model.std(d))
    return centre - margin > s.range_min and centre + margin < s.range_max


@pytest.mark.parametrize("name,seed", [("gazebo", 0), ("lds01", 1)])
def test_bias_and_std_match_the_configured_curve(name, seed):
    sensor = profile(name)
    model = RangeErrorModel(sensor)
    stats = band_stats(sensor, seed)
    checked = 0
    for d, (mean_err, std, n) in stats.items():
        if not usable(model, d):
            continue
        checked += 1
        sigma = float(model.std(d))
        assert n > 0.95 * N * (1 - sensor.noise.dropout_prob)
        se_mean = sigma / np.sqrt(n)
        se_std = sigma / np.sqrt(2 * (n - 1))
        assert abs(mean_err - float(model.bias(np.float64(d)))) < 3 * se_mean, (d, mean_err)
        assert abs(std - sigma) < 3 * se_std, (d, std, sigma)
    assert checked >= 8


def test_gazebo_std_is_flat_and_lds01_std_grows():
    for name, grows in (("gazebo", False), ("lds01", True)):
        sensor = profile(name)
        stats = band_stats(sensor, seed=7)
        (_, s1, n1), (_, s3, n3) = stats[1.0], stats[3.0]
        se = np.sqrt(s1**2 / (2 * (n1 - 1)) + s3**2 / (2 * (n3 - 1)))
        if grows:
            assert s3 - s1 > 3 * se
        else:
            assert abs(s3 - s1) < 3 * se


def test_lds01_bias_inside_the_datasheet_bounds():
    d = np.linspace(0.12, 3.5, 3381)  # every millimetre
    bound = np.where(d < 0.5, 0.015, 0.05 * d)
    for unit in range(50):
        sensor = dataclasses.replace(profile("lds01"), unit=unit)
        b = RangeErrorModel(sensor).bias(d)
        assert np.all(np.abs(b) < bound), unit
        # Bias is a real curve, not zero: a few millimetres at least somewhere.
        assert np.abs(b).max() > 0.003


def test_noise_is_batched_and_deterministic():
    model = RangeErrorModel(profile("lds01"))
    d = torch.full((64, 360), 1.5, dtype=torch.float64)
    a = model.sample(d, torch.Generator().manual_seed(3))
    b = model.sample(d, torch.Generator().manual_seed(3))
    c = model.sample(d, torch.Generator().manual_seed(4))
    assert a.shape == (64, 360) and a.dtype == torch.float32
    assert torch.equal(a, b) and not torch.equal(a, c)
    # No return (inf) and surfaces beyond range_max read 0.0.
    far = model.sample(
        torch.tensor([[np.inf, 3.6, 5.0]], dtype=torch.float64), torch.Generator().manual_seed(0)
    )
    assert torch.all(far == 0)
