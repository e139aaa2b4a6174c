"""Simulated 2-D worlds: obstacle polygons (and circles), or a map_server occupancy map.

A world is what the lidar sees at its scan height: solid obstacles whose boundaries are line
segments (``World.segments (S, 4)``), plus optional exact circles (``World.circles (C, 3)``). A
map_server world turns its occupied cells into the boundary segments between an occupied and a
non-occupied cell, merged into straight runs, so one ray caster serves both.

``World.rasterise`` gives the ground-truth occupancy grid: a cell is occupied (1) when any
positive-area part of it lies inside an obstacle (supercover), free (0) when a 4-connected flood
fill over non-occupied cells reaches it from a spawn point, unknown (NaN) otherwise -- the rules of
the shipped ``turtlebot3_*.pgm`` maps.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from slam_ann.errors import LogFormatError, WorldError
from slam_ann.grid.spec import GridSpec, OccupancyMap
from slam_ann.sim.building import generate_building
from slam_ann.sim.config import (
    BUILTIN_WORLDS,
    GENERATED,
    MAP_WORLD,
    CorridorLoopConfig,
    RouteConfig,
    WorldConfig,
    builtin_config,
    load_route,
)
from slam_ann.sim.corridor import corridor_polygons, corridor_route
from slam_ann.sim.polygon import box  # noqa: F401 - re-exported: worlds are built with world.box
from slam_ann.sim.raster import (
    LATTICE_EPS,
    flood_fill,
    occupancy_segments,
    resample_map,
    supercover,
)


def worlds_dir():
    """The package-data folder holding the built-in worlds (a ``Traversable``)."""
    return resources.files("slam_ann.sim.worlds")


@dataclass(frozen=True, eq=False)
class World:
    """A simulated world.

    ``polygons``: solid obstacles, each ``(P, 2)`` vertices of a simple polygon (not repeated at
    the end); ``circles (C, 3)`` solid discs ``(cx, cy, r)``; ``spawn_points (Q, 2)`` seeds of
    the free-space flood fill (m). ``occupancy``: for a map_server world, the map itself (its
    occupied cells are the obstacles, and its free cells the free space). ``default_route``: the
    route the world ships with, if any. ``source`` names the file or generator, for errors.
    """

    name: str
    polygons: tuple[np.ndarray, ...] = ()
    circles: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    spawn_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    occupancy: OccupancyMap | None = None
    default_route: RouteConfig | None = None
    source: str = "<memory>"
    meta: dict[str, Any] = field(default_factory=dict)
    _cache: dict[Any, Any] = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        polys = []
        for i, p in enumerate(self.polygons):
            p = np.asarray(p, dtype=np.float64)
            if p.ndim != 2 or p.shape[1] != 2:
                raise WorldError(f"{self.source}: polygon {i} must be (P, 2), got {p.shape}")
            if len(p) > 1 and np.allclose(p[0], p[-1]):
                p = p[:-1]
            area = _signed_area(p) if len(p) >= 3 else 0.0
            if area == 0:
                continue  # a degenerate polygon has no inside: no wall
            # Anticlockwise: every segment has the obstacle on its left (the caster relies on it).
            polys.append(p if area > 0 else p[::-1].copy())
        circles = np.asarray(self.circles, dtype=np.float64).reshape(-1, 3)
        circles = circles[circles[:, 2] > 0]
        object.__setattr__(self, "polygons", tuple(polys))
        object.__setattr__(self, "circles", circles)
        object.__setattr__(
            self, "spawn_points", np.asarray(self.spawn_points, dtype=np.float64).reshape(-1, 2)
        )
        occupied = 0 if self.occupancy is None else int(np.sum(self.occupancy.occupancy > 0.5))
        if not polys and not len(circles) and occupied == 0:
            what = "occupied cell" if self.occupancy is not None else "polygon with area or circle"
            raise WorldError(f"{self.source}: world {self.name!r} has no walls (no {what})")

    # -- geometry -------------------------------------------------------------------------------

    @property
    def segments(self) -> np.ndarray:
        """``(S, 4)`` float64 obstacle boundary segments ``(x1, y1, x2, y2)``, oriented with the
        obstacle on their left (anticlockwise round each polygon)."""
        if "segments" not in self._cache:
            if self.occupancy is not None:
                segs = occupancy_segments(self.occupancy)
            else:
                segs = polygon_segments(self.polygons)
            self._cache["segments"] = segs
        return self._cache["segments"]

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` of the obstacles (m)."""
        if self.occupancy is not None:
            xmin, xmax, ymin, ymax = self.occupancy.grid.extent
            return (xmin, ymin, xmax, ymax)
        pts = [p for p in self.polygons]
        if len(self.circles):
            c = self.circles
            pts.append(np.concatenate([c[:, :2] - c[:, 2:], c[:, :2] + c[:, 2:]]))
        allp = np.concatenate(pts)
        lo, hi = allp.min(axis=0), allp.max(axis=0)
        return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))

    def is_occupied(self, points: np.ndarray) -> np.ndarray:
        """``(P,)`` bool: points ``(P, 2)`` inside an obstacle (or an occupied map cell)."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if self.occupancy is not None:
            g = self.occupancy.grid
            ix, iy = g.world_to_cell(pts[:, 0], pts[:, 1])
            inside = g.in_bounds(ix, iy)
            out = np.zeros(len(pts), dtype=bool)
            occ = self.occupancy.occupancy
            out[inside] = occ[iy[inside], ix[inside]] > 0.5
            return out
        out = np.zeros(len(pts), dtype=bool)
        for poly in self.polygons:
            out |= _points_in_polygon(pts, poly)
        if len(self.circles):
            c = self.circles
            d2 = ((pts[:, None, :] - c[None, :, :2]) ** 2).sum(-1)
            out |= (d2 < c[None, :, 2] ** 2).any(axis=1)
        return out

    def path_clearance(self, starts: np.ndarray, ends: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Smallest distance (m) from each straight path ``starts[i] -> ends[i]`` (``(P, 2)``
        each) to any obstacle boundary, and the index of the nearest segment (``S`` + circle index
        for a circle). Returns ``(P,)`` distances and ``(P,)`` indices."""
        a = np.asarray(starts, dtype=np.float64).reshape(-1, 2)
        b = np.asarray(ends, dtype=np.float64).reshape(-1, 2)
        segs = self.segments
        d = _segment_segment_distance(a, b, segs)  # (P, S)
        if len(self.circles):
            c = self.circles
            dc = _point_segment_distance_np(c[:, :2], a, b).T - c[None, :, 2]  # (P, C)
            d = np.concatenate([d, np.maximum(dc, 0.0)], axis=1)
        idx = np.argmin(d, axis=1)
        return d[np.arange(len(a)), idx], idx

    def describe_obstacle(self, index: int) -> str:
        """Human-readable location of obstacle primitive ``index`` (from ``path_clearance``)."""
        segs = self.segments
        if index < len(segs):
            x1, y1, x2, y2 = segs[index]
            return f"the wall from ({x1:.3f}, {y1:.3f}) to ({x2:.3f}, {y2:.3f})"
        cx, cy, r = self.circles[index - len(segs)]
        return f"the circle at ({cx:.3f}, {cy:.3f}) of radius {r:.3f}"

    # -- ground truth ---------------------------------------------------------------------------

    def grid_spec(self, resolution: float = 0.05, margin: float = 0.5) -> GridSpec:
        """The ground-truth grid: the obstacles' bounds grown by ``margin`` (m), on the
        ``resolution`` lattice. A map world keeps its own extent (no margin)."""
        xmin, ymin, xmax, ymax = self.bounds
        if self.occupancy is not None:
            margin = 0.0
        ox = math.floor((xmin - margin) / resolution + LATTICE_EPS) * resolution
        oy = math.floor((ymin - margin) / resolution + LATTICE_EPS) * resolution
        w = math.ceil((xmax + margin - ox) / resolution - LATTICE_EPS)
        h = math.ceil((ymax + margin - oy) / resolution - LATTICE_EPS)
        return GridSpec(round(ox, 9), round(oy, 9), resolution, max(1, w), max(1, h))

    def rasterise(self, resolution: float = 0.05, margin: float = 0.5) -> OccupancyMap:
        """The ground-truth trinary map at ``resolution`` (m): ``occupancy (H, W)`` 1 occupied,
        0 free, NaN unknown (see the module docstring for the rules)."""
        key = ("raster", float(resolution), float(margin))
        if key in self._cache:
            return self._cache[key]
        grid = self.grid_spec(resolution, margin)
        if self.occupancy is not None:
            occ_map = resample_map(self.occupancy, grid)
        else:
            occupied = supercover(self.polygons, self.circles, grid)
            free = flood_fill(~occupied, grid, self.spawn_points)
            values = np.full(grid.shape, np.nan, dtype=np.float32)
            values[free] = 0.0
            values[occupied] = 1.0
            occ_map = OccupancyMap(values, grid)
        self._cache[key] = occ_map
        return occ_map


