"""The corridor effect (docs/accuracy.md): exploring a corridor, GMapping's miss rule shortens it
and skipping the beams that end in never-observed space (``unseen_endpoints``) does not; where
nothing along the corridor fixes the pose, the climb's ``motion_prior`` keeps the motion model's."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from slam_ann.grid.cells import field_table
from slam_ann.grid.pool import TileMaps
from slam_ann.grid.spec import GridSpec
from slam_ann.io.log import LaserInfo
from slam_ann.rbpf import native
from slam_ann.rbpf.config import GMappingConfig, UnseenEndpoints
from slam_ann.rbpf.kernels import Kernels, NativeKernels
from slam_ann.rbpf.likelihood import seen_endpoints
from slam_ann.rbpf.scan import prepare_scan
from slam_ann.sim.raycast import cast_rays
from slam_ann.sim.rooms import wall_with_gaps
from slam_ann.sim.world import World, box

ANGLES = np.radians(np.arange(360.0))
LASER = LaserInfo(0.12, 3.5)
STEP = 0.3  # m between processed scans (the lds01 preset's linear_update)
STEPS = 40


def _doors_corridor() -> World:
    """A 2 m corridor with a 0.9 m doorway every 4 m on each side (offset), rooms behind: the
    along-axis features are door edges only, as in a generated building's block corridors."""
    gaps = [(x, x + 0.9) for x in np.arange(2.0, 38.0, 4.0)]
    polys = wall_with_gaps(-5, 40, -1.2, -1.0, gaps)
    polys += wall_with_gaps(-5, 40, 1.0, 1.2, [(a + 1.7, b + 1.7) for a, b in gaps])
    polys += [box(-5, -4.2, 40, -4.0), box(-5, 4.0, 40, 4.2)]
    polys += [box(x - 0.1, -4.0, x + 0.1, -1.2) for x in np.arange(0.0, 40.0, 4.0)]
    polys += [box(x + 1.6, 1.2, x + 1.8, 4.0) for x in np.arange(0.0, 40.0, 4.0)]
    return World("doors", tuple(polys))


def _kernels(mode: UnseenEndpoints):
    cfg = GMappingConfig(particles=1, max_range=3.5, max_urange=3.5, unseen_endpoints=mode)
    table = field_table(cfg.kernel_size, cfg.delta, cfg.sigma, cfg.lsigma)
    out = [Kernels(cfg, table, torch.device("cpu"), False)]
    if native.load() is not None:
        out.append(NativeKernels(cfg, table, native.load()))
    return cfg, out


def _explore(world: World, cfg: GMappingConfig, kern, sigma=None) -> float:
    """Drive ``STEPS`` x ``STEP`` m along the corridor with perfect odometry, matching each
    noise-free scan against the map so far; returns the along-axis error at the end (m)."""
    segs = torch.as_tensor(world.segments)
    maps = TileMaps(1, GridSpec(-6.0, -5.2, 0.05, 1024, 224), torch.device("cpu"))
    pose = torch.zeros(1, 3, dtype=torch.float64)
    x = 0.0
    for step in range(STEPS):
        origins = torch.tensor([[x, 0.0]], dtype=torch.float64).expand(360, 2)
        r = cast_rays(origins, torch.as_tensor(ANGLES), segs, 3.5).numpy()
        scan = prepare_scan(np.where(np.isfinite(r), r, 0.0), ANGLES, LASER, cfg)
        if step:
            pose, _, _ = kern.scan_match(maps, pose, scan.match_points, sigma)
        maps.reserve(maps.tiles_per_map)
        kern.integrate(maps, pose, scan.free_points, scan.hit_points, 8, scan.free_beams)
        x += STEP
        pose = pose + torch.tensor([[STEP, 0.0, 0.0]], dtype=torch.float64)
    return float(pose[0, 0]) - x


