"""``corridor_loop``: a generated office wing where odometry drift makes closing the loop hard.

Layout (``CorridorLoopConfig``, defaults in ``configs/world/corridor_loop.yaml``): the outer
wall's inner faces span ``[0, length] x [0, width]``; a corridor ``corridor_width`` wide runs all
round inside it, around an inner block of two rows of rooms (south and north) split by a middle
wall. Rooms open onto the long corridors through doorways (except ``closed_rooms``); the rooms at
the block's ends also open onto the short corridors. Every room holds a desk, and pilasters stand
on the outer wall's inner face, so that a 3.5 m lidar sees a feature every few metres along a
corridor whose axis would otherwise be degenerate.

This module gives the geometry (``corridor_polygons``, ``corridor_route``);
``slam_ann.sim.world.corridor_loop`` makes the ``World`` of it (so neither module imports the
other's importer).
"""

from __future__ import annotations

import math

import numpy as np

from slam_ann.sim.config import CorridorLoopConfig, RouteConfig
from slam_ann.sim.corridor_graph import corridor_route as grid_route
from slam_ann.sim.polygon import box
from slam_ann.sim.rooms import room_block, row_spans


def corridor_polygons(cfg: CorridorLoopConfig) -> list[np.ndarray]:
    """The wing's obstacles: a list of ``(4, 2)`` boxes (walls, pilasters, desks)."""
    L, Wd, cw, t = cfg.length, cfg.width, cfg.corridor_width, cfg.wall_thickness
    n = cfg.rooms_per_side
    polys: list[np.ndarray] = [
        box(-t, -t, L + t, 0.0),  # outer walls: south, north, west, east
        box(-t, Wd, L + t, Wd + t),
        box(-t, 0.0, 0.0, Wd),
        box(L, 0.0, L + t, Wd),
    ]
    bx0, bx1, by0, by1 = cw, L - cw, cw, Wd - cw  # the inner block
    room_w = (bx1 - bx0) / n
    half_door = 0.5 * cfg.doorway_width
    closed = set(cfg.closed_rooms)
    # Doorways sit off-centre, alternating sides, so neighbouring rooms do not look alike.
    shift = 0.25 * room_w

    def door_centre(i: int) -> float:
        return bx0 + (i + 0.5) * room_w + (shift if i % 2 else -shift)

    south_gaps = [
        (door_centre(i) - half_door, door_centre(i) + half_door)
        for i in range(n)
        if i not in closed
    ]
    north_gaps = [
        (door_centre(i) - half_door, door_centre(i) + half_door)
        for i in range(n)
        if (n + i) not in closed
    ]
    west_gaps, east_gaps = [], []
    # A doorway into each open end room of the block (x = bx0 and x = bx1), centred on its row.
    spans = row_spans(by0, by1, t, two_rows=True)
    for gaps, rooms in ((west_gaps, (0, n)), (east_gaps, (n - 1, 2 * n - 1))):
        for (ylo, yhi), r in zip(spans, rooms, strict=True):
            if r not in closed:
                c = 0.5 * (ylo + yhi)
                gaps.append((c - half_door, c + half_door))
    polys += room_block(
        bx0, bx1, by0, by1, t, n, True, south_gaps, north_gaps, west_gaps, east_gaps
    )
    # One desk per room, away from the walls and offset along x by room, so each room differs.
    dw, dd = cfg.desk_size
    for row, (ylo, yhi) in enumerate(spans):
        for i in range(n):
            xc = bx0 + (i + 0.5) * room_w + 0.2 * room_w * math.sin(1.7 * (i + row * n))
            yc = 0.5 * (ylo + yhi) + (0.25 if row else -0.25) * (yhi - ylo) * 0.5
            polys.append(box(xc - 0.5 * dw, yc - 0.5 * dd, xc + 0.5 * dw, yc + 0.5 * dd))
    # Pilasters on the outer wall's inner face, clear of the corners where the robot turns.
    pw, pd = cfg.pilaster_size
    sp = cfg.pilaster_spacing
    for k, x in enumerate(np.arange(cw + 0.5 * sp, L - cw, sp)):
        if k % 2 == 0:
            polys.append(box(x - 0.5 * pw, 0.0, x + 0.5 * pw, pd))
        else:
            polys.append(box(x - 0.5 * pw + 0.5 * sp, Wd - pd, x + 0.5 * pw + 0.5 * sp, Wd))
    for k, y in enumerate(np.arange(cw + 0.5 * sp, Wd - cw, sp)):
        if k % 2 == 0:
            polys.append(box(0.0, y - 0.5 * pw, pd, y + 0.5 * pw))
        else:
            polys.append(box(L - pd, y - 0.5 * pw, L, y + 0.5 * pw))
    return polys


def corridor_route(cfg: CorridorLoopConfig) -> RouteConfig:
    """The default route: once round the corridor's centre line anticlockwise from the start,
    then ``route_overlap`` further, so the robot revisits where it began (the one-block case of
    ``slam_ann.sim.corridor_graph.corridor_route``)."""
    h = 0.5 * cfg.corridor_width
    xs, ys = (h, cfg.length - h), (h, cfg.width - h)
    return grid_route(xs, ys, cfg.start_offset, cfg.route_overlap, "corridor_loop default")
