"""``generated``: office buildings drawn from a seed, for as many unseen test inputs as needed.

A floor (the outer wall's inner faces span ``[0, length] x [0, width]``) holds a grid of room
blocks, ``nx`` along x and ``ny`` along y, with a corridor all round each block: vertical
corridors at the west and east walls and between block columns, horizontal ones at the south and
north walls and between block rows. Each block is a loop, and the corridor round the whole floor
is one more. Blocks hold one or two rows of rooms (``slam_ann.sim.rooms``) with doorways onto the
corridors; rooms hold a desk and round clutter; the outer wall carries pilasters; wide corridors
hold free-standing pillars; and one corridor stretch may be left featureless, the case where a
short-range lidar cannot fix the position along the corridor. The default route drives every
corridor (``slam_ann.sim.corridor_graph``), so it closes every loop.

``corridor_loop`` is the member with one block of two rows, fixed sizes and its own door and desk
rules (``slam_ann.sim.corridor``); both are built of the same blocks and the same route rule.
Everything is drawn from ``numpy.random.default_rng(seed)`` in a fixed order, so a seed always
gives the same building.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slam_ann.sim.config import BuildingConfig, RouteConfig
from slam_ann.sim.corridor_graph import corridor_route
from slam_ann.sim.polygon import box
from slam_ann.sim.rooms import room_block, row_spans

# Positions are drawn on this lattice (m): walls then meet the 5 cm ground-truth grid cleanly.
SNAP = 0.05
# Smallest block depth (m) that still holds a row of rooms behind its two walls.
MIN_BLOCK_DEPTH = 4.0
# Pillars and pilasters keep this far (m) from a corridor crossing, where the robot turns.
CROSSING_CLEARANCE = 1.5
# Free gap (m) between a pillar and its wall, and between room furniture and the room's walls.
PILLAR_GAP = 0.2
FURNITURE_GAP = 0.3


def _snap(v):
    # The outer round drops the float noise of the product (24.450000000000003).
    return np.round(np.round(np.asarray(v, dtype=np.float64) / SNAP) * SNAP, 6)


@dataclass(frozen=True, eq=False)
class Building:
    """One generated building: ``polygons`` (``(4, 2)`` boxes, anticlockwise), ``circles (C, 3)``
    ``(cx, cy, r)``, its default ``route`` and ``summary`` (plain data: sizes, loops, the
    featureless stretch, the route's length)."""

    polygons: list[np.ndarray]
    circles: np.ndarray
    route: RouteConfig
    summary: dict


@dataclass(frozen=True)
class _Stretch:
    """A featureless corridor stretch: along ``axis`` ``h`` (a horizontal corridor, index
    ``line``, x in ``[lo, hi]``) or ``v`` (a vertical one, y in ``[lo, hi]``)."""

    axis: str
    line: int
    lo: float
    hi: float

    def covers(self, axis: str, line: int, a: float, b: float, pad: float = 0.5) -> bool:
        """Does the interval ``[a, b]`` along corridor ``(axis, line)`` touch the stretch?"""
        return axis == self.axis and line == self.line and b >= self.lo - pad and a <= self.hi + pad


def _stretch_summary(stretch: _Stretch, hy, hw, vx, vw) -> dict:
    """The stretch as plain data: its corridor, its span along it and the corridor's band across
    it (m)."""
    lo, width = (hy, hw) if stretch.axis == "h" else (vx, vw)
    band = [float(lo[stretch.line]), float(lo[stretch.line] + width[stretch.line])]
    return {
        "axis": stretch.axis,
        "corridor": stretch.line,
        "from_m": stretch.lo,
        "to_m": stretch.hi,
        "band_m": band,
    }


def _split(total: float, n: int, rng: np.random.Generator) -> np.ndarray:
    """``(n,)`` lengths summing to ``total``, each within 20 % of the mean."""
    w = rng.uniform(0.8, 1.2, n)
    return total * w / w.sum()


def _lines(extent: float, widths: np.ndarray, blocks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Corridor lower edges ``(n + 1,)`` and block lower edges ``(n,)`` along one axis, snapped,
    corridor 0 against the wall at 0 and the last one against the wall at ``extent``."""
    corridor_lo = [0.0]
    block_lo = []
    pos = 0.0
    for k, b in enumerate(blocks):
        pos += widths[k]
        block_lo.append(pos)
        pos += b
        corridor_lo.append(pos)
    corridor_lo = _snap(corridor_lo)
    corridor_lo[-1] = extent - widths[-1]
    return corridor_lo, _snap(block_lo)


def generate_building(seed: int, size, cfg: BuildingConfig | None = None) -> Building:
    """The building of ``seed`` in the family ``cfg`` (module doc); ``size`` ``(length, width)``
    m fixes the floor, None draws it from ``cfg.length_range`` x ``cfg.width_range``."""
    cfg = cfg or BuildingConfig()
    rng = np.random.default_rng(int(seed))
    t = cfg.wall_thickness
    drawn = (rng.uniform(*cfg.length_range), rng.uniform(*cfg.width_range))
    L, Wd = (float(v) for v in _snap(size if size is not None else drawn))
    cw_mean = 0.5 * sum(cfg.corridor_width_range)

    # -- the corridor grid ---------------------------------------------------------------------
    target_len, target_depth = (
        rng.uniform(*cfg.block_length_range),
        rng.uniform(*cfg.block_depth_range),
    )
    nx = int(np.clip(round((L - cw_mean) / (target_len + cw_mean)), 1, cfg.max_blocks[0]))
    ny = int(np.clip(round((Wd - cw_mean) / (target_depth + cw_mean)), 1, cfg.max_blocks[1]))
    vw = _snap(rng.uniform(*cfg.corridor_width_range, cfg.max_blocks[0] + 1))
    hw = _snap(rng.uniform(*cfg.corridor_width_range, cfg.max_blocks[1] + 1))
    # Fewer blocks while they would be too small for rooms, or there would be too many loops.
    while nx > 1 and (
        nx * ny > cfg.max_loops or (L - vw[: nx + 1].sum()) / nx < cfg.room_width_range[0]
    ):
        nx -= 1
    while ny > 1 and (nx * ny > cfg.max_loops or (Wd - hw[: ny + 1].sum()) / ny < MIN_BLOCK_DEPTH):
        ny -= 1
    vw, hw = vw[: nx + 1], hw[: ny + 1]
    vx, bx = _lines(L, vw, _split(L - vw.sum(), nx, rng))
    hy, by = _lines(Wd, hw, _split(Wd - hw.sum(), ny, rng))
    xs, ys = vx + 0.5 * vw, hy + 0.5 * hw  # corridor centre lines: the route's graph
    block_x = [(bx[i], vx[i + 1]) for i in range(nx)]
    block_y = [(by[j], hy[j + 1]) for j in range(ny)]

    # -- a featureless stretch ----------------------------------------------------------------
    # Candidates are the corridor sides between two crossings, where walls run unbroken on both
    # sides (a block's side, and the outer wall or another block's side); the draws are made
    # whether or not the building gets a stretch, so switching it off changes nothing else.
    candidates = [("h", j, bx[i], vx[i + 1]) for j in range(ny + 1) for i in range(nx)]
    candidates += [("v", i, by[j], hy[j + 1]) for i in range(nx + 1) for j in range(ny)]
    lo_len, hi_len = cfg.featureless_length_range
    candidates = [c for c in candidates if c[3] - c[2] >= lo_len]
    coin, pick, u_len, u_start = rng.random(), rng.integers(1 << 30), rng.random(), rng.random()
    stretch = None
    if coin < cfg.featureless_probability and candidates:
        axis, line, a, b = candidates[int(pick) % len(candidates)]
        length = lo_len + u_len * (min(hi_len, b - a) - lo_len)
        start = a + u_start * (b - a - length)
        stretch = _Stretch(axis, line, float(start), float(start + length))

    def blank(axis: str, line: int, a: float, b: float) -> bool:
        return stretch is not None and stretch.covers(axis, line, a, b)

    # -- walls ---------------------------------------------------------------------------------
    polys: list[np.ndarray] = [
        box(-t, -t, L + t, 0.0),  # outer walls: south, north, west, east
        box(-t, Wd, L + t, Wd + t),
        box(-t, 0.0, 0.0, Wd),
        box(L, 0.0, L + t, Wd),
    ]
    circles: list[list[float]] = []
    half_door = 0.5 * cfg.doorway_width
    rooms_total = closed_total = 0
    for j, (y0, y1) in enumerate(block_y):
        for i, (x0, x1) in enumerate(block_x):
            two_rows = (y1 - y0) >= cfg.two_row_depth
            n = max(1, round((x1 - x0) / rng.uniform(*cfg.room_width_range)))
            room_w = (x1 - x0) / n
            spans = row_spans(y0, y1, t, two_rows)
            gaps = {"s": [], "n": [], "w": [], "e": []}
            for r, (ylo, yhi) in enumerate(spans):
                for k in range(n):
                    rooms_total += 1
                    side = ("s", "n")[r] if two_rows else ("s", "n")[int(rng.integers(2))]
                    play = max(0.0, 0.5 * (room_w - t - cfg.doorway_width) - 0.2)
                    c = x0 + (k + 0.5) * room_w + rng.uniform(-play, play)
                    line = j if side == "s" else j + 1  # the horizontal corridor it opens onto
                    opened = rng.random() >= cfg.closed_fraction
                    if opened and not blank("h", line, c - half_door, c + half_door):
                        gaps[side].append((c - half_door, c + half_door))
                    else:
                        closed_total += 1
                    for end, at_end, vline in (("w", k == 0, i), ("e", k == n - 1, i + 1)):
                        cy = 0.5 * (ylo + yhi)
                        if (
                            at_end
                            and rng.random() < cfg.end_door_probability
                            and not blank("v", vline, cy - half_door, cy + half_door)
                        ):
                            gaps[end].append((cy - half_door, cy + half_door))
                    # Furniture: a desk and round clutter, clear of the room's walls.
                    rx0, rx1 = x0 + k * room_w + 0.5 * t, x0 + (k + 1) * room_w - 0.5 * t
                    dw, dd = cfg.desk_size if rng.random() < 0.5 else cfg.desk_size[::-1]
                    m = FURNITURE_GAP
                    dx = rng.uniform(rx0 + m + 0.5 * dw, rx1 - m - 0.5 * dw)
                    dy = rng.uniform(ylo + m + 0.5 * dd, yhi - m - 0.5 * dd)
                    polys.append(box(dx - 0.5 * dw, dy - 0.5 * dd, dx + 0.5 * dw, dy + 0.5 * dd))
                    for _ in range(
                        int(rng.integers(cfg.clutter_per_room[0], cfg.clutter_per_room[1] + 1))
                    ):
                        rad = rng.uniform(*cfg.clutter_radius_range)
                        circles.append(
                            [
                                rng.uniform(rx0 + m + rad, rx1 - m - rad),
                                rng.uniform(ylo + m + rad, yhi - m - rad),
                                rad,
                            ]
                        )
            polys += room_block(
                x0, x1, y0, y1, t, n, two_rows, gaps["s"], gaps["n"], gaps["w"], gaps["e"]
            )

    # -- pilasters on the outer wall -------------------------------------------------------------
    pw, pd = cfg.pilaster_size
    faces = (  # (corridor axis, line, length, box of a pilaster at position u along the face)
        ("h", 0, L, lambda u: box(u - 0.5 * pw, 0.0, u + 0.5 * pw, pd)),
        ("h", ny, L, lambda u: box(u - 0.5 * pw, Wd - pd, u + 0.5 * pw, Wd)),
        ("v", 0, Wd, lambda u: box(0.0, u - 0.5 * pw, pd, u + 0.5 * pw)),
        ("v", nx, Wd, lambda u: box(L - pd, u - 0.5 * pw, L, u + 0.5 * pw)),
    )
    pilasters = 0
    for axis, line, extent, make in faces:
        if rng.random() >= cfg.pilaster_probability:
            continue
        sp = rng.uniform(*cfg.pilaster_spacing_range)
        for u in np.arange(1.0 + rng.uniform(0, sp), extent - 1.0, sp):
            if not blank(axis, line, u - pw, u + pw):
                polys.append(make(float(u)))
                pilasters += 1

    # -- pillars in wide corridors ------------------------------------------------------------
    pillars = 0
    segments = [("h", j, hy[j], hw[j], bx[i], vx[i + 1]) for j in range(ny + 1) for i in range(nx)]
    segments += [("v", i, vx[i], vw[i], by[j], hy[j + 1]) for i in range(nx + 1) for j in range(ny)]
    for axis, line, lo, width, a, b in segments:
        if width < cfg.pillar_min_corridor or rng.random() >= cfg.pillar_probability:
            continue
        s = rng.uniform(*cfg.pillar_size_range)
        sp = rng.uniform(*cfg.pillar_spacing_range)
        off = lo + PILLAR_GAP + 0.5 * s if rng.random() < 0.5 else lo + width - PILLAR_GAP - 0.5 * s
        for u in np.arange(a + CROSSING_CLEARANCE, b - CROSSING_CLEARANCE, sp):
            if blank(axis, line, u - s, u + s):
                continue
            cx, cy = (u, off) if axis == "h" else (off, u)
            polys.append(box(cx - 0.5 * s, cy - 0.5 * s, cx + 0.5 * s, cy + 0.5 * s))
            pillars += 1

    route = corridor_route(
        xs, ys, float(xs[0] + cfg.start_offset), cfg.route_overlap, f"generated world {seed} route"
    )
    pts = route.points
    loops = [2.0 * ((xs[-1] - xs[0]) + (ys[-1] - ys[0]))]
    if nx * ny > 1:
        loops += [
            2.0 * ((xs[i + 1] - xs[i]) + (ys[j + 1] - ys[j])) for j in range(ny) for i in range(nx)
        ]
    summary = {
        "seed": int(seed),
        "size_m": [L, Wd],
        "blocks": [nx, ny],
        "corridor_widths_m": {"vertical": vw.tolist(), "horizontal": hw.tolist()},
        "loops_m": [round(float(v), 2) for v in loops],
        "rooms": rooms_total,
        "closed_rooms": closed_total,
        "pilasters": pilasters,
        "pillars": pillars,
        "clutter": len(circles),
        "featureless": None if stretch is None else _stretch_summary(stretch, hy, hw, vx, vw),
        "route_length_m": round(float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum()), 2),
    }
    return Building(polys, np.asarray(circles, dtype=np.float64).reshape(-1, 3), route, summary)
