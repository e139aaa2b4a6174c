"""The one container of filter state: poses, weights and maps of all particles of all trials.

Resampling goes through ``gather``, which moves every per-particle tensor together (no aliasing of
shared particle objects, no weights left misaligned with their maps).
"""

from __future__ import annotations

import mmap
from dataclasses import dataclass

import numpy as np
import torch

from slam_ann.grid.spec import GridSpec


def zero_words(shape: tuple[int, ...], device: torch.device) -> torch.Tensor:
    """A zeroed int32 tensor. On CPU it is an anonymous memory mapping: page aligned, so a 4 KiB
    tile is exactly one page, and pages nobody writes cost no RAM (an empty cell is the all-zero
    word, see ``slam_ann.grid.cells``)."""
    if device.type == "cpu":
        count = int(np.prod(shape))
        buf = mmap.mmap(-1, max(1, count) * 4, flags=mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS)
        return torch.from_numpy(np.frombuffer(buf, dtype=np.int32, count=count).reshape(shape))
    return torch.zeros(shape, dtype=torch.int32, device=device)


@dataclass
class FilterState:
    """``poses (K, N, 3)`` float64 world poses; ``log_weights (K, N)`` float64 accumulated
    log-likelihood since the last resampling (GMapping's ``weight``); ``weight_sums (K, N)``
    accumulated over the particle's whole ancestry (GMapping's ``weightSum``, which picks the best
    particle); ``words (K, N, MW)`` int32 tiled maps; ``tile_mask (K, N, TT)`` bool, the tiles each
    map has written; ``grid`` their geometry."""

    poses: torch.Tensor
    log_weights: torch.Tensor
    weight_sums: torch.Tensor
    words: torch.Tensor
    tile_mask: torch.Tensor
    grid: GridSpec

    @property
    def trials(self) -> int:
        """K."""
        return int(self.poses.shape[0])

    @property
    def particles(self) -> int:
        """N."""
        return int(self.poses.shape[1])

    def gather(self, idx: torch.Tensor, reset: torch.Tensor, copy_tiles) -> None:
        """Resample in place: new slot ``n`` of trial ``k`` becomes a copy of particle
        ``idx[k, n]``. ``idx (K, N)`` must keep survivors in their own slots
        (``resample.keep_survivors_in_place``), so copies only read survivors; ``reset (K,)`` bool
        marks trials whose log-weights restart at 0. A map copy moves only the tiles either map
        has written, through ``copy_tiles(words (P, MW), dst, src, tiles)``.
        """
        K, N = idx.shape
        self.poses = torch.gather(self.poses, 1, idx[..., None].expand(K, N, 3))
        self.weight_sums = torch.gather(self.weight_sums, 1, idx)
        lw = torch.gather(self.log_weights, 1, idx)
        self.log_weights = torch.where(reset[:, None], torch.zeros_like(lw), lw)
        moved = idx != torch.arange(N, device=idx.device).expand(K, N)
        if not bool(moved.any()):
            return
        kk, dst = torch.nonzero(moved, as_tuple=True)
        src = idx[kk, dst]
        maps = self.words.view(K * N, -1)
        for k, d, s in zip(kk.tolist(), dst.tolist(), src.tolist(), strict=True):
            sel = torch.nonzero(self.tile_mask[k, s] | self.tile_mask[k, d]).flatten()
            copy_tiles(maps, k * N + d, k * N + s, sel)
            self.tile_mask[k, d] |= self.tile_mask[k, s]
