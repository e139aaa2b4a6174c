"""GMapping's odometry motion model (``MotionModel::drawFromMotion``), batched over particles.

Grisetti et al. 2007 sample ``x_t ~ p(x_t | x_{t-1}, u_t)`` (their eq. 5's proposal before
matching): the odometry increment ``delta = odom_{t-1} ⊖ odom_t`` gets independent Gaussian noise
per component, then is composed onto each particle's pose.
"""

from __future__ import annotations

import numpy as np
import torch

from slam_ann.geometry import compose_fields, wrap_angle
from slam_ann.rbpf.config import GMappingConfig


def motion_std(delta, cfg: GMappingConfig):
    """Per-component noise std of GMapping's model. ``delta: (..., 3)`` (a tensor or an array)
    -> ``(..., 3)`` of the same kind.

    x: ``srr|dx| + str|dθ| + 0.3 srr|dy|``; y: ``srr|dy| + str|dθ| + 0.3 srr|dx|``;
    θ: ``stt|dθ| + srt sqrt(dx² + dy²)``.
    """
    xp = torch if isinstance(delta, torch.Tensor) else np
    dx, dy, dth = abs(delta[..., 0]), abs(delta[..., 1]), abs(delta[..., 2])
    sxy = 0.3 * cfg.srr
    sx = cfg.srr * dx + cfg.str * dth + sxy * dy
    sy = cfg.srr * dy + cfg.str * dth + sxy * dx
    sth = cfg.stt * dth + cfg.srt * xp.sqrt(dx * dx + dy * dy)
    return xp.stack([sx, sy, sth], -1)


def sample_motion(poses: torch.Tensor, delta, cfg: GMappingConfig, noise: torch.Tensor):
    """Advance every particle by a noisy odometry increment.

    ``poses: (K, N, 3)`` float64, ``delta: (3,)`` the odometry increment in the previous odometry
    frame (a float64 array or tensor), ``noise: (K, N, 3)`` standard-normal draws (each trial's
    from its own generator, so a batch of trials equals separate runs). Returns ``(K, N, 3)``.
    """
    return motion_step(poses, increment_and_std(delta, cfg, poses.device), noise)


def increment_and_std(delta, cfg: GMappingConfig, device) -> torch.Tensor:
    """``(2, 3)`` float64 on ``device``: the odometry increment ``delta (3,)`` and its noise std
    (``motion_std``)."""
    # The std is a function of the increment alone: on the host, so the increment and its std
    # reach the device as one (2, 3) tensor and the per-reading program stays short.
    d = delta.cpu().numpy() if isinstance(delta, torch.Tensor) else np.asarray(delta, np.float64)
    return torch.as_tensor(np.stack([d, motion_std(d, cfg)]), device=device)


def motion_step(poses: torch.Tensor, mean_std: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
    """``sample_motion`` from tensors alone (a CUDA graph can capture it): ``poses (K, N, 3)``,
    ``mean_std (2, 3)`` from ``increment_and_std``, ``noise (K, N, 3)``; returns ``(K, N, 3)``."""
    mean, std = mean_std.unbind(0)
    dx, dy, dth = (mean + std * noise).unbind(-1)
    return compose_fields(poses, dx, dy, wrap_angle(dth))


def prior_sigma(cfg: GMappingConfig, linear: float, angular: float) -> tuple[float, float]:
    """The motion model's std ``(m, rad)`` for ``linear`` m and ``angular`` rad of motion since
    the last processed scan (``motion_std``'s terms summed over the readings, as GMapping's
    noise accumulates), for the hill climb's ``motion_prior``. Floored at half a cell and half
    the first angular step: a particle that barely moved is still free to move that far."""
    sxy = max(0.5 * cfg.delta, cfg.srr * linear + cfg.str * angular)
    sth = max(0.5 * cfg.astep, cfg.stt * angular + cfg.srt * linear)
    return sxy, sth
