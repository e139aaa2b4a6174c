import math

import torch

from slam_ann.rbpf.config import GMappingConfig
from slam_ann.rbpf.motion import motion_std, sample_motion


def test_motion_std_is_gmappings_formula():
    cfg = GMappingConfig(srr=0.1, srt=0.2, str=0.3, stt=0.4)
    d = torch.tensor([0.5, -0.2, 0.3], dtype=torch.float64)
    s = motion_std(d, cfg)
    assert math.isclose(s[0], 0.1 * 0.5 + 0.3 * 0.3 + 0.03 * 0.2, rel_tol=1e-12)
    assert math.isclose(s[1], 0.1 * 0.2 + 0.3 * 0.3 + 0.03 * 0.5, rel_tol=1e-12)
    assert math.isclose(s[2], 0.4 * 0.3 + 0.2 * math.hypot(0.5, 0.2), rel_tol=1e-12)


def test_sampled_increments_match_configured_moments():
    # From the identity pose the sampled pose *is* the noisy increment: its mean must be the
    # odometry increment and its std GMapping's per-component std. Six moments are checked, so
    # each gets 4 standard errors (family-wise false-alarm rate 4e-4 under the model).
    cfg = GMappingConfig(srr=0.1, srt=0.2, str=0.1, stt=0.2)
    n = 40_000
    delta = torch.tensor([0.3, 0.05, 0.2], dtype=torch.float64)
    g = torch.Generator().manual_seed(7)
    noise = torch.randn(1, n, 3, generator=g, dtype=torch.float64)
    poses = sample_motion(torch.zeros(1, n, 3, dtype=torch.float64), delta, cfg, noise)[0]
    std = motion_std(delta, cfg)
    for c in range(3):
        se_mean = std[c] / math.sqrt(n)
        se_std = std[c] / math.sqrt(2 * (n - 1))
        assert abs(poses[:, c].mean() - delta[c]) < 4 * se_mean
        assert abs(poses[:, c].std() - std[c]) < 4 * se_std


def test_noise_is_composed_in_the_previous_frame():
    cfg = GMappingConfig(srr=0.0, srt=0.0, str=0.0, stt=0.0)
    start = torch.tensor([[[1.0, 2.0, math.pi / 2]]], dtype=torch.float64)
    out = sample_motion(
        start,
        torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64),
        cfg,
        torch.zeros(1, 1, 3, dtype=torch.float64),
    )
    assert torch.allclose(out, torch.tensor([[[1.0, 3.0, math.pi / 2]]], dtype=torch.float64))
