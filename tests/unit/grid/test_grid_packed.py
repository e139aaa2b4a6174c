"""Packed maps (slam_ann.grid.packed): exact round trip, much smaller than float32, a sequence."""

import numpy as np
import pytest

from slam_ann.grid.packed import PackedMap, PackedMaps
from slam_ann.grid.spec import GridSpec, OccupancyMap


def slam_like_map(seed: int, h: int = 300, w: int = 260) -> OccupancyMap:
    """A map shaped like a SLAM result: unknown border, free interior, a few hits/visits ratios
    on walls (every float bit pattern must survive, NaN placement included)."""
    rng = np.random.default_rng(seed)
    occ = np.full((h, w), np.nan, dtype=np.float32)
    occ[20:-20, 15:-15] = 0.0
    walls = rng.random((h, w)) < 0.03
    hits = rng.integers(1, 9, size=(h, w))
    visits = hits + rng.integers(0, 9, size=(h, w))
    occ[walls] = (hits / visits)[walls].astype(np.float32)
    occ[0, 0] = -0.0  # signed zero: a bit pattern a lossy codec would lose
    return OccupancyMap(occ, GridSpec(-1.25, 3.5, 0.05, w, h))


def test_round_trip_is_bit_exact():
    m = slam_like_map(0)
    back = PackedMap.pack(m).unpack()
    assert back.grid == m.grid
    assert back.occupancy.dtype == np.float32
    assert back.occupancy.tobytes() == m.occupancy.tobytes()
    assert back.occupancy.flags.writeable


def test_packed_is_much_smaller_than_float32():
    m = slam_like_map(1)
    p = PackedMap.pack(m)
    # 3 % of cells carry one of ~50 ratios, the rest is 0 or NaN: zlib gets far below the
    # 4 bytes per cell a float32 array holds (measured ~0.4 bytes here; the bound leaves room)
    assert p.nbytes < m.occupancy.nbytes / 4


def test_packed_maps_sequence_and_join():
    maps = [slam_like_map(s, 40 + s, 50 + s) for s in range(5)]
    a, b = PackedMaps.of(maps[:2]), PackedMaps.of(maps[2:])
    assert PackedMaps.of(a) is a  # already packed: not packed again
    joined = PackedMaps.join([a, b])
    assert len(joined) == 5
    assert joined.packed[:2] == a.packed  # joined without unpacking
    for got, want in zip(joined, maps, strict=True):
        assert got.grid == want.grid
        assert got.occupancy.tobytes() == want.occupancy.tobytes()
    assert [m.grid for m in joined[1:3]] == [maps[1].grid, maps[2].grid]
    assert joined[-1].grid == maps[-1].grid
    with pytest.raises(IndexError):
        joined[5]
    # a plain list joins too (packed on the way in)
    mixed = PackedMaps.join([maps[:1], b])
    assert len(mixed) == 4 and mixed[0].occupancy.tobytes() == maps[0].occupancy.tobytes()
