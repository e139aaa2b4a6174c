"""Walls of a block of rooms between corridors: the piece every generated building is made of.

A block's outer faces span ``[x0, x1] x [y0, y1]``; walls of thickness ``t`` run along its four
sides, a middle wall splits it into a south and a north row of rooms when it has two rows, and
partitions split each row into ``rooms`` rooms of equal width. Doorways are gaps in the walls,
given by the caller as ``(a, b)`` intervals along the wall.
"""

from __future__ import annotations

import numpy as np

from slam_ann.sim.polygon import box


def wall_with_gaps(x0: float, x1: float, y0: float, y1: float, gaps) -> list[np.ndarray]:
    """Boxes of a horizontal wall ``[x0, x1] x [y0, y1]`` with doorway gaps ``(a, b)`` cut out."""
    pieces, cursor = [], x0
    for a, b in sorted(gaps):
        if a > cursor:
            pieces.append(box(cursor, y0, a, y1))
        cursor = max(cursor, b)
    if x1 > cursor:
        pieces.append(box(cursor, y0, x1, y1))
    return pieces


def transpose(p: np.ndarray) -> np.ndarray:
    """Mirror a polygon across y = x (and restore the anticlockwise order)."""
    return p[::-1, ::-1].copy()


def row_spans(y0: float, y1: float, t: float, two_rows: bool) -> list[tuple[float, float]]:
    """``[(ylo, yhi), ...]`` the free interior of each row of a block (south row first)."""
    if not two_rows:
        return [(y0 + t, y1 - t)]
    ymid = 0.5 * (y0 + y1)
    return [(y0 + t, ymid - 0.5 * t), (ymid + 0.5 * t, y1 - t)]


def room_block(
    x0: float,
    x1: float,
    y0: float,
    y1: float,
    t: float,
    rooms: int,
    two_rows: bool,
    south_gaps=(),
    north_gaps=(),
    west_gaps=(),
    east_gaps=(),
) -> list[np.ndarray]:
    """The walls of one block: ``(4, 2)`` boxes in the order south wall, north wall, middle wall
    (two rows only), west end wall, east end wall, partitions (west to east, south row first).

    Gaps are doorways: ``south_gaps`` / ``north_gaps`` are x intervals in the long walls,
    ``west_gaps`` / ``east_gaps`` y intervals in the end walls.
    """
    polys = wall_with_gaps(x0, x1, y0, y0 + t, south_gaps)
    polys += wall_with_gaps(x0, x1, y1 - t, y1, north_gaps)
    if two_rows:
        ymid = 0.5 * (y0 + y1)
        polys.append(box(x0, ymid - 0.5 * t, x1, ymid + 0.5 * t))
    # End walls are horizontal walls in transposed coordinates, mirrored back.
    for ex0, ex1, gaps in ((x0, x0 + t, west_gaps), (x1 - t, x1, east_gaps)):
        for p in wall_with_gaps(y0 + t, y1 - t, ex0, ex1, gaps):
            polys.append(transpose(p))
    room_w = (x1 - x0) / rooms
    spans = row_spans(y0, y1, t, two_rows)
    for k in range(1, rooms):
        x = x0 + k * room_w
        for ylo, yhi in spans:
            polys.append(box(x - 0.5 * t, ylo, x + 0.5 * t, yhi))
    return polys
