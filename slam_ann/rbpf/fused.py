"""The scan match's scoring written per endpoint, for ``torch.compile`` (``backend=compile``).

The eager programs (``slam_ann.rbpf.likelihood``, ``slam_ann.rbpf.scanmatch``) lay the endpoint
planes and the four corners in leading dimensions, ``(2, ..., B)`` and ``(4, ..., B)``, so that
each eager operation is one contiguous pass serving both axes or all corners. Inductor fuses by
iteration space instead: with those leading dimensions it emits a loop nest per layout and keeps
the planes and indices in memory between them, which compiles the climb into something slower
than the eager one (docs/benchmarks.md, "Tensor path"). Here every intermediate has the
endpoints' own shape ``(..., B)`` (x and y, the four corners, their values), so Inductor fuses
the transform, the corner reads, the bilinear weights and the beam sum into a few vectorised
loops over the endpoints.

The floating-point operations are those of the eager programs, in the same order (the transform
of ``slam_ann.grid.frame.cell_planes``, the clamps of ``slam_ann.grid.cells.clamp_planes``, the
bilinear of ``likelihood.endpoint_values``), so run eagerly these functions return the eager
programs' results bit for bit (a test checks it); compiled, only the beam sum's order differs.
They cover ``match_target: centres``, where a corner's value is one read of a score plane
(``slam_ann.rbpf.plane``) or of ``centre_values`` by the word's target fields; the other targets
decode words per corner and go to the eager programs' functions, which compile as they are.
"""

from __future__ import annotations

import torch

from slam_ann.grid.cells import TARGET_FIELDS, CellAxes, cell_axes
from slam_ann.grid.pool import CELL_BITS
from slam_ann.rbpf import likelihood
from slam_ann.rbpf.scanmatch import climb_round, round_candidates, take_best_move


def endpoint_cells(poses: torch.Tensor, points: torch.Tensor, origin: torch.Tensor, resolution):
    """``(u, v)``, each ``(..., B)`` float32: robot-frame ``points (B, 2)`` seen from ``poses
    (..., 3)`` float64, in cell units (``cell_planes``'s two planes as two tensors)."""
    t = ((poses[..., :2] - origin) / resolution).to(torch.float32)
    th = poses[..., 2]
    c = (torch.cos(th) / resolution).to(torch.float32)[..., None]
    s = (torch.sin(th) / resolution).to(torch.float32)[..., None]
    px, py = points[:, 0], points[:, 1]
    return px * c + py * -s + t[..., 0:1], px * s + py * c + t[..., 1:2]


def corner_cells(u, v, base, width: int, height: int, axes: CellAxes):
    """The bilinear read of endpoints ``u, v (..., B)`` (float32, cell units): ``(fx, fy,
    cells)`` with ``fx, fy (..., B)`` the weights along x and y and ``cells`` the logical word
    indices of the corners (x0, y0), (x0+1, y0), (x0, y0+1), (x0+1, y0+1), each ``(..., B)`` in
    ``axes``' dtype; ``base`` broadcasts against ``u`` (``(..., 1)`` int64 first table entry of
    each row's map). As ``likelihood.corner_reads``, which holds the why."""
    gu, gv = u - 0.5, v - 0.5
    x0 = gu.floor().clamp(0.0, float(width - 2))
    y0 = gv.floor().clamp(0.0, float(height - 2))
    fx = (gu - x0).clamp(0.0, 1.0)
    fy = (gv - y0).clamp(0.0, 1.0)
    cells = axes.cells
    xi = x0.to(cells.dtype)
    yi = y0.to(cells.dtype) + width  # the rows' parts follow the columns' in ``cells``
    first = base.to(cells.dtype) << CELL_BITS
    r0, r1 = cells[yi] + first, cells[yi + 1] + first
    q0, q1 = cells[xi], cells[xi + 1]
    return fx, fy, (r0 + q0, r0 + q1, r1 + q0, r1 + q1)


def _read(tiles, offsets, cell):
    """The pool word (or score-plane value) of logical word ``cell``."""
    return tiles[cell + offsets[cell >> CELL_BITS]]


