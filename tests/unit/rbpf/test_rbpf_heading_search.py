"""``heading_search``: a coarse search over yaw before the hill climb. A start heading beyond the
climb's basin (a fast turn whose odometry lags the scan) is found again; a good start stays put;
native and tensor kernels pick the same heading."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from slam_ann.errors import ConfigError
from slam_ann.grid.cells import field_table
from slam_ann.grid.pool import TileMaps
from slam_ann.grid.spec import GridSpec
from slam_ann.io.log import LaserInfo
from slam_ann.rbpf import native
from slam_ann.rbpf.config import GMappingConfig, UnseenEndpoints
from slam_ann.rbpf.kernels import Kernels, NativeKernels
from slam_ann.rbpf.scan import prepare_scan
from slam_ann.sim.raycast import cast_rays
from slam_ann.sim.world import World, box

ANGLES = np.radians(np.arange(360.0))
LASER = LaserInfo(0.12, 8.0)
GRID = GridSpec(-6.0, -6.0, 0.05, 240, 240)


def _room() -> World:
    """A 9 x 7 m room with three pillars placed without symmetry."""
    polys = [box(-4.6, -3.6, 4.6, -3.4), box(-4.6, 3.4, 4.6, 3.6)]
    polys += [box(-4.6, -3.4, -4.4, 3.4), box(4.4, -3.4, 4.6, 3.4)]
    polys += [box(1.0, 1.0, 1.4, 1.4), box(-2.5, -1.5, -2.1, -0.9), box(2.5, -2.6, 3.3, -2.2)]
    return World("room", tuple(polys))


def _kernels(**options):
    cfg = GMappingConfig(particles=1, max_range=8.0, max_urange=8.0, **options)
    table = field_table(cfg.kernel_size, cfg.delta, cfg.sigma, cfg.lsigma)
    out = [Kernels(cfg, table, torch.device("cpu"), False)]
    if native.load() is not None:
        out.append(NativeKernels(cfg, table, native.load()))
    return cfg, out


def _mapped(cfg, kern):
    """The room's scan from the origin, mapped three times at the origin; returns (maps, scan)."""
    segs = torch.as_tensor(_room().segments)
    origins = torch.zeros(360, 2, dtype=torch.float64)
    r = cast_rays(origins, torch.as_tensor(ANGLES), segs, 8.0).numpy()
    scan = prepare_scan(np.where(np.isfinite(r), r, 0.0), ANGLES, LASER, cfg)
    maps = TileMaps(1, GRID, torch.device("cpu"))
    for _ in range(3):
        maps.reserve(maps.tiles_per_map)
        kern.integrate(maps, torch.zeros(1, 3, dtype=torch.float64), scan.free_points,
                       scan.hit_points, 8)  # fmt: skip
    return maps, scan


def _match(start_deg: float, **options):
    """Each backend's matched pose ``(3,)`` from ``(0, 0, start_deg)``."""
    cfg, kernels = _kernels(**options)
    out = []
    for kern in kernels:
        maps, scan = _mapped(cfg, kern)
        start = torch.tensor([[0.0, 0.0, np.radians(start_deg)]], dtype=torch.float64)
        matched, _, _ = kern.scan_match(maps, start, scan.match_points, (0.05, 0.1))
        out.append(matched[0])
    return out


def test_a_heading_beyond_the_climbs_basin_is_found_by_the_search():
    # 28 degrees off: far endpoints land metres from their walls and the climb settles in
    # another basin (measured: 28 degrees; from 20 degrees it still finds the way back), checked
    # here so that the search is what fixes it.
    for pose in _match(28.0):
        assert abs(np.degrees(float(pose[2]))) > 3.0
    for pose in _match(28.0, heading_search=0.6):
        assert abs(np.degrees(float(pose[2]))) < 0.5
        assert float(torch.linalg.norm(pose[:2])) < 0.05


@pytest.mark.parametrize("start_deg", [0.0, 0.8])
def test_a_start_the_climb_can_fix_stays_where_the_climb_takes_it(start_deg):
    # Where the motion sample is already in the right basin the search changes nothing that
    # matters: both end at the mapped pose.
    for with_search in (_match(start_deg), _match(start_deg, heading_search=0.4)):
        for pose in with_search:
            assert abs(np.degrees(float(pose[2]))) < 0.5
            assert float(torch.linalg.norm(pose[:2])) < 0.05


@pytest.mark.skipif(native.load() is None, reason="no C compiler for the native kernels")
@pytest.mark.parametrize(
    "options",
    [{}, {"unseen_endpoints": UnseenEndpoints.skip, "motion_prior": 1.0}],
    ids=["gmapping", "lds01_rules"],
)
def test_native_and_tensor_kernels_pick_the_same_heading(options):
    for start in (-26.0, 9.0, 30.0):
        torch_pose, native_pose = _match(start, heading_search=0.6, **options)
        assert torch.allclose(torch_pose, native_pose, atol=1e-9), (start, options)


@pytest.mark.parametrize(
    ("field", "value", "what"),
    [
        ("heading_search", -0.1, "in \\[0, pi\\]"),
        ("heading_search", 4.0, "in \\[0, pi\\]"),
        ("heading_search_step", 0.0, "> 0"),
        ("heading_search_step", 0.0001, "<= 1000"),
    ],
)
def test_a_bad_heading_search_is_refused_naming_the_field(field, value, what):
    options = {"heading_search": 0.4, field: value}
    with pytest.raises(ConfigError, match=rf"slam\.heading_search\S* must be {what}"):
        GMappingConfig(**options)
