import math

import numpy as np
import torch

from slam_ann.geometry import (
    circular_mean,
    compose,
    interpolate_poses,
    inverse,
    relative,
    transform_points,
    wrap_angle,
)


def test_wrap_angle_range_and_identity():
    theta = torch.linspace(-20, 20, 1001, dtype=torch.float64)
    w = wrap_angle(theta)
    assert torch.all(w >= -math.pi) and torch.all(w < math.pi)
    assert torch.allclose(torch.sin(w), torch.sin(theta), atol=1e-12)
    assert torch.allclose(torch.cos(w), torch.cos(theta), atol=1e-12)


def test_compose_relative_inverse_round_trip():
    g = torch.Generator().manual_seed(0)
    a = torch.randn(50, 3, generator=g, dtype=torch.float64) * 3
    b = torch.randn(50, 3, generator=g, dtype=torch.float64) * 3
    c = compose(a, relative(a, b))
    assert torch.allclose(c[:, :2], b[:, :2], atol=1e-12)
    assert torch.allclose(
        wrap_angle(c[:, 2] - b[:, 2]), torch.zeros(50, dtype=torch.float64), atol=1e-12
    )
    ident = compose(a, inverse(a))
    assert torch.allclose(ident, torch.zeros_like(ident), atol=1e-12)


def test_compose_known_value_numpy():
    a = np.array([1.0, 2.0, math.pi / 2])
    b = np.array([1.0, 0.0, 0.0])
    np.testing.assert_allclose(compose(a, b), [1.0, 3.0, math.pi / 2], atol=1e-12)


def test_transform_points_matches_compose():
    pose = torch.tensor([0.5, -1.0, 0.3], dtype=torch.float64)
    pts = torch.tensor([[1.0, 0.0], [0.0, 2.0]], dtype=torch.float64)
    out = transform_points(pose, pts)
    for p, o in zip(pts, out, strict=True):
        ref = compose(pose, torch.cat([p, torch.zeros(1, dtype=torch.float64)]))
        assert torch.allclose(o, ref[:2], atol=1e-12)


def test_circular_mean_across_the_cut():
    theta = torch.tensor([math.pi - 0.1, -math.pi + 0.1], dtype=torch.float64)
    m = circular_mean(theta)
    assert abs(abs(float(m)) - math.pi) < 1e-9


def test_interpolate_poses_shortest_arc():
    stamps = np.array([0.0, 1.0])
    poses = np.array([[0.0, 0.0, math.pi - 0.2], [2.0, 0.0, -math.pi + 0.2]])
    out = interpolate_poses(stamps, poses, np.array([0.5, -1.0, 2.0]))
    np.testing.assert_allclose(out[0, :2], [1.0, 0.0])
    assert abs(abs(out[0, 2]) - math.pi) < 1e-9
    np.testing.assert_allclose(out[1], poses[0])
    np.testing.assert_allclose(out[2], poses[1])
