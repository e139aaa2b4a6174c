"""The filter's hot loops, as tensor programs (eager or fused with ``torch.compile``) or as the
hand-fused C kernels of ``slam_ann/rbpf/native``.

Both implement ``score``, ``scan_match`` and ``integrate`` with the same semantics; the tensor
programs are the reference and run on any device, the C kernels are the fast CPU path. Map
contents agree bit for bit; scores differ only by float summation order.
"""

from __future__ import annotations

import shutil
import warnings

import torch

from slam_ann.grid.cells import TILE_CELLS, FieldTable
from slam_ann.grid.frame import grid_transform
from slam_ann.grid.occupancy import MapGeometry, integrate_scan
from slam_ann.grid.spec import GridSpec
from slam_ann.rbpf.config import GMappingConfig, MatchTarget
from slam_ann.rbpf.likelihood import pose_scores
from slam_ann.rbpf.scanmatch import climb_round

BACKENDS = ("auto", "native", "torch", "compile")


def compiler_available(device: torch.device) -> bool:
    """Whether ``torch.compile`` can build kernels for ``device`` here."""
    if device.type == "cuda":
        return True
    return any(shutil.which(c) for c in ("g++", "c++", "clang++"))


def _origin(grid: GridSpec, device) -> torch.Tensor:
    return torch.tensor([grid.origin_x, grid.origin_y], dtype=torch.float64, device=device)