def test_gmappings_miss_rule_shortens_an_explored_corridor_and_skipping_does_not():
    world = _doors_corridor()
    # Miss: every scan is pulled back toward the mapped part (measured: -0.6 to -0.9 m over
    # 11.7 m). Skip stays within 6 cells (measured 0.18-0.23 m): door edges seen at grazing
    # angles are placed to a few cells, and 40 scans add up what is left.
    cfg, kernels = _kernels(UnseenEndpoints.miss)
    for kern in kernels:
        assert _explore(world, cfg, kern) < -0.5, type(kern).__name__
    for mode in (UnseenEndpoints.skip, UnseenEndpoints.skip_match):
        cfg, kernels = _kernels(mode)
        for kern in kernels:
            assert abs(_explore(world, cfg, kern)) < 6 * cfg.delta, (mode, type(kern))


@pytest.mark.skipif(native.load() is None, reason="no C compiler for the native kernels")
@pytest.mark.parametrize("mode", list(UnseenEndpoints))
def test_native_and_tensor_scores_agree_with_each_rule(mode):
    world = _doors_corridor()
    cfg, (torch_k, native_k) = _kernels(mode)
    segs = torch.as_tensor(world.segments)
    maps = TileMaps(1, GridSpec(-6.0, -5.2, 0.05, 1024, 224), torch.device("cpu"))
    origins = torch.zeros(360, 2, dtype=torch.float64)
    r = cast_rays(origins, torch.as_tensor(ANGLES), segs, 3.5).numpy()
    scan = prepare_scan(np.where(np.isfinite(r), r, 0.0), ANGLES, LASER, cfg)
    maps.reserve(maps.tiles_per_map)
    native_k.integrate(
        maps, torch.zeros(1, 3, dtype=torch.float64), scan.free_points, scan.hit_points, 8
    )
    # Poses from on the mapped pose to a metre ahead: ever more endpoints in unseen space.
    poses = torch.zeros(9, 3, dtype=torch.float64)
    poses[:, 0] = torch.linspace(0.0, 1.0, 9)
    poses[:, 2] = torch.linspace(-0.02, 0.02, 9)
    ids = torch.zeros(9, dtype=torch.int64)
    for loglik in (False, True):
        a = torch_k.score(maps, ids, poses, scan.match_points, loglik=loglik)
        b = native_k.score(maps, ids, poses, scan.match_points, loglik=loglik)
        assert torch.allclose(a, b, rtol=1e-5, atol=1e-3), (loglik, a, b)
    m_t = torch_k.scan_match(maps, poses[4:5], scan.match_points)[0]
    m_n = native_k.scan_match(maps, poses[4:5], scan.match_points)[0]
    assert torch.allclose(m_t, m_n, atol=1e-9)


def test_seen_endpoints_needs_all_four_cells_of_the_read_touched():
    # One scan mapped at the origin: its own endpoints are mostly seen, the same scan from 2 m
    # ahead ends mostly in unseen space, and an empty map sees nothing.
    world = _doors_corridor()
    cfg, (kern, *_) = _kernels(UnseenEndpoints.skip)
    segs = torch.as_tensor(world.segments)
    origins = torch.zeros(360, 2, dtype=torch.float64)
    r = cast_rays(origins, torch.as_tensor(ANGLES), segs, 3.5).numpy()
    scan = prepare_scan(np.where(np.isfinite(r), r, 0.0), ANGLES, LASER, cfg)
    maps = TileMaps(2, GridSpec(-6.0, -5.2, 0.05, 1024, 224), torch.device("cpu"))
    maps.reserve(maps.tiles_per_map)
    kern.integrate(
        maps, torch.zeros(1, 3, dtype=torch.float64), scan.free_points, scan.hit_points, 8
    )
    poses = torch.tensor([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 0.0, 0.0]], dtype=torch.float64)
    ids = torch.tensor([0, 0, 1])
    g = maps.grid
    seen = seen_endpoints(
        maps.tiles.view(-1), maps.read_offsets(), ids, poses, scan.match_points,
        torch.tensor([g.origin_x, g.origin_y], dtype=torch.float64), g.resolution, g.width,
        g.height, maps.tiles_x, maps.tiles_per_map,
    )  # fmt: skip
    here, ahead, empty = (float(v) for v in seen.mean(dim=1))
    assert here > 0.3 and ahead < here and empty == 0.0
    # From 2 m ahead, every endpoint beyond what the scan at the origin reached is unseen.
    pts = scan.match_points.to(torch.float64)
    beyond = pts[:, 0] + 2.0 > 3.5 + 2 * g.resolution
    assert beyond.sum() > 10 and float(seen[1][beyond].sum()) == 0.0


