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
from slam_ann.grid.frame import grid_transform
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
        # Sizes that happen to coincide (30 particles, 30 rows) must not become a guard, or each
        # new active-set size recompiles.
        torch.fx.experimental._config.use_duck_shape = False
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
            if ids.numel() == 1:  # a compiled kernel specialises size 1; run the last one twice
                ids, cur, cur_score = ids.repeat(2), cur.repeat(2, 1), cur_score.repeat(2)
                best, steps, refinements = best.repeat(2), steps.repeat(2, 1), refinements.repeat(2)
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


def _ptr(t: torch.Tensor) -> int:
    return t.data_ptr()


class NativeKernels:
    """The same three kernels as ``Kernels``, run by the hand-fused C library (CPU only).

    ``lib`` comes from ``slam_ann.rbpf.native.load()``. Results match the tensor programs: map
    updates bit for bit, scores to float32 summation order.
    """

    compiled = False

    def __init__(self, cfg: GMappingConfig, table: FieldTable, lib):
        self.cfg = cfg
        self.table = table
        self.lib = lib
        self.device = torch.device("cpu")
        self.score_lut = table.score.contiguous()
        self.loglik_lut = table.loglik.contiguous()
        self.bilinear = int(cfg.interpolation is Interpolation.bilinear)
        self.offsets = table.offsets.to(torch.int32).contiguous()
        self.offset_near = table.offset_near.to(torch.int32).contiguous()

    @staticmethod
    def _threads() -> int:
        return max(1, torch.get_num_threads())

    def _frames(self, grid: GridSpec, poses: torch.Tensor):
        origin = torch.tensor([grid.origin_x, grid.origin_y], dtype=torch.float64)
        rot, shift = grid_transform(poses, origin, grid.resolution)
        return rot.reshape(-1, 4).contiguous(), shift.reshape(-1, 2).contiguous()

    def score(self, flat_words, grid: GridSpec, map_ids, poses, points, loglik: bool = False):
        """``(R,)`` score (or log-likelihood) of ``poses (R, 3)`` against maps ``map_ids (R,)``."""
        rot, shift = self._frames(grid, poses)
        ids = map_ids.to(torch.int64).contiguous()
        pts = points.contiguous()
        out = torch.empty(poses.shape[0], dtype=torch.float32)
        lut = self.loglik_lut if loglik else self.score_lut
        self.lib.score_poses(_ptr(flat_words), grid.height, grid.width, _ptr(ids), _ptr(rot),
                             _ptr(shift), poses.shape[0], _ptr(pts), pts.shape[0], _ptr(lut),
                             self.bilinear, _ptr(out), self._threads())
        return out

    def scan_match(self, flat_words, grid: GridSpec, poses, points):
        """Hill-climb ``poses (P, 3)``; returns ``(matched (P, 3), score (P,), rounds)``."""
        cfg = self.cfg
        out = poses.to(torch.float64).contiguous().clone()
        P = out.shape[0]
        origin = torch.tensor([grid.origin_x, grid.origin_y], dtype=torch.float64)
        pts = points.contiguous()
        score = torch.empty(P, dtype=torch.float32)
        rounds = torch.empty(P, dtype=torch.int32)
        self.lib.climb(_ptr(flat_words), grid.height, grid.width, P, _ptr(out), _ptr(origin),
                       grid.resolution, _ptr(pts), pts.shape[0], _ptr(self.score_lut),
                       self.bilinear, cfg.lstep, cfg.astep, cfg.iterations, cfg.max_rounds,
                       _ptr(score), _ptr(rounds), self._threads())
        return out, score, int(rounds.max()) if P else 0

    def integrate(self, words: torch.Tensor, grid: GridSpec, poses, free_points, hit_points,
                  border: int) -> None:
        """Integrate one scan into maps ``words (P, H, W)`` seen from ``poses (P, 3)`` (in place)."""
        if not words.is_contiguous():
            raise ValueError("native integrate needs contiguous maps")
        rot, shift = self._frames(grid, poses)
        free, hit = free_points.contiguous(), hit_points.contiguous()
        self.lib.integrate(_ptr(words), grid.height, grid.width, poses.shape[0], _ptr(rot),
                           _ptr(shift), _ptr(free), free.shape[0], _ptr(hit), hit.shape[0],
                           _ptr(self.offsets), _ptr(self.offset_near), self.offsets.shape[0],
                           self.cfg.fullness_threshold, border, self._threads())


BACKENDS = ("auto", "native", "torch", "compile")


def make_kernels(backend: str, cfg: GMappingConfig, table: FieldTable, device: torch.device):
    """Pick the kernels for ``backend`` on ``device``; returns ``(kernels, resolved backend)``."""
    from slam_ann.errors import ConfigError
    from slam_ann.rbpf import native

    if backend not in BACKENDS:
        raise ConfigError(f"backend must be one of {list(BACKENDS)}, got {backend!r}")
    if backend in ("auto", "native") and device.type == "cpu":
        lib = native.load()
        if lib is not None:
            return NativeKernels(cfg, table, lib), "native"
        if backend == "native":
            raise ConfigError(
                "backend=native needs a C compiler (cc/gcc/clang) to build slam_ann/rbpf/native/"
                "kernels.c; none worked here (use backend=torch)"
            )
    if backend == "native":
        raise ConfigError(f"backend=native runs on the CPU only, the device is {device}")
    use_compile = backend == "compile" and compiler_available(device)
    return Kernels(cfg, table, device, use_compile), ("compile" if use_compile else "torch")
