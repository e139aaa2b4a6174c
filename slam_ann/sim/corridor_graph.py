"""A route that drives every corridor of a grid of corridors, and so closes every loop.

The corridors' centre lines form a grid graph: vertical lines at ``xs (I,)``, horizontal lines
at ``ys (J,)``, a node where two cross. Inner nodes have four corridors and corners two, but the
other border nodes three: no closed walk uses every edge exactly once while they remain odd. As
in the Chinese postman problem, the odd nodes are paired so that the shortest paths joining them
are shortest in total, those paths are driven twice, and an Euler circuit of the result
(Hierholzer's algorithm) is the route: every corridor is driven, every block's loop is closed.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from slam_ann.sim.config import RouteConfig

Node = tuple[int, int]


def _pairings(nodes: list) -> list[list[tuple]]:
    """Every way to split ``nodes`` (an even count) into pairs."""
    if not nodes:
        return [[]]
    first, rest = nodes[0], nodes[1:]
    out = []
    for k, other in enumerate(rest):
        for tail in _pairings(rest[:k] + rest[k + 1 :]):
            out.append([(first, other), *tail])
    return out


def _grid_path(a: Node, b: Node) -> list[tuple[Node, Node]]:
    """The edges of a shortest grid path from ``a`` to ``b``: along x first, then along y."""
    path, (i, j) = [], a
    while i != b[0]:
        step = 1 if b[0] > i else -1
        path.append(((i, j), (i + step, j)))
        i += step
    while j != b[1]:
        step = 1 if b[1] > j else -1
        path.append(((i, j), (i, j + step)))
        j += step
    return path


def corridor_edges(xs, ys) -> list[tuple[Node, Node, float]]:
    """The edges to drive ``(a, b, length m)``: every corridor once, plus the edges a postman
    tour drives twice: shortest paths joining the odd nodes in the pairing of least total length
    (module doc; a grid has at most a handful of odd nodes, so every pairing is tried)."""
    ni, nj = len(xs), len(ys)

    def length(a: Node, b: Node) -> float:
        return float(abs(xs[a[0]] - xs[b[0]]) + abs(ys[a[1]] - ys[b[1]]))

    edges = [((i, j), (i + 1, j)) for j in range(nj) for i in range(ni - 1)]
    edges += [((i, j), (i, j + 1)) for i in range(ni) for j in range(nj - 1)]
    degree: dict[Node, int] = defaultdict(int)
    for a, b in edges:
        degree[a] += 1
        degree[b] += 1
    odd = sorted(n for n, d in degree.items() if d % 2)
    best = min(_pairings(odd), key=lambda pairs: sum(length(a, b) for a, b in pairs))
    extra = [e for a, b in best for e in _grid_path(a, b)]
    return [(a, b, length(a, b)) for a, b in edges + extra]


def euler_circuit(edges: list[tuple[Node, Node, float]], start: Node, first: Node) -> list[Node]:
    """A closed walk ``[start, first, ..., start]`` using every edge once (Hierholzer), its first
    edge ``start -> first``. Deterministic: neighbours are tried in sorted order."""
    adj: dict[Node, list[tuple[Node, int]]] = defaultdict(list)
    for k, (a, b, _) in enumerate(edges):
        adj[a].append((b, k))
        adj[b].append((a, k))
    for n in adj:
        adj[n].sort()
    used = [False] * len(edges)
    pos: dict[Node, int] = defaultdict(int)
    stack, walk = [start], []
    while stack:
        v = stack[-1]
        while pos[v] < len(adj[v]) and used[adj[v][pos[v]][1]]:
            pos[v] += 1
        if pos[v] < len(adj[v]):
            u, k = adj[v][pos[v]]
            used[k] = True
            stack.append(u)
        else:
            walk.append(stack.pop())
    walk.reverse()
    # A closed walk can start at any visit of `start`, in either direction: find the edge.
    for seq in (walk, walk[::-1]):
        for k in range(len(seq) - 1):
            if seq[k] == start and seq[k + 1] == first:
                return seq[k:-1] + seq[:k] + [start]
    raise ValueError(f"no edge {start} -> {first} in the corridor graph")


def corridor_route(xs, ys, start_x: float, overlap: float, source: str) -> RouteConfig:
    """The route through the corridor grid ``xs (I,)`` x ``ys (J,)`` (m, centre lines): it starts
    at ``(start_x, ys[0])`` heading east (between the first two nodes of the bottom corridor),
    drives the Euler circuit (module doc) back round, then ``overlap`` m on along the circuit's
    beginning, so the robot passes its start again and the first loop closes."""
    xs, ys = np.asarray(xs, dtype=np.float64), np.asarray(ys, dtype=np.float64)
    walk = euler_circuit(corridor_edges(xs, ys), (0, 0), (1, 0))
    pts = np.array([[xs[i], ys[j]] for i, j in walk])
    waypoints = [tuple(p) for p in pts[1:]]
    # Past the start along the circuit's first edges.
    remaining = (start_x - xs[0]) + overlap
    pos, k = pts[0], 1
    while remaining > 1e-9:
        nxt = pts[k % (len(pts) - 1)]
        seg = float(np.linalg.norm(nxt - pos))
        if remaining <= seg:
            waypoints.append(tuple(pos + (nxt - pos) * (remaining / seg)))
            break
        waypoints.append(tuple(nxt))
        remaining -= seg
        pos, k = nxt, k + 1
    return RouteConfig(
        (float(start_x), float(ys[0]), 0.0),
        tuple((float(x), float(y)) for x, y in waypoints),
        source,
    )
