"""The generated building family: reproducible, within its ranges, connected and drivable."""

from __future__ import annotations

import math

import numpy as np
import pytest

from slam_ann.errors import ConfigError, WorldError
from slam_ann.sim.config import BuildingConfig, DriveConfig, WorldConfig, builtin_config
from slam_ann.sim.drive import check_route, drive_route
from slam_ann.sim.world import load_world

SEEDS = range(12)


def _world(seed: int, size=None):
    return load_world(WorldConfig(name="generated", seed=seed, size=size))


def _polys_equal(a, b) -> bool:
    return len(a.polygons) == len(b.polygons) and all(
        np.array_equal(p, q) for p, q in zip(a.polygons, b.polygons, strict=True)
    )


def test_the_same_seed_gives_the_same_building_and_others_differ():
    a, b, c = _world(5), _world(5), _world(6)
    assert _polys_equal(a, b) and np.array_equal(a.circles, b.circles)
    assert a.default_route == b.default_route
    assert not _polys_equal(a, c)
    assert load_world("generated:5").meta == a.meta  # the command-line form names the same one


def test_the_command_line_form_takes_a_floor_size():
    w = load_world("generated:5:24x15")
    assert w.meta["building"]["size_m"] == pytest.approx([24.0, 15.0])
    assert w.meta == load_world(WorldConfig(name="generated", seed=5, size=(24.0, 15.0))).meta
    for bad in ("generated:5:24", "generated:5:24x", "generated:x:24x14", "generated:5:1x2:3"):
        with pytest.raises(WorldError, match="generated:<seed>:<L>x<W>"):
            load_world(bad)


@pytest.mark.parametrize("seed", SEEDS)
def test_buildings_stay_within_the_family_ranges(seed):
    cfg = BuildingConfig()
    s = _world(seed).meta["building"]
    length, width = s["size_m"]
    assert cfg.length_range[0] <= length <= cfg.length_range[1]
    assert cfg.width_range[0] <= width <= cfg.width_range[1]
    widths = s["corridor_widths_m"]["vertical"] + s["corridor_widths_m"]["horizontal"]
    lo, hi = cfg.corridor_width_range
    assert all(lo - 0.025 <= w <= hi + 0.025 for w in widths)  # snapped to 5 cm
    nx, ny = s["blocks"]
    assert (
        1 <= nx <= cfg.max_blocks[0] and 1 <= ny <= cfg.max_blocks[1] and nx * ny <= cfg.max_loops
    )
    # The outer loop and every block's loop, each within the family's 50-300 m.
    assert len(s["loops_m"]) == (1 if nx * ny == 1 else 1 + nx * ny)
    assert all(50.0 <= v <= 300.0 for v in s["loops_m"]), s["loops_m"]
    if s["featureless"] is not None:
        f = s["featureless"]
        flo, fhi = cfg.featureless_length_range
        assert flo - 1e-9 <= f["to_m"] - f["from_m"] <= fhi + 1e-9


def test_the_family_holds_every_feature_somewhere():
    summaries = [_world(s).meta["building"] for s in SEEDS]
    assert any(s["featureless"] for s in summaries) and any(not s["featureless"] for s in summaries)
    assert all(s["rooms"] > s["closed_rooms"] > 0 for s in summaries)
    assert sum(s["pillars"] for s in summaries) > 0 and sum(s["clutter"] for s in summaries) > 0
    assert sum(s["pilasters"] for s in summaries) > 0
    assert len({s["blocks"][0] for s in summaries}) > 1  # one and several block columns


def _free(world):
    gt = world.rasterise(0.05, 0.5)
    return gt, gt.occupancy == 0.0


@pytest.mark.parametrize("seed", SEEDS)
def test_route_stays_in_the_connected_free_space_and_every_corridor_is_driven(seed):
    world = _world(seed)
    gt, free = _free(world)
    g = gt.grid
    route = world.default_route
    pts = route.points
    # Every route point is free space reached from the start (the flood fill seeds there).
    ix, iy = g.world_to_cell(pts[:, 0], pts[:, 1])
    assert free[iy, ix].all()
    # The robot clears every obstacle along every straight stretch.
    check_route(world, route, builtin_config(DriveConfig, "drive", "turtlebot3_burger"))
    # Every corridor crossing of the grid is a waypoint: every corridor is driven.
    nx, ny = world.meta["building"]["blocks"]
    crossings = {(round(x, 3), round(y, 3)) for x, y in pts}
    xs = sorted({round(x, 3) for x, _ in pts})
    ys = sorted({round(y, 3) for _, y in pts})
    assert len(xs) >= nx + 1 and len(ys) >= ny + 1
    assert len(crossings) >= (nx + 1) * (ny + 1)
    # A closed tour plus the overlap: it passes its start again.
    s = world.meta["building"]["route_length_m"]
    assert math.isclose(s, float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum()), abs_tol=0.01)


