"""Issue 12 (a): ``sensor.noise.bias_gain`` sizes the unit's bias curve.

Through the wall protocol (``simulate_calibration``, 20,000 readings per distance, fixed seeds),
the measured mean error per distance equals ``clip(g * b1(d), +-e(d))`` within 3 standard errors
(``std(d) / sqrt(n)``, the model's own noise) at gains 0, 1, 4 and saturates at the envelope at
gain 100; gain 1 reproduces the readings of the curve as it was before the knob, bit for bit.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from slam_ann.errors import ConfigError
from slam_ann.sensor.lds01 import RangeErrorModel
from slam_ann.sensor.spec import NoiseConfig, SensorConfig
from slam_ann.sim.calibration import simulate_calibration
from slam_ann.sim.config import CalibrationConfig, builtin_config

N = 20_000
DISTANCES = (0.3, 0.5, 0.75, 1.0, 1.5, 2.0, 2.5, 3.0)
MAD_K = 5.0  # outlier screen as test_sensor_noise: |r - median| > 5 robust sigma


def lds01(gain: float, unit: int = 0) -> SensorConfig:
    """The lds01 profile of configs/sensor/lds01.yaml with ``bias_gain = gain``."""
    s = builtin_config(SensorConfig, "sensor", "lds01")
    noise = dataclasses.replace(s.noise, bias_gain=gain)
    return dataclasses.replace(s, unit=unit, noise=noise)


def measured_bias(sensor: SensorConfig, seed: int) -> dict[float, tuple[float, int]]:
    """Per distance: mean error of the valid, outlier-screened wall readings, and their count."""
    cal = CalibrationConfig(
        start=DISTANCES[0], stop=DISTANCES[0], extra_distances=DISTANCES, readings_per_distance=N
    )
    table = simulate_calibration(sensor, cal, seed)
    out = {}
    for d in DISTANCES:
        r = table.reading[np.isclose(table.true_distance, d)]
        r = r[r > 0]
        med = np.median(r)
        mad = 1.4826 * np.median(np.abs(r - med))
        r = r[np.abs(r - med) <= MAD_K * mad]
        out[d] = (float(np.mean(r - d)), len(r))
    return out


def inside_band(model: RangeErrorModel, d: float) -> bool:
    """Readings > 6 sigma inside [range_min, range_max]: no truncation bias in the mean."""
    s = model.sensor
    centre = d + float(model.bias(np.float64(d)))
    margin = 6.0 * float(model.std(d))
    return centre - margin > s.range_min and centre + margin < s.range_max


@pytest.mark.parametrize("gain,seed", [(0.0, 11), (1.0, 12), (4.0, 13), (100.0, 14)])
def test_measured_bias_is_gain_times_curve_clipped_to_the_envelope(gain, seed):
    model = RangeErrorModel(lds01(gain))
    unit_curve = RangeErrorModel(lds01(1.0)).bias  # b1(d), the unit's own curve
    stats = measured_bias(model.sensor, seed)
    checked = unclipped = 0
    for d, (mean_err, n) in stats.items():
        if not inside_band(model, d):
            continue
        checked += 1
        b1 = float(unit_curve(np.float64(d)))
        env = float(model.accuracy_envelope(np.float64(d)))
        want = float(np.clip(gain * b1, -env, env))
        assert float(model.bias(np.float64(d))) == pytest.approx(want, abs=1e-15)
        se = float(model.std(d)) / math.sqrt(n)
        assert abs(mean_err - want) < 3 * se, (gain, d, mean_err, want, se)
        unclipped += abs(gain * b1) < env
        # Never outside the datasheet's +-15 mm / +-5 % bound, whatever the gain.
        bound = 0.015 if d < 0.5 else 0.05 * d
        assert abs(mean_err) < bound + 3 * se
        if abs(gain * b1) >= env:
            # Saturated: the bias sits on the envelope, with the sign of the unit's curve.
            assert want == math.copysign(env, b1)
    assert checked >= 6
    if gain <= 4:
        # The test compares g * b1 itself, not only the clip, at most distances.
        assert unclipped >= 4, unclipped
    else:
        # Gain 100 saturates everywhere but near a zero crossing of the unit's curve.
        assert checked - unclipped >= checked - 1, (checked, unclipped)


def test_gain_zero_is_bias_disabled():
    d = np.linspace(0.12, 3.5, 500)
    off = dataclasses.replace(lds01(1.0).noise, bias_enabled=False)
    a = RangeErrorModel(lds01(0.0)).bias(d)
    b = RangeErrorModel(dataclasses.replace(lds01(1.0), noise=off)).bias(d)
    assert np.all(a == 0) and np.all(b == 0)
    assert RangeErrorModel(dataclasses.replace(lds01(3.0), noise=off)).bias_gain == 0.0


class _CurveBeforeTheKnob(RangeErrorModel):
    """The bias exactly as lds01.py computed it before ``bias_gain`` existed."""

    def bias(self, d, angle=None):
        n, c = self.noise, self.coefficients
        xp = torch if isinstance(d, torch.Tensor) else np
        u = c.offset + c.scale * (d - n.bias_pivot)
        u = u + c.amp * xp.sin(2.0 * np.pi * d / c.period + c.phase)
        env = self.accuracy_envelope(d)
        out = env * xp.tanh(u / env)
        if angle is not None and n.angle_bias_amp != 0.0:
            out = out + n.angle_bias_amp * xp.cos(angle)
        return out


@pytest.mark.parametrize("unit", [0, 3, 17])
def test_gain_one_reproduces_the_old_readings_bit_for_bit(unit):
    sensor = builtin_config(SensorConfig, "sensor", "lds01")
    assert sensor.noise.bias_gain == 1.0  # the shipped default
    sensor = dataclasses.replace(sensor, unit=unit)
    d = torch.linspace(0.05, 4.0, 360, dtype=torch.float64).expand(16, 360)
    angles = torch.from_numpy(sensor.angles)
    new = RangeErrorModel(sensor).sample(d, torch.Generator().manual_seed(unit), angles)
    old = _CurveBeforeTheKnob(sensor).sample(d, torch.Generator().manual_seed(unit), angles)
    assert torch.equal(new, old)
    x = np.linspace(0.1, 3.6, 1000)
    assert np.array_equal(RangeErrorModel(sensor).bias(x), _CurveBeforeTheKnob(sensor).bias(x))


@pytest.mark.parametrize("bad", [-0.5, math.nan, math.inf, -math.inf])
def test_bad_gain_is_a_one_line_config_error(bad):
    with pytest.raises(ConfigError) as err:
        NoiseConfig(bias_gain=bad)
    msg = str(err.value)
    assert "sensor.noise.bias_gain" in msg and str(bad) in msg and "\n" not in msg


@pytest.mark.parametrize("value,ok", [("2.5", True), ("-1.0", False)])
def test_gain_is_a_compose_time_override(value, ok):
    from hydra import compose, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra

    import slam_ann.cli.calibrate  # noqa: F401 - registers the calibrate schema
    from slam_ann.cli.common import to_object

    GlobalHydra.instance().clear()
    with initialize_config_module(config_module="slam_ann_configs", version_base=None):
        cfg = compose("calibrate", overrides=["sensor=lds01", f"sensor.noise.bias_gain={value}"])
    GlobalHydra.instance().clear()
    if ok:
        assert to_object(cfg).sensor.noise.bias_gain == 2.5
    else:
        with pytest.raises(ConfigError, match=r"sensor\.noise\.bias_gain .*-1\.0"):
            to_object(cfg)