# -- construction -------------------------------------------------------------------------------


def polygon_segments(polygons) -> np.ndarray:
    """``(S, 4)`` the edges of closed polygons (each ``(P, 2)``, not repeated at the end)."""
    if not polygons:
        return np.zeros((0, 4))
    parts = [np.concatenate([p, np.roll(p, -1, axis=0)], axis=1) for p in polygons]
    return np.concatenate(parts).astype(np.float64)


def corridor_loop(cfg: CorridorLoopConfig | None = None) -> World:
    """The generated ``corridor_loop`` world with its default route (``slam_ann.sim.corridor``)."""
    cfg = cfg or CorridorLoopConfig()
    route = corridor_route(cfg)
    return World(
        "corridor_loop",
        tuple(corridor_polygons(cfg)),
        np.zeros((0, 3)),
        np.asarray([route.start_pose[:2]]),
        None,
        route,
        "corridor_loop (generated)",
        {"generator": "slam_ann.sim.corridor", "config": asdict(cfg)},
    )


def generated_world(cfg: WorldConfig) -> World:
    """The building of the generated family (``slam_ann.sim.building``) that ``cfg.seed`` and
    ``cfg.size`` select, with its default route."""
    b = generate_building(cfg.seed, cfg.size, cfg.building)
    return World(
        f"generated_{cfg.seed}",
        tuple(b.polygons),
        b.circles,
        np.asarray([b.route.start_pose[:2]]),
        None,
        b.route,
        f"generated world (seed {cfg.seed})",
        {"generator": "slam_ann.sim.building", "building": b.summary},
    )


