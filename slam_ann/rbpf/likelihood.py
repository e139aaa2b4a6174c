"""Beam-endpoint scoring against each particle's match field (GMapping's ``score`` and
``likelihoodAndScore``, Grisetti et al. 2007 eq. 6), all candidates of all particles at once.

For an endpoint ``p`` GMapping searches the ``(2k+1)^2`` window around ``p``'s cell for an
occupied cell and, with ``mu`` the offset from ``p`` to that cell's mean hit point, adds
``exp(-|mu|^2 / sigma)`` to the score and ``-|mu|^2 / lsigma`` to the log-likelihood
(``-0.5 / lsigma`` when the window holds none). Here the search is precomputed per cell (the
target point of ``slam_ann.grid.cells``: the occupied cell's mean hit point nearest to the cell's
centre) and read with one gather. Departures from GMapping, on purpose: the target is chosen by
distance to the cell centre, not to ``p``; the "free cell behind the hit" test is dropped.

The functions here are pure tensor programs without data-dependent control flow, so
``torch.compile`` can fuse them (see ``slam_ann.rbpf.kernels``).
"""

from __future__ import annotations

import torch

from slam_ann.grid.cells import SUBCELL, TARGET_BIT, flat_index
from slam_ann.grid.frame import grid_transform, to_cells


def endpoint_values(
    flat_words: torch.Tensor,
    base: torch.Tensor,
    uv: torch.Tensor,
    width: int,
    height: int,
    tiles_x: int,
    scale: float,
    is_score: bool,
    none: float,
) -> torch.Tensor:
    """Sum over beams of the per-endpoint value.

    ``flat_words (P*MW,)`` int32, ``base (R, 1)`` int64 first word of each row's map,
    ``uv (R, B, 2)`` float32 endpoints in cell units. With ``d2`` the squared distance (cells^2)
    to the endpoint cell's target, a beam adds ``exp(scale * d2)`` (``is_score``) or
    ``scale * d2``, and ``none`` without a target. Returns ``(R,)`` float32.
    """
    fx = uv[..., 0].floor().clamp(0, width - 1)
    fy = uv[..., 1].floor().clamp(0, height - 1)
    w = flat_words[base + flat_index(fx.to(torch.int64), fy.to(torch.int64), tiles_x)]
    has = (w & TARGET_BIT) != 0
    tx = (((w >> 8) & 0xFF) ^ 0x80) - 0x80
    ty = ((w & 0xFF) ^ 0x80) - 0x80
    dx = uv[..., 0] - (fx + 0.5 + tx.to(torch.float32) / SUBCELL)
    dy = uv[..., 1] - (fy + 0.5 + ty.to(torch.float32) / SUBCELL)
    d2 = dx * dx + dy * dy
    value = torch.exp(scale * d2) if is_score else scale * d2
    return torch.where(has, value, torch.full_like(value, none)).sum(-1)


def pose_scores(
    flat_words: torch.Tensor,
    map_ids: torch.Tensor,
    poses: torch.Tensor,
    points: torch.Tensor,
    origin: torch.Tensor,
    resolution: float,
    width: int,
    height: int,
    tiles_x: int,
    map_words: int,
    scale: float,
    is_score: bool,
    none: float,
) -> torch.Tensor:
    """Score (``is_score``) or log-likelihood of each pose against its particle's map.

    ``map_ids: (R,)``, ``poses: (R, 3)`` float64, ``points: (B, 2)`` float32 robot-frame endpoints,
    ``origin (2,)`` float64 -> ``(R,)`` float32.
    """
    rot, shift = grid_transform(poses, origin, resolution)
    uv = to_cells(points, rot, shift)
    base = (map_ids.to(torch.int64) * map_words)[:, None]
    return endpoint_values(flat_words, base, uv, width, height, tiles_x, scale, is_score, none)