def bilinear_sum(tiles, offsets, base, u, v, width, height, axes, values, weights=None):
    """``(...,)`` float32: the sum over beams of the bilinear value at endpoints ``u, v (...,
    B)``, each times ``weights`` when given; ``tiles`` a score plane (float32, read as it is) or
    the pool's words with ``values`` their ``centre_values``."""
    fx, fy, cells = corner_cells(u, v, base, width, height, axes)
    if tiles.is_floating_point():
        v00, v10, v01, v11 = (_read(tiles, offsets, c) for c in cells)
    else:
        v00, v10, v01, v11 = (values[_read(tiles, offsets, c) & TARGET_FIELDS] for c in cells)
    row0 = v00 + fx * (v10 - v00)
    row1 = v01 + fx * (v11 - v01)
    out = row0 + fy * (row1 - row0)
    if weights is not None:
        out = out * weights
    return out.sum(-1)


def _covers(tiles, mean_hits: bool, acc, values) -> bool:
    """Whether the per-endpoint form covers this read: ``centres`` (a plane, or words with their
    value table), no accumulators."""
    return acc is None and not mean_hits and (tiles.is_floating_point() or values is not None)


def pose_scores(
    tiles, offsets, map_ids, poses, points, origin, resolution, width, height, tiles_x,
    tiles_per_map, scale, is_score, none, mean_hits=False, acc=None, weights=None, axes=None,
    values=None,
):  # fmt: skip
    """``likelihood.pose_scores`` (same arguments, ``(R,)`` float32), per endpoint."""
    if not _covers(tiles, mean_hits, acc, values):
        return likelihood.pose_scores(
            tiles, offsets, map_ids, poses, points, origin, resolution, width, height, tiles_x,
            tiles_per_map, scale, is_score, none, mean_hits, acc, weights, axes, values,
        )  # fmt: skip
    if axes is None:
        axes = cell_axes(width, tiles_x, height, device=poses.device)
    u, v = endpoint_cells(poses, points, origin, resolution)
    base = (map_ids.to(torch.int64) * tiles_per_map)[:, None]
    return bilinear_sum(tiles, offsets, base, u, v, width, height, axes, values, weights)


def seen_endpoints(
    tiles, offsets, map_ids, poses, points, origin, resolution, width, height, tiles_x,
    tiles_per_map, axes=None,
):  # fmt: skip
    """``likelihood.seen_endpoints`` (same arguments, ``(R, B)`` float32), per endpoint."""
    if axes is None:
        axes = cell_axes(width, tiles_x, height, device=poses.device)
    u, v = endpoint_cells(poses, points, origin, resolution)
    base = (map_ids.to(torch.int64) * tiles_per_map)[:, None]
    cells = corner_cells(u, v, base, width, height, axes)[-1]
    w00, w10, w01, w11 = (_read(tiles, offsets, c) for c in cells)
    return ((w00 != 0) & (w10 != 0) & (w01 != 0) & (w11 != 0)).to(torch.float32)


def round_of_climb(
    tiles, offsets, ids, cur, cur_score, best, steps, refinements, points, origin, resolution,
    width, height, tiles_x, tiles_per_map, scale, iterations, mean_hits=False, acc=None,
    weights=None, start=None, prior=(0.0, 1.0, 1.0), axes=None, values=None, moves=None,
):  # fmt: skip
    """``scanmatch.climb_round`` (same arguments and returns), per endpoint."""
    if not _covers(tiles, mean_hits, acc, values):
        return climb_round(
            tiles, offsets, ids, cur, cur_score, best, steps, refinements, points, origin,
            resolution, width, height, tiles_x, tiles_per_map, scale, iterations, mean_hits,
            acc, weights, start, prior, axes, values, moves,
        )  # fmt: skip
    cand, best, steps, refinements = round_candidates(
        cur, cur_score, best, steps, refinements, moves
    )
    if axes is None:
        axes = cell_axes(width, tiles_x, height, device=cur.device)
    u, v = endpoint_cells(cand, points, origin, resolution)  # (A, 6, B) each
    base = (ids.to(torch.int64) * tiles_per_map)[:, None, None]
    w = None if weights is None else weights[:, None, :]
    scores = bilinear_sum(tiles, offsets, base, u, v, width, height, axes, values, w)  # (A, 6)
    cur, cur_score, keep = take_best_move(
        cand, scores, cur, cur_score, best, refinements, iterations, start, prior
    )
    return cur, cur_score, best, steps, refinements, keep
