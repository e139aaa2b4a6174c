"""Ray casting against analytic geometry (acceptance 3: 1e-5 m on random rays)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from slam_ann.errors import ShapeError
from slam_ann.sim.raycast import cast_rays, cast_scans
from slam_ann.sim.world import World, box, load_world, polygon_segments

TOL = 1e-5  # m, the acceptance bound
RNG_SEED = 20240611


def _box_distance(p: np.ndarray, theta: np.ndarray, x0, y0, x1, y1) -> np.ndarray:
    """Exit distance of rays from inside an axis-aligned box (slab method)."""
    dx, dy = np.cos(theta), np.sin(theta)
    with np.errstate(divide="ignore"):
        tx = np.where(dx > 0, (x1 - p[:, 0]) / dx, np.where(dx < 0, (x0 - p[:, 0]) / dx, np.inf))
        ty = np.where(dy > 0, (y1 - p[:, 1]) / dy, np.where(dy < 0, (y0 - p[:, 1]) / dy, np.inf))
    return np.minimum(tx, ty)


def _room(x0, y0, x1, y1, t=0.2) -> World:
    """A closed box room: four wall rectangles of thickness t around [x0, x1] x [y0, y1]."""
    walls = (
        box(x0 - t, y0 - t, x1 + t, y0),
        box(x0 - t, y1, x1 + t, y1 + t),
        box(x0 - t, y0, x0, y1),
        box(x1, y0, x1 + t, y1),
    )
    return World("room", walls, spawn_points=np.array([[0.5 * (x0 + x1), 0.5 * (y0 + y1)]]))


def test_box_world_matches_slab_distances():
    rng = np.random.default_rng(RNG_SEED)
    x0, y0, x1, y1 = -1.3, 0.4, 2.7, 3.1
    world = _room(x0, y0, x1, y1)
    p = np.stack([rng.uniform(x0, x1, 5000), rng.uniform(y0, y1, 5000)], axis=1)
    theta = rng.uniform(-math.pi, math.pi, 5000)
    expected = _box_distance(p, theta, x0, y0, x1, y1)
    got = cast_rays(
        torch.from_numpy(p),
        torch.from_numpy(theta),
        torch.from_numpy(world.segments),
        max_range=100.0,
    ).numpy()
    assert np.all(np.isfinite(got))
    assert np.max(np.abs(got - expected)) < TOL
    # Beyond max_range nothing is hit: inf, never a clipped value.
    short = cast_rays(
        torch.from_numpy(p),
        torch.from_numpy(theta),
        torch.from_numpy(world.segments),
        max_range=1.0,
    ).numpy()
    far = expected > 1.0
    assert far.any() and np.all(np.isinf(short[far]))
    assert np.max(np.abs(short[~far] - expected[~far])) < TOL


def test_circle_primitive_matches_analytic_roots():
    rng = np.random.default_rng(RNG_SEED + 1)
    c, R = np.array([0.7, -0.4]), 2.5
    circles = torch.tensor([[c[0], c[1], R]], dtype=torch.float64)
    empty = torch.zeros((0, 4), dtype=torch.float64)
    # From inside (a circular room): the far root.
    r = R * np.sqrt(rng.uniform(0, 0.95, 4000))
    phi = rng.uniform(-math.pi, math.pi, 4000)
    p = c + np.stack([r * np.cos(phi), r * np.sin(phi)], axis=1)
    theta = rng.uniform(-math.pi, math.pi, 4000)
    d = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    w = c - p
    b = np.sum(w * d, axis=1)
    expected = b + np.sqrt(b * b - np.sum(w * w, axis=1) + R * R)
    got = cast_rays(torch.from_numpy(p), torch.from_numpy(theta), empty, 10.0, circles).numpy()
    assert np.max(np.abs(got - expected)) < TOL
    # From outside, aimed at the disc: the near root; aimed past it: no hit.
    q = c + 4.0 * np.stack([np.cos(phi), np.sin(phi)], axis=1)
    aim = np.arctan2(c[1] - q[:, 1], c[0] - q[:, 0]) + rng.uniform(-0.3, 0.3, 4000)
    d = np.stack([np.cos(aim), np.sin(aim)], axis=1)
    w = c - q
    b = np.sum(w * d, axis=1)
    disc = b * b - np.sum(w * w, axis=1) + R * R
    hit = disc >= 0
    got = cast_rays(torch.from_numpy(q), torch.from_numpy(aim), empty, 10.0, circles).numpy()
    assert np.max(np.abs(got[hit] - (b - np.sqrt(disc))[hit])) < TOL
    assert np.all(np.isinf(got[~hit]))


def test_polygonal_circle_matches_regular_polygon_geometry():
    """A 72-gon (how the world files store cylinders) from its centre: the distance to the edge
    is apothem / cos(angle off the edge's normal)."""
    n, R = 72, 1.7
    k = np.arange(n)
    verts = R * np.stack([np.cos(2 * np.pi * k / n), np.sin(2 * np.pi * k / n)], axis=1)
    # The polygon as a wall ring: its edges seen from inside.
    segs = torch.from_numpy(polygon_segments([verts]))
    rng = np.random.default_rng(RNG_SEED + 2)
    theta = rng.uniform(-math.pi, math.pi, 3000)
    apothem = R * math.cos(math.pi / n)
    off = (theta % (2 * np.pi / n)) - np.pi / n  # angle from the nearest edge normal
    expected = apothem / np.cos(off)
    got = cast_rays(
        torch.zeros(3000, 2, dtype=torch.float64), torch.from_numpy(theta), segs, 5.0
    ).numpy()
    assert np.max(np.abs(got - expected)) < TOL


@pytest.mark.parametrize("name", ["turtlebot3_world", "corridor_loop"])
def test_scan_culling_is_exact(name):
    """cast_scans (sector and back-face culling) equals brute force, with origins moving within
    each scan as a spinning laser on a moving robot's do."""
    world = load_world(name)
    occ = world.rasterise()
    rng = np.random.default_rng(RNG_SEED + 3)
    free = np.argwhere(occ.occupancy == 0)
    pick = free[rng.integers(0, len(free), 24)]
    cx, cy = occ.grid.cell_to_world(pick[:, 1], pick[:, 0])
    B = 360
    drift = np.linspace(0.0, 0.024, B)[None, :, None] * rng.normal(size=(24, 1, 2))
    origins = np.stack([cx, cy], axis=1)[:, None, :] + drift
    angles = rng.uniform(-np.pi, np.pi, (24, 1)) + np.linspace(0, 2 * np.pi, B, endpoint=False)
    angles = angles + np.linspace(0.0, 0.1, B)[None, :]
    o, a = torch.from_numpy(origins), torch.from_numpy(angles)
    segs, circ = torch.from_numpy(world.segments), torch.from_numpy(world.circles)
    fast = cast_scans(o, a, segs, 3.5, circ, oriented=True)
    slow = cast_rays(o.reshape(-1, 2), a.reshape(-1), segs, 3.5, circ).reshape(24, B)
    assert torch.equal(torch.isinf(fast), torch.isinf(slow))
    fin = torch.isfinite(slow)
    assert fin.float().mean() > 0.3
    assert torch.max(torch.abs(fast[fin] - slow[fin])) < 1e-12


def test_shapes_are_checked():
    segs = torch.zeros(3, 4, dtype=torch.float64)
    with pytest.raises(ShapeError, match=r"origins must be \(R, 2\)"):
        cast_rays(torch.zeros(5, 3), torch.zeros(5), segs, 1.0)
    with pytest.raises(ShapeError, match="angles must be"):
        cast_rays(torch.zeros(5, 2), torch.zeros(4), segs, 1.0)
    with pytest.raises(ShapeError, match=r"segments must be \(S, 4\)"):
        cast_scans(torch.zeros(2, 5, 2), torch.zeros(2, 5), torch.zeros(3, 3), 1.0)
