"""Map alignment: recover a known rotation and translation of a simulated-looking map."""

from __future__ import annotations

import math

import numpy as np
import pytest

from slam_ann.errors import DataError
from slam_ann.eval.align import align_maps, alignment_from_initial_pose, score_alignment
from slam_ann.eval.config import AlignConfig
from slam_ann.geometry import compose, inverse
from slam_ann.grid.spec import GridSpec, OccupancyMap

RES = 0.05
# An asymmetric floor plan (m): outer walls of a 10 x 7 m room, interior walls and two boxes.
SEGMENTS = np.array(
    [
        [0, 0, 10, 0],
        [10, 0, 10, 7],
        [10, 7, 0, 7],
        [0, 7, 0, 0],
        [3, 0, 3, 4],
        [3, 5.2, 3, 7],
        [6, 7, 6, 3.5],
        [6, 2.5, 8.5, 2.5],
        [1, 5, 2, 5],
        [2, 5, 2, 6],
        [2, 6, 1, 6],
        [1, 6, 1, 5],
        [7.5, 5, 8.8, 5.6],
        [4.2, 1.1, 5.0, 1.1],
    ],
    dtype=np.float64,
)
# Put the walls on truth cell centres (grid origin -0.5 m, 0.05 m cells): a wall exactly on a cell
# boundary would be drawn half a cell off by floor(), a bias of the test map, not of the aligner.
SEGMENTS = SEGMENTS + RES / 2


def _segment_points(segments: np.ndarray, step: float) -> np.ndarray:
    pts = []
    for x0, y0, x1, y1 in segments:
        n = max(2, int(math.hypot(x1 - x0, y1 - y0) / step) + 1)
        f = np.linspace(0.0, 1.0, n)
        pts.append(np.stack([x0 + f * (x1 - x0), y0 + f * (y1 - y0)], axis=1))
    return np.concatenate(pts)


def make_map(world_to_frame: np.ndarray, res: float = RES) -> OccupancyMap:
    """Rasterise SEGMENTS seen in a frame where frame point = compose(world_to_frame, world point).

    Free inside the outer room, occupied on the walls, unknown outside.
    """
    wpts = _segment_points(SEGMENTS, res / 4)
    pts = compose(np.broadcast_to(world_to_frame, (len(wpts), 3)), np.c_[wpts, np.zeros(len(wpts))])
    grid = GridSpec.from_bounds(*pts[:, 0:2].min(0), *pts[:, 0:2].max(0), res, margin=0.5)
    cx, cy = grid.cell_centers()
    inv = inverse(np.asarray(world_to_frame, dtype=np.float64))
    c, s = math.cos(inv[2]), math.sin(inv[2])
    wx, wy = inv[0] + c * cx - s * cy, inv[1] + s * cx + c * cy
    occ = np.full(grid.shape, np.nan, dtype=np.float32)
    occ[(wx > 0) & (wx < 10) & (wy > 0) & (wy < 7)] = 0.0
    ix, iy = grid.world_to_cell(pts[:, 0], pts[:, 1])
    occ[iy, ix] = 1.0
    return OccupancyMap(occ, grid)


@pytest.mark.parametrize(
    "true_pose",
    [
        (0.7, -0.45, math.radians(33.0)),
        (-1.3, 2.1, math.radians(-121.4)),
        (0.2, 0.3, math.radians(178.2)),
        (3.0, -2.0, math.radians(90.13)),
    ],
)
def test_align_recovers_known_transform(true_pose):
    truth = make_map(np.zeros(3))
    # estimate frame: estimate point p maps to truth as compose(true_pose, p)
    estimate = make_map(inverse(np.asarray(true_pose)))
    al = align_maps(estimate, truth, AlignConfig())
    yaw_err = abs((al.pose[2] - true_pose[2] + math.pi) % (2 * math.pi) - math.pi)
    assert math.degrees(yaw_err) < 1.0
    # Translation within one cell, both of the pose itself and of every mapped wall point.
    assert math.hypot(al.pose[0] - true_pose[0], al.pose[1] - true_pose[1]) < RES
    wpts = _segment_points(SEGMENTS, 0.5)
    epts = compose(
        np.broadcast_to(inverse(np.asarray(true_pose)), (len(wpts), 3)),
        np.c_[wpts, np.zeros(len(wpts))],
    )
    back = compose(np.broadcast_to(np.asarray(al.pose), (len(epts), 3)), epts)
    assert np.abs(back[:, :2] - wpts).max() < RES
    assert al.method == "automatic"
    assert al.score > 0.95


def test_initial_pose_alignment_is_exact_and_scored():
    true_pose = np.array([0.4, -0.2, math.radians(12.0)])
    truth = make_map(np.zeros(3))
    estimate = make_map(inverse(true_pose))
    al = alignment_from_initial_pose(estimate, truth, true_pose)
    assert al.method == "initial_pose" and al.pose == tuple(true_pose)
    assert al.score > 0.98
    # A wrong pose scores visibly worse: 0.5 m off leaves most wall cells away from the walls.
    assert score_alignment(estimate, truth, true_pose + np.array([0.5, 0.0, 0.0])) < 0.5


def test_align_deterministic_and_json_round_trip():
    truth = make_map(np.zeros(3))
    estimate = make_map(inverse(np.array([0.3, 0.1, 0.5])))
    a, b = align_maps(estimate, truth), align_maps(estimate, truth)
    assert a == b
    from slam_ann.eval.align import Alignment

    assert Alignment.from_json(a.to_json()) == a


def test_align_needs_occupied_cells():
    truth = make_map(np.zeros(3))
    empty = OccupancyMap(np.zeros((20, 20), np.float32), GridSpec(0.0, 0.0, RES, 20, 20))
    with pytest.raises(DataError, match="occupied cells"):
        align_maps(empty, truth)
