"""The improved proposal as GMapping runs it: a hill climb per particle (``ScanMatcher::optimize``),
here batched over all particles of all trials.

Each round every still-active particle tries six moves from its current pose, ``±ldelta`` in x and
y (map frame) and ``±adelta`` in yaw, all scored in one call; it takes the best move if that raises
its score. A round with no gain halves both steps (a "refinement"); a particle stops after
``iterations`` refinements and a round without gain. Converged particles leave the batch, so late
rounds cost little. ``max_rounds`` caps the loop (GMapping has no cap).
"""

from __future__ import annotations

import torch

from slam_ann.grid.cells import CellAxes
from slam_ann.grid.frame import cell_planes
from slam_ann.rbpf.likelihood import endpoint_values


def prior_penalty(
    poses: torch.Tensor, start: torch.Tensor, weight: float, sxy: float, sth: float
) -> torch.Tensor:
    """``weight * d^2 / 2`` with ``d`` the Mahalanobis distance of ``poses (..., 3)`` from
    ``start (..., 3)`` under stds ``sxy`` (m, x and y) and ``sth`` (rad): the ``motion_prior``
    term of the climb's objective, float32 (kernels.c's ``prior_penalty``, the same operations)."""
    d = poses - start
    q = d[..., 0] * d[..., 0] / (sxy * sxy) + d[..., 1] * d[..., 1] / (sxy * sxy)
    q = q + d[..., 2] * d[..., 2] / (sth * sth)
    return (weight * 0.5 * q).to(torch.float32)


# GMapping's move order (Front, Back, Left, Right, TurnLeft, TurnRight): ties go to the first.
MOVES = (
    (1.0, 0.0, 0.0),
    (-1.0, 0.0, 0.0),
    (0.0, -1.0, 0.0),
    (0.0, 1.0, 0.0),
    (0.0, 0.0, 1.0),
    (0.0, 0.0, -1.0),
)


def climb_round(
    tiles: torch.Tensor,
    offsets: torch.Tensor,
    ids: torch.Tensor,
    cur: torch.Tensor,
    cur_score: torch.Tensor,
    best: torch.Tensor,
    steps: torch.Tensor,
    refinements: torch.Tensor,
    points: torch.Tensor,
    origin: torch.Tensor,
    resolution: float,
    width: int,
    height: int,
    tiles_x: int,
    tiles_per_map: int,
    scale: float,
    iterations: int,
    mean_hits: bool = False,
    acc: torch.Tensor | None = None,
    weights: torch.Tensor | None = None,
    start: torch.Tensor | None = None,
    prior: tuple[float, float, float] = (0.0, 1.0, 1.0),
    axes: CellAxes | None = None,
    values: torch.Tensor | None = None,
    moves: torch.Tensor | None = None,
):
    """One round of the batched hill climb for ``A`` active particles (pure: returns new state).

    ``tiles``/``offsets``: the map pool's words (or their score plane, see
    ``likelihood.endpoint_values``) and ``TileMaps.read_offsets`` (``slam_ann.grid.pool``);
    ``ids (A,)`` map of each particle, ``cur (A, 3)`` float64 pose, ``cur_score (A,)`` its score,
    ``best (A,)`` the score at the start of the previous round, ``steps (A, 3)`` current
    (ldelta, ldelta, adelta), ``refinements (A,)`` int64; ``acc`` the pool's accumulators
    (``match_target: gmapping_mean``) or None; ``weights (A, B)`` the active particles'
    per-beam weights (``unseen_endpoints: skip``) or None; ``start (A, 3)`` the active particles'
    motion samples and ``prior`` ``(weight, sxy m, sth rad)`` the climb's motion prior
    (``motion_prior``; scores are then the objective, less ``prior_penalty``); ``axes`` and
    ``values`` as ``slam_ann.rbpf.likelihood.endpoint_values``; ``moves (6, 3)`` float64
    ``MOVES`` on the poses' device (built when None). Returns
    ``(cur, cur_score, best, steps, refinements, keep)`` with ``keep (A,)`` bool: still climbing.
    """
    cand, best, steps, refinements = round_candidates(
        cur, cur_score, best, steps, refinements, moves
    )
    # All six candidates of every particle in one read: (A, 6, B) endpoints against the
    # particle's map, broadcast over the candidates.
    uv = cell_planes(cand, points, origin, resolution)
    base = (ids.to(torch.int64) * tiles_per_map)[:, None, None]
    scores = endpoint_values(
        tiles, offsets, base, uv, width, height, tiles_x, scale, True, 0.0, mean_hits, acc,
        None if weights is None else weights[:, None, :], axes, values,
    )  # fmt: skip
    cur, cur_score, keep = take_best_move(
        cand, scores, cur, cur_score, best, refinements, iterations, start, prior
    )
    return cur, cur_score, best, steps, refinements, keep


def round_candidates(cur, cur_score, best, steps, refinements, moves=None):
    """The start of a climb round for ``A`` particles: one whose last round gained nothing
    (``best >= cur_score``) counts a refinement and halves its steps. Returns ``(cand (A, 6,
    3), best, steps, refinements)``: the six moves from ``cur (A, 3)`` (``moves (6, 3)``,
    ``MOVES`` when None) and the new state, ``best`` the score at this round's start."""
    halve = best >= cur_score
    refinements = refinements + halve.to(refinements.dtype)
    steps = torch.where(halve[:, None], steps * 0.5, steps)
    if moves is None:
        moves = torch.tensor(MOVES, dtype=cur.dtype, device=cur.device)
    return cur[:, None, :] + moves * steps[:, None, :], cur_score, steps, refinements


def take_best_move(cand, scores, cur, cur_score, best, refinements, iterations, start, prior):
    """The end of a climb round: each particle takes its best-scoring candidate of ``cand (A, 6,
    3)`` (``scores (A, 6)``, less the motion prior's penalty from ``start (A, 3)`` when
    ``prior`` has a weight; ties to the first) if it beats ``cur_score``. Returns ``(cur,
    cur_score, keep)`` with ``keep (A,)`` bool: still climbing."""
    if prior[0] != 0.0:
        scores = scores - prior_penalty(cand, start[:, None, :], *prior)
    top, arg = scores.max(dim=1)
    gain = top > cur_score
    A = cand.shape[0]
    picked = torch.gather(cand, 1, arg[:, None, None].expand(A, 1, 3))[:, 0]
    cur = torch.where(gain[:, None], picked, cur)
    cur_score = torch.where(gain, top, cur_score)
    keep = (cur_score > best) | (refinements < iterations)
    return cur, cur_score, keep
