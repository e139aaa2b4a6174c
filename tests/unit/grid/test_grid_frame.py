"""The planar cell transform computes, bit for bit, what the per-pose affine map computes (the
C kernels' frames come from ``grid_transform``, the tensor programs' from ``cell_planes``)."""

from __future__ import annotations

import torch

from slam_ann.grid.frame import cell_planes, grid_transform, to_cells


def test_cell_planes_equal_the_affine_map_bit_for_bit():
    g = torch.Generator().manual_seed(4)
    # Poses far from the grid origin and all headings; points out to 80 m.
    poses = torch.rand(50, 3, generator=g, dtype=torch.float64) * torch.tensor(
        [200.0, 150.0, 2 * torch.pi], dtype=torch.float64
    ) - torch.tensor([100.0, 75.0, torch.pi], dtype=torch.float64)
    points = (torch.rand(400, 2, generator=g) - 0.5) * 160.0
    origin = torch.tensor([-123.4, -56.7], dtype=torch.float64)
    rot, shift = grid_transform(poses, origin, 0.05)
    want = to_cells(points, rot, shift)  # (R, B, 2)
    got = cell_planes(poses, points, origin, 0.05)  # (2, R, B)
    assert got.shape == (2, 50, 400) and got.dtype == torch.float32
    assert torch.equal(got.movedim(0, -1), want)
    # Any leading shape: (A, 6) candidates read as the (A * 6) poses they are.
    many = cell_planes(poses.view(10, 5, 3), points, origin, 0.05)
    assert torch.equal(many.reshape(2, 50, 400), got)