def load_world(spec: str | Path | WorldConfig) -> World:
    """A world by built-in name, map_server YAML path or ``WorldConfig``.

    Built-ins: ``turtlebot3_world`` and ``turtlebot3_house`` (the Turtlebot3 Gazebo worlds
    sliced at the LDS height, ROBOTIS, Apache-2.0), ``corridor_loop`` (generated from
    ``configs/world/corridor_loop.yaml``, or from ``WorldConfig.corridor``) and ``generated``
    (the building family; ``generated:<seed>`` picks a member, ``generated:<seed>:<L>x<W>`` one
    of an ``L`` x ``W`` m floor, as ``world.seed`` and ``world.size`` do). Raises ``WorldError`` or
    ``LogFormatError`` naming the file for a bad or missing one.
    """
    if isinstance(spec, WorldConfig):
        cfg = spec
    else:
        text = str(spec)
        if text in BUILTIN_WORLDS:
            cfg = builtin_world_config(text)
        elif text.startswith(GENERATED + ":"):
            cfg = _generated_spec(text)
        elif text.endswith((".yaml", ".yml")) or "/" in text:
            cfg = WorldConfig(name=MAP_WORLD, map=text)
        else:
            raise WorldError(
                f"world {text!r} is neither a built-in world {list(BUILTIN_WORLDS)} nor a "
                "map_server YAML path"
            )
    if cfg.name == MAP_WORLD:
        return load_map_world(cfg.map)
    if cfg.name == "corridor_loop":
        return corridor_loop(cfg.corridor)
    if cfg.name == GENERATED:
        return generated_world(cfg)
    return load_polygon_world(cfg.name)


def _generated_spec(text: str) -> WorldConfig:
    """The ``WorldConfig`` of ``generated:<seed>[:<L>x<W>]``."""
    parts = text.split(":")
    seed = parts[1]
    size = None
    try:
        if len(parts) > 3 or not seed.lstrip("-").isdigit():
            raise ValueError
        if len(parts) == 3:
            length, width = (float(v) for v in parts[2].lower().split("x"))
            size = (length, width)
    except ValueError:
        raise WorldError(
            f"world {text!r}: expected generated:<integer seed> or generated:<seed>:<L>x<W> "
            "(metres, e.g. generated:5:24x15)"
        ) from None
    return replace(builtin_world_config(GENERATED), seed=int(seed), size=size)


def builtin_world_config(name: str) -> WorldConfig:
    """The ``WorldConfig`` of a built-in world, from ``configs/world/<name>.yaml``."""
    return builtin_config(WorldConfig, "world", name)


