"""Beam-endpoint scoring against each particle's match field (GMapping's ``score`` and
``likelihoodAndScore``, Grisetti et al. 2007 eq. 6), all candidates of all particles at once.

For an endpoint ``p`` GMapping searches the ``(2k+1)^2`` window around ``p``'s cell for the nearest
occupied cell and adds ``exp(-|mu|^2 / sigma)`` to the score and ``-|mu|^2 / lsigma`` to the
log-likelihood (``-0.5 / lsigma`` when the window is empty). Here that search is precomputed per
cell (the ``near`` field of ``slam_ann.grid.cells``) and read with one gather per corner.
Departures from GMapping, on purpose: distances are between cell centres, not to each cell's mean
hit point; the "free cell behind the hit" test is dropped; with ``bilinear`` the per-beam values
are interpolated between the four surrounding cell centres, which makes the score continuous in
the pose (what a hill climb with halving steps needs below one cell).

The functions here are pure tensor programs without data-dependent control flow, so
``torch.compile`` can fuse each into one loop (see ``slam_ann.rbpf.kernels``).
"""

from __future__ import annotations

import torch

from slam_ann.grid.cells import NEAR_MASK
from slam_ann.grid.frame import grid_transform, to_cells


def endpoint_values(
    flat_words: torch.Tensor,
    base: torch.Tensor,
    uv: torch.Tensor,
    lut: torch.Tensor,
    width: int,
    height: int,
    bilinear: bool,
) -> torch.Tensor:
    """Sum over beams of a per-cell value read at endpoints.

    ``flat_words: (P*H*W,)`` int16, ``base: (R, 1)`` int64 first cell of each row's map,
    ``uv: (R, B, 2)`` float32 endpoints in cell units, ``lut: (16,)`` float32 value per ``near``.
    Returns ``(R,)`` float32.
    """
    if not bilinear:
        ix = uv[..., 0].floor().clamp(0, width - 1).to(torch.int64)
        iy = uv[..., 1].floor().clamp(0, height - 1).to(torch.int64)
        near = (flat_words[base + iy * width + ix] & NEAR_MASK).to(torch.int64)
        return lut[near].sum(-1)
    u = uv - 0.5  # cell centres sit at integer + 0.5
    x0 = u[..., 0].floor()
    y0 = u[..., 1].floor()
    fx = (u[..., 0] - x0).clamp(0.0, 1.0)
    fy = (u[..., 1] - y0).clamp(0.0, 1.0)
    i = base + y0.clamp(0, height - 2).to(torch.int64) * width + x0.clamp(0, width - 2).to(
        torch.int64
    )
    v00 = lut[(flat_words[i] & NEAR_MASK).to(torch.int64)]
    v10 = lut[(flat_words[i + 1] & NEAR_MASK).to(torch.int64)]
    v01 = lut[(flat_words[i + width] & NEAR_MASK).to(torch.int64)]
    v11 = lut[(flat_words[i + width + 1] & NEAR_MASK).to(torch.int64)]
    bottom = v00 + fx * (v10 - v00)
    top = v01 + fx * (v11 - v01)
    return (bottom + fy * (top - bottom)).sum(-1)


def pose_scores(
    flat_words: torch.Tensor,
    map_ids: torch.Tensor,
    poses: torch.Tensor,
    points: torch.Tensor,
    origin: torch.Tensor,
    resolution: float,
    lut: torch.Tensor,
    width: int,
    height: int,
    bilinear: bool,
) -> torch.Tensor:
    """Score (or log-likelihood, with the matching ``lut``) of each pose against its map.

    ``map_ids: (R,)`` particle whose map each pose reads, ``poses: (R, 3)`` float64,
    ``points: (B, 2)`` float32 robot-frame endpoints -> ``(R,)`` float32.
    """
    rot, shift = grid_transform(poses, origin, resolution)
    uv = to_cells(points, rot, shift)
    base = (map_ids.to(torch.int64) * (width * height))[:, None]
    return endpoint_values(flat_words, base, uv, lut, width, height, bilinear)
