"""Exact, batched 2-D ray casting in torch against line segments and circles.

A ray ``p + t d`` (``|d| = 1``, ``t >= 0``) meets segment ``a + u e`` (``0 <= u <= 1``) at
``t = (w x e) / (d x e)``, ``u = (w x d) / (d x e)`` with ``w = a - p`` and ``x`` the 2-D cross
product; it meets circle ``|q - c| = r`` at the smallest non-negative root of
``t^2 - 2 (w . d) t + |w|^2 - r^2 = 0`` with ``w = c - p``. Every ray is tested against every
candidate primitive at once, in chunks that bound memory; nothing is approximated, so the result
is exact up to floating point (float64 by default: ~1e-12 m at 10 m).
"""

from __future__ import annotations

import math

import torch

from slam_ann.errors import ShapeError
from slam_ann.geometry import wrap_angle

# Pairs (ray x primitive) per chunk: ~8 float64 temporaries of this size live at once. Small
# enough (1 MB each) to stay in the allocator's cache: fresh large buffers cost page faults.
DEFAULT_CHUNK = 1 << 17
# Elements of the (scans x sectors x segments) culling arrays per chunk.
CULL_CHUNK = 1 << 20


def _segment_hits(
    px: torch.Tensor,
    py: torch.Tensor,
    dx: torch.Tensor,
    dy: torch.Tensor,
    seg: torch.Tensor,
    max_range: float,
) -> torch.Tensor:
    """Ray distances against segments, broadcasting rays ``(..., 1)`` against ``seg (..., K, 4)``
    given as ``(ax, ay, ex, ey)``: start point and direction vector."""
    ax, ay, ex, ey = seg[..., 0], seg[..., 1], seg[..., 2], seg[..., 3]
    wx = ax - px
    wy = ay - py
    denom = dx * ey - dy * ex
    t = (wx * ey - wy * ex) / denom
    u_num = wx * dy - wy * dx
    # 0 <= u <= 1 without dividing: u_num has denom's sign and no larger magnitude. A parallel or
    # zero-length segment (denom = 0) gives t = +-inf or NaN, which the range test rejects.
    hit = (u_num * denom >= 0) & (u_num.abs() <= denom.abs()) & (t >= 0) & (t <= max_range)
    return t.masked_fill_(~hit, math.inf).amin(dim=-1)


def _as_vectors(segments: torch.Tensor) -> torch.Tensor:
    """``(S, 4)`` segments ``(x1, y1, x2, y2)`` as ``(x1, y1, x2 - x1, y2 - y1)``."""
    return torch.cat([segments[:, :2], segments[:, 2:] - segments[:, :2]], dim=1)


def _circle_hits(
    px: torch.Tensor,
    py: torch.Tensor,
    dx: torch.Tensor,
    dy: torch.Tensor,
    circ: torch.Tensor,
    max_range: float,
) -> torch.Tensor:
    """Ray distances against circles ``circ (C, 3)`` ``(cx, cy, r)`` for rays ``(..., 1)``."""
    wx, wy = circ[:, 0] - px, circ[:, 1] - py
    b = wx * dx + wy * dy
    c = wx * wx + wy * wy - circ[:, 2] * circ[:, 2]
    disc = b * b - c
    root = torch.sqrt(torch.clamp(disc, min=0.0))
    near, far = b - root, b + root
    # From outside (c > 0) the near root is the entry; from inside the far root is the exit.
    t = torch.where(near >= 0, near, far)
    hit = (disc >= 0) & (t >= 0) & (t <= max_range)
    return torch.where(hit, t, torch.full_like(t, math.inf)).amin(dim=-1)


