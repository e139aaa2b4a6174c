"""From robot-frame metres to grid cell units, for a batch of poses."""

from __future__ import annotations

import torch


def to_cells(points: torch.Tensor, rot: torch.Tensor, shift: torch.Tensor) -> torch.Tensor:
    """Robot-frame ``points (B, 2)`` -> cell units ``(R, B, 2)`` for each of R poses.

    Written elementwise on purpose: a batched matmul with a 2x2 inner product is a poor BLAS call,
    while these four multiply-adds fuse into the caller's loop under ``torch.compile``.
    """
    px, py = points[:, 0], points[:, 1]
    u = px * rot[:, 0, 0, None] + py * rot[:, 1, 0, None] + shift[:, :, 0]
    v = px * rot[:, 0, 1, None] + py * rot[:, 1, 1, None] + shift[:, :, 1]
    return torch.stack([u, v], dim=-1)


def grid_transform(
    poses: torch.Tensor, origin: torch.Tensor, resolution: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-pose affine map into cell units.

    ``poses: (R, 3)`` float64 world poses, ``origin: (2,)`` float64 grid origin (m) ->
    ``rot (R, 2, 2)`` and ``shift (R, 1, 2)`` float32 with ``cells = points @ rot + shift`` for
    robot-frame ``points (B, 2)``. The pose is made grid-relative in float64 first, so float32 keeps
    sub-millimetre precision however far the map lies from the world origin.
    """
    t = ((poses[:, :2] - origin) / resolution).to(torch.float32)
    c = (torch.cos(poses[:, 2]) / resolution).to(torch.float32)
    s = (torch.sin(poses[:, 2]) / resolution).to(torch.float32)
    rot = torch.stack([torch.stack([c, s], -1), torch.stack([-s, c], -1)], -2)
    return rot, t[:, None, :]


def cell_planes(poses: torch.Tensor, points: torch.Tensor, origin: torch.Tensor, resolution):
    """``uv (2, ..., B)`` float32: robot-frame ``points (B, 2)`` seen from ``poses (..., 3)``
    float64 in cell units, x plane then y plane (``grid_transform`` then ``to_cells``, the same
    float operations, for any leading shape). Both planes are one expression,
    ``px * (c, s) + py * (-s, c) + (tx, ty)``, so each operation serves both axes."""
    t = ((poses[..., :2] - origin) / resolution).to(torch.float32)
    th = poses[..., 2]
    cs = (torch.stack([torch.cos(th), torch.sin(th)]) / resolution).to(torch.float32)
    c, s = cs.unbind(0)
    # The point columns made contiguous first (a copy of B pairs): a broadcast product over
    # a stride-2 column runs far slower on the CPU. With the sums in place, 400 replayed MIT
    # CSAIL climb rounds took 120 us a call against 220 us.
    px, py = points.t().contiguous().unbind(0)
    uv = px * cs[..., None]
    uv += py * torch.stack([-s, c])[..., None]
    uv += t.movedim(-1, 0)[..., None]
    return uv
