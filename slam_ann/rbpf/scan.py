"""Turn one laser scan into pose-independent robot-frame geometry the filter can batch over.

Every particle sees the same scan from its own pose, so endpoints and ray sample points are
computed once per scan in the robot frame (at the scan's stamp) and mapped by each particle's pose
inside the batched kernels. A spinning head (LDS-01) takes beam ``b`` at ``b * time_increment``
after the stamp; with ``deskew`` the robot's motion over that time (constant velocity from the
last odometry interval) is undone so a turning robot's scan is not smeared.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from slam_ann.errors import ShapeError
from slam_ann.geometry import compose
from slam_ann.io.log import LaserInfo
from slam_ann.rbpf.config import GMappingConfig


@dataclass(frozen=True, eq=False)
class PreparedScan:
    """One scan's robot-frame geometry (float32, on the filter's device).

    ``match_points (Bm, 2)``: endpoints of beams used for matching and weighting (valid, at most
    ``max_urange``, every ``(lskip+1)``-th beam). ``free_points (L, 2)``: samples along every valid
    beam (range clipped to ``max_urange``), one per cell length, the endpoint excluded, beam by
    beam; ``free_beams (L,)`` int32: the beam of each (GMapping's per-beam counting).
    ``hit_points (Bh, 2)``: endpoints of valid beams shorter than ``max_urange``.
    ``extent_points (E, 2)``: ray origins and (clipped) ends of every valid beam; every cell the
    scan touches lies in their bounding box. ``reach (float)``: the longest ray (m) from the robot
    origin.
    """

    match_points: torch.Tensor
    free_points: torch.Tensor
    hit_points: torch.Tensor
    extent_points: torch.Tensor
    reach: float
    free_beams: torch.Tensor | None = None


def beam_offsets(
    num_beams: int, time_increment: float, velocity: np.ndarray | None, deskew: bool
) -> np.ndarray:
    """``(B, 3)`` robot pose at each beam's time relative to the stamp (constant velocity).

    ``velocity``: ``(3,)`` (vx, vy, wz) in the robot frame, or None (no motion known).
    """
    offs = np.zeros((num_beams, 3))
    if deskew and velocity is not None and time_increment > 0:
        tau = np.arange(num_beams) * time_increment
        offs = tau[:, None] * np.asarray(velocity, dtype=np.float64)[None, :]
    return offs


def prepare_scan(
    ranges: np.ndarray,
    angles: np.ndarray,
    laser: LaserInfo,
    cfg: GMappingConfig,
    velocity: np.ndarray | None = None,
    device: torch.device | str = "cpu",
) -> PreparedScan:
    """Build a ``PreparedScan`` from raw readings.

    ``ranges (B,)`` metres (0.0, NaN, inf and readings above ``max_range`` or outside the laser's
    band are skipped, as GMapping's ``registerScan`` does), ``angles (B,)`` rad in the laser frame,
    ``velocity (3,)`` robot-frame (vx, vy, wz) for de-skewing or None.
    """
    r = np.asarray(ranges, dtype=np.float64)
    a = np.asarray(angles, dtype=np.float64)
    if r.shape != a.shape or r.ndim != 1:
        raise ShapeError(f"scan ranges {r.shape} and beam angles {a.shape} must be equal (B,)")
    max_range = min(cfg.max_range, laser.range_max) if laser.range_max > 0 else cfg.max_range
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(r) & (r > 0) & (r >= laser.range_min) & (r <= max_range)
    offs = beam_offsets(len(r), laser.time_increment, velocity, cfg.deskew)
    # Laser pose at each beam's time, in the robot frame at the stamp.
    lpose = compose(offs, np.asarray(laser.mount, dtype=np.float64)[None, :])
    rr = np.where(valid, r, 0.0)
    clipped = np.minimum(rr, cfg.max_urange)
    ca, sa = np.cos(lpose[:, 2] + a), np.sin(lpose[:, 2] + a)
    ends = np.stack([lpose[:, 0] + clipped * ca, lpose[:, 1] + clipped * sa], axis=1)
    hit = valid & (rr < cfg.max_urange)
    use = valid & (rr <= cfg.max_urange) & (np.arange(len(r)) % (cfg.lskip + 1) == 0)

    # Free samples: n_b = ceil(length / delta) points at t = j / n_b, j = 0 .. n_b - 1 (the ray's
    # origin included, its endpoint excluded, as GMapping's grid line).
    n = np.where(valid, np.ceil(clipped / cfg.delta).astype(np.int64), 0)
    beam = np.repeat(np.arange(len(r)), n)
    first = np.repeat(np.cumsum(n) - n, n)
    j = np.arange(int(n.sum())) - first
    t = j / np.maximum(n[beam], 1)
    origins = lpose[beam, :2]
    free = origins + t[:, None] * (ends[beam] - origins)
    reach = float(np.max(np.hypot(ends[:, 0], ends[:, 1]), initial=0.0)) if valid.any() else 0.0

    def tensor(x: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(np.ascontiguousarray(x, dtype=np.float32), device=device)

    extent = np.concatenate([lpose[[0, -1], :2], ends[valid]])
    beams = torch.as_tensor(beam.astype(np.int32), device=device)
    return PreparedScan(
        tensor(ends[use]), tensor(free), tensor(ends[hit]), tensor(extent), reach, beams
    )
