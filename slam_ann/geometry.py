"""SE(2) pose algebra: the one owner of angle wrapping, composition and circular means.

Every function takes torch tensors or numpy arrays (and returns the same kind); poses are
``(..., 3)`` ``(x, y, yaw)`` in metres and radians with any leading batch shape.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch

Array = Any  # torch.Tensor or np.ndarray: the functions below dispatch on the type


def _xp(a: Array):
    return torch if isinstance(a, torch.Tensor) else np


def _stack(xp, parts, axis: int = -1):
    return xp.stack(parts, axis) if xp is np else xp.stack(parts, dim=axis)


def wrap_angle(theta: Array) -> Array:
    """Wrap angles to [-pi, pi). ``theta``: any shape, radians."""
    return (theta + math.pi) % (2.0 * math.pi) - math.pi


def _fields(a: Array):
    """``(x, y, yaw)`` views of poses ``a (..., 3)``: one operation on a tensor, where three
    indexings would be three (a tensor program's per-reading motion step counts them)."""
    return a.unbind(-1) if isinstance(a, torch.Tensor) else tuple(np.moveaxis(a, -1, 0))


def compose(a: Array, b: Array) -> Array:
    """Pose composition a ⊕ b (b expressed in a's frame). ``a, b: (..., 3)`` broadcastable."""
    return compose_fields(a, *_fields(b))


def compose_fields(a: Array, bx: Array, by: Array, bth: Array) -> Array:
    """``compose(a, b)`` with ``b`` given as its fields ``(x, y, yaw)``, each ``(...)``."""
    xp = _xp(a)
    ax, ay, ath = _fields(a)
    c, s = xp.cos(ath), xp.sin(ath)
    x = ax + c * bx - s * by
    y = ay + s * bx + c * by
    return _stack(xp, [x, y, wrap_angle(ath + bth)])


def relative(a: Array, b: Array) -> Array:
    """Relative pose a ⊖ b: b expressed in a's frame, so ``compose(a, relative(a, b)) == b``.

    ``a, b: (..., 3)`` broadcastable.
    """
    xp = _xp(a)
    c, s = xp.cos(a[..., 2]), xp.sin(a[..., 2])
    dx, dy = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
    return _stack(xp, [c * dx + s * dy, -s * dx + c * dy, wrap_angle(b[..., 2] - a[..., 2])])


def inverse(a: Array) -> Array:
    """Inverse pose: ``compose(a, inverse(a))`` is the identity. ``a: (..., 3)``."""
    xp = _xp(a)
    c, s = xp.cos(a[..., 2]), xp.sin(a[..., 2])
    x = -(c * a[..., 0] + s * a[..., 1])
    y = s * a[..., 0] - c * a[..., 1]
    return _stack(xp, [x, y, wrap_angle(-a[..., 2])])


def transform_points(pose: Array, points: Array) -> Array:
    """Map points from a pose's local frame to the world.

    ``pose: (..., 3)``, ``points: (..., P, 2)``.

    The pose's batch shape broadcasts against the points' leading dimensions; returns (..., P, 2).
    """
    xp = _xp(points)
    c = xp.cos(pose[..., 2])[..., None]
    s = xp.sin(pose[..., 2])[..., None]
    px, py = points[..., 0], points[..., 1]
    x = pose[..., 0][..., None] + c * px - s * py
    y = pose[..., 1][..., None] + s * px + c * py
    return _stack(xp, [x, y])


def circular_mean(theta: Array, weights: Array | None = None, axis: int = -1) -> Array:
    """Weighted circular mean ``atan2(Σ w sin θ, Σ w cos θ)`` along ``axis``."""
    xp = _xp(theta)
    if weights is None:
        weights = xp.ones_like(theta)
    if xp is np:
        return np.arctan2((weights * np.sin(theta)).sum(axis), (weights * np.cos(theta)).sum(axis))
    return torch.atan2((weights * theta.sin()).sum(axis), (weights * theta.cos()).sum(axis))


def interpolate_poses(stamps: np.ndarray, poses: np.ndarray, query: np.ndarray) -> np.ndarray:
    """Linear pose interpolation (yaw along the shortest arc), clamped at both ends.

    ``stamps: (T,)`` increasing seconds, ``poses: (T, 3)``, ``query: (Q,)`` -> ``(Q, 3)``.
    """
    stamps = np.asarray(stamps, dtype=np.float64)
    poses = np.asarray(poses, dtype=np.float64)
    query = np.asarray(query, dtype=np.float64)
    if len(stamps) == 1:
        return np.repeat(poses[:1], len(query), axis=0)
    idx = np.clip(np.searchsorted(stamps, query, side="right") - 1, 0, len(stamps) - 2)
    t0, t1 = stamps[idx], stamps[idx + 1]
    span = np.where(t1 > t0, t1 - t0, 1.0)
    f = np.clip((query - t0) / span, 0.0, 1.0)
    p0, p1 = poses[idx], poses[idx + 1]
    dyaw = wrap_angle(p1[:, 2] - p0[:, 2])
    out = np.empty((len(query), 3))
    out[:, :2] = p0[:, :2] + f[:, None] * (p1[:, :2] - p0[:, :2])
    out[:, 2] = wrap_angle(p0[:, 2] + f * dyaw)
    return out
