"""The filter's hot loops, eager or fused with ``torch.compile``.

Each kernel is a pure tensor function (``likelihood.pose_scores``, ``scanmatch.climb_round``,
``grid.occupancy.map_cells``, ``visit_words``, ``hit_words``). Eager torch runs them as ~20 separate passes over
the data; ``torch.compile`` (inductor: C++/OpenMP on CPU, Triton on CUDA) fuses each into one loop,
which is 5-8x faster on CPU here. Scatters into the maps stay eager on purpose: in-place writes to a
graph input are where compilers copy whole buffers.

``use_compile`` ``auto`` compiles when a C++ compiler (CPU) or CUDA is present; the first call of
each kernel then costs seconds (cached on disk across runs by torch's inductor cache).
"""

from __future__ import annotations

import shutil
import warnings

import torch

from slam_ann.grid.cells import FieldTable
from slam_ann.grid.occupancy import apply_field_updates, hit_words, map_cells, visit_words
from slam_ann.grid.spec import GridSpec
from slam_ann.rbpf.config import GMappingConfig, Interpolation
from slam_ann.rbpf.likelihood import pose_scores
from slam_ann.rbpf.scanmatch import climb_round


def compiler_available(device: torch.device) -> bool:
    """Whether ``torch.compile`` can build kernels for ``device`` here."""
    if device.type == "cuda":
        return True
    return any(shutil.which(c) for c in ("g++", "c++", "clang++"))


class Kernels:
    """The hot loops for one filter: ``score``, ``scan_match`` and ``integrate``."""

    def __init__(self, cfg: GMappingConfig, table: FieldTable, device: torch.device,
                 use_compile: bool):
        self.cfg = cfg
        self.table = table
        self.device = device
        self.score_lut = table.score.to(device)
        self.loglik_lut = table.loglik.to(device)
        self.bilinear = cfg.interpolation is Interpolation.bilinear
        self.compiled = bool(use_compile)
        wrap = self._compile if use_compile else (lambda f: f)
        self._scores = wrap(pose_scores)
        self._round = wrap(climb_round)
        self._cells = wrap(map_cells)
        self._visit = wrap(visit_words)
        self._hit = wrap(hit_words)

    @staticmethod
    def _compile(fn):
        compiled = torch.compile(fn, dynamic=True)
        state = {"fn": compiled}

        def call(*args, **kwargs):
            try:
                return state["fn"](*args, **kwargs)
            except Exception as err:  # a broken toolchain must not stop a SLAM run
                if state["fn"] is fn:
                    raise
                warnings.warn(f"torch.compile failed ({err!r:.200}); running eager", stacklevel=2)
                state["fn"] = fn
                return fn(*args, **kwargs)

        return call

    # -------------------------------------------------------------- scoring
    def score(self, flat_words, grid: GridSpec, map_ids, poses, points, loglik: bool = False):
        """``(R,)`` score (or log-likelihood) of ``poses (R, 3)`` against maps ``map_ids (R,)``."""
        origin = torch.tensor([grid.origin_x, grid.origin_y], dtype=torch.float64,
                              device=self.device)
        lut = self.loglik_lut if loglik else self.score_lut
        return self._scores(flat_words, map_ids, poses, points, origin, grid.resolution, lut,
                            grid.width, grid.height, self.bilinear)

    def scan_match(self, flat_words, grid: GridSpec, poses, points):
        """Hill-climb ``poses (P, 3)``; returns ``(matched (P, 3), score (P,), rounds)``."""
        cfg = self.cfg
        dev = self.device
        P = poses.shape[0]
        origin = torch.tensor([grid.origin_x, grid.origin_y], dtype=torch.float64, device=dev)
        args = (grid.resolution, self.score_lut, grid.width, grid.height, self.bilinear)
        ids = torch.arange(P, device=dev)
        cur = poses.clone()
        cur_score = self._scores(flat_words, ids, cur, points, origin, *args)
        best = torch.full_like(cur_score, -1.0)
        steps = torch.tensor([cfg.lstep, cfg.lstep, cfg.astep], dtype=poses.dtype, device=dev)
        steps = steps.expand(P, 3).clone()
        refinements = torch.zeros(P, dtype=torch.int64, device=dev)
        out_pose, out_score = cur.clone(), cur_score.clone()
        rounds = 0
        while ids.numel() and rounds < cfg.max_rounds:
            rounds += 1
            cur, cur_score, best, steps, refinements, keep = self._round(
                flat_words, ids, cur, cur_score, best, steps, refinements, points, origin,
                *args, cfg.iterations,
            )
            if not bool(keep.all()):
                done = ~keep
                out_pose[ids[done]] = cur[done]
                out_score[ids[done]] = cur_score[done]
                ids, cur, cur_score = ids[keep], cur[keep], cur_score[keep]
                best, steps, refinements = best[keep], steps[keep], refinements[keep]
        if ids.numel():  # hit max_rounds: keep the best pose found so far
            out_pose[ids] = cur
            out_score[ids] = cur_score
        out_pose[:, 2] = torch.remainder(out_pose[:, 2] + torch.pi, 2 * torch.pi) - torch.pi
        return out_pose, out_score, rounds

    # -------------------------------------------------------------- map update
    def integrate(self, words: torch.Tensor, grid: GridSpec, poses, free_points, hit_points,
                  border: int) -> None:
        """Integrate one scan into maps ``words (P, H, W)`` seen from ``poses (P, 3)`` (in place)."""
        cfg = self.cfg
        origin = torch.tensor([grid.origin_x, grid.origin_y], dtype=torch.float64,
                              device=self.device)
        P = poses.shape[0]
        per = free_points.shape[0] + hit_points.shape[0]
        chunk = max(1, cfg.chunk_samples // max(1, per))
        flat = words.view(-1)
        full = cfg.fullness_threshold
        for p0 in range(0, P, chunk):
            pp = poses[p0 : p0 + chunk]
            geo = (origin, grid.resolution, grid.width, grid.height, border, p0)
            free = self._cells(pp, free_points, *geo).reshape(-1)
            hit = self._cells(pp, hit_points, *geo).reshape(-1)
            all_idx = torch.cat([free, hit])
            new, occ0, occ1 = self._visit(flat[all_idx], full)
            flat[all_idx] = new
            new_hit, occ_hit = self._hit(flat[hit], full)
            flat[hit] = new_hit
            apply_field_updates(flat, free, hit, occ0, occ1, occ_hit, self.table, full, grid.width)
