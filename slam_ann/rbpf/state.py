"""The one container of filter state: poses, weights and maps of all particles of all trials.

Resampling goes through ``gather``, which moves every per-particle tensor together (no aliasing of
shared particle objects, no weights left misaligned with their maps).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from slam_ann.grid.spec import GridSpec


def zero_words(shape: tuple[int, ...], device: torch.device) -> torch.Tensor:
    """A zeroed int16 tensor. On CPU it comes from calloc'd numpy memory, so pages nobody writes
    cost no RAM (an empty cell is the all-zero word, see ``slam_ann.grid.cells``)."""
    if device.type == "cpu":
        return torch.from_numpy(np.zeros(shape, dtype=np.int16))
    return torch.zeros(shape, dtype=torch.int16, device=device)


@dataclass
class FilterState:
    """``poses (K, N, 3)`` float64 world poses; ``log_weights (K, N)`` float64 accumulated
    log-likelihood since the last resampling (GMapping's ``weight``); ``weight_sums (K, N)``
    accumulated over the particle's whole ancestry (GMapping's ``weightSum``, which picks the best
    particle); ``words (K, N, H, W)`` int16 maps; ``grid`` their geometry; ``used`` the cell box
    ``(ix0, iy0, ix1, iy1)`` (exclusive ends) any scan has touched."""

    poses: torch.Tensor
    log_weights: torch.Tensor
    weight_sums: torch.Tensor
    words: torch.Tensor
    grid: GridSpec
    used: tuple[int, int, int, int] | None = None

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
        ``idx[k, n]``. ``idx (K, N)`` must keep survivors in their own slots
        (``resample.keep_survivors_in_place``); ``reset (K,)`` bool marks trials whose
        log-weights restart at 0. Maps are copied only inside the used box, map by map from views,
        so no temporary copy of a map is ever made.
        """
        K, N = idx.shape
        self.poses = torch.gather(self.poses, 1, idx[..., None].expand(K, N, 3))
        self.weight_sums = torch.gather(self.weight_sums, 1, idx)
        lw = torch.gather(self.log_weights, 1, idx)
        self.log_weights = torch.where(reset[:, None], torch.zeros_like(lw), lw)
        slots = torch.arange(N, device=idx.device).expand(K, N)
        moved = idx != slots
        if not bool(moved.any()) or self.used is None:
            return
        kk, dst = torch.nonzero(moved, as_tuple=True)
        src = idx[kk, dst]
        x0, y0, x1, y1 = self.used
        for k, d, s in zip(kk.tolist(), dst.tolist(), src.tolist(), strict=True):
            self.words[k, d, y0:y1, x0:x1].copy_(self.words[k, s, y0:y1, x0:x1])
