"""The postman route through a grid of corridors: every corridor driven, the cheapest repeats."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from slam_ann.sim.config import CorridorLoopConfig
from slam_ann.sim.corridor import corridor_route
from slam_ann.sim.corridor_graph import corridor_edges, euler_circuit


def _key(a, b):
    return (min(a, b), max(a, b))


@pytest.mark.parametrize("shape", [(2, 2), (3, 2), (2, 3), (3, 3), (4, 3)])
def test_the_circuit_drives_every_corridor_and_returns(shape):
    xs = np.cumsum(np.r_[1.0, np.full(shape[0] - 1, 20.0)])
    ys = np.cumsum(np.r_[1.0, np.full(shape[1] - 1, 12.0)])
    edges = corridor_edges(xs, ys)
    walk = euler_circuit(edges, (0, 0), (1, 0))
    assert walk[0] == walk[-1] == (0, 0) and walk[1] == (1, 0)
    driven = Counter(_key(a, b) for a, b in zip(walk[:-1], walk[1:], strict=True))
    assert driven == Counter(_key(a, b) for a, b, _ in edges)  # each listed edge exactly once
    grid = {_key((i, j), (i + 1, j)) for i in range(shape[0] - 1) for j in range(shape[1])}
    grid |= {_key((i, j), (i, j + 1)) for i in range(shape[0]) for j in range(shape[1] - 1)}
    assert set(driven) == grid  # every corridor, nothing else
    for a, b in zip(walk[:-1], walk[1:], strict=True):  # moves along one corridor at a time
        assert abs(a[0] - b[0]) + abs(a[1] - b[1]) == 1


def test_the_repeated_corridors_are_the_cheapest_pairing():
    # Two blocks one above the other: the middle corridor's ends are the odd crossings, and driving
    # it twice (24 m) beats going round either block to join them (10 + 24 + 10 m).
    xs, ys = np.array([1.0, 25.0]), np.array([1.0, 11.0, 21.0])
    edges = corridor_edges(xs, ys)
    driven = Counter(_key(a, b) for a, b, _ in edges)
    assert driven[((0, 1), (1, 1))] == 2
    assert sum(n for n in driven.values()) == 7 + 1
    assert sum(length for _, _, length in edges) == pytest.approx(3 * 24 + 4 * 10 + 24)
    # A 3 x 2 grid: the odd crossings are the bottom and top middle ones; joining them through
    # the middle column (10 m) beats any other pairing.
    edges = corridor_edges(np.array([0.0, 20.0, 40.0]), np.array([0.0, 10.0]))
    extra = sum(length for _, _, length in edges) - (4 * 20 + 3 * 10)
    assert extra == pytest.approx(10.0)


def test_corridor_loop_route_is_the_one_block_case():
    cfg = CorridorLoopConfig()
    route = corridor_route(cfg)
    h = 0.5 * cfg.corridor_width
    assert route.start_pose == (cfg.start_offset, h, 0.0)
    assert route.waypoints == (
        (cfg.length - h, h),
        (cfg.length - h, cfg.width - h),
        (h, cfg.width - h),
        (h, h),
        (cfg.start_offset + cfg.route_overlap, h),
    )
