"""The scan match as one CUDA graph per processed scan (``slam.cuda_graphs: true``).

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
    rows: torch.Tensor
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
        tiles, rows = k._pool(maps)
        acc = k._acc(maps)
        shape = k.match_shape(maps)
        weight, sxy, sth = k.prior(sigma)
        base = (
            tuple(poses.shape), tiles.data_ptr(), tiles.numel(), rows.numel(), rows.dtype,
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
                torch.empty_like(poses), torch.empty_like(points), torch.empty_like(rows),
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
        g.rows.copy_(rows)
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
            shape, tiles, g.rows, acc, g.origin, g.poses, g.points, prior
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
