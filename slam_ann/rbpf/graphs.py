"""The filter's step as captured CUDA graphs (``slam.cuda_graphs: true``): the scan match
(``GraphedMatch``), each reading's motion step (``GraphedFunction``) and, under ``count: scan``,
the map update's two fixed-size parts (``GraphedUpdate``, ``slam_ann.grid.fixed_update``).

On a GPU an eager tensor program pays a kernel launch and Python dispatch for every operation,
however small its tensors, and the masked hill climb (``max_rounds`` rounds for every particle,
no value read back: ``Kernels._climb_masked``) is thousands of operations per scan. Captured once
as a CUDA graph, a scan match is a few copies into the graph's input buffers, one replay and
the copies out.

A graph replays fixed kernels on fixed addresses, so one holds for one shape set: the particle
and beam counts, the grid (its sizes are constants of the index arithmetic), the pool's word
tensor (a map update edits it in place, a growth reallocates it), the table's size and the
accumulators. A scan with other beam counts captures another graph beside the first; a new pool,
grid or table drops them all (the pool grows between scans, outside every capture). Graphs share
one memory pool: their input buffers live outside it and each replay's outputs are copied out
before the next replay, so no graph reads what another one wrote.

Without ``capture`` (any device) the same buffers feed ``Kernels.match_core`` directly: the
CPU tests check this plumbing against the eager scan match, bit for bit.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field

import torch

# A bound on the graphs kept for one pool and grid (one per beam count), not tuned on a device:
# each holds its kernels and input buffers, and a laser whose valid-beam count moves between
# scans would otherwise keep one per count it ever met. Beams are not padded to fixed sizes, so
# such a log captures often (a padded sum would no longer equal the eager one bit for bit).
MAX_GRAPHS = 16
# Eager runs before a capture, on a side stream, as torch.cuda.graph's documentation asks: they
# make the libraries' lazy state (handles, workspaces, compiled kernels) outside the capture.
WARMUP_RUNS = 2


@dataclass
class _Graph:
    """One captured scan match: its input buffers, its outputs, the graph (None uncaptured) and
    the tensors the capture reads, held so their memory is not reused while it may replay."""

    poses: torch.Tensor
    points: torch.Tensor
    offsets: torch.Tensor
    origin: torch.Tensor
    sigma: torch.Tensor
    reads: tuple
    graph: object = None
    outputs: tuple = field(default_factory=tuple)


class GraphedMatch:
    """``Kernels.scan_match`` from static input buffers, captured as one CUDA graph per shape
    set and replayed (``capture``), or run directly from the same buffers (``capture=False``).
    ``kernels`` must run the masked climb (``compact=False``): the compacting one reads a value
    back every round, which a graph cannot."""

    def __init__(self, kernels, capture: bool):
        if kernels.compact:
            raise ValueError("cuda_graphs needs the masked hill climb (Kernels(compact=False))")
        self.kernels = kernels
        self.capture = bool(capture)
        self.built = 0  # shape sets met so far (a graph each)
        self.captures = 0  # of them captured
        self._base = None
        self._graphs: OrderedDict[tuple, _Graph] = OrderedDict()
        self._mempool = torch.cuda.graph_pool_handle() if self.capture else None

    def __call__(self, maps, poses, points, sigma):
        """``(matched (P, 3), score (P,), rounds)`` as ``Kernels.scan_match`` for these
        arguments."""
        k = self.kernels
        tiles, offsets = k._pool(maps)
        acc = k._acc(maps)
        shape = k.match_shape(maps)
        weight, sxy, sth = k.prior(sigma)
        base = (
            tuple(poses.shape), tiles.data_ptr(), tiles.numel(), offsets.numel(), offsets.dtype,
            None if acc is None else (acc.data_ptr(), acc.numel()), shape[:5], weight != 0.0,
        )  # fmt: skip
        if base != self._base:  # a new pool, grid or table: no graph of the old ones can replay
            self._graphs.clear()
            self._base = base
        key = tuple(points.shape)
        g = self._graphs.get(key)
        fresh = g is None
        if fresh:
            g = _Graph(
                torch.empty_like(poses), torch.empty_like(points), torch.empty_like(offsets),
                torch.empty(2, dtype=torch.float64, device=poses.device),
                torch.empty(2, dtype=torch.float64, device=poses.device), (tiles, acc, shape),
            )  # fmt: skip
            self._graphs[key] = g
            self.built += 1
            while len(self._graphs) > MAX_GRAPHS:
                self._graphs.popitem(last=False)
        else:
            self._graphs.move_to_end(key)
        g.poses.copy_(poses)
        g.points.copy_(points)
        g.offsets.copy_(offsets)
        g.origin.copy_(k.origin(maps.grid))
        g.sigma[0], g.sigma[1] = sxy, sth
        if fresh and self.capture:
            self._capture(g, weight)
        if g.graph is None:
            out = self._run(g, weight)
        else:
            g.graph.replay()
            out = g.outputs
        return tuple(t.clone() for t in out)

    def _run(self, g: _Graph, weight: float):
        tiles, acc, shape = g.reads
        # The stds as 0-d device tensors: a graph replays with the values of the moment, where
        # Python floats would be constants of the capture.
        prior = (weight, g.sigma[0], g.sigma[1]) if weight != 0.0 else (0.0, 1.0, 1.0)
        return self.kernels.match_core(
            shape, tiles, g.offsets, acc, g.origin, g.poses, g.points, prior
        )

    def _capture(self, g: _Graph, weight: float) -> None:
        side = torch.cuda.Stream()
        side.wait_stream(torch.cuda.current_stream())
        with torch.cuda.stream(side):
            for _ in range(WARMUP_RUNS):
                self._run(g, weight)
        torch.cuda.current_stream().wait_stream(side)
        graph = torch.cuda.CUDAGraph()
        with torch.cuda.graph(graph, pool=self._mempool):
            g.outputs = self._run(g, weight)
        g.graph = graph
        self.captures += 1


class GraphedFunction:
    """A function of tensors alone (no host reads, no tensors made from host data, no writes to
    its inputs), run from static input buffers: captured as one CUDA graph per input shape set
    and replayed (``capture``), or called directly (``capture=False``). The outputs are cloned
    out, since graphs share one memory pool."""

    def __init__(self, fn, capture: bool):
        self.fn = fn
        self.capture = bool(capture)
        self.captures = 0
        self._graphs: OrderedDict[tuple, list] = OrderedDict()  # [graph, buffers, output]
        self._mempool = torch.cuda.graph_pool_handle() if self.capture else None

    def __call__(self, *inputs: torch.Tensor):
        """``fn(*inputs)``."""
        key = tuple((tuple(x.shape), x.dtype) for x in inputs)
        entry = self._graphs.get(key)
        fresh = entry is None
        if fresh:
            entry = self._graphs[key] = [None, tuple(torch.empty_like(x) for x in inputs), None]
            while len(self._graphs) > MAX_GRAPHS:
                self._graphs.popitem(last=False)
        else:
            self._graphs.move_to_end(key)
        buffers = entry[1]
        for b, x in zip(buffers, inputs, strict=True):
            b.copy_(x)
        if not self.capture:
            return self._run(buffers).clone()
        if fresh:
            side = torch.cuda.Stream()
            side.wait_stream(torch.cuda.current_stream())
            with torch.cuda.stream(side):
                for _ in range(WARMUP_RUNS):
                    self._run(buffers)
            torch.cuda.current_stream().wait_stream(side)
            graph = torch.cuda.CUDAGraph()
            with torch.cuda.graph(graph, pool=self._mempool):
                entry[2] = self._run(buffers)
            entry[0] = graph
            self.captures += 1
        entry[0].replay()
        return entry[2].clone()

    def _run(self, buffers):
        return self.fn(*buffers)


# Caps of the fixed-size map update, per map, before any scan has shown what it needs: rows
# handed out for the samples' tiles, cells whose match-field window changed (samples, so a cell
# named by several samples counts for each) and rows for the windows' tiles. A scan that needs
# more finishes eagerly and raises the cap to the next power of two above its need, so a run
# settles after a few scans (one capture per cap set).
ROWS_PER_MAP = 64
DIRTY_PER_MAP = 1024
WINDOW_ROWS_PER_MAP = 16


def padded(n: int) -> int:
    """``n`` rounded up to one of 2 sizes per power of two (``2^k`` and ``1.5 * 2^k``: at most
    50 % more, a third on average): a scan's sample counts, which move with every scan, then
    meet a few graphs, not one each. Finer steps capture more often: each first meeting of a
    size runs uncaptured."""
    if n <= 4:
        return n
    top = 1 << (n - 1).bit_length()
    return top * 3 // 4 if n <= top * 3 // 4 else top


def _pow2(n: int) -> int:
    return 1 << max(0, int(n) - 1).bit_length()


@dataclass
class _Update:
    """One shape set of the fixed-size map update: input buffers and the two parts' graphs."""

    poses: torch.Tensor
    free: torch.Tensor
    hits: torch.Tensor
    free_weight: torch.Tensor
    weight: torch.Tensor
    origin: torch.Tensor
    counters: torch.Tensor
    graphs: list = field(default_factory=lambda: [None, None])
    outputs: list = field(default_factory=lambda: [None, None])
    runs: int = 0


