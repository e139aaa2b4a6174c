"""The SLAM solution's length scale against odometry: the one reference a range scale lacks.

A range error ``b(d) = s d`` scales every scan about its origin; a map and a path both scaled by
``1 + s`` explain such scans perfectly, so the map cannot tell it: a pure range scale factor
trades against an odometry scale error. Wheel odometry measures length independently:
the ratio of the SLAM path's length to the odometry's over the same stretches is the scale the
map carries, ``lambda``, and ``expected / lambda`` is the range in odometry's metres. This trades
the range scale for the odometry's own scale error (on a Turtlebot3 the wheel radius, ~0.1-1 %),
which is the better known of the two; ``scale=map`` keeps the map's scale instead.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from slam_ann.errors import DataError, ShapeError


@dataclass(frozen=True)
class PathScale:
    """``ratio``: SLAM path length / odometry path length over ``stretches`` stretches of
    ``baseline`` processed scans each (``odometry_m`` metres of odometry in all); ``spread``:
    the std of the ratio over the run's ``blocks`` consecutive parts, divided by sqrt(blocks)
    (a standard error)."""

    ratio: float
    spread: float
    stretches: int
    odometry_m: float
    baseline: int
    blocks: int

    def to_dict(self) -> dict:
        """Plain types."""
        return asdict(self)


def path_scale(
    slam_poses: np.ndarray,
    odom_poses: np.ndarray,
    baseline: int = 3,
    min_step: float = 0.05,
    blocks: int = 4,
) -> PathScale:
    """The scale of ``slam_poses (F, 3)`` against ``odom_poses (F, 3)`` (the same frames, e.g.
    the processed scans), from the translations between frames ``baseline`` apart where the
    odometry moved at least ``min_step * baseline`` m (turning in place says nothing about
    length, and short stretches let scan-matching jitter lengthen the SLAM path). Raises
    ``DataError`` when no stretch qualifies."""
    s = np.asarray(slam_poses, dtype=np.float64)
    o = np.asarray(odom_poses, dtype=np.float64)
    if s.shape != o.shape or s.ndim != 2 or s.shape[1] != 3:
        raise ShapeError(f"need slam and odometry poses (F, 3) alike, got {s.shape}, {o.shape}")
    k = int(baseline)
    if s.shape[0] <= k:
        raise DataError(f"path scale: {s.shape[0]} poses, need more than the baseline {k}")
    ls = np.linalg.norm(s[k:, :2] - s[:-k, :2], axis=1)
    lo = np.linalg.norm(o[k:, :2] - o[:-k, :2], axis=1)
    use = lo >= min_step * k
    if not use.any():
        raise DataError(
            f"path scale: the odometry never moved {min_step * k:g} m over {k} processed scans"
        )
    ratio = float(ls[use].sum() / lo[use].sum())
    parts = [p for p in np.array_split(np.flatnonzero(use), blocks) if p.size]
    per = np.array([ls[p].sum() / lo[p].sum() for p in parts])
    spread = float(per.std(ddof=1) / np.sqrt(len(per))) if len(per) > 1 else float("nan")
    return PathScale(ratio, spread, int(use.sum()), float(lo[use].sum()), k, len(parts))


@dataclass(frozen=True)
class ScaleChoice:
    """The length reference chosen for one iteration: ``reference`` (``map`` or ``odometry``),
    ``z`` the map's disagreement with odometry in standard errors, and ``why`` in words."""

    reference: str
    z: float
    why: str

    def to_dict(self) -> dict:
        """Plain types."""
        return asdict(self)


def choose_scale(est: PathScale, odometry_std: float, z_max: float) -> ScaleChoice:
    """``odometry`` when the SLAM path's length disagrees with the odometry's by more than
    ``z_max`` standard errors, else ``map``. The standard error combines the odometry's own
    length-scale uncertainty ``odometry_std`` (a share: a wheel radius known to ~0.5 %) with the
    ratio's spread over the run's parts (``PathScale.spread``): below that the odometry cannot
    tell the map anything, and the map's scale, which does not wander with wheel slip, is kept."""
    spread = est.spread if np.isfinite(est.spread) else 0.0
    sigma = float(np.hypot(odometry_std, spread))
    z = abs(est.ratio - 1.0) / sigma if sigma > 0 else float("inf")
    if z > z_max:
        return ScaleChoice(
            "odometry",
            z,
            f"the path is {est.ratio:.4f} x the odometry's length, {z:.1f} standard errors "
            f"({sigma:.4f}) from 1, beyond {z_max:g}",
        )
    return ScaleChoice(
        "map",
        z,
        f"the path is {est.ratio:.4f} x the odometry's length, {z:.1f} standard errors "
        f"({sigma:.4f}) from 1, within {z_max:g}: the odometry cannot correct the map's scale",
    )
