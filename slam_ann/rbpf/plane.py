"""The score of every pool word, kept beside the words, for the tensor scan match on the CPU.

Under ``match_target: centres`` a word's score value depends on its target fields alone
(``slam_ann.rbpf.likelihood.centre_values``), so the scan match reads a word and then looks its
value up: a mask and a second gather for each of the four corners of every endpoint, a sixth of
an eager round's time on the CPU. A plane of those values, one float32 per pool word, lets the
match gather the value directly, eager or compiled (``backend=compile`` on MIT CSAIL: 10 % less
CPU for the whole run). It is rewritten only for the tiles a scan's map update wrote (about a
thousand rows a scan on MIT CSAIL at 30 particles, against the ~1.6 million endpoints the match
reads), and rebuilt from the live rows when the pool was written by other means.
"""

from __future__ import annotations

import weakref

import torch

from slam_ann.grid.cells import TARGET_FIELDS, take
from slam_ann.grid.occupancy import unique_entries
from slam_ann.grid.pool import TileMaps, zero_words


class ScorePlane:
    """``lut[word & TARGET_FIELDS]`` for every word of one pool (``lut``: ``centre_values`` of
    the score, ``(2^17,)`` float32), in step with the words.

    ``read(maps)`` gives the plane, rebuilding it when it has not followed every write of
    ``maps`` (``TileMaps.version``); ``wrote(maps, entries, version)`` follows one integrate
    that took the pool from ``version`` and wrote the tiles of ``entries``. The zero row reads
    0.0, the value of the empty word under the score (no target).
    """

    def __init__(self, lut: torch.Tensor):
        self.lut = lut
        self.plane: torch.Tensor | None = None  # (C + 1, 1024) float32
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
        """``(C*1024 + 1024,)`` float32: the score value of every word of ``maps``' pool."""
        if not self._follows(maps, maps.version):
            self._rebuild(maps)
        return self.plane.view(-1)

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
        self.plane = zero_words(tuple(maps.tiles.shape), maps.device).view(torch.float32)
        table = maps.table.view(-1)
        live = torch.unique(table[table >= 0]).to(torch.int64)
        if live.numel():
            self._write(maps, live)
        self._maps = weakref.ref(maps)
        self._key = self._key_of(maps, maps.version)

    def _write(self, maps: TileMaps, rows: torch.Tensor) -> None:
        words = maps.tiles.index_select(0, rows)  # (n, 1024)
        self.plane.index_copy_(0, rows, take(self.lut, words & TARGET_FIELDS))