class GraphedUpdate:
    """``Kernels.integrate`` for ``count: scan`` as the two fixed-size parts of
    ``slam_ann.grid.fixed_update``, each captured as a CUDA graph per shape set and replayed
    (``capture``), or run directly from the same buffers (``capture=False``, any device).

    A shape set is the particle count, the padded free-sample and the endpoint counts, the caps,
    the grid and the pool's tensors (``TileMaps.gather`` and the map update edit them in place;
    a growth reallocates them). The first scan of a shape set runs uncaptured (it is the
    warm-up a capture needs, and a capture records without running), the next captures. Between
    the parts the host reads one count (whether the samples' tiles fitted their cap) and after
    the second one more, with the pool's row counters: a scan over a cap finishes eagerly."""

    def __init__(
        self,
        kernels,
        capture: bool,
        per_map: tuple[int, int, int] = (ROWS_PER_MAP, DIRTY_PER_MAP, WINDOW_ROWS_PER_MAP),
    ):
        self.kernels = kernels
        self.capture = bool(capture)
        self.per_map = per_map  # the first caps: rows, changed cells, window rows per map
        self.caps: dict[str, int] = {}
        self.captures = 0
        self.eager_finishes = 0  # scans whose needs passed a cap
        self._base = None
        self._sets: OrderedDict[tuple, _Update] = OrderedDict()
        self._mempool = torch.cuda.graph_pool_handle() if self.capture else None

    def __call__(self, maps, poses, free_points, hit_points, border: int) -> None:
        """Integrate one scan into every map of ``maps`` (as ``Kernels.integrate``)."""
        from slam_ann.grid import fixed_update as fu
        from slam_ann.grid.occupancy import MapGeometry, recompute_targets, unique_entries
        from slam_ann.grid.pool import CELL_BITS, FREE_COUNT, NEXT_FRESH

        k = self.kernels
        cfg = k.cfg
        F, E = free_points.shape[0], hit_points.shape[0]
        if F + E == 0:
            return
        P = poses.shape[0]
        if not self.caps or self.caps["maps"] != P:
            rows, dirty, window_rows = self.per_map
            self.caps = {
                "maps": P,
                "rows": P * rows,
                "dirty": P * dirty,
                "window_rows": P * window_rows,
            }
        geom = MapGeometry(maps.grid.width, maps.grid.height)
        axes = k._axes_of(maps)
        base = (
            maps.tiles.data_ptr(), maps.table.data_ptr(), maps.refcount.data_ptr(),
            maps.free.data_ptr(), maps.capacity, tuple(maps.table.shape),
        )  # fmt: skip
        if base != self._base:  # a grown pool or grid: no graph of the old ones can replay
            self._sets.clear()
            self._base = base
        Fp, Ep = padded(F), padded(E)
        caps = (self.caps["rows"], self.caps["dirty"], self.caps["window_rows"])
        key = (P, Fp, Ep, caps)
        u = self._sets.get(key)
        if u is None:
            dev = poses.device
            u = _Update(
                torch.empty_like(poses),
                torch.empty(Fp, 2, dtype=free_points.dtype, device=dev),
                torch.empty(Ep, 2, dtype=hit_points.dtype, device=dev),
                torch.empty(Fp, dtype=torch.int32, device=dev),
                torch.empty(Ep, dtype=torch.int32, device=dev),
                torch.empty(2, dtype=torch.float64, device=dev),
                torch.empty(2, dtype=torch.int64, device=dev),
            )
            self._sets[key] = u
            while len(self._sets) > MAX_GRAPHS:
                self._sets.popitem(last=False)
        else:
            self._sets.move_to_end(key)
        # Padding repeats a real sample: a free sample names a cell the scan visits anyway, an
        # endpoint (weight 0) a cell the real one hits; neither changes a count.
        u.poses.copy_(poses)
        fill = free_points[-1:] if F else hit_points[:1]
        u.free.copy_(torch.cat([free_points, fill.expand(Fp - F, 2)]) if Fp > F else free_points)
        u.hits.copy_(
            torch.cat([hit_points, hit_points[:1].expand(Ep - E, 2)]) if Ep > E else hit_points
        )
        u.free_weight.fill_(1)
        u.free_weight[F:] = 0
        u.weight.fill_(1)
        u.weight[E:] = 0
        u.origin.copy_(k.origin(maps.grid))
        u.counters.copy_(maps.header[:2])
        consts = (geom, axes, maps.grid.resolution, border)

        def part_a():
            return fu.private_part(
                maps, geom, axes, u.poses, u.origin, consts[2], u.free, u.hits, border,
                u.counters, caps[0],
            )  # fmt: skip

        def part_b():
            return fu.count_part(
                maps, geom, axes, u.poses, u.origin, consts[2], u.free, u.hits,
                u.free_weight, u.weight, border, u.counters, k._offsets, cfg.fullness_threshold,
                k.by_centres, caps[1], caps[2],
            )  # fmt: skip

        fresh = u.runs == 0
        u.runs += 1
        need_rows = int(self._run(u, 0, part_a, fresh))
        if need_rows > caps[0]:  # the rest of the samples' tiles, eagerly
            maps.header[FREE_COUNT], maps.header[NEXT_FRESH] = u.counters.tolist()
            free_idx, hit_idx, _ = fu.sample_cells(
                geom, axes, u.poses, u.origin, consts[2], u.free, u.hits, border
            )
            every = torch.cat([free_idx, hit_idx]) >> CELL_BITS
            maps.make_private(unique_entries(every, maps.table.numel()))
            u.counters.copy_(maps.header[:2])
            self.caps["rows"] = _pow2(need_rows)
            self.eager_finishes += 1
        needs, cells, dirty = self._run(u, 1, part_b, fresh)
        packed = torch.cat([needs, u.counters]).tolist()
        maps.header[FREE_COUNT], maps.header[NEXT_FRESH] = packed[2], packed[3]
        if packed[0] > caps[1] or packed[1] > caps[2]:
            # Recomputing targets is idempotent: the capped pass's cells come out the same.
            recompute_targets(
                maps, geom, cells[dirty], k.table, cfg.fullness_threshold, k.by_centres
            )
            self.caps["dirty"] = max(caps[1], _pow2(packed[0]))
            self.caps["window_rows"] = max(caps[2], _pow2(packed[1]))
            self.eager_finishes += 1
        maps._note_peak()

    def _run(self, u: _Update, part: int, fn, fresh: bool):
        """Run ``fn`` (part ``part`` of ``u``) directly, or replay its graph (captured on its
        second run)."""
        if not self.capture or fresh:
            return fn()
        if u.graphs[part] is None:
            graph = torch.cuda.CUDAGraph()
            with torch.cuda.graph(graph, pool=self._mempool):
                u.outputs[part] = fn()
            u.graphs[part] = graph
            self.captures += 1
        u.graphs[part].replay()
        return u.outputs[part]
