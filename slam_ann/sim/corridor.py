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
from slam_ann.sim.polygon import box


def _wall_with_gaps(x0: float, x1: float, y0: float, y1: float, gaps: list[tuple[float, float]]):
    """Boxes of a horizontal wall ``[x0, x1] x [y0, y1]`` with doorway gaps ``(a, b)`` cut out."""
    pieces, cursor = [], x0
    for a, b in sorted(gaps):
        if a > cursor:
            pieces.append(box(cursor, y0, a, y1))
        cursor = max(cursor, b)
    if x1 > cursor:
        pieces.append(box(cursor, y0, x1, y1))
    return pieces


def _transpose(p: np.ndarray) -> np.ndarray:
    """Mirror a polygon across y = x (and restore the anticlockwise order)."""
    return p[::-1, ::-1].copy()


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
    ymid = 0.5 * (by0 + by1)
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
    polys += _wall_with_gaps(bx0, bx1, by0, by0 + t, south_gaps)
    polys += _wall_with_gaps(bx0, bx1, by1 - t, by1, north_gaps)
    polys.append(box(bx0, ymid - 0.5 * t, bx1, ymid + 0.5 * t))  # the middle wall
    # End walls of the block (x = bx0 and x = bx1), with a doorway into each open end room.
    for x0, x1, rooms in ((bx0, bx0 + t, (0, n)), (bx1 - t, bx1, (n - 1, 2 * n - 1))):
        gaps = []
        for j, r in enumerate(rooms):
            if r in closed:
                continue
            ylo, yhi = (by0 + t, ymid - 0.5 * t) if j == 0 else (ymid + 0.5 * t, by1 - t)
            c = 0.5 * (ylo + yhi)
            gaps.append((c - half_door, c + half_door))
        # Build as a horizontal wall in transposed coordinates, then mirror back.
        for p in _wall_with_gaps(by0 + t, by1 - t, x0, x1, gaps):
            polys.append(_transpose(p))
    # Partition walls between neighbouring rooms.
    for k in range(1, n):
        x = bx0 + k * room_w
        polys.append(box(x - 0.5 * t, by0 + t, x + 0.5 * t, ymid - 0.5 * t))
        polys.append(box(x - 0.5 * t, ymid + 0.5 * t, x + 0.5 * t, by1 - t))
    # One desk per room, away from the walls and offset along x by room, so each room differs.
    dw, dd = cfg.desk_size
    for row, (ylo, yhi) in enumerate(((by0 + t, ymid - 0.5 * t), (ymid + 0.5 * t, by1 - t))):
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
    then ``route_overlap`` further, so the robot revisits where it began."""
    L, Wd, cw = cfg.length, cfg.width, cfg.corridor_width
    h = 0.5 * cw
    start = np.array([cfg.start_offset, h])
    corners = np.array([[L - h, h], [L - h, Wd - h], [h, Wd - h], [h, h]])
    waypoints = [tuple(c) for c in corners]
    # Past the start along the south corridor (and onwards round the loop for a long overlap).
    remaining = (start[0] - h) + cfg.route_overlap
    pos, i = corners[3], 0
    while remaining > 1e-9:
        nxt = corners[i % 4]
        seg = float(np.linalg.norm(nxt - pos))
        if remaining <= seg:
            waypoints.append(tuple(pos + (nxt - pos) * (remaining / seg)))
            break
        waypoints.append(tuple(nxt))
        remaining -= seg
        pos, i = nxt, i + 1
    return RouteConfig(
        (float(start[0]), float(start[1]), 0.0),
        tuple((float(x), float(y)) for x, y in waypoints),
        "corridor_loop default",
    )
