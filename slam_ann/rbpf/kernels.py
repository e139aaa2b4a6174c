"""The filter's hot loops, as tensor programs (eager or fused with ``torch.compile``) or as the
hand-fused C kernels of ``slam_ann/rbpf/native``.

Both implement ``score``, ``scan_match`` and ``integrate`` with the same semantics over the one
copy-on-write tile layout (``slam_ann.grid.pool.TileMaps``); the tensor programs are the reference
and run on any device, the C kernels are the fast CPU path. Map contents agree bit for bit; scores
differ only by float summation order.
"""

from __future__ import annotations

import shutil

import torch

from slam_ann.errors import ConfigError
from slam_ann.geometry import wrap_angle
from slam_ann.grid.cells import FieldTable
from slam_ann.grid.frame import grid_transform
from slam_ann.grid.occupancy import integrate_scan
from slam_ann.grid.pool import TileMaps
from slam_ann.grid.spec import GridSpec
from slam_ann.rbpf import fused, native
from slam_ann.rbpf.config import CountMode, GMappingConfig, MatchTarget, UnseenEndpoints
from slam_ann.rbpf.graphs import GraphedFunction, GraphedMatch, GraphedUpdate
from slam_ann.rbpf.likelihood import (
    cell_axes,
    centre_values,
    index_dtype,
    pose_scores,
    seen_endpoints,
)
from slam_ann.rbpf.motion import motion_step
from slam_ann.rbpf.plane import ScorePlane
from slam_ann.rbpf.scanmatch import MOVES, climb_round, prior_penalty

BACKENDS = ("auto", "native", "torch", "compile")


def compiler_available(device: torch.device) -> bool:
    """Whether ``torch.compile`` can build kernels for ``device`` here."""
    if device.type == "cuda":
        return True
    return any(shutil.which(c) for c in ("g++", "c++", "clang++"))


def _unviewed(value):
    """``value`` with every tensor in it (or in a tuple of it, named tuples keeping their type)
    detached from its view base."""
    if isinstance(value, torch.Tensor):
        return value.detach() if value._base is not None else value
    if isinstance(value, tuple):
        items = [_unviewed(v) for v in value]
        return type(value)(*items) if hasattr(value, "_fields") else tuple(items)
    return value


# Dimensions up to this size are the programs' fixed ones (3 pose fields, 6 moves, 2 axes);
# every larger one is a batch size (particles, poses, beams, pool words) that changes from scan
# to scan. A batch of 8 or fewer compiles static first and, when it changes, once more with it
# symbolic (automatic dynamic shapes).
FIXED_DIM = 8


def _mark_batch_dims(args: tuple) -> None:
    """Mark every dimension above ``FIXED_DIM`` of the tensors in ``args`` dynamic for
    ``torch.compile`` (``torch._dynamo.maybe_mark_dynamic``: a hint, never an error), so the
    first compilation already holds for the sizes of later scans."""
    for a in args:
        if isinstance(a, torch.Tensor):
            for d, n in enumerate(a.shape):
                if n > FIXED_DIM:
                    torch._dynamo.maybe_mark_dynamic(a, d)
        elif isinstance(a, tuple):  # the grid's ``CellAxes``
            _mark_batch_dims(a)


def _compile_advice(said: str) -> str:
    """What to do after a failed compile whose error reads ``said``."""
    if "CppCompileError" in said:
        # Seen on a machine whose Inductor cache had served earlier runs: the generated C++
        # failed against the cache's precompiled header, and an empty cache compiled the same
        # code.
        return (
            "if it compiled before, retry with an empty cache (TORCHINDUCTOR_CACHE_DIR set to "
            "a new folder), else use backend=torch"
        )
    return "use backend=torch"


def check_cuda_graphs(cfg: GMappingConfig, device: torch.device) -> None:
    """Raise ``ConfigError`` when ``cfg`` asks for CUDA graphs on a device without them."""
    if cfg.cuda_graphs and device.type != "cuda":
        raise ConfigError(
            f"slam.cuda_graphs=true captures CUDA graphs and needs a CUDA device, the device is "
            f"{device} (set slam.cuda_graphs=false)"
        )


