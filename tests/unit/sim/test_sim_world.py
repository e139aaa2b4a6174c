"""Worlds: built-ins, ground-truth rasterisation, map_server worlds, corridor_loop."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from PIL import Image

from slam_ann.errors import LogFormatError, WorldError
from slam_ann.grid.spec import GridSpec, OccupancyMap
from slam_ann.io.map_server import write_map
from slam_ann.sim.config import CorridorLoopConfig, DriveConfig, WorldConfig
from slam_ann.sim.drive import check_route
from slam_ann.sim.raycast import cast_rays
from slam_ann.sim.world import World, box, corridor_loop, load_world, worlds_dir


def _shipped(name: str) -> np.ndarray:
    """The shipped PGM as occupancy (bottom row first): 1 occupied, 0 free, NaN unknown."""
    img = np.array(Image.open(str(worlds_dir().joinpath(f"{name}.pgm"))))[::-1]
    out = np.full(img.shape, np.nan)
    out[img == 0] = 1.0
    out[img == 254] = 0.0
    return out


def _same(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.nan_to_num(a, nan=-1.0) == np.nan_to_num(b, nan=-1.0)


def _closes_loop(pts: np.ndarray, near: float = 0.3, apart: float = 5.0) -> bool:
    """Does the path come back within ``near`` m of where it was ``apart`` m of travel before?"""
    dense, along = [], []
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        n = max(2, int(np.ceil(np.linalg.norm(b - a) / 0.05)))
        f = np.linspace(0.0, 1.0, n, endpoint=False)[:, None]
        dense.append(a + f * (b - a))
    dense = np.concatenate(dense)
    along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(dense, axis=0), axis=1))])
    close = np.linalg.norm(dense[:, None] - dense[None], axis=-1) < near
    return bool(np.any(close & (np.abs(along[:, None] - along[None]) > apart)))


def test_turtlebot3_world_rasterises_to_the_shipped_map():
    occ = load_world("turtlebot3_world").rasterise(0.05)
    assert occ.grid == GridSpec(-3.8, -3.9, 0.05, 180, 156)
    assert _same(occ.occupancy, _shipped("turtlebot3_world")).all()


def test_turtlebot3_house_rasterises_close_to_the_shipped_map():
    occ = load_world("turtlebot3_house").rasterise(0.05)
    assert occ.grid == GridSpec(-8.1, -5.9, 0.05, 324, 236)
    # Edges within micrometres of a cell boundary may fall either way: 11 of 76,464 cells.
    assert (~_same(occ.occupancy, _shipped("turtlebot3_house"))).sum() <= 20


def test_builtin_worlds_ship_credit_spawns_and_valid_routes():
    readme = worlds_dir().joinpath("README.md").read_text()
    assert "Apache" in readme and "ROBOTIS" in readme
    drive = DriveConfig()
    for name in ("turtlebot3_world", "turtlebot3_house", "corridor_loop"):
        world = load_world(name)
        assert world.default_route is not None
        check_route(world, world.default_route, drive)
        assert _closes_loop(world.default_route.points), name
    world = load_world("turtlebot3_world")
    np.testing.assert_allclose(world.spawn_points, [[-2.0, -0.5]])
    np.testing.assert_allclose(
        load_world("turtlebot3_house").spawn_points, [[-3.0, 1.0], [-2.0, -0.5]]
    )
    # Cylinders are exact circles (Gazebo's rays hit the true cylinder).
    assert len(world.circles) == 9 and np.allclose(world.circles[:, 2], 0.15)


def test_supercover_free_and_unknown_rules():
    # A room on lattice lines: its walls cover exactly their cells, nothing bleeds inside.
    walls = (
        box(-0.2, -0.2, 2.2, 0.0),
        box(-0.2, 1.0, 2.2, 1.2),
        box(-0.2, 0.0, 0.0, 1.0),
        box(2.0, 0.0, 2.2, 1.0),
    )
    tiny = box(1.01, 0.51, 1.03, 0.53)  # 2 cm, inside one 0.1 m cell
    world = World("room", (*walls, tiny), spawn_points=np.array([[0.5, 0.5]]))
    occ = world.rasterise(0.1, margin=0.3)
    g = occ.grid
    assert (g.origin_x, g.origin_y) == pytest.approx((-0.5, -0.5))
    v = occ.occupancy
    inner = v[5:15, 5:25]  # cells of [0, 2] x [0, 1]
    assert np.nansum(inner) == 1.0 and inner[5, 10] == 1.0  # only the tiny square's cell
    assert np.all(inner[~np.isnan(inner)] >= 0) and not np.isnan(inner).any()
    assert np.sum(v == 1.0) == 2 * 24 * 2 + 2 * 10 * 2 + 1
    assert np.isnan(v[0, 0]) and np.isnan(v[-1, -1])  # outside the walls: unknown
    # A cell only touched by a wall's face is not occupied; a 1 mm overlap makes it occupied.
    nudged = World("n", (box(0.0, 0.0, 0.501, 0.2),), spawn_points=np.array([[1.0, 1.0]]))
    o2 = nudged.rasterise(0.1, margin=0.0)
    assert o2.occupancy[0, 5] == 1.0 and o2.grid.width == 6


def test_world_without_walls_is_rejected():
    with pytest.raises(WorldError, match="has no walls"):
        World("empty", (np.zeros((3, 2)),))
    empty = OccupancyMap(np.zeros((5, 5), np.float32), GridSpec(0, 0, 0.1, 5, 5))
    with pytest.raises(WorldError, match="no walls"):
        World("m", occupancy=empty, source="m.yaml")


def test_map_world_round_trip(tmp_path):
    """A map_server world: boundary segments of its occupied cells, the same caster."""
    world = World(
        "room",
        (
            box(-0.2, -0.2, 2.2, 0.0),
            box(-0.2, 1.0, 2.2, 1.2),
            box(-0.2, 0.0, 0.0, 1.0),
            box(2.0, 0.0, 2.2, 1.0),
        ),
        spawn_points=np.array([[1.0, 0.5]]),
    )
    occ = world.rasterise(0.05)
    yaml_path = write_map(occ, tmp_path / "room.yaml")
    mw = load_world(str(yaml_path))
    assert mw.occupancy is not None and len(mw.segments) > 0
    # Merged runs: the room's inner faces are 4 segments, the outer faces 4 more.
    assert len(mw.segments) == 8
    rng = np.random.default_rng(5)
    p = np.stack([rng.uniform(0.1, 1.9, 500), rng.uniform(0.1, 0.9, 500)], axis=1)
    th = rng.uniform(-np.pi, np.pi, 500)
    a = cast_rays(torch.from_numpy(p), torch.from_numpy(th), torch.from_numpy(mw.segments), 9.0)
    b = cast_rays(torch.from_numpy(p), torch.from_numpy(th), torch.from_numpy(world.segments), 9.0)
    assert torch.max(torch.abs(a - b)) < 1e-9
    same = mw.rasterise(0.05)
    assert _same(same.occupancy, occ.occupancy).all()
    coarse = mw.rasterise(0.1)
    assert np.nansum(coarse.occupancy) >= np.nansum(occ.occupancy) / 4
    assert mw.is_occupied(np.array([[1.0, -0.1], [1.0, 0.5]])).tolist() == [True, False]


def test_map_world_errors_name_the_file(tmp_path):
    with pytest.raises(WorldError, match="nowhere.yaml: map YAML not found"):
        load_world(str(tmp_path / "nowhere.yaml"))
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        "image: missing.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n"
        "occupied_thresh: 0.65\nfree_thresh: 0.196\nnegate: 0\n"
    )
    with pytest.raises(LogFormatError, match="missing.pgm"):
        load_world(str(bad))
    with pytest.raises(WorldError, match="neither a built-in world"):
        load_world("no_such_world")


def test_world_config_picks_the_corridor_parameters():
    small = CorridorLoopConfig(length=20.0, width=10.0, rooms_per_side=4, closed_rooms=(1,))
    w = load_world(WorldConfig(name="corridor_loop", corridor=small))
    xmin, ymin, xmax, ymax = w.bounds
    assert (xmax - xmin, ymax - ymin) == pytest.approx((20.4, 10.4))


def test_corridor_loop_layout():
    cfg = CorridorLoopConfig()
    world = corridor_loop(cfg)
    xmin, ymin, xmax, ymax = world.bounds
    assert (xmax - xmin, ymax - ymin) == pytest.approx((43.4, 16.4))  # walls included
    occ = world.rasterise()
    # The corridor is ~2 m wide all round: free across the south and west corridors.
    g = occ.grid
    for x, y0, y1 in ((10.0, 0.16, 1.95), (30.0, 0.16, 1.95)):
        ix, iy0 = g.world_to_cell(x, y0)
        _, iy1 = g.world_to_cell(x, y1)
        assert np.all(occ.occupancy[iy0 : iy1 + 1, ix] == 0.0)
    # Some rooms are reachable through doorways, the closed ones are not.
    room_w = (cfg.length - 2 * cfg.corridor_width) / cfg.rooms_per_side
    for i in range(cfg.rooms_per_side):
        x = cfg.corridor_width + (i + 0.15) * room_w
        ix, iy = g.world_to_cell(x, 2.5)
        expected = np.nan if i in cfg.closed_rooms else 0.0
        np.testing.assert_equal(occ.occupancy[iy, ix], expected)
    # The default route drives the loop and past its start: about 110 m + overlap.
    pts = world.default_route.points
    length = np.linalg.norm(np.diff(pts, axis=0), axis=1).sum()
    assert length == pytest.approx(2 * (41 + 14) - 3.0 + 3.0 + cfg.route_overlap, abs=1e-9)
    d, _ = world.path_clearance(pts[:-1], pts[1:])
    assert d.min() >= 0.8