def cast_rays(
    origins: torch.Tensor,
    angles: torch.Tensor,
    segments: torch.Tensor,
    max_range: float,
    circles: torch.Tensor | None = None,
    chunk: int = DEFAULT_CHUNK,
) -> torch.Tensor:
    """Distance along each ray to the first segment or circle it meets, brute force.

    ``origins (R, 2)`` m, ``angles (R,)`` rad (world frame), ``segments (S, 4)`` rows
    ``(x1, y1, x2, y2)``, ``circles (C, 3)`` rows ``(cx, cy, r)`` or None. Returns ``(R,)``
    distances in the dtype of ``origins``: ``inf`` where nothing lies within ``max_range``
    (inclusive). Rays are processed ``chunk // S`` at a time.
    """
    if origins.ndim != 2 or origins.shape[1] != 2:
        raise ShapeError(f"origins must be (R, 2), got {tuple(origins.shape)}")
    if angles.shape != origins.shape[:1]:
        raise ShapeError(
            f"angles must be (R,) = {tuple(origins.shape[:1])}, got {tuple(angles.shape)}"
        )
    if segments.ndim != 2 or segments.shape[1] != 4:
        raise ShapeError(f"segments must be (S, 4), got {tuple(segments.shape)}")
    if circles is not None and (circles.ndim != 2 or circles.shape[1] != 3):
        raise ShapeError(f"circles must be (C, 3), got {tuple(circles.shape)}")
    dtype, device = origins.dtype, origins.device
    segments = segments.to(dtype=dtype, device=device)
    R = origins.shape[0]
    vec = _as_vectors(segments)
    out = torch.full((R,), math.inf, dtype=dtype, device=device)
    per = max(1, chunk // max(1, segments.shape[0] + (0 if circles is None else circles.shape[0])))
    for lo in range(0, R, per):
        o, a = origins[lo : lo + per], angles[lo : lo + per].to(dtype)
        px, py = o[:, :1], o[:, 1:]
        dx, dy = torch.cos(a)[:, None], torch.sin(a)[:, None]
        best = out[lo : lo + per]
        if segments.shape[0]:
            best = torch.minimum(best, _segment_hits(px, py, dx, dy, vec[None], max_range))
        if circles is not None and circles.shape[0]:
            circ = circles.to(dtype=dtype, device=device)
            best = torch.minimum(best, _circle_hits(px, py, dx, dy, circ, max_range))
        out[lo : lo + per] = best
    return out


def point_segment_distance(points: torch.Tensor, segments: torch.Tensor) -> torch.Tensor:
    """Euclidean distance from each point to each segment: ``points (P, 2)``,
    ``segments (S, 4)`` -> ``(P, S)``."""
    a, b = segments[None, :, :2], segments[None, :, 2:]
    e = b - a
    w = points[:, None, :] - a
    ee = (e * e).sum(-1)
    u = torch.where(ee > 0, (w * e).sum(-1) / torch.where(ee > 0, ee, torch.ones_like(ee)), 0.0)
    u = u.clamp(0.0, 1.0)
    return torch.linalg.vector_norm(w - u[..., None] * e, dim=-1)


def _arcs(
    centre: torch.Tensor, segments: torch.Tensor, idx: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Mid angle and half-width ``(t, K)`` of the arc that segments ``idx (t, K)`` subtend
    from ``centre (t, 2)``."""
    seg = segments[idx]  # (t, K, 4)
    ca = seg[..., :2] - centre[:, None, :]
    cb = seg[..., 2:] - centre[:, None, :]
    alpha = torch.atan2(ca[..., 1], ca[..., 0])
    span = wrap_angle(torch.atan2(cb[..., 1], cb[..., 0]) - alpha)
    return alpha + 0.5 * span, 0.5 * span.abs()


def _first_true(mask: torch.Tensor, k: int) -> torch.Tensor:
    """Indices of the first ``k`` true entries along the last axis, -1 where there are fewer."""
    order = torch.sort(mask.to(torch.int8), dim=-1, descending=True, stable=True).indices[..., :k]
    return torch.where(torch.gather(mask, -1, order), order, torch.full_like(order, -1))


def cast_scans(
    origins: torch.Tensor,
    angles: torch.Tensor,
    segments: torch.Tensor,
    max_range: float,
    circles: torch.Tensor | None = None,
    oriented: bool = False,
    sector_beams: int = 8,
    chunk: int = DEFAULT_CHUNK,
) -> torch.Tensor:
    """Ray cast whole scans, each beam against only the segments that can lie in its path.

    ``origins (T, B, 2)`` and ``angles (T, B)`` (world frame): beam ``b`` of scan ``t``; the
    origins may differ within a scan (a moving, spinning laser). ``segments (S, 4)``, ``circles
    (C, 3)`` or None. Returns ``(T, B)`` distances, ``inf`` where nothing lies within ``max_range``.

    Exact, not approximate: the result equals ``cast_rays`` against everything. Each scan's beams
    are grouped into sectors of ``sector_beams`` consecutive beams; a sector keeps a segment only
    if the segment comes within ``max_range + spread`` of the scan's origin centroid (``spread``:
    the farthest origin from it) and the angular interval the segment subtends from the centroid,
    widened by ``asin(spread / distance)``, overlaps the sector's beam directions. With
    ``oriented`` (segments of solid polygons, anticlockwise: the obstacle on each segment's left)
    a segment whose outer side faces away from every origin is dropped too: a ray from free space
    cannot meet it before it meets the polygon's near side.
    """
    if origins.ndim != 3 or origins.shape[2] != 2:
        raise ShapeError(f"origins must be (T, B, 2), got {tuple(origins.shape)}")
    if angles.shape != origins.shape[:2]:
        raise ShapeError(
            f"angles must be (T, B) = {tuple(origins.shape[:2])}, got {tuple(angles.shape)}"
        )
    if segments.ndim != 2 or segments.shape[1] != 4:
        raise ShapeError(f"segments must be (S, 4), got {tuple(segments.shape)}")
    dtype, device = origins.dtype, origins.device
    segments = segments.to(dtype=dtype, device=device)
    angles = angles.to(dtype)
    T, B = angles.shape
    S = segments.shape[0]
    out = torch.full((T, B), math.inf, dtype=dtype, device=device)
    if circles is not None and circles.shape[0]:
        circ = circles.to(dtype=dtype, device=device)
        flat = cast_rays(
            origins.reshape(-1, 2), angles.reshape(-1), segments[:0], max_range, circ, chunk
        )
        out = flat.reshape(T, B)
    if S == 0 or T == 0:
        return out
    n_sec = -(-B // sector_beams)
    pad = n_sec * sector_beams - B
    o_sec = torch.cat([origins, origins[:, -1:].expand(T, pad, 2)], 1).reshape(T, n_sec, -1, 2)
    a_sec = torch.cat([angles, angles[:, -1:].expand(T, pad)], 1).reshape(T, n_sec, -1)
    # Each sector's directions as an arc: offsets from its first beam, unwrapped.
    rel = wrap_angle(a_sec - a_sec[..., :1])
    lo_off, hi_off = rel.amin(-1), rel.amax(-1)
    sec_mid = a_sec[..., 0] + 0.5 * (lo_off + hi_off)  # (T, n_sec)
    sec_half = 0.5 * (hi_off - lo_off)
    centre = origins.mean(dim=1)  # (T, 2)
    spread = torch.linalg.vector_norm(origins - centre[:, None], dim=-1).amax(dim=1)  # (T,)
    ex, ey = segments[:, 2] - segments[:, 0], segments[:, 3] - segments[:, 1]
    elen = torch.sqrt(ex * ex + ey * ey).clamp_min(1e-300)
    tol = 1e-9
    res = torch.empty((T, n_sec, o_sec.shape[2]), dtype=dtype, device=device)
    vec = _as_vectors(segments)
    per_cull = max(1, CULL_CHUNK // (4 * S))
    for lo in range(0, T, per_cull):
        hi = min(T, lo + per_cull)
        c, rho = centre[lo:hi], spread[lo:hi, None]
        # Scan level: segments within reach (and, when oriented, facing some origin).
        near = point_segment_distance(c, segments)  # (t, S)
        keep = near <= (max_range + rho) * (1.0 + tol) + tol
        if oriented:
            # Signed distance of the centroid on each segment's outer (right-hand) side.
            side = (
                (c[:, None, 0] - segments[None, :, 0]) * ey
                - (c[:, None, 1] - segments[None, :, 1]) * ex
            ) / elen
            keep &= side >= -rho - tol
        k1 = int(keep.sum(dim=1).max())
        if k1 == 0:
            res[lo:hi] = math.inf
            continue
        idx1 = _first_true(keep, k1)  # (t, k1) segment indices, -1 for padding
        ok1 = idx1 >= 0
        idx1 = idx1.clamp_min(0)
        # Sector level: the segment's arc seen from the centroid, widened for the spread.
        mid, half = _arcs(c, segments, idx1)
        d1 = torch.gather(near, 1, idx1)
        ratio = rho / d1.clamp_min(1e-300)
        widen = torch.where(ratio < 1.0, torch.asin(ratio.clamp(max=1.0)), math.pi)
        gap = wrap_angle(mid[:, None, :] - sec_mid[lo:hi, :, None]).abs()  # (t, n_sec, k1)
        mask = ok1[:, None, :] & (
            gap <= (half + widen)[:, None, :] + sec_half[lo:hi, :, None] + 1e-7
        )
        k = int(mask.sum(dim=-1).max())
        if k == 0:
            res[lo:hi] = math.inf
            continue
        pos = _first_true(mask, k)  # (t, n_sec, k) positions into idx1, -1 for padding
        valid = pos >= 0
        seg_idx = torch.gather(idx1[:, None, :].expand(-1, n_sec, -1), 2, pos.clamp_min(0))
        # Padding entries become zero-length segments, which never register a hit.
        cand = torch.where(
            valid[..., None], vec[seg_idx], torch.zeros((), dtype=dtype, device=device)
        )
        per_hit = max(1, chunk // (n_sec * sector_beams * k))
        for s0 in range(0, hi - lo, per_hit):
            s1 = min(hi - lo, s0 + per_hit)
            o = o_sec[lo + s0 : lo + s1]
            a = a_sec[lo + s0 : lo + s1]
            px, py = o[..., :1], o[..., 1:]
            dx, dy = torch.cos(a)[..., None], torch.sin(a)[..., None]
            res[lo + s0 : lo + s1] = _segment_hits(px, py, dx, dy, cand[s0:s1, :, None], max_range)
    return torch.minimum(out, res.reshape(T, -1)[:, :B])
