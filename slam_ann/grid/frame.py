"""From robot-frame metres to grid cell units, for a batch of poses."""

from __future__ import annotations

import torch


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
