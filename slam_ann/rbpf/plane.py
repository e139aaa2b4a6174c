"""The score of every pool word, kept beside the words, for the tensor scan match on the CPU.

Under ``match_target: centres`` a word's score value depends on its target fields alone
(``slam_ann.rbpf.likelihood.centre_values``), so the scan match reads a word and then looks its
value up: a mask and a second gather for each of the four corners of every endpoint, a sixth of
an eager round's time on the CPU. A plane of those values, one float32 per pool word, lets the
match gather the value directly, eager or compiled (``backend=compile`` on MIT CSAIL: 10 % less
CPU for the whole run). It is rewritten only for the tiles a scan's map update wrote (about a
thousand rows a scan on MIT CSAIL at 30 particles, against the ~1.6 million endpoints the match
reads), and rebuilt from the live rows when the pool was written by other means.

Eager, the plane holds quads: each word's value with those of its +x, +y and +x+y neighbours in
the same tile, so one 16-byte gather reads an endpoint's four corners
(``slam_ann.rbpf.likelihood.quad_reads``; four times the plane's memory, rows never written
cost none). Compiled code reads the one-value plane: the quads' corner-by-corner reads at tile
edges select positions on the host, which a compiled graph cannot.
"""

from __future__ import annotations

import weakref

import torch
import torch.nn.functional as F

from slam_ann.grid.cells import TARGET_FIELDS, TILE, TILE_CELLS, take
from slam_ann.grid.occupancy import unique_entries
from slam_ann.grid.pool import TileMaps, zero_words


class ScorePlane:
    """``lut[word & TARGET_FIELDS]`` for every word of one pool (``lut``: ``centre_values`` of
    the score, ``(2^17,)`` float32), in step with the words.

    ``read(maps)`` gives the plane, rebuilding it when it has not followed every write of
    ``maps`` (``TileMaps.version``); ``wrote(maps, entries, version)`` follows one integrate
    that took the pool from ``version`` and wrote the tiles of ``entries``. The zero row reads
    0.0, the value of the empty word under the score (no target). ``quads``: each word holds
    ``(own, +x, +y, +x+y)`` values within its tile (see the module's docstring).
    """

    def __init__(self, lut: torch.Tensor, quads: bool = False):
        self.lut = lut
        self.quads = bool(quads)
        self.plane: torch.Tensor | None = None  # (C + 1, 1024) or (C + 1, 1024, 4) float32
        self._maps = None  # weak reference: a pool that is gone cannot be mistaken for a new one
        self._key = None

    @staticmethod
    def _key_of(maps: TileMaps, version: int):
        return (maps.tiles.data_ptr(), tuple(maps.tiles.shape), version)

    def _follows(self, maps: TileMaps, version: int) -> bool:
        return (
            self._maps is not None
            and self._maps() is maps
            and self._key == self._key_of(maps, version)
        )

    def read(self, maps: TileMaps) -> torch.Tensor:
        """``(C*1024 + 1024,)`` float32: the score value of every word of ``maps``' pool; with
        ``quads`` ``(C*1024 + 1024, 4)``, each word's quad."""
        if not self._follows(maps, maps.version):
            self._rebuild(maps)
        return self.plane.view(-1, 4) if self.quads else self.plane.view(-1)

    def wrote(self, maps: TileMaps, entries, version: int) -> None:
        """Follow an integrate of ``maps`` that found it at ``version`` and wrote the tiles of
        the table entries in ``entries`` (a sequence of int64 tensors); a plane that had not
        followed ``version`` is left to be rebuilt on the next ``read``."""
        if not self._follows(maps, version):
            return
        parts = tuple(e for e in entries if e.numel())
        if parts:
            # The two passes of an update write many of the same tiles: each once. After the
            # update every written entry names a row its map owns.
            written = unique_entries(parts, maps.table.numel())
            self._write(maps, maps.table.view(-1)[written].to(torch.int64))
        self._key = self._key_of(maps, maps.version)

    def _rebuild(self, maps: TileMaps) -> None:
        # Lazily zeroed on the CPU, as the pool: rows never written cost no memory.
        shape = tuple(maps.tiles.shape) + ((4,) if self.quads else ())
        self.plane = zero_words(shape, maps.device).view(torch.float32)
        table = maps.table.view(-1)
        live = torch.unique(table[table >= 0]).to(torch.int64)
        if live.numel():
            self._write(maps, live)
        self._maps = weakref.ref(maps)
        self._key = self._key_of(maps, maps.version)

    def _write(self, maps: TileMaps, rows: torch.Tensor) -> None:
        words = maps.tiles.index_select(0, rows)  # (n, 1024)
        values = take(self.lut, words & TARGET_FIELDS)
        if self.quads:
            values = quads_of(values)
        self.plane.index_copy_(0, rows, values)


def quads_of(values: torch.Tensor) -> torch.Tensor:
    """``(n, 1024, 4)``: for tiles' values ``(n, 1024)`` (cell ``iy * 32 + ix``) each cell's
    ``(own, +x, +y, +x+y)`` values, 0.0 past the tile's last column or row."""
    n = values.shape[0]
    v = F.pad(values.view(n, TILE, TILE), (0, 1, 0, 1))  # (n, 33, 33) [y][x]
    quad = torch.stack([v[:, :TILE, :TILE], v[:, :TILE, 1:], v[:, 1:, :TILE], v[:, 1:, 1:]], -1)
    return quad.view(n, TILE_CELLS, 4)
