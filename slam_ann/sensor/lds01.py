"""The range error model of a low-cost spinning lidar (LDS-01) and of the Gazebo laser.

A reading of a surface at true distance ``d`` is ``r = d + b(d) + e`` with a smooth, unit-specific
bias curve ``b`` and Gaussian noise ``e`` whose std grows with ``d``; some readings drop out (0.0)
and a few are outliers. Readings outside the valid band are reported as 0.0, as the real driver
does. See ``NoiseConfig`` for the exact formulas and ``configs/sensor/*.yaml`` for the sources.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from slam_ann.sensor.spec import NoiseConfig, SensorConfig


@dataclass(frozen=True)
class BiasCoefficients:
    """One unit's draw of the bias curve's coefficients (m, m/m, m, m, rad)."""

    offset: float
    scale: float
    amp: float
    period: float
    phase: float


def draw_bias_coefficients(noise: NoiseConfig, unit: int) -> BiasCoefficients:
    """Draw a unit's bias coefficients, deterministically from ``unit``."""
    rng = np.random.default_rng(np.random.SeedSequence([0x1D501, int(unit)]))
    return BiasCoefficients(
        offset=float(rng.uniform(*noise.bias_offset_range)),
        scale=float(rng.uniform(*noise.bias_scale_range)),
        amp=float(rng.uniform(*noise.bias_amp_range)),
        period=float(rng.uniform(*noise.bias_period_range)),
        phase=float(rng.uniform(0.0, 2.0 * np.pi)),
    )


def _lib(d):
    return torch if isinstance(d, torch.Tensor) else np


class RangeErrorModel:
    """Batched, seeded sampler of readings from true ranges for one sensor unit.

    ``bias(d)``, ``std(d)`` and ``accuracy_envelope(d)`` take numpy arrays or torch tensors of any
    shape (metres) and return the same kind; ``sample`` draws readings for a batch of scans.
    """

    def __init__(self, sensor: SensorConfig):
        self.sensor = sensor
        self.noise = sensor.noise
        self.coefficients = draw_bias_coefficients(sensor.noise, sensor.unit)

    def accuracy_envelope(self, d):
        """Smooth envelope inside the datasheet's accuracy bound at distance ``d`` (m)."""
        n = self.noise
        xp = _lib(d)
        t = xp.clip((d - n.accuracy_near_limit) / n.accuracy_blend_width, 0.0, 1.0)
        s = t * t * (3.0 - 2.0 * t)  # smoothstep: C1 blend of the two datasheet regimes
        bound = n.accuracy_near_abs * (1.0 - s) + n.accuracy_far_frac * d * s
        return n.envelope_margin * bound

    @property
    def bias_gain(self) -> float:
        """The effective gain on the unit's bias curve: ``noise.bias_gain``, 0 when
        ``noise.bias_enabled`` is false."""
        return float(self.noise.bias_gain) if self.noise.bias_enabled else 0.0

    def unit_bias(self, d):
        """The unit's own bias curve ``b1(d)`` (m) at gain 1: the drawn offset + slope + wave,
        squashed into the envelope ``e(d)`` by ``e tanh(u / e)`` (``NoiseConfig``)."""
        n, c = self.noise, self.coefficients
        xp = _lib(d)
        u = c.offset + c.scale * (d - n.bias_pivot)
        u = u + c.amp * xp.sin(2.0 * np.pi * d / c.period + c.phase)
        env = self.accuracy_envelope(d)
        return env * xp.tanh(u / env)

    def bias(self, d, angle=None):
        """Systematic error ``b(d) = clip(g * b1(d), -e(d), e(d))`` (m) at true distance ``d``,
        ``g`` = ``bias_gain``, ``e`` = ``accuracy_envelope``; ``angle`` (rad) adds the optional
        beam-angle term ``angle_bias_amp * cos(angle)``. This is the curve every reading is drawn
        around, so anything that wants the "true" bias (calibration analysis, figures) reads it
        here."""
        n = self.noise
        xp = _lib(d)
        g = self.bias_gain
        if g == 0.0:
            out = d * 0.0
        else:
            # |b1| <= e (tanh <= 1) and 1.0 * x == x: gain 1 is the unit's curve exactly.
            env = self.accuracy_envelope(d)
            out = xp.clip(g * self.unit_bias(d), -env, env)
        if angle is not None and n.angle_bias_amp != 0.0:
            out = out + n.angle_bias_amp * xp.cos(angle)
        return out

    def std(self, d):
        """Std of the Gaussian noise (m) at true distance ``d``."""
        return self.noise.std0 + self.noise.std_slope * d

    def sample(
        self,
        true_ranges: torch.Tensor,
        generator: torch.Generator,
        angles: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Readings for true ranges.

        ``true_ranges: (..., B)`` metres, ``inf`` where a beam hits nothing; ``angles: (B,)`` or
        None. Returns ``(..., B)`` float32 readings with 0.0 for dropouts, no-return and readings
        outside ``[range_min, range_max]``. Deterministic given the generator's state.
        """
        s, n = self.sensor, self.noise
        d = true_ranges.to(torch.float64)
        finite = torch.isfinite(d)
        d0 = torch.where(finite, d, torch.zeros_like(d))
        eps = torch.randn(d.shape, generator=generator, dtype=torch.float64, device=d.device)
        u = torch.rand(d.shape, generator=generator, dtype=torch.float64, device=d.device)
        v = torch.rand(d.shape, generator=generator, dtype=torch.float64, device=d.device)
        r = d0 + self.bias(d0, angles) + self.std(d0) * eps
        outlier = (u >= n.dropout_prob) & (u < n.dropout_prob + n.outlier_prob)
        r = torch.where(outlier, s.range_min + v * (s.range_max - s.range_min), r)
        valid = finite & (u >= n.dropout_prob) & (r >= s.range_min) & (r <= s.range_max)
        # A surface beyond the band gives no return: the driver reports 0.0, never a clipped value.
        valid &= d0 <= s.range_max
        return torch.where(valid, r, torch.zeros_like(r)).to(torch.float32)
