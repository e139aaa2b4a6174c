"""The per-endpoint scoring that ``backend=compile`` compiles (``slam_ann.rbpf.fused``): run
eagerly it must return what the eager programs return, bit for bit, on a mapped run's pool (shared
and private tiles, endpoints at tile edges and beyond the grid), and the compiled kernels must use
it where it applies and fall back where it does not."""

from __future__ import annotations

import pytest
import torch

from slam_ann.rbpf import fused, likelihood, scanmatch
from slam_ann.rbpf.config import GMappingConfig, MatchTarget
from slam_ann.rbpf.filter import RBPF
from slam_ann.rbpf.kernels import Kernels
from slam_ann.rbpf.scan import prepare_scan

LDS = dict(max_range=3.5, max_urange=3.5, linear_update=0.3, angular_update=0.1, particles=4)


@pytest.fixture(scope="module")
def mapped(tb3_run):
    """``(kernels, maps, points, poses (R, 3))``: a two-trial run's pool after 200 readings, one
    scan's match points, and poses around the particles' own (some far outside the grid)."""
    log = tb3_run.log.select(slice(0, 200))
    rbpf = RBPF(GMappingConfig(**LDS), log.laser, log.angles, trials=2, seed=3, backend="torch")
    rbpf.run(log)
    k, maps = rbpf.kernels, rbpf.state.maps
    points = prepare_scan(log.ranges[150], log.angles, log.laser, k.cfg).match_points
    g = torch.Generator().manual_seed(5)
    own = rbpf.state.poses.reshape(maps.maps, 3)
    spread = torch.tensor([0.4, 0.4, 0.5], dtype=torch.float64)
    near = own.repeat(6, 1) + (torch.rand(6 * maps.maps, 3, generator=g, dtype=torch.float64)
                               - 0.5) * spread  # fmt: skip
    far = own + torch.tensor([40.0, -40.0, 0.0], dtype=torch.float64)
    return k, maps, points, torch.cat([near, far])


def geometry(k: Kernels, maps):
    return (*k._geo(maps),)


def test_scores_equal_the_eager_programs_bit_for_bit(mapped):
    k, maps, points, poses = mapped
    tiles, offsets = k._pool(maps)
    plane = k._plane.read(maps)
    ids = torch.arange(poses.shape[0]) % maps.maps
    axes, values = k._axes_of(maps), k._values[True]
    scale = k.table.score_scale
    weights = likelihood.seen_endpoints(tiles, offsets, ids, poses, points, *geometry(k, maps),
                                        axes)  # fmt: skip
    got_seen = fused.seen_endpoints(tiles, offsets, ids, poses, points, *geometry(k, maps), axes)
    assert torch.equal(got_seen, weights)
    assert 0 < float(weights.mean()) < 1  # some endpoints seen, some not
    for src in (plane, tiles):
        for w in (None, weights):
            args = (src, offsets, ids, poses, points, *geometry(k, maps), scale, True, 0.0,
                    False, None, w, axes, values)  # fmt: skip
            want = likelihood.pose_scores(*args)
            assert torch.equal(fused.pose_scores(*args), want)
            assert float(want.max()) > 1.0  # the poses near the particles score their map
    # Mean hits decode each corner's word: the value table does not apply, even when given.
    args = (tiles, offsets, ids, poses, points, *geometry(k, maps), scale, True, 0.0, True, None,
            None, axes, values)  # fmt: skip
    assert torch.equal(fused.pose_scores(*args), likelihood.pose_scores(*args))


@pytest.mark.parametrize("prior", [(0.0, 1.0, 1.0), (1.0, 0.2, 0.1)])
def test_climb_rounds_equal_the_eager_rounds_bit_for_bit(mapped, prior):
    k, maps, points, poses = mapped
    tiles, offsets = k._pool(maps)
    plane = k._plane.read(maps)
    A = poses.shape[0]
    ids = torch.arange(A) % maps.maps
    axes, values = k._axes_of(maps), k._values[True]
    geo = geometry(k, maps)
    weights = likelihood.seen_endpoints(tiles, offsets, ids, poses, points, *geo, axes)
    score = likelihood.pose_scores(plane, offsets, ids, poses, points, *geo, k.table.score_scale,
                                   True, 0.0, False, None, weights, axes, values)  # fmt: skip
    state = (poses.clone(), score, torch.full_like(score, -1.0),
             k._steps.expand(A, 3).clone(), torch.zeros(A, dtype=torch.int64))  # fmt: skip
    moved = 0
    for _ in range(12):
        args = (plane, offsets, ids, *state, points, *geo, k.table.score_scale,
                k.cfg.iterations, False, None, weights, poses, prior, axes, values,
                k._moves)  # fmt: skip
        want = scanmatch.climb_round(*args)
        got = fused.round_of_climb(*args)
        for a, b in zip(want, got, strict=True):
            assert torch.equal(a, b)
        moved += int((want[0] != state[0]).any(1).sum())
        state = want[:5]
    assert moved > A  # the rounds took steps


def test_compiled_kernels_take_the_per_endpoint_form_where_it_applies(mapped, monkeypatch):
    k, maps, points, poses = mapped
    calls = []
    for name in ("pose_scores", "round_of_climb", "seen_endpoints"):
        real = getattr(fused, name)

        def counted(*a, _real=real, _name=name, **kw):
            calls.append(_name)
            return _real(*a, **kw)

        monkeypatch.setattr(fused, name, counted)
    monkeypatch.setattr(torch, "compile", lambda fn, **kw: fn)  # the same functions, eager
    ids = torch.arange(maps.maps)
    start = poses[: maps.maps]
    for target in (MatchTarget.centres, MatchTarget.mean_hits):
        cfg = GMappingConfig(**{**LDS, "match_target": target})
        eager = Kernels(cfg, k.table, torch.device("cpu"), False)
        compiled = Kernels(cfg, k.table, torch.device("cpu"), True)
        calls.clear()
        for a, b in zip(eager.scan_match(maps, start, points), compiled.scan_match(
            maps, start, points), strict=True):  # fmt: skip
            assert torch.equal(a, b)
        assert torch.equal(eager.score(maps, ids, start, points, loglik=True),
                           compiled.score(maps, ids, start, points, loglik=True))  # fmt: skip
        assert {"pose_scores", "round_of_climb"} <= set(calls)
