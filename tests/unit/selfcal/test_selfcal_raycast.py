"""Grid ray traversal against a hand-made grid: the cell it stops in, where, and why."""

from __future__ import annotations

import numpy as np
import pytest

from slam_ann.errors import ShapeError
from slam_ann.grid.spec import GridSpec
from slam_ann.selfcal.raycast import HIT, NO_HIT, OUTSIDE, UNKNOWN, cast_grid

RES = 0.1


def _grid():
    # 10 x 10 cells of 0.1 m from (0, 0); a wall in column 7; all known but column 9's top half.
    g = GridSpec(0.0, 0.0, RES, 10, 10)
    occ = np.zeros(g.shape, dtype=bool)
    occ[:, 7] = True
    known = np.ones(g.shape, dtype=bool)
    known[5:, 9] = False
    return g, occ, known


def test_a_ray_along_x_stops_at_the_wall_cell_where_it_enters_it():
    g, occ, known = _grid()
    rays = cast_grid(g, occ, known, np.array([[0.15, 0.55]]), np.array([0.0]), 5.0)
    assert rays.status[0] == HIT
    assert tuple(rays.cell[0]) == (7, 5)
    assert rays.t_enter[0] == pytest.approx(0.7 - 0.15, abs=1e-12)
    assert rays.free_cells[0] == 6  # columns 1..6, the origin's included


def test_an_oblique_ray_enters_the_wall_at_the_exact_distance():
    g, occ, known = _grid()
    a = np.deg2rad(30.0)
    o = np.array([[0.05, 0.05]])
    rays = cast_grid(g, occ, known, o, np.array([a]), 5.0)
    # x reaches 0.7 at t = 0.65 / cos 30; y is then 0.05 + t sin 30 = 0.425: row 4.
    t = 0.65 / np.cos(a)
    assert rays.status[0] == HIT
    assert rays.t_enter[0] == pytest.approx(t, abs=1e-12)
    assert tuple(rays.cell[0]) == (7, int(np.floor((0.05 + t * np.sin(a)) / RES)))


def test_every_other_outcome_is_named():
    g, occ, known = _grid()
    occ[:, 7] = False
    o = np.array([[0.15, 0.75], [0.15, 0.15], [0.15, 0.15], [0.15, 0.15]])
    a = np.array([0.0, 0.0, np.pi, 0.0])
    rays = cast_grid(g, occ, known, o, a, np.array(5.0))
    assert rays.status[0] == UNKNOWN and tuple(rays.cell[0]) == (9, 7)
    assert rays.status[1] == OUTSIDE and tuple(rays.cell[1]) == (-1, -1)
    assert rays.status[2] == OUTSIDE
    short = cast_grid(g, occ, known, o[3:], a[3:], 0.3)
    assert short.status[0] == NO_HIT


def test_a_ray_along_a_diagonal_visits_no_cell_twice_and_reaches_the_corner_wall():
    g = GridSpec(0.0, 0.0, RES, 10, 10)
    occ = np.zeros(g.shape, dtype=bool)
    occ[8, 8] = True
    rays = cast_grid(g, occ, np.ones(g.shape, bool), np.array([[0.05, 0.05]]), [np.pi / 4], 5.0)
    assert rays.status[0] == HIT and tuple(rays.cell[0]) == (8, 8)
    # Corner crossings step x then y: 8 + 8 cell boundaries before (8, 8), 16 free cells.
    assert rays.free_cells[0] == 16
    assert rays.t_enter[0] == pytest.approx(np.hypot(0.75, 0.75), abs=1e-9)


def test_shapes_are_checked():
    g, occ, known = _grid()
    with pytest.raises(ShapeError, match="origins"):
        cast_grid(g, occ, known, np.zeros((3, 3)), np.zeros(3), 1.0)
    with pytest.raises(ShapeError, match="grid"):
        cast_grid(g, occ[:5], known, np.zeros((1, 2)), np.zeros(1), 1.0)