def fixed_update_applies(cfg: GMappingConfig) -> bool:
    """Whether ``cuda_graphs`` also captures the map update: the fixed-size update covers
    ``count: scan`` with targets in the cell words (``centres``, ``mean_hits``); under ``count:
    beam`` or ``gmapping_mean`` the map update runs eagerly."""
    return cfg.count is CountMode.scan and cfg.match_target is not MatchTarget.gmapping_mean


def _origin(grid: GridSpec, device) -> torch.Tensor:
    return torch.tensor([grid.origin_x, grid.origin_y], dtype=torch.float64, device=device)


class Kernels:
    """Tensor-program kernels (any device); ``use_compile`` fuses the pure ones.

    ``compact``: the hill climb drops converged particles after every round (one host
    synchronisation per round: cheap on CPU); otherwise it runs a fixed budget of ``max_rounds``
    masked rounds with no host synchronisation at all (the GPU path).
    """

    def __init__(
        self,
        cfg: GMappingConfig,
        table: FieldTable,
        device: torch.device,
        use_compile: bool,
        compact: bool | None = None,
    ):
        self.cfg = cfg
        self.table = table
        self.device = device
        self.compiled = bool(use_compile)
        self.compact = device.type == "cpu" if compact is None else bool(compact)
        self.mean_hits = cfg.match_target is MatchTarget.mean_hits
        self.accumulate = cfg.match_target is MatchTarget.gmapping_mean
        # Which calls leave unseen endpoints out: the hill climb, and the weight (score with
        # loglik) only under ``skip``.
        self.skip_in_match = cfg.unseen_endpoints is not UnseenEndpoints.miss
        self.skip_in_weight = cfg.unseen_endpoints is UnseenEndpoints.skip
        centres = cfg.match_target is MatchTarget.centres
        # Host-made constants of the scan match, made once: a CUDA graph cannot capture a copy
        # from host memory.
        f64 = dict(dtype=torch.float64, device=device)
        self._steps = torch.tensor([cfg.lstep, cfg.lstep, cfg.astep], **f64)
        self._moves = torch.tensor(MOVES, **f64)
        J = cfg.heading_search_steps
        j = torch.arange(-J, J + 1, **f64)
        self._headings = j[j != 0]  # (2J,) multiples of heading_search_step, 0 left out
        self.by_centres = centres
        self._offsets = table.offsets.to(device)
        self.graphs = None
        self.update = None
        # One reading's motion sample (K, N, 3) from (poses, increment and std, noise).
        self.motion = motion_step
        if cfg.cuda_graphs:
            check_cuda_graphs(cfg, device)
            self.graphs = GraphedMatch(self, capture=True)
            self.motion = GraphedFunction(motion_step, capture=True)
            if fixed_update_applies(cfg):
                self.update = GraphedUpdate(self, capture=True)
        # Per-cell values for every word, built once: scoring reads them with one gather.
        self._values = (
            {
                True: centre_values(table.score_scale, True, 0.0, device),
                False: centre_values(table.loglik_scale, False, table.null_loglik, device),
            }
            if centres
            else {True: None, False: None}
        )
        # On the CPU under ``centres``, the scan match reads score values from a plane kept
        # beside the words (``slam_ann.rbpf.plane``), eager or compiled: one gather fewer per
        # corner either way. The graphs' update writes the words in place on the device.
        on_cpu = device.type == "cpu" and not cfg.cuda_graphs
        self._plane = ScorePlane(self._values[True]) if centres and on_cpu else None
        self._axes_key = None
        self._axes = None
        # Compiled, the scoring is written per endpoint (``slam_ann.rbpf.fused``: the layout
        # Inductor fuses); eager, with planes and corners leading (one pass per operation).
        if use_compile:
            self._scores = self._compile(fused.pose_scores)
            self._round = self._compile(fused.round_of_climb)
            self._seen = self._compile(fused.seen_endpoints)
        else:
            self._scores, self._round, self._seen = pose_scores, climb_round, seen_endpoints

    @staticmethod
    def _compile(fn):
        # Automatic dynamic shapes, with the batch dimensions symbolic from the first call
        # (``_mark_batch_dims``): one compilation per function and input dtype. Without the
        # marks the first call compiles for its sizes and each later size change once more.
        # ``dynamic=True`` would make every dimension symbolic, the fixed ones too (6 moves, 3
        # pose fields), whose index arithmetic then runs on symbols in the compiled loops.
        compiled = torch.compile(fn, dynamic=None)

        def call(*args, **kwargs):
            # The pool's flat tables are views of tensors whose layout changes when the filter
            # resamples or grows the map (a gather's (K, N, TT) result, a wider table); dynamo
            # guards on a view's base and would recompile at each such change. The functions
            # only read them, so they get the tensors without the view relation.
            args = tuple(_unviewed(a) for a in args)
            _mark_batch_dims(args)
            # Sizes that happen to coincide (30 particles, 30 rows) must not share one symbol,
            # or a later scan where they differ recompiles. torch has no public switch for
            # duck shaping (torch.compile takes no such option), so its private config is
            # patched, for this call only, not process-wide.
            try:
                with torch.fx.experimental._config.patch(use_duck_shape=False):
                    return compiled(*args, **kwargs)
            except Exception as err:  # noqa: BLE001 - any compiler failure, said in one line
                said = " ".join(f"{type(err).__name__}: {err}".split())
                raise ConfigError(
                    f"backend=compile: torch.compile failed ({said[:200]}); {_compile_advice(said)}"
                ) from None

        return call

    def _geo(self, maps: TileMaps):
        g = maps.grid
        return (
            _origin(g, self.device),
            g.resolution,
            g.width,
            g.height,
            maps.tiles_x,
            maps.tiles_per_map,
        )

    def _pool(self, maps: TileMaps):
        """``(tiles (C*1024,), offsets (P*TT,))``: the pool's words and ``TileMaps.read_offsets``
        in the reads' index dtype (built once per call: a write, resampling or growth moves
        them)."""
        dtype = index_dtype(maps.tiles, maps.table)
        return maps.tiles.view(-1), maps.read_offsets(dtype)

    def _axes_of(self, maps: TileMaps):
        """``cell_axes`` of the pool's grid, rebuilt only when the grid or the pool grows."""
        g = maps.grid
        dtype = index_dtype(maps.tiles, maps.table)
        key = (g.width, g.height, maps.tiles_x, dtype)
        if key != self._axes_key:
            self._axes_key = key
            self._axes = cell_axes(g.width, maps.tiles_x, g.height, self.device, dtype)
        return self._axes

    def _acc(self, maps: TileMaps):
        return _acc_of(self.cfg, maps, flat=True)

    def score(self, maps: TileMaps, map_ids, poses, points, loglik: bool = False):
        """``(R,)`` score (or log-likelihood) of ``poses (R, 3)`` against maps ``map_ids (R,)``."""
        t = self.table
        scale, none = (t.loglik_scale, t.null_loglik) if loglik else (t.score_scale, 0.0)
        tiles, offsets = self._pool(maps)
        skip = self.skip_in_weight if loglik else self.skip_in_match
        weights = self._weights(maps, map_ids, poses, points, offsets) if skip else None
        return self._scores(
            tiles,
            offsets,
            map_ids,
            poses,
            points,
            *self._geo(maps),
            scale,
            not loglik,
            none,
            self.mean_hits,
            self._acc(maps),
            weights,
            self._axes_of(maps),
            self._values[not loglik],
        )

    def _weights(self, maps: TileMaps, map_ids, poses, points, offsets):
        """``(R, B)`` the beams each pose scores: those ending where the map was observed
        (``offsets``: ``maps.read_offsets``, as ``_pool`` gives it)."""
        return self._seen(
            maps.tiles.view(-1), offsets, map_ids, poses, points, *self._geo(maps),
            self._axes_of(maps),
        )  # fmt: skip

    def scan_match(self, maps: TileMaps, poses, points, sigma=None):
        """Hill-climb ``poses (P, 3)`` (map ``p`` for pose ``p``); returns
        ``(matched (P, 3), score (P,), rounds)`` with ``rounds`` a 0-d int64 tensor (the most
        rounds any particle took). ``sigma`` ``(m, rad)``: the motion model's std for the climb's
        ``motion_prior`` (``slam_ann.rbpf.motion.prior_sigma``; None: no prior)."""
        if self.graphs is not None:
            return self.graphs(maps, poses, points, sigma)
        tiles, offsets = self._pool(maps)
        return self.match_core(
            self.match_shape(maps), tiles, offsets, self._acc(maps), self.origin(maps.grid), poses,
            points, self.prior(sigma), None if self._plane is None else self._plane.read(maps),
        )  # fmt: skip

    def origin(self, grid: GridSpec) -> torch.Tensor:
        """``(2,)`` float64 the grid's origin on the kernels' device."""
        return _origin(grid, self.device)

    def prior(self, sigma) -> tuple[float, float, float]:
        """``(weight, sxy, sth)`` of the climb's motion prior for ``sigma`` (see ``_prior``)."""
        return _prior(self.cfg, sigma)

    def match_shape(self, maps: TileMaps) -> tuple:
        """What ``match_core`` takes from the pool's grid besides tensors: ``(resolution,
        width, height, tiles_x, tiles_per_map, axes)``, fixed until the map grows."""
        g = maps.grid
        return (g.resolution, g.width, g.height, maps.tiles_x, maps.tiles_per_map,
                self._axes_of(maps))  # fmt: skip

    def match_core(self, shape, tiles, offsets, acc, origin, poses, points, prior, plane=None):
        """``scan_match`` from tensors alone: ``shape`` from ``match_shape``, ``tiles``/``offsets``
        as ``_pool`` gives them, ``acc`` the flat accumulators or None, ``origin (2,)`` float64,
        ``prior`` ``(weight, sxy, sth)`` (floats, or the two stds as 0-d float64 tensors),
        ``plane`` the pool's score plane (``ScorePlane.read``) to score from, or None. It
        makes no tensor from host data and, in the masked climb, reads no value back, so a CUDA
        graph can capture it (``slam_ann.rbpf.graphs``)."""
        cfg = self.cfg
        *dims, axes = shape
        P = poses.shape[0]
        geo = (origin, *dims, self.table.score_scale)
        ids = torch.arange(P, device=poses.device)
        cur = poses.clone()
        look = (axes, self._values[True])
        # Each particle keeps for the whole climb the beams seen from its start pose.
        weights = self._seen(tiles, offsets, ids, cur, points, origin, *dims, axes) if (
            self.skip_in_match
        ) else None  # fmt: skip
        # Scores come from the plane where there is one; the seen test above needs the words.
        src = tiles if plane is None else plane
        cur_score = self._scores(
            src, offsets, ids, cur, points, *geo, True, 0.0, self.mean_hits, acc, weights, *look
        )
        if cfg.heading_search_steps > 0:
            cur, cur_score = self._heading_search(
                src, offsets, geo, ids, cur, cur_score, points, acc, weights, prior, look
            )
        best = torch.full_like(cur_score, -1.0)
        steps = self._steps.expand(P, 3).clone()
        refinements = torch.zeros(P, dtype=torch.int64, device=poses.device)
        climb = self._climb_compact if self.compact else self._climb_masked
        out_pose, out_score, rounds = climb(
            src, offsets, geo, ids, cur, cur_score, best, steps, refinements, points, acc,
            weights, prior, poses, (*look, self._moves),
        )  # fmt: skip
        if prior[0] != 0.0:  # report the score itself, not the objective
            out_score = out_score + prior_penalty(out_pose, poses, *prior)
        out_pose[:, 2] = wrap_angle(out_pose[:, 2])
        return out_pose, out_score, rounds

    def _heading_search(
        self, tiles, offsets, geo, ids, cur, cur_score, points, acc=None, w=None,
        prior=(0.0, 1.0, 1.0), look=(None, None),
    ):  # fmt: skip
        """``heading_search``: score every particle's headings ``cur + j * step``
        (``j = -J..J``, 0 left out) at its position in one batched call; returns ``(cur (P, 3),
        cur_score (P,))`` moved to the best heading where it scores above the motion sample.
        The same candidates in the same order as kernels.c's climb (first maximum wins).
        ``look``: the grid's ``cell_axes`` and the score lookup table (or None)."""
        cfg = self.cfg
        P = cur.shape[0]
        j = self._headings
        C = j.shape[0]
        cand = cur[:, None, :].expand(P, C, 3).clone()  # (P, C, 3)
        cand[..., 2] = cur[:, None, 2] + j[None, :] * cfg.heading_search_step
        # Each particle's map id and beam weights once per candidate, by expand: a
        # repeat_interleave may read its output size back from the device.
        rep_w = None if w is None else w[:, None, :].expand(P, C, w.shape[1]).reshape(P * C, -1)
        scores = self._scores(
            tiles, offsets, ids[:, None].expand(P, C).reshape(-1), cand.reshape(P * C, 3), points,
            *geo, True, 0.0, self.mean_hits, acc, rep_w, *look,
        ).reshape(P, C)  # fmt: skip
        if prior[0] != 0.0:
            scores = scores - prior_penalty(cand, cur[:, None, :], *prior)
        top, arg = scores.max(dim=1)
        gain = top > cur_score
        picked = torch.gather(cand, 1, arg[:, None, None].expand(P, 1, 3))[:, 0]
        return torch.where(gain[:, None], picked, cur), torch.where(gain, top, cur_score)

    def _climb_compact(
        self, tiles, offsets, geo, ids, cur, cur_score, best, steps, ref, points, acc=None, w=None,
        prior=(0.0, 1.0, 1.0), start=None, look=(None, None, None),
    ):  # fmt: skip
        """Rounds until every particle stops; converged particles leave the batch. ``start
        (P, 3)``: the motion samples, the prior's centres (default: ``cur``); ``look``: the
        grid's ``cell_axes``, the score lookup table (or None) and the ``MOVES`` tensor."""
        cfg = self.cfg
        out_pose, out_score = cur.clone(), cur_score.clone()
        start = (cur if start is None else start).clone()
        rounds = 0
        while ids.numel() and rounds < cfg.max_rounds:
            rounds += 1
            if ids.numel() == 1 and self.compiled:  # compiled kernels specialise size 1
                ids, cur, cur_score = ids.repeat(2), cur.repeat(2, 1), cur_score.repeat(2)
                best, steps, ref = best.repeat(2), steps.repeat(2, 1), ref.repeat(2)
                w = None if w is None else w.repeat(2, 1)
                start = start.repeat(2, 1)
            cur, cur_score, best, steps, ref, keep = self._round(
                tiles, offsets, ids, cur, cur_score, best, steps, ref, points, *geo,
                cfg.iterations, self.mean_hits, acc, w, start, prior, *look,
            )  # fmt: skip
            if not bool(keep.all()):
                # Positions once, then one index_select per tensor: a boolean mask would find
                # its positions again for each of them.
                stay, gone = keep.nonzero().flatten(), (~keep).nonzero().flatten()
                at = ids.index_select(0, gone)
                out_pose.index_copy_(0, at, cur.index_select(0, gone))
                out_score.index_copy_(0, at, cur_score.index_select(0, gone))
                ids, cur, cur_score, best, steps, ref, start = (
                    t.index_select(0, stay) for t in (ids, cur, cur_score, best, steps, ref, start)
                )
                w = None if w is None else w.index_select(0, stay)
        if ids.numel():  # hit max_rounds: keep the best pose found so far
            out_pose[ids] = cur
            out_score[ids] = cur_score
        return out_pose, out_score, torch.tensor(rounds, dtype=torch.int64)

    def _climb_masked(
        self, tiles, offsets, geo, ids, cur, cur_score, best, steps, ref, points, acc=None, w=None,
        prior=(0.0, 1.0, 1.0), start=None, look=(None, None, None),
    ):  # fmt: skip
        """``max_rounds`` rounds for everyone; a particle that stopped keeps its pose (the same
        result as ``_climb_compact``, with no host synchronisation); arguments as there."""
        cfg = self.cfg
        active = torch.ones(ids.shape[0], dtype=torch.bool, device=ids.device)
        taken = torch.zeros(ids.shape[0], dtype=torch.int64, device=ids.device)
        start = (cur if start is None else start).clone()
        for _ in range(cfg.max_rounds):
            n_cur, n_score, n_best, n_steps, n_ref, keep = self._round(
                tiles, offsets, ids, cur, cur_score, best, steps, ref, points, *geo,
                cfg.iterations, self.mean_hits, acc, w, start, prior, *look,
            )  # fmt: skip
            a = active[:, None]
            cur = torch.where(a, n_cur, cur)
            steps = torch.where(a, n_steps, steps)
            cur_score = torch.where(active, n_score, cur_score)
            best = torch.where(active, n_best, best)
            ref = torch.where(active, n_ref, ref)
            taken = taken + active.to(torch.int64)
            active = active & keep
        return cur, cur_score, taken.max()

    def integrate(
        self, maps: TileMaps, poses, free_points, hit_points, border: int, free_beams=None
    ) -> None:
        """Integrate one scan into every map of ``maps`` seen from ``poses (P, 3)`` (in place,
        copy on write); ``free_beams (F,)`` the beam of each free sample (needed for
        ``count: beam``)."""
        cfg = self.cfg
        version = maps.version
        maps.version += 1
        if self.update is not None:
            self.update(maps, poses, free_points, hit_points, border)
            return
        beams = _beams_for(cfg, free_beams, free_points)
        _acc_of(cfg, maps)  # checks the pool has the accumulators this mode needs
        g = maps.grid
        origin = _origin(g, self.device)
        P = poses.shape[0]
        per = free_points.shape[0] + hit_points.shape[0]
        chunk = max(1, cfg.chunk_samples // max(1, per))
        written = []
        for p0 in range(0, P, chunk):
            written += integrate_scan(
                maps,
                poses[p0 : p0 + chunk],
                origin,
                g.resolution,
                free_points,
                hit_points,
                self.table,
                cfg.fullness_threshold,
                border,
                first_map=p0,
                free_beams=beams,
                by_centres=cfg.match_target is MatchTarget.centres,
                axes=self._axes_of(maps),
            )
        if self._plane is not None:
            self._plane.wrote(maps, written, version)


def _prior(cfg: GMappingConfig, sigma) -> tuple[float, float, float]:
    """``(weight, sxy, sth)`` of the climb's motion prior: ``(0, 1, 1)`` (none) when
    ``motion_prior`` is 0 or no ``sigma`` is given."""
    if cfg.motion_prior == 0.0 or sigma is None:
        return (0.0, 1.0, 1.0)
    return (float(cfg.motion_prior), float(sigma[0]), float(sigma[1]))


def _ptr(t: torch.Tensor) -> int:
    return t.data_ptr()


def _acc_of(cfg: GMappingConfig, maps: TileMaps, flat: bool = False):
    """The pool's accumulators when ``cfg`` needs them (``match_target: gmapping_mean``), else
    None; raises when that mode meets a pool built without them (``TileMaps(accumulators=)``)."""
    if cfg.match_target is not MatchTarget.gmapping_mean:
        return None
    if maps.acc is None:
        raise ValueError("match_target: gmapping_mean needs TileMaps(..., accumulators=True)")
    return maps.acc.view(-1) if flat else maps.acc


def _beams_for(cfg: GMappingConfig, free_beams, free_points):
    """The free samples' beams ``(F,)`` when ``cfg.count`` is ``beam``, else None (scan)."""
    if cfg.count is not CountMode.beam:
        return None
    if free_beams is None or free_beams.shape[0] != free_points.shape[0]:
        raise ValueError("count: beam needs free_beams (F,) for the free samples (PreparedScan)")
    return free_beams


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
        self.mode = native.target_mode(cfg.match_target)
        self.skip_in_match = int(cfg.unseen_endpoints is not UnseenEndpoints.miss)
        self.skip_in_weight = int(cfg.unseen_endpoints is UnseenEndpoints.skip)
        self.motion = motion_step  # as Kernels.motion

    @staticmethod
    def _threads() -> int:
        return max(1, torch.get_num_threads())

    def _frames(self, grid: GridSpec, poses: torch.Tensor):
        rot, shift = grid_transform(poses, _origin(grid, "cpu"), grid.resolution)
        return rot.reshape(-1, 4).contiguous(), shift.reshape(-1, 2).contiguous()

    def _geo(self, maps: TileMaps):
        g = maps.grid
        acc = _acc_of(self.cfg, maps)
        return (
            _ptr(maps.tiles),
            None if acc is None else _ptr(acc),
            _ptr(maps.table),
            maps.tiles_per_map,
            g.width,
            g.height,
            maps.tiles_x,
        )

    def score(self, maps: TileMaps, map_ids, poses, points, loglik: bool = False):
        """``(R,)`` score (or log-likelihood) of ``poses (R, 3)`` against maps ``map_ids (R,)``."""
        t = self.table
        scale, none = (t.loglik_scale, t.null_loglik) if loglik else (t.score_scale, 0.0)
        rot, shift = self._frames(maps.grid, poses)
        ids = map_ids.to(torch.int64).contiguous()
        pts = points.contiguous()
        out = torch.empty(poses.shape[0], dtype=torch.float32)
        failed = self.lib.score_poses(
            *self._geo(maps),
            _ptr(ids),
            _ptr(rot),
            _ptr(shift),
            poses.shape[0],
            _ptr(pts),
            pts.shape[0],
            scale,
            int(not loglik),
            none,
            self.mode,
            self.skip_in_weight if loglik else self.skip_in_match,
            _ptr(out),
            self._threads(),
        )
        native.check(failed, "score_poses")
        return out

    def scan_match(self, maps: TileMaps, poses, points, sigma=None):
        """Hill-climb ``poses (P, 3)``; returns ``(matched (P, 3), score (P,), rounds)``;
        ``sigma`` as ``Kernels.scan_match``."""
        cfg = self.cfg
        prior = _prior(cfg, sigma)
        out = poses.to(torch.float64).contiguous().clone()
        P = out.shape[0]
        pts = points.contiguous()
        score = torch.empty(P, dtype=torch.float32)
        rounds = torch.zeros(max(P, 1), dtype=torch.int32)
        origin = _origin(maps.grid, "cpu")  # held: ctypes gets only its address
        failed = self.lib.climb(
            *self._geo(maps),
            P,
            _ptr(out),
            _ptr(origin),
            maps.grid.resolution,
            _ptr(pts),
            pts.shape[0],
            self.table.score_scale,
            self.mode,
            cfg.lstep,
            cfg.astep,
            cfg.iterations,
            cfg.max_rounds,
            self.skip_in_match,
            *prior,
            cfg.heading_search_steps,
            cfg.heading_search_step,
            _ptr(score),
            _ptr(rounds),
            self._threads(),
        )
        native.check(failed, "climb")
        return out, score, rounds.max().to(torch.int64)

    def integrate(
        self, maps: TileMaps, poses, free_points, hit_points, border: int, free_beams=None
    ) -> None:
        """Integrate one scan into every map of ``maps`` (in place, copy on write). The caller
        has reserved enough pool rows (``TileMaps.reserve``): C cannot move the pool."""
        maps.version += 1
        rot, shift = self._frames(maps.grid, poses)
        free, hit = free_points.contiguous(), hit_points.contiguous()
        beams = _beams_for(self.cfg, free_beams, free_points)
        beams = None if beams is None else beams.to(torch.int32).contiguous()
        failed = self.lib.integrate(
            *self._geo(maps),
            _ptr(maps.refcount),
            _ptr(maps.free),
            _ptr(maps.header),
            poses.shape[0],
            _ptr(rot),
            _ptr(shift),
            _ptr(free),
            free.shape[0],
            None if beams is None else _ptr(beams),
            _ptr(hit),
            hit.shape[0],
            _ptr(self.offsets),
            self.offsets.shape[0],
            self.cfg.fullness_threshold,
            border,
            int(self.mode == native.TARGET_CENTRES),
            self._threads(),
        )
        native.check(failed, "integrate")
        maps.check()


def make_kernels(backend: str, cfg: GMappingConfig, table: FieldTable, device: torch.device):
    """Pick the kernels for ``backend`` on ``device``; returns ``(kernels, resolved backend)``."""
    if backend not in BACKENDS:
        raise ConfigError(f"backend must be one of {list(BACKENDS)}, got {backend!r}")
    if backend in ("auto", "native") and device.type == "cpu":
        check_cuda_graphs(cfg, device)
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
    if backend == "compile" and not compiler_available(device):
        raise ConfigError(
            "backend=compile needs a C++ compiler (g++/c++/clang++) for torch.compile on the "
            "CPU; none was found (use backend=torch)"
        )
    use_compile = backend == "compile"
    return Kernels(cfg, table, device, use_compile), ("compile" if use_compile else "torch")
