"""Timing of MapScore and automatic map alignment on a building-sized map; prints JSON.

    python benchmarks/eval.py                 # ~1000 x 500 cells (50 x 25 m at 0.05 m)
    python benchmarks/eval.py --scale 0.5     # a quarter of the cells, for a quick check

The map is generated in code (outer walls, a corridor of rooms, random boxes; fixed seed); the
estimate is the same floor plan drawn in a rotated and shifted frame, so the alignment error is
reported too.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import time

import numpy as np

from slam_ann.eval.align import align_maps
from slam_ann.eval.map_score import map_score
from slam_ann.geometry import compose, inverse
from slam_ann.grid.spec import GridSpec, OccupancyMap

RES = 0.05


def floor_plan(width_m: float, height_m: float, rng: np.random.Generator) -> np.ndarray:
    """Wall segments ``(S, 4)`` ``x0 y0 x1 y1`` (m) of a building: outer walls, rooms, boxes."""
    w, h = width_m, height_m
    segs = [[0, 0, w, 0], [w, 0, w, h], [w, h, 0, h], [0, h, 0, 0]]
    cy = h / 2
    segs += [[0, cy - 1, w, cy - 1], [0, cy + 1, w, cy + 1]]  # a 2 m corridor
    x = 0.0
    while x < w - 4:
        x += rng.uniform(3.0, 6.0)
        segs += [[x, 0, x, cy - 1], [x, cy + 1, x, h]]
    for _ in range(int(w * h / 40)):
        bx, by, s = rng.uniform(0.5, w - 1.5), rng.uniform(0.5, h - 1.5), rng.uniform(0.3, 1.0)
        segs += [
            [bx, by, bx + s, by],
            [bx + s, by, bx + s, by + s],
            [bx + s, by + s, bx, by + s],
            [bx, by + s, bx, by],
        ]
    return np.asarray(segs, dtype=np.float64) + RES / 2


def rasterise(segs: np.ndarray, world_to_frame: np.ndarray, w: float, h: float) -> OccupancyMap:
    """The plan drawn in a frame (frame point = world_to_frame ⊕ world point): walls occupied,
    inside free, outside unknown."""
    pts = []
    for x0, y0, x1, y1 in segs:
        n = max(2, int(math.hypot(x1 - x0, y1 - y0) / (RES / 4)) + 1)
        f = np.linspace(0, 1, n)
        pts.append(np.stack([x0 + f * (x1 - x0), y0 + f * (y1 - y0)], axis=1))
    wp = np.concatenate(pts)
    fp = compose(np.broadcast_to(world_to_frame, (len(wp), 3)), np.c_[wp, np.zeros(len(wp))])
    grid = GridSpec.from_bounds(*fp[:, :2].min(0), *fp[:, :2].max(0), RES, margin=0.5)
    cx, cy = grid.cell_centers()
    inv = inverse(world_to_frame)
    c, s = math.cos(inv[2]), math.sin(inv[2])
    wx, wy = inv[0] + c * cx - s * cy, inv[1] + s * cx + c * cy
    occ = np.full(grid.shape, np.nan, np.float32)
    occ[(wx > 0) & (wx < w) & (wy > 0) & (wy < h)] = 0.0
    ix, iy = grid.world_to_cell(fp[:, 0], fp[:, 1])
    occ[iy, ix] = 1.0
    return OccupancyMap(occ, grid)


def main() -> None:
    """Run the benchmark and print one JSON object."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scale", type=float, default=1.0, help="linear size factor (1: 50 x 25 m)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    w, h = 50.0 * args.scale, 25.0 * args.scale
    rng = np.random.default_rng(args.seed)
    segs = floor_plan(w, h, rng)
    truth = rasterise(segs, np.zeros(3), w, h)
    true_pose = np.array([1.7, -2.3, math.radians(37.3)])
    est = rasterise(segs, inverse(true_pose), w, h)

    def best_of(fn):
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            out = fn()
            times.append(time.perf_counter() - t0)
        return out, min(times)

    score, t_score = best_of(lambda: map_score(est, truth, estimate_to_truth=tuple(true_pose)))
    al, t_align = best_of(lambda: align_maps(est, truth))
    yaw_err = math.degrees(abs((al.pose[2] - true_pose[2] + math.pi) % (2 * math.pi) - math.pi))
    print(
        json.dumps(
            {
                "benchmark": "eval",
                "truth_cells_hw": list(truth.grid.shape),
                "estimate_cells_hw": list(est.grid.shape),
                "occupied_cells_estimate": int((est.occupancy > 0.65).sum()),
                "map_score_s": round(t_score, 4),
                "align_maps_s": round(t_align, 4),
                "mapscore_overall_at_true_pose": round(score.overall, 6),
                "align_yaw_err_deg": round(yaw_err, 4),
                "align_trans_err_cells": round(
                    math.hypot(al.pose[0] - true_pose[0], al.pose[1] - true_pose[1]) / RES, 3
                ),
                "align_score": round(al.score, 4),
                "repeats": args.repeats,
                "machine": platform.processor() or platform.machine(),
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
