"""An objective loop-closure criterion from ground-truth poses (instead of looking at a picture).

* A *revisit* is a pair of ground-truth poses ``(i, j)``, ``j`` later, with at least
  ``min_travel`` m of travel between them (path length along the truth) and at most
  ``revisit_radius`` m apart.
* Thinning: the candidate pairs form connected components in the ``(i, j)`` index plane (pairs
  adjacent when both indices differ by at most 1). One component is one *revisit event* (the robot
  passing again through a place it saw before: a run of consecutive later poses near a run of
  consecutive earlier ones); each event keeps its closest pair (ties: the earliest ``j``, then
  ``i``). A long re-traversal of a corridor is one event.
* The loop is *closed* when, for every revisit pair, the estimate's relative pose
  ``est_i ⊖ est_j`` differs from the truth's ``gt_i ⊖ gt_j`` by at most ``max_trans_err`` m and
  ``max_rot_err_deg`` degrees (``e = (gt_i ⊖ gt_j) ⊖ (est_i ⊖ est_j)``).
* Estimate and truth are matched by timestamp (nearest truth pose within ``max_dt``); revisits are
  searched among the matched truth poses, with the travel measured along the full truth.
* A trajectory without any revisit is *not applicable* (``applicable=False``, ``closed=False``):
  the report counts closed / applicable trials.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from slam_ann.eval.config import LoopClosureConfig
from slam_ann.eval.trajectory_metrics import match_by_timestamp
from slam_ann.geometry import relative, wrap_angle
from slam_ann.trajectory import Trajectory

# Rows of the distance matrix computed at once: bounds memory to CHUNK * T floats.
_CHUNK = 512


def find_revisits(
    gt: Trajectory,
    radius: float = 1.0,
    min_travel: float = 20.0,
    path_length: np.ndarray | None = None,
) -> list[tuple[int, int]]:
    """Revisit pairs ``[(i, j), ...]`` of ``gt (T,)`` indices, one per revisit event (module doc).

    ``path_length (T,)``: cumulative travel (m) at each pose, default ``gt.path_length()``. Sorted
    by ``j``.
    """
    xy = gt.poses[:, :2]
    s = gt.path_length() if path_length is None else np.asarray(path_length, dtype=np.float64)
    t = len(xy)
    ii, jj, dd = [], [], []
    for j0 in range(0, t, _CHUNK):
        j = np.arange(j0, min(t, j0 + _CHUNK))
        d = np.linalg.norm(xy[j][:, None, :] - xy[None, :, :], axis=2)  # (chunk, T)
        ok = (d <= radius) & ((s[j][:, None] - s[None, :]) >= min_travel)
        a, b = np.nonzero(ok)
        jj.append(j[a])
        ii.append(b)
        dd.append(d[a, b])
    if not jj:
        return []
    ii, jj, dd = np.concatenate(ii), np.concatenate(jj), np.concatenate(dd)
    if len(ii) == 0:
        return []
    # Connected components (8-neighbourhood in the (i, j) plane) by union-find.
    key = {(int(a), int(b)): k for k, (a, b) in enumerate(zip(ii, jj, strict=True))}
    parent = list(range(len(ii)))

    def find(k: int) -> int:
        while parent[k] != k:
            parent[k] = parent[parent[k]]
            k = parent[k]
        return k

    for (a, b), k in key.items():
        for da, db in ((1, -1), (1, 0), (1, 1), (0, 1)):
            other = key.get((a + da, b + db))
            if other is not None:
                ra, rb = find(k), find(other)
                if ra != rb:
                    parent[max(ra, rb)] = min(ra, rb)
    roots = np.array([find(k) for k in range(len(ii))])
    pairs = []
    for r in np.unique(roots):
        members = np.nonzero(roots == r)[0]
        # lexsort: last key primary -> distance, then j, then i
        best = members[np.lexsort((ii[members], jj[members], dd[members]))[0]]
        pairs.append((int(ii[best]), int(jj[best])))
    return sorted(pairs, key=lambda p: (p[1], p[0]))


@dataclass(frozen=True)
class LoopClosureResult:
    """``closed``: every revisit pair within the thresholds (``applicable``: any pair at all).

    ``pairs`` are ``(t_i, t_j)`` truth stamps of the revisit pairs, ``trans_errors`` (m) and
    ``rot_errors_deg`` their relative-pose errors, ``n_closed_pairs`` how many pass,
    ``max_trans_err`` / ``max_rot_err_deg`` the worst errors (NaN when no pair).
    """

    closed: bool
    applicable: bool
    n_pairs: int
    n_closed_pairs: int
    max_trans_err: float
    max_rot_err_deg: float
    pairs: list = field(default_factory=list)
    trans_errors: list = field(default_factory=list)
    rot_errors_deg: list = field(default_factory=list)
    thresholds: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        """Plain-type dict (NaN as ``None``)."""
        d = dict(self.__dict__)
        for k in ("max_trans_err", "max_rot_err_deg"):
            d[k] = None if math.isnan(d[k]) else float(d[k])
        d["pairs"] = [[float(a), float(b)] for a, b in self.pairs]
        d["trans_errors"] = [float(v) for v in self.trans_errors]
        d["rot_errors_deg"] = [float(v) for v in self.rot_errors_deg]
        return d

    @classmethod
    def from_json(cls, d: dict) -> LoopClosureResult:
        """Inverse of ``to_json``."""
        d = dict(d)
        for k in ("max_trans_err", "max_rot_err_deg"):
            d[k] = math.nan if d[k] is None else float(d[k])
        d["pairs"] = [tuple(p) for p in d.get("pairs", [])]
        return cls(**d)


def loop_closure(
    estimate: Trajectory, gt: Trajectory, config: LoopClosureConfig | None = None
) -> LoopClosureResult:
    """Loop-closure criterion of ``estimate (T,)`` against the truth ``gt (T',)`` (module doc)."""
    config = config or LoopClosureConfig()
    ie, ig = match_by_timestamp(estimate.stamps, gt.stamps, config.max_dt)
    thresholds = {
        "revisit_radius": config.revisit_radius,
        "min_travel": config.min_travel,
        "max_trans_err": config.max_trans_err,
        "max_rot_err_deg": config.max_rot_err_deg,
        "max_dt": config.max_dt,
    }
    travel = gt.path_length()[ig]
    matched_gt = Trajectory(gt.stamps[ig], gt.poses[ig]) if len(ig) else None
    pairs = (
        find_revisits(matched_gt, config.revisit_radius, config.min_travel, travel)
        if matched_gt is not None and len(ig) > 1
        else []
    )
    if not pairs:
        return LoopClosureResult(False, False, 0, 0, math.nan, math.nan, thresholds=thresholds)
    a = np.array([p[0] for p in pairs])
    b = np.array([p[1] for p in pairs])
    g, e = gt.poses[ig], estimate.poses[ie]
    err = relative(relative(g[a], g[b]), relative(e[a], e[b]))
    trans = np.linalg.norm(err[:, :2], axis=1)
    rot = np.degrees(np.abs(wrap_angle(err[:, 2])))
    ok = (trans <= config.max_trans_err) & (rot <= config.max_rot_err_deg)
    stamps = gt.stamps[ig]
    return LoopClosureResult(
        closed=bool(ok.all()),
        applicable=True,
        n_pairs=len(pairs),
        n_closed_pairs=int(ok.sum()),
        max_trans_err=float(trans.max()),
        max_rot_err_deg=float(rot.max()),
        pairs=[(float(stamps[i]), float(stamps[j])) for i, j in pairs],
        trans_errors=trans.tolist(),
        rot_errors_deg=rot.tolist(),
        thresholds=thresholds,
    )
