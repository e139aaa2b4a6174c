"""The packed map cell: GMapping's hit/visit counts and a match-field code in one int16.

A particle's map is an ``int16`` grid ``(H, W)``; all particles of all trials are one tensor
``words (K, N, H, W)``. Each word holds, from the top bit down::

    bits 15..8  visits  (0..255)  beams that passed through or ended in the cell
    bits  7..4  hits    (0..15)   beams that ended in the cell
    bits  3..0  near    (0..15)   how close the nearest occupied cell is (the match field)

Why this layout:

* Occupancy is GMapping's ``hits / visits`` (unknown while ``visits == 0``). Counts saturate by
  halving both when either would overflow, which keeps the ratio (and lets old evidence fade, as a
  saturating count must). Hits rarely exceed a few per visit window, so 4 bits keep the ratio to
  1/15 where it matters (walls, hits ~ visits).
* The match field is what scan matching and the weight read: for a cell ``c``, with ``j`` the
  index of the smallest distance ``|q - c|`` (cells, sorted distinct values) to a cell ``q`` inside
  the ``(2k+1)^2`` window whose occupancy is above ``fullness_threshold``, ``near = 15 - j``;
  ``near = 0`` (``NEAR_NONE``) when the window holds no occupied cell. Keeping it in the same word
  means one gather per lookup and one tensor to copy on resampling: 2 bytes per cell per particle.
* An empty cell is the all-zero word, so a map allocated as zeroed memory costs no RAM until a
  page is written (Linux maps untouched calloc pages lazily): a generous map extent is cheap.
* Putting ``near`` in the low bits makes ``max`` over words with the same counts equal to the word
  with the closest occupied cell, which the field update relies on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

VISITS_SHIFT = 8
HITS_SHIFT = 4
MAX_VISITS = 255
MAX_HITS = 15
NEAR_MASK = 0xF
NEAR_NONE = 0
NEAR_MAX = 15
EMPTY_WORD = 0  # no visits, no hits, no occupied cell near


def unpack(words: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``(visits, hits, near)`` as int32 tensors of the words' shape."""
    w = words.to(torch.int32)
    return (w >> VISITS_SHIFT) & 0xFF, (w >> HITS_SHIFT) & MAX_HITS, w & NEAR_MASK


def pack(visits: torch.Tensor, hits: torch.Tensor, near: torch.Tensor) -> torch.Tensor:
    """Inverse of ``unpack`` (int32 inputs in range); returns int16 words (two's complement)."""
    return ((visits << VISITS_SHIFT) | (hits << HITS_SHIFT) | near).to(torch.int16)


def is_occupied(visits: torch.Tensor, hits: torch.Tensor, fullness_threshold: float) -> torch.Tensor:
    """GMapping's test ``hits / visits > fullness_threshold`` (unknown cells are not occupied)."""
    return (visits > 0) & (hits.to(torch.float32) > fullness_threshold * visits.to(torch.float32))


def occupancy(words: torch.Tensor) -> torch.Tensor:
    """Occupancy probability ``hits / visits`` as float32, NaN where never visited."""
    visits, hits, _ = unpack(words)
    v = visits.to(torch.float32)
    return torch.where(visits > 0, hits.to(torch.float32) / v.clamp(min=1), float("nan"))


@dataclass(frozen=True)
class FieldTable:
    """Window geometry and per-``near`` values of the match field for one ``kernel_size``.

    ``offsets (O, 2)`` int (dx, dy) of the window, ``offset_near (O,)`` the ``near`` value an
    occupied cell at that offset gives, ``distances (C,)`` cells per class, ``score (16,)`` and
    ``loglik (16,)`` float32 per ``near`` value: GMapping's per-beam ``exp(-|mu|^2 / sigma)`` and
    ``-|mu|^2 / lsigma`` with ``|mu|`` the class distance in metres; ``NEAR_NONE`` scores 0 and
    has GMapping's null likelihood ``-0.5 / lsigma``.
    """

    offsets: torch.Tensor
    offset_near: torch.Tensor
    distances: tuple[float, ...]
    score: torch.Tensor
    loglik: torch.Tensor


def field_table(
    kernel_size: int, resolution: float, sigma: float, lsigma: float, null_likelihood: float = -0.5
) -> FieldTable:
    """Build the field's window and lookup tables (see ``FieldTable``).

    Raises ``ValueError`` when the window has more distance classes than the 4-bit code holds.
    """
    k = int(kernel_size)
    pairs = [(dx, dy) for dy in range(-k, k + 1) for dx in range(-k, k + 1)]
    sq = sorted({dx * dx + dy * dy for dx, dy in pairs})
    if len(sq) > NEAR_MAX:
        raise ValueError(f"kernel_size {k} has {len(sq)} distance classes; at most {NEAR_MAX} fit")
    offsets = torch.tensor(pairs, dtype=torch.int64)
    near = torch.tensor([NEAR_MAX - sq.index(dx * dx + dy * dy) for dx, dy in pairs])
    score = torch.zeros(16, dtype=torch.float32)
    loglik = torch.full((16,), null_likelihood / lsigma, dtype=torch.float32)
    for j, d2 in enumerate(sq):
        mu2 = d2 * resolution * resolution
        score[NEAR_MAX - j] = math.exp(-mu2 / sigma)
        loglik[NEAR_MAX - j] = -mu2 / lsigma
    return FieldTable(offsets, near, tuple(math.sqrt(v) for v in sq), score, loglik)
