"""Offset + slope + wave: exact on a synthetic curve, and what 'recovered' means."""

from __future__ import annotations

import numpy as np
import pytest

from slam_ann.errors import ShapeError
from slam_ann.selfcal.components import compare_curves, decompose
from slam_ann.selfcal.scale import path_scale

D = np.arange(0.2, 3.3 + 1e-9, 0.01)
PIVOT = 1.5


def _curve(offset, slope, amp, period=1.5, phase=0.3):
    return offset + slope * (D - PIVOT) + amp * np.sin(2 * np.pi * D / period + phase)


def test_decompose_returns_the_line_it_was_built_from_when_the_wave_is_orthogonal():
    # A wave with whole periods over the span and zero mean: the line fit sees none of it...
    c, wave = decompose(D, _curve(0.004, 0.01, 0.0), PIVOT)
    assert c.offset == pytest.approx(0.004, abs=1e-12)
    assert c.slope == pytest.approx(0.01, abs=1e-12)
    assert c.wave_rms == pytest.approx(0.0, abs=1e-12)
    # ...and with a wave the residual is exactly the curve minus the fitted line.
    curve = _curve(0.004, 0.01, 0.008)
    c, wave = decompose(D, curve, PIVOT)
    np.testing.assert_allclose(curve - wave, c.offset + c.slope * (D - PIVOT), atol=1e-12)
    assert c.wave_rms == pytest.approx(np.sqrt(np.mean(wave**2)))
    # A sine's RMS is amp / sqrt(2) over whole periods; over 2.07 periods, within 10 %.
    assert c.wave_rms == pytest.approx(0.008 / np.sqrt(2), rel=0.1)


def test_an_offset_error_alone_is_named_and_the_rest_recovered():
    true = _curve(0.008, 0.01, 0.008)
    learned = true - 0.008  # the map absorbed the offset
    r = compare_curves(D, learned, true, PIVOT, tolerance=0.005)
    assert r["rmse_m"] == pytest.approx(0.008, abs=1e-12)
    assert r["rmse_up_to_offset_m"] == pytest.approx(0.0, abs=1e-12)
    parts = r["components"]
    assert parts["offset"]["error_rms_m"] == pytest.approx(0.008, abs=1e-12)
    assert not parts["offset"]["recovered"]
    assert parts["slope"]["recovered"] and parts["wave"]["recovered"]


def test_a_missing_slope_counts_by_its_rms_over_the_span():
    true = _curve(0.0, 0.02, 0.008)
    learned = _curve(0.0, 0.0, 0.008)
    r = compare_curves(D, learned, true, PIVOT, tolerance=0.005)
    lever = np.sqrt(np.mean((D - PIVOT) ** 2))
    assert r["components"]["slope"]["error_rms_m"] == pytest.approx(0.02 * lever, rel=1e-9)
    assert not r["components"]["slope"]["recovered"]
    assert r["rmse_up_to_line_m"] == pytest.approx(0.0, abs=1e-12)
    # The parts' errors add in quadrature to the RMSE when the wave difference is zero.
    assert r["rmse_m"] == pytest.approx(0.02 * np.sqrt(np.mean((D - PIVOT) ** 2)), rel=1e-9)


def test_a_small_part_is_recovered_only_within_tolerance():
    true = _curve(0.001, 0.0, 0.0)
    ok = compare_curves(D, true + 0.004, true, PIVOT, tolerance=0.005)
    bad = compare_curves(D, true + 0.006, true, PIVOT, tolerance=0.005)
    assert ok["components"]["offset"]["recovered"]
    assert not bad["components"]["offset"]["recovered"]


def test_decompose_checks_shapes():
    with pytest.raises(ShapeError):
        decompose(D, D[:-1], PIVOT)


def test_path_scale_measures_a_scaled_path_and_ignores_turning_in_place():
    rng = np.random.default_rng(0)
    steps = np.concatenate([np.full(100, 0.3), np.zeros(20)])  # a straight run, then turns
    x = np.cumsum(steps)
    odom = np.stack([x, np.zeros_like(x), np.linspace(0, 3, x.size)], axis=1)
    slam = odom.copy()
    slam[:, :2] *= 1.02
    slam[:, :2] += rng.normal(0, 0.002, size=(x.size, 2))  # scan-matching jitter
    s = path_scale(slam, odom, baseline=3)
    # 2 mm jitter over 0.9 m stretches: the ratio is 1.02 within a few 1e-4.
    assert s.ratio == pytest.approx(1.02, abs=5e-4)
    # Stretches ending in the turns still moved 0.3 m or more; the last 19 start in them.
    assert s.stretches == 99