def load_polygon_world(name: str) -> World:
    """A built-in polygon world: ``<name>.json`` in the package data, with its default route."""
    base = worlds_dir()
    path = base.joinpath(f"{name}.json")
    if not path.is_file():
        raise WorldError(f"built-in world {name!r} not found at {path}")
    data = json.loads(path.read_text())
    try:
        polygons = [np.asarray(p, dtype=np.float64) for p in data["polygons"]]
        spawns = [[s["x"], s["y"]] for s in data.get("spawn_poses", [])]
    except (KeyError, TypeError, ValueError) as err:
        raise LogFormatError(f"{path}: malformed world file ({err})") from None
    polygons, circles = _exact_cylinders(polygons, data.get("objects", []))
    route_file = base.joinpath(f"{name}_route.yaml")
    route = load_route(Path(str(route_file))) if route_file.is_file() else None
    meta = {"source": data.get("source", {}), "scan_height_m": data.get("scan_height_m")}
    return World(name, tuple(polygons), circles, np.asarray(spawns), None, route, str(path), meta)


def _exact_cylinders(polygons: list[np.ndarray], objects: list[dict]):
    """Swap the inscribed polygons of free-standing vertical cylinders for exact circles.

    Gazebo's rays hit the true cylinder; the polygon (a 72-gon) is up to 0.1 mm inside it, and
    costs 72 segments where a circle costs one primitive.
    """
    circles = []
    for obj in objects:
        circ = obj.get("circle")
        if not circ:
            continue
        c, r = np.asarray(circ["center"], dtype=np.float64), float(circ["radius"])
        for k, p in enumerate(polygons):
            dist = np.linalg.norm(p - c, axis=1)
            if len(p) >= 8 and np.all(np.abs(dist - r) < 1e-3 * r + 1e-9):
                polygons.pop(k)
                circles.append([c[0], c[1], r])
                break
    return polygons, np.asarray(circles, dtype=np.float64).reshape(-1, 3)


def load_map_world(yaml_path: str | Path) -> World:
    """A world from a map_server map: its occupied cells are the obstacles."""
    from slam_ann.io.map_server import read_map

    path = Path(yaml_path)
    if not path.is_file():
        raise WorldError(f"{path}: map YAML not found")
    occ_map = read_map(path)
    tri = occ_map.trinary()
    values = np.where(np.isnan(tri), np.nan, tri).astype(np.float32)
    return World(
        path.stem,
        (),
        np.zeros((0, 3)),
        np.zeros((0, 2)),
        OccupancyMap(values, occ_map.grid),
        None,
        str(path),
        {"map": str(path)},
    )


# -- small geometry helpers ---------------------------------------------------------------------


def _signed_area(p: np.ndarray) -> float:
    q = np.roll(p, -1, axis=0)
    return 0.5 * float(np.sum(p[:, 0] * q[:, 1] - q[:, 0] * p[:, 1]))


def _points_in_polygon(pts: np.ndarray, poly: np.ndarray) -> np.ndarray:
    a, b = poly, np.roll(poly, -1, axis=0)
    py = pts[:, 1:2]
    crosses = (a[None, :, 1] > py) != (b[None, :, 1] > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        x = a[None, :, 0] + (py - a[None, :, 1]) * (b[None, :, 0] - a[None, :, 0]) / (
            b[None, :, 1] - a[None, :, 1]
        )
    return (np.sum(crosses & (pts[:, :1] < x), axis=1) % 2) == 1


def _point_segment_distance_np(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(P, S)`` distance from points ``(P, 2)`` to segments ``a, b (S, 2)``."""
    e = b - a
    w = points[:, None, :] - a[None]
    ee = (e * e).sum(-1)
    u = np.clip(np.divide((w * e).sum(-1), ee, out=np.zeros_like(w[..., 0]), where=ee > 0), 0, 1)
    return np.linalg.norm(w - u[..., None] * e[None], axis=-1)


def _segment_segment_distance(a: np.ndarray, b: np.ndarray, segs: np.ndarray) -> np.ndarray:
    """``(P, S)`` distance between path segments ``a -> b (P, 2)`` and ``segs (S, 4)``."""
    c, d = segs[:, :2], segs[:, 2:]
    dist = np.minimum.reduce(
        [
            _point_segment_distance_np(a, c, d),
            _point_segment_distance_np(b, c, d),
            _point_segment_distance_np(c, a, b).T,
            _point_segment_distance_np(d, a, b).T,
        ]
    )

    def orient(p, q, r):  # sign of (q - p) x (r - p), broadcast (P, S)
        return np.sign(
            (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1])
            - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0])
        )

    A, B = a[:, None, :], b[:, None, :]
    C, D = c[None], d[None]
    cross = (orient(A, B, C) * orient(A, B, D) < 0) & (orient(C, D, A) * orient(C, D, B) < 0)
    return np.where(cross, 0.0, dist)