@pytest.mark.parametrize("seed", [3, 11])
def test_open_rooms_are_reachable_and_closed_ones_are_not(seed):
    world = _world(seed)
    gt, free = _free(world)
    known = ~np.isnan(gt.occupancy)
    # Free space reached from the start spans rooms as well as corridors: more than the corridors'
    # own area, and closed rooms stay unknown (not reached), so some interior cells are unknown.
    s = world.meta["building"]
    length, width = s["size_m"]
    corridor_area = (
        sum(s["corridor_widths_m"]["vertical"]) * width
        + sum(s["corridor_widths_m"]["horizontal"]) * length
    )
    assert free.sum() * 0.05**2 > 1.2 * corridor_area
    inner = np.zeros_like(known)
    ix0, iy0 = gt.grid.world_to_cell(0.1, 0.1)
    ix1, iy1 = gt.grid.world_to_cell(length - 0.1, width - 0.1)
    inner[iy0:iy1, ix0:ix1] = True
    assert (~known & inner).sum() > 0


def test_a_small_building_is_driven_to_the_end_of_its_route():
    world = _world(0, size=(20.0, 15.0))
    drive = builtin_config(DriveConfig, "drive", "turtlebot3_burger")
    result = drive_route(world.default_route, drive)
    assert result.completed
    end = result.poses[-1, :2]
    assert np.linalg.norm(end - np.asarray(world.default_route.waypoints[-1])) < 0.05


def test_size_and_family_values_are_checked():
    with pytest.raises(ConfigError, match="world.size"):
        WorldConfig(name="generated", size=(100.0, 20.0))
    with pytest.raises(ConfigError, match="corridor_width_range"):
        BuildingConfig(corridor_width_range=(3.0, 1.5))
    with pytest.raises(ConfigError, match="closed_fraction"):
        BuildingConfig(closed_fraction=1.5)


def _stretch_features(world, f) -> tuple[int, int]:
    """Along the stretch every 5 cm: how many points just behind either corridor wall are not
    solid (a doorway), and how many points inside the corridor are (a pilaster, pillar or
    clutter)."""
    along_axis = 0 if f["axis"] == "h" else 1
    s = np.arange(f["from_m"], f["to_m"], 0.05)
    band_lo, band_hi = f["band_m"]

    def points(across: float) -> np.ndarray:
        p = np.zeros((len(s), 2))
        p[:, along_axis], p[:, 1 - along_axis] = s, across
        return p

    gaps = sum(int((~world.is_occupied(points(c))).sum()) for c in (band_lo - 0.05, band_hi + 0.05))
    inside = np.linspace(band_lo + 0.03, band_hi - 0.03, 12)
    things = sum(int(world.is_occupied(points(c)).sum()) for c in inside)
    return gaps, things


def test_featureless_stretch_has_no_doorway_pilaster_or_pillar():
    checked = 0
    for seed in SEEDS:
        world = _world(seed)
        f = world.meta["building"]["featureless"]
        if f is None:
            continue
        checked += 1
        assert _stretch_features(world, f) == (0, 0), seed
    assert checked >= 3


def test_without_the_stretch_the_same_corridor_has_features():
    # The control for the test above: switch the stretch off and the same span has doorways or
    # pilasters again, in a building otherwise the same.
    hits = 0
    for seed in SEEDS:
        f = _world(seed).meta["building"]["featureless"]
        if f is None:
            continue
        plain = load_world(
            WorldConfig(
                name="generated", seed=seed, building=BuildingConfig(featureless_probability=0.0)
            )
        )
        assert plain.meta["building"]["featureless"] is None
        gaps, things = _stretch_features(plain, f)
        hits += (gaps + things) > 0
    assert hits >= 3
