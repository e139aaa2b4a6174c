"""The one container of filter state: poses, weights and maps of all particles of all trials.

Resampling goes through ``gather``, which moves every per-particle tensor together (no aliasing of
shared particle objects, no weights left misaligned with their maps). Maps are copy-on-write tile
tables over one shared pool (``slam_ann.grid.pool.TileMaps``), so moving a map moves a table row.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from slam_ann.grid.pool import TileMaps
from slam_ann.grid.spec import GridSpec


@dataclass
class FilterState:
    """``poses (K, N, 3)`` float64 world poses; ``log_weights (K, N)`` float64 accumulated
    log-likelihood since the last resampling (GMapping's ``weight``); ``weight_sums (K, N)``
    accumulated over the particle's whole ancestry (GMapping's ``weightSum``, which picks the best
    particle); ``maps``: the ``K * N`` maps (map ``k * N + n`` is particle ``n`` of trial ``k``)."""

    poses: torch.Tensor
    log_weights: torch.Tensor
    weight_sums: torch.Tensor
    maps: TileMaps

    @property
    def grid(self) -> GridSpec:
        """The maps' grid."""
        return self.maps.grid

    @property
    def trials(self) -> int:
        """K."""
        return int(self.poses.shape[0])

    @property
    def particles(self) -> int:
        """N."""
        return int(self.poses.shape[1])

    def gather(self, idx: torch.Tensor, reset: torch.Tensor) -> None:
        """Resample in place: new slot ``n`` of trial ``k`` becomes a copy of particle
        ``idx[k, n]`` (``idx (K, N)`` int64); ``reset (K,)`` bool marks trials whose log-weights
        restart at 0. Maps are shared, not copied: the tile tables are gathered."""
        K, N = idx.shape
        self.poses = torch.gather(self.poses, 1, idx[..., None].expand(K, N, 3))
        self.weight_sums = torch.gather(self.weight_sums, 1, idx)
        lw = torch.gather(self.log_weights, 1, idx)
        self.log_weights = torch.where(reset[:, None], torch.zeros_like(lw), lw)
        self.maps.gather(idx)
