"""The C kernels report an allocation they cannot make; Python raises it as one error."""

from __future__ import annotations

import ctypes

import pytest
import torch

from slam_ann.errors import AllocationError
from slam_ann.rbpf import native

LIB = native.load()
pytestmark = pytest.mark.skipif(LIB is None, reason="no C compiler for the native kernels")

# More beams than any address space holds (2^45 endpoints of 8 bytes: 256 TiB, beyond x86-64's
# 128 TiB of user space), so the allocation fails whatever the machine's overcommit setting.
ABSURD = 2**45


def _p(t: torch.Tensor) -> int:
    return t.data_ptr()


def _geometry():
    """One map of one tile: tiles, table, tiles_per_map, width, height, tiles_x."""
    tiles = torch.zeros(1, 1 << 10, dtype=torch.int32)
    table = torch.zeros(1, dtype=torch.int32)
    return tiles, table


def _score(beams: int, points: int) -> tuple[int, torch.Tensor]:
    """``score_poses`` of one pose with ``unseen_endpoints: skip`` on one empty map, told it has
    ``beams`` endpoints while ``points`` are allocated; returns (bytes failed, scores (1,))."""
    tiles, table = _geometry()
    ids = torch.zeros(1, dtype=torch.int64)
    rot = torch.tensor([1.0, 0.0, 0.0, 1.0])
    shift = torch.zeros(2)
    pts = torch.zeros(points, 2)
    out = torch.zeros(1)
    failed = LIB.score_poses(
        _p(tiles), None, _p(table), 1, 32, 32, 1, _p(ids), _p(rot), _p(shift), 1, _p(pts),
        beams, 1.0, 1, 0.0, 0, 1, _p(out), 1,
    )  # fmt: skip
    return failed, out


def test_score_poses_reports_the_unseen_scratch_it_cannot_allocate():
    failed, out = _score(ABSURD, 1)
    assert failed == 4 * 2 * ABSURD  # 2 floats per endpoint
    assert torch.isnan(out).all()  # the pose is not scored from a missing buffer
    with pytest.raises(AllocationError, match=rf"score_poses\): could not allocate {failed} bytes"):
        native.check(failed, "score_poses")


def test_integrate_reports_its_work_buffers_and_leaves_the_map_alone():
    tiles, table = _geometry()
    tiles[0, 5] = 7
    before = tiles.clone()
    refcount = torch.ones(1, dtype=torch.int32)
    free_stack = torch.zeros(1, dtype=torch.int32)
    header = torch.zeros(4, dtype=torch.int64)
    rot = torch.tensor([1.0, 0.0, 0.0, 1.0])
    shift = torch.zeros(2)
    free = torch.zeros(1, 2)
    hit = torch.zeros(1, 2)
    offs = torch.zeros(2, dtype=torch.int32)
    failed = LIB.integrate(
        _p(tiles), None, _p(table), 1, 32, 32, 1, _p(refcount), _p(free_stack), _p(header), 1,
        _p(rot), _p(shift), _p(free), ABSURD, None, _p(hit), 1, _p(offs), 1, 0.5, 0, 0, 1,
    )  # fmt: skip
    assert failed >= 8 * ABSURD  # the per-sample lists: 8 bytes per free sample at least
    assert torch.equal(tiles, before)
    with pytest.raises(AllocationError, match="integrate"):
        native.check(failed, "integrate")


def test_a_successful_call_reports_nothing():
    failed, _ = _score(4, 4)
    assert failed == 0
    native.check(failed, "score_poses")  # no error
    assert ctypes.c_int64 is LIB.score_poses.restype