def _plain_corridor() -> World:
    """A 2 m corridor with nothing along it: the score cannot fix the pose along its axis."""
    return World("plain", (box(-5, -1.2, 40, -1.0), box(-5, 1.0, 40, 1.2)))


def test_motion_prior_keeps_a_direction_the_scan_cannot_fix():
    # Along a corridor with nothing in it the climb follows tiny score differences (measured:
    # 0.09 m with the tensor programs and 1.9 m with the C kernels over 11.7 m: rounding decides);
    # with the prior every match stays where the motion model put it, so perfect odometry gives
    # the true length to within half a cell on both.
    world = _plain_corridor()
    errors = {}
    for prior in (0.0, 1.0):
        cfg = GMappingConfig(
            particles=1, max_range=3.5, max_urange=3.5, unseen_endpoints=UnseenEndpoints.skip,
            motion_prior=prior,
        )  # fmt: skip
        table = field_table(cfg.kernel_size, cfg.delta, cfg.sigma, cfg.lsigma)
        kernels = [Kernels(cfg, table, torch.device("cpu"), False)]
        if native.load() is not None:
            kernels.append(NativeKernels(cfg, table, native.load()))
        for kern in kernels:
            errors[prior, type(kern).__name__] = abs(_explore(world, cfg, kern, (0.03, 0.06)))
    for (prior, name), err in errors.items():
        if prior:
            assert err < 0.5 * cfg.delta, name
            assert err < errors[0.0, name], name


def test_motion_prior_still_recovers_a_known_offset():
    # Where the scan does fix the pose (door edges, room walls) the prior only tempers the match:
    # a 3 cm / -2 cm / 1 deg offset comes back to within a cell.
    world = _doors_corridor()
    cfg = GMappingConfig(particles=1, max_range=3.5, max_urange=3.5, motion_prior=1.0)
    table = field_table(cfg.kernel_size, cfg.delta, cfg.sigma, cfg.lsigma)
    kernels = [Kernels(cfg, table, torch.device("cpu"), False)]
    if native.load() is not None:
        kernels.append(NativeKernels(cfg, table, native.load()))
    segs = torch.as_tensor(world.segments)
    origins = torch.zeros(360, 2, dtype=torch.float64)
    r = cast_rays(origins, torch.as_tensor(ANGLES), segs, 3.5).numpy()
    scan = prepare_scan(np.where(np.isfinite(r), r, 0.0), ANGLES, LASER, cfg)
    found = []
    for kern in kernels:
        maps = TileMaps(1, GridSpec(-6.0, -5.2, 0.05, 1024, 224), torch.device("cpu"))
        for _ in range(3):
            maps.reserve(maps.tiles_per_map)
            kern.integrate(maps, torch.zeros(1, 3, dtype=torch.float64), scan.free_points,
                           scan.hit_points, 8)  # fmt: skip
        start = torch.tensor([[0.03, -0.02, np.radians(1.0)]], dtype=torch.float64)
        matched, score, _ = kern.scan_match(maps, start, scan.match_points, (0.03, 0.06))
        assert float(torch.linalg.norm(matched[0, :2])) < cfg.delta, type(kern).__name__
        assert abs(float(matched[0, 2])) < np.radians(0.5)
        plain = kern.score(maps, torch.zeros(1, dtype=torch.int64), matched, scan.match_points)
        assert torch.allclose(score, plain, rtol=1e-5)  # the score itself, not the objective
        found.append(matched)
    assert all(torch.allclose(m, found[0], atol=1e-9) for m in found)
