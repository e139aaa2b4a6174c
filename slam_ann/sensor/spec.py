"""Typed sensor configuration: geometry of the scan and the parameters of its error model.

YAML holds the values (``configs/sensor/*.yaml``, each number with its source); these frozen
dataclasses hold their meaning and validate them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from slam_ann.errors import ConfigError


@dataclass(frozen=True)
class NoiseConfig:
    """Error model of one range reading ``r`` of a surface at true distance ``d`` (m).

    ``r = d + b(d) + e``, ``e ~ N(0, std(d)^2)``, ``std(d) = std0 + std_slope * d``; with
    probability ``dropout_prob`` the reading is lost (0.0), with ``outlier_prob`` it is replaced by
    a uniform draw in the valid band. ``b(d)`` is the unit's systematic bias curve: when
    ``bias_enabled``, ``u(d) = offset + scale * (d - bias_pivot) + amp * sin(2 pi d / period +
    phase)``
    with the coefficients drawn once per unit from the ``*_range`` intervals (seeded by the sensor's
    ``unit``), squashed smoothly into the datasheet accuracy envelope: ``b1 = e(d) tanh(u / e(d))``.
    ``bias_gain`` ``g`` sizes it: ``b(d) = clip(g * b1(d), -e(d), e(d))`` (0: no bias, 1: the
    unit's own curve, exactly; large gains saturate at the envelope ``e``). ``bias_enabled:
    false`` is the same as ``bias_gain: 0``. The optional beam-angle term ``angle_bias_amp`` is
    its own knob and is not scaled.
    """

    std0: float = 0.01
    std_slope: float = 0.0
    dropout_prob: float = 0.0
    outlier_prob: float = 0.0
    bias_enabled: bool = False
    bias_gain: float = 1.0
    bias_offset_range: tuple[float, float] = (0.0, 0.0)
    bias_scale_range: tuple[float, float] = (0.0, 0.0)
    bias_pivot: float = 1.5
    bias_amp_range: tuple[float, float] = (0.0, 0.0)
    bias_period_range: tuple[float, float] = (1.0, 1.0)
    # Datasheet accuracy envelope: +-near_abs below near_limit, +-far_frac*d above, blended
    # smoothly over blend_width and scaled by envelope_margin so the bias stays strictly inside.
    accuracy_near_abs: float = 0.015
    accuracy_near_limit: float = 0.5
    accuracy_far_frac: float = 0.05
    accuracy_blend_width: float = 0.2
    envelope_margin: float = 0.9
    angle_bias_amp: float = 0.0

    def __post_init__(self) -> None:
        for name in ("std0", "std_slope", "dropout_prob", "outlier_prob"):
            if getattr(self, name) < 0:
                raise ConfigError(f"sensor.noise.{name} must be >= 0, got {getattr(self, name)}")
        if not (math.isfinite(self.bias_gain) and self.bias_gain >= 0):
            raise ConfigError(
                f"sensor.noise.bias_gain must be a finite number >= 0, got {self.bias_gain}"
            )
        if self.dropout_prob + self.outlier_prob >= 1:
            raise ConfigError(
                "sensor.noise.dropout_prob + outlier_prob must be < 1, got "
                f"{self.dropout_prob} + {self.outlier_prob}"
            )
        for name in (
            "bias_offset_range",
            "bias_scale_range",
            "bias_amp_range",
            "bias_period_range",
        ):
            lo, hi = getattr(self, name)
            if lo > hi:
                raise ConfigError(f"sensor.noise.{name} must be [low, high], got [{lo}, {hi}]")
        if self.bias_period_range[0] <= 0:
            raise ConfigError(
                f"sensor.noise.bias_period_range must be > 0, got {list(self.bias_period_range)}"
            )
        if not 0 < self.envelope_margin <= 1:
            raise ConfigError(
                f"sensor.noise.envelope_margin must be in (0, 1], got {self.envelope_margin}"
            )


@dataclass(frozen=True)
class SensorConfig:
    """A 2D spinning laser: scan geometry, timing and error model.

    ``angle_min_deg`` / ``angle_increment_deg`` give beam ``b``'s direction in the laser frame,
    ``rate_hz`` the scan rate; with ``spin`` each beam is taken at its own time within the
    revolution (``time_increment = 1 / (rate_hz * beams)``). ``mount`` is the laser pose in the
    base frame ``(x, y, yaw)``. ``unit`` seeds the unit's own bias curve.
    """

    name: str = "lds01"
    beams: int = 360
    angle_min_deg: float = 0.0
    angle_increment_deg: float = 1.0
    range_min: float = 0.12
    range_max: float = 3.5
    rate_hz: float = 5.0
    spin: bool = True
    mount: tuple[float, float, float] = (0.0, 0.0, 0.0)
    frame_id: str = "base_scan"
    unit: int = 0
    noise: NoiseConfig = field(default_factory=NoiseConfig)

    def __post_init__(self) -> None:
        if self.beams < 1:
            raise ConfigError(f"sensor.beams must be >= 1, got {self.beams}")
        if not 0 <= self.range_min < self.range_max:
            raise ConfigError(
                f"sensor.range_min/range_max must satisfy 0 <= min < max, got "
                f"{self.range_min} / {self.range_max}"
            )
        if self.rate_hz <= 0:
            raise ConfigError(f"sensor.rate_hz must be > 0, got {self.rate_hz}")
        if len(self.mount) != 3:
            raise ConfigError(f"sensor.mount must be [x, y, yaw], got {list(self.mount)}")

    @property
    def angles(self) -> np.ndarray:
        """``(B,)`` beam directions in the laser frame, radians."""
        b = np.arange(self.beams, dtype=np.float64)
        return np.deg2rad(self.angle_min_deg + b * self.angle_increment_deg)

    @property
    def scan_time(self) -> float:
        """Seconds per scan."""
        return 1.0 / self.rate_hz

    @property
    def time_increment(self) -> float:
        """Seconds between consecutive beams (0 when the head does not spin)."""
        return self.scan_time / self.beams if self.spin else 0.0

    @property
    def fov(self) -> float:
        """Angular span covered by the beams, radians."""
        return math.radians(self.angle_increment_deg * self.beams)
