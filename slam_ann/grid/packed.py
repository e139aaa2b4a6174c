"""Finished trials' maps held losslessly compressed until they are written.

A run of K trials in batches (``slam_ann.rbpf.batches``) keeps every finished trial's best map
while the next batch runs, and all K while the outputs are written; as float32 arrays they would
grow with K. The probabilities are a few hits/visits ratios between long runs of 0 and NaN, so
zlib packs them to a small fraction (sizes and times: docs/benchmarks.md, "Memory"). Packing is
exact: unpacked maps are the same bytes.
"""

from __future__ import annotations

import zlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from slam_ann.grid.spec import GridSpec, OccupancyMap

#: zlib level: the fastest; higher levels save little for several times the time.
ZLIB_LEVEL = 1


@dataclass(frozen=True)
class PackedMap:
    """An ``OccupancyMap`` as zlib-compressed float32 bytes (``data``) and its ``grid``."""

    data: bytes
    grid: GridSpec

    @classmethod
    def pack(cls, occ: OccupancyMap) -> PackedMap:
        """Compress ``occ`` (its ``occupancy (H, W)`` float32, C order)."""
        arr = np.ascontiguousarray(occ.occupancy, dtype=np.float32)
        return cls(zlib.compress(arr, ZLIB_LEVEL), occ.grid)  # the buffer itself, no copy

    def unpack(self) -> OccupancyMap:
        """The map again, bit for bit (a fresh, writable array)."""
        flat = np.frombuffer(zlib.decompress(self.data), dtype=np.float32)
        return OccupancyMap(flat.reshape(self.grid.shape).copy(), self.grid)

    @property
    def nbytes(self) -> int:
        """Bytes the packed map holds."""
        return len(self.data)


class PackedMaps(Sequence):
    """A read-only sequence of ``OccupancyMap`` kept packed: ``maps[k]`` unpacks trial ``k``
    (a new array each time: keep it while using it, drop it after), ``len`` is K."""

    def __init__(self, packed: Iterable[PackedMap]) -> None:
        self._packed: tuple[PackedMap, ...] = tuple(packed)

    @classmethod
    def of(cls, maps: Iterable[OccupancyMap | PackedMap]) -> PackedMaps:
        """Pack ``maps`` (already packed ones are kept as they are; a ``PackedMaps`` is not
        unpacked to be joined)."""
        if isinstance(maps, PackedMaps):
            return maps
        return cls(m if isinstance(m, PackedMap) else PackedMap.pack(m) for m in maps)

    @classmethod
    def join(cls, parts: Iterable[Sequence[OccupancyMap]]) -> PackedMaps:
        """One sequence of the maps of ``parts`` in order, packing only those not yet packed."""
        packed: list[PackedMap] = []
        for part in parts:
            packed.extend(cls.of(part).packed)
        return cls(packed)

    @property
    def packed(self) -> tuple[PackedMap, ...]:
        """The packed maps."""
        return self._packed

    @property
    def nbytes(self) -> int:
        """Bytes held by all packed maps."""
        return sum(p.nbytes for p in self._packed)

    def __len__(self) -> int:
        return len(self._packed)

    def __getitem__(self, index):
        if isinstance(index, slice):
            return [p.unpack() for p in self._packed[index]]
        return self._packed[index].unpack()