class Kernels:
    """Tensor-program kernels (any device); ``use_compile`` fuses the pure ones."""

    def __init__(
        self, cfg: GMappingConfig, table: FieldTable, device: torch.device, use_compile: bool
    ):
        self.cfg = cfg
        self.table = table
        self.device = device
        self.compiled = bool(use_compile)
        self.mean_hits = cfg.match_target is MatchTarget.mean_hits
        wrap = self._compile if use_compile else (lambda f: f)
        self._scores = wrap(pose_scores)
        self._round = wrap(climb_round)

    @staticmethod
    def _compile(fn):
        # Sizes that happen to coincide (30 particles, 30 rows) must not become a guard.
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

    def score(self, flat_words, grid: GridSpec, map_ids, poses, points, loglik: bool = False):
        """``(R,)`` score (or log-likelihood) of ``poses (R, 3)`` against maps ``map_ids (R,)``."""
        g = MapGeometry(grid.width, grid.height)
        t = self.table
        scale, none = (t.loglik_scale, t.null_loglik) if loglik else (t.score_scale, 0.0)
        return self._scores(
            flat_words,
            map_ids,
            poses,
            points,
            _origin(grid, self.device),
            grid.resolution,
            g.width,
            g.height,
            g.tiles_x,
            g.map_words,
            scale,
            not loglik,
            none,
            self.mean_hits,
        )

    def scan_match(self, flat_words, grid: GridSpec, poses, points):
        """Hill-climb ``poses (P, 3)``; returns ``(matched (P, 3), score (P,), rounds)``."""
        cfg = self.cfg
        dev = self.device
        g = MapGeometry(grid.width, grid.height)
        P = poses.shape[0]
        origin = _origin(grid, dev)
        geo = (grid.resolution, g.width, g.height, g.tiles_x, g.map_words, self.table.score_scale)
        ids = torch.arange(P, device=dev)
        cur = poses.clone()
        cur_score = self._scores(
            flat_words, ids, cur, points, origin, *geo, True, 0.0, self.mean_hits
        )
        best = torch.full_like(cur_score, -1.0)
        steps = torch.tensor([cfg.lstep, cfg.lstep, cfg.astep], dtype=poses.dtype, device=dev)
        steps = steps.expand(P, 3).clone()
        refinements = torch.zeros(P, dtype=torch.int64, device=dev)
        out_pose, out_score = cur.clone(), cur_score.clone()
        rounds = 0
        while ids.numel() and rounds < cfg.max_rounds:
            rounds += 1
            if ids.numel() == 1 and self.compiled:  # compiled kernels specialise size 1
                ids, cur, cur_score = ids.repeat(2), cur.repeat(2, 1), cur_score.repeat(2)
                best, steps, refinements = best.repeat(2), steps.repeat(2, 1), refinements.repeat(2)
            cur, cur_score, best, steps, refinements, keep = self._round(
                flat_words,
                ids,
                cur,
                cur_score,
                best,
                steps,
                refinements,
                points,
                origin,
                *geo,
                cfg.iterations,
                self.mean_hits,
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

    def integrate(
        self, flat_words, tile_mask, grid: GridSpec, poses, free_points, hit_points, border: int
    ) -> None:
        """Integrate one scan into every map of ``flat_words (P*MW,)`` seen from ``poses (P, 3)``
        (in place); ``tile_mask (P*TT,)`` records written tiles."""
        cfg = self.cfg
        g = MapGeometry(grid.width, grid.height)
        origin = _origin(grid, self.device)
        P = poses.shape[0]
        per = free_points.shape[0] + hit_points.shape[0]
        chunk = max(1, cfg.chunk_samples // max(1, per))
        for p0 in range(0, P, chunk):
            integrate_scan(
                flat_words,
                g,
                poses[p0 : p0 + chunk],
                origin,
                grid.resolution,
                free_points,
                hit_points,
                self.table,
                cfg.fullness_threshold,
                border,
                tile_mask,
                first_map=p0,
            )

    def copy_tiles(self, words, dst: int, src: int, tiles: torch.Tensor) -> None:
        """Copy ``tiles`` of map ``src`` onto map ``dst`` of ``words (P, MW)``."""
        view = words.view(words.shape[0], -1, TILE_CELLS)
        view[dst, tiles] = view[src, tiles]

    def regrid(
        self, old, new, old_tiles_x: int, new_tiles_x: int, tiles, left: int, bottom: int
    ) -> None:
        """Copy written ``tiles`` of every map of ``old (P, MW)`` into ``new (P, MW')``, shifted by
        ``(left, bottom)`` tiles."""
        moved = (tiles // old_tiles_x + bottom) * new_tiles_x + (tiles % old_tiles_x + left)
        o = old.view(old.shape[0], -1, TILE_CELLS)
        n = new.view(new.shape[0], -1, TILE_CELLS)
        for p in range(old.shape[0]):
            n[p, moved] = o[p, tiles]


def _ptr(t: torch.Tensor) -> int:
    return t.data_ptr()


class NativeKernels:
    """The same kernels run by the hand-fused C library (CPU only); ``lib`` comes from
    ``slam_ann.rbpf.native.load()``."""

    compiled = False

    def __init__(self, cfg: GMappingConfig, table: FieldTable, lib):
        self.cfg = cfg
        self.table = table
        self.lib = lib
        self.device = torch.device("cpu")
        self.offsets = table.offsets.to(torch.int32).contiguous()
        self.mean_hits = int(cfg.match_target is MatchTarget.mean_hits)

    @staticmethod
    def _threads() -> int:
        return max(1, torch.get_num_threads())

    def _frames(self, grid: GridSpec, poses: torch.Tensor):
        rot, shift = grid_transform(poses, _origin(grid, "cpu"), grid.resolution)
        return rot.reshape(-1, 4).contiguous(), shift.reshape(-1, 2).contiguous()

    def score(self, flat_words, grid: GridSpec, map_ids, poses, points, loglik: bool = False):
        """``(R,)`` score (or log-likelihood) of ``poses (R, 3)`` against maps ``map_ids (R,)``."""
        g = MapGeometry(grid.width, grid.height)
        t = self.table
        scale, none = (t.loglik_scale, t.null_loglik) if loglik else (t.score_scale, 0.0)
        rot, shift = self._frames(grid, poses)
        ids = map_ids.to(torch.int64).contiguous()
        pts = points.contiguous()
        out = torch.empty(poses.shape[0], dtype=torch.float32)
        self.lib.score_poses(
            _ptr(flat_words),
            g.width,
            g.height,
            g.tiles_x,
            g.map_words,
            _ptr(ids),
            _ptr(rot),
            _ptr(shift),
            poses.shape[0],
            _ptr(pts),
            pts.shape[0],
            scale,
            int(not loglik),
            none,
            self.mean_hits,
            _ptr(out),
            self._threads(),
        )
        return out

    def scan_match(self, flat_words, grid: GridSpec, poses, points):
        """Hill-climb ``poses (P, 3)``; returns ``(matched (P, 3), score (P,), rounds)``."""
        cfg = self.cfg
        g = MapGeometry(grid.width, grid.height)
        out = poses.to(torch.float64).contiguous().clone()
        P = out.shape[0]
        pts = points.contiguous()
        score = torch.empty(P, dtype=torch.float32)
        rounds = torch.empty(P, dtype=torch.int32)
        origin = _origin(grid, "cpu")  # held: ctypes gets only its address
        self.lib.climb(
            _ptr(flat_words),
            g.width,
            g.height,
            g.tiles_x,
            g.map_words,
            P,
            _ptr(out),
            _ptr(origin),
            grid.resolution,
            _ptr(pts),
            pts.shape[0],
            self.table.score_scale,
            self.mean_hits,
            cfg.lstep,
            cfg.astep,
            cfg.iterations,
            cfg.max_rounds,
            _ptr(score),
            _ptr(rounds),
            self._threads(),
        )
        return out, score, int(rounds.max()) if P else 0

    def integrate(
        self, flat_words, tile_mask, grid: GridSpec, poses, free_points, hit_points, border: int
    ) -> None:
        """Integrate one scan into every map of ``flat_words (P*MW,)`` (in place)."""
        g = MapGeometry(grid.width, grid.height)
        rot, shift = self._frames(grid, poses)
        free, hit = free_points.contiguous(), hit_points.contiguous()
        mask = tile_mask.view(torch.uint8)
        self.lib.integrate(
            _ptr(flat_words),
            g.width,
            g.height,
            g.tiles_x,
            g.map_words,
            poses.shape[0],
            _ptr(rot),
            _ptr(shift),
            _ptr(free),
            free.shape[0],
            _ptr(hit),
            hit.shape[0],
            _ptr(self.offsets),
            self.offsets.shape[0],
            self.cfg.fullness_threshold,
            border,
            _ptr(mask),
            g.tiles,
            self._threads(),
        )


def _native_copy_tiles(self, words, dst: int, src: int, tiles: torch.Tensor) -> None:
    """Copy ``tiles`` of map ``src`` onto map ``dst`` of ``words (P, MW)`` (touches only them)."""
    t = tiles.to(torch.int64).contiguous()
    self.lib.copy_tiles(_ptr(words), words.shape[1], dst, src, _ptr(t), t.numel(), 0)


def _native_regrid(
    self, old, new, old_tiles_x: int, new_tiles_x: int, tiles, left: int, bottom: int
) -> None:
    """Copy written ``tiles`` of every map of ``old (P, MW)`` into ``new (P, MW')``."""
    t = tiles.to(torch.int64).contiguous()
    self.lib.regrid_tiles(
        _ptr(old),
        old.shape[1],
        old_tiles_x,
        _ptr(new),
        new.shape[1],
        new_tiles_x,
        old.shape[0],
        _ptr(t),
        t.numel(),
        left,
        bottom,
    )


NativeKernels.copy_tiles = _native_copy_tiles
NativeKernels.regrid = _native_regrid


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
