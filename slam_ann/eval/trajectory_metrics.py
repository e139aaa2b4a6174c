"""Trajectory metrics in SE(2): ATE, RPE and Kümmerle et al.'s relation error.

Conventions (printed by the report):

* Poses of the estimate and the reference are matched by timestamp: each estimate pose takes the
  reference pose nearest in time, kept when ``|dt| <= max_dt`` (evo's association; one reference
  pose may serve two estimate poses only if they are both within ``max_dt``, which with scan-rate
  trajectories does not happen for ``max_dt`` below half a scan period).
* With ``interpolate_reference`` the reference is instead evaluated at every estimate stamp
  ``t`` with ``t_0 - max_dt <= t <= t_last + max_dt``: from reference pose ``r_i`` at ``t_i`` (the
  last one at or before ``t``, ``propagate_from="previous"``, or the nearest in time,
  ``"nearest"``),
  ``r(t) = r_i ⊕ (odo(t_i) ⊖ odo(t))``, i.e. the odometry increment between ``t_i`` and ``t``
  composed onto the reference pose (``⊖`` is ``relative``: ``odo(t)`` in ``odo(t_i)``'s frame;
  ``odo`` linearly interpolated in its own stamps). Without an odometry trajectory the reference is
  interpolated linearly between its poses (``Trajectory.at``).
* ATE: translational error ``|p_est' - p_ref|`` after aligning the estimate with ``align``
  (``se2``: least-squares rotation + translation, no scale, Umeyama/Horn in 2D; ``first``: the first
  matched poses coincide; ``none``), reported as RMSE / mean / median / max (m) over matched poses;
  the rotational RMSE (deg) after the same alignment is reported too.
* RPE: for matched pairs ``(k, k')`` ``delta`` apart (frames, metres of reference travel or
  seconds), ``e = (r_k ⊖ r_k') ⊖ (e_k ⊖ e_k')``; translational ``|e_xy|`` (m), rotational
  ``|e_yaw|`` (deg). Independent of any global alignment.
* Relations (Kümmerle et al., "On measuring the accuracy of SLAM algorithms", 2009): each relation
  ``(t1, t2, δ*)`` is the reference displacement ``x(t1) ⊖ x(t2)`` in ``x(t1)``'s frame;
  ``e = δ* ⊖ (est(t1) ⊖ est(t2))``, translational ``|e_xy|`` m, rotational ``|e_yaw|`` deg, reported
  as mean ± std (and the mean of squares, the paper's ε); relations whose stamps have no estimate
  pose within ``max_dt`` are skipped and counted. ``z``, roll and pitch are ignored (2D).
* Standard deviations are population standard deviations (ddof 0), as evo and the Kümmerle tool.

TUM files (evo's format) are read and written by ``slam_ann.io.tum``; reference trajectories and
relations files by ``slam_ann.io.reference``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from slam_ann.errors import ConfigError, DataError
from slam_ann.eval.config import PROPAGATE_FROM, RPE_UNITS, TRAJECTORY_ALIGNMENTS
from slam_ann.geometry import compose, relative, wrap_angle
from slam_ann.io.reference import Relations
from slam_ann.trajectory import Trajectory


def _opt(v: float) -> float | None:
    return None if v is None or math.isnan(v) else float(v)


def _nan(v) -> float:
    return math.nan if v is None else float(v)


# ---------------------------------------------------------------------------------------------
# Timestamp matching and reference interpolation


def match_by_timestamp(
    stamps: np.ndarray, reference_stamps: np.ndarray, max_dt: float = 0.05
) -> tuple[np.ndarray, np.ndarray]:
    """Indices ``(i_est (P,), i_ref (P,))`` pairing each ``stamps (T,)`` entry with the nearest
    ``reference_stamps (T',)`` entry within ``max_dt`` s (both increasing)."""
    s = np.asarray(stamps, dtype=np.float64)
    r = np.asarray(reference_stamps, dtype=np.float64)
    if len(s) == 0 or len(r) == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    j = np.clip(np.searchsorted(r, s), 1, len(r) - 1) if len(r) > 1 else np.zeros(len(s), np.int64)
    if len(r) > 1:
        j = np.where(np.abs(r[j - 1] - s) <= np.abs(r[j] - s), j - 1, j)
    ok = np.abs(r[j] - s) <= max_dt
    return np.nonzero(ok)[0].astype(np.int64), j[ok].astype(np.int64)


def interpolate_reference(
    reference: Trajectory,
    query: np.ndarray,
    odometry: Trajectory | None = None,
    max_dt: float = 0.05,
    propagate_from: str = "previous",
) -> tuple[np.ndarray, np.ndarray]:
    """Reference poses at ``query (Q,)`` stamps: ``(valid (Q,) bool, poses (Q, 3))``.

    With ``odometry``: ``r(t) = r_i ⊕ relative(odo(t_i), odo(t))`` from reference pose ``i`` (the
    last at or before ``t`` -- the first one for ``t < t_0`` -- or the nearest in time); without:
    linear interpolation between reference poses. Valid where
    ``t_0 - max_dt <= t <= t_last + max_dt``; poses are NaN elsewhere.
    """
    if propagate_from not in PROPAGATE_FROM:
        raise ConfigError(f"propagate_from must be one of {PROPAGATE_FROM}, got {propagate_from!r}")
    q = np.asarray(query, dtype=np.float64)
    rs, rp = reference.stamps, reference.poses
    valid = (q >= rs[0] - max_dt) & (q <= rs[-1] + max_dt)
    out = np.full((len(q), 3), np.nan)
    if not valid.any():
        return valid, out
    qv = q[valid]
    if odometry is None:
        out[valid] = reference.at(qv)
        return valid, out
    i = np.clip(np.searchsorted(rs, qv, side="right") - 1, 0, len(rs) - 1)
    if propagate_from == "nearest" and len(rs) > 1:
        nxt = np.clip(i + 1, 0, len(rs) - 1)
        i = np.where(np.abs(rs[nxt] - qv) < np.abs(rs[i] - qv), nxt, i)
    odo_i = odometry.at(rs[i])
    odo_t = odometry.at(qv)
    out[valid] = compose(rp[i], relative(odo_i, odo_t))
    return valid, out


def matched_poses(
    estimate: Trajectory,
    reference: Trajectory,
    max_dt: float = 0.05,
    interpolate: bool = False,
    odometry: Trajectory | None = None,
    propagate_from: str = "previous",
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Matched ``(stamps (P,), estimate poses (P, 3), reference poses (P, 3))`` (module doc)."""
    if interpolate:
        valid, ref = interpolate_reference(
            reference, estimate.stamps, odometry, max_dt, propagate_from
        )
        return estimate.stamps[valid], estimate.poses[valid], ref[valid]
    ie, ir = match_by_timestamp(estimate.stamps, reference.stamps, max_dt)
    return estimate.stamps[ie], estimate.poses[ie], reference.poses[ir]


# ---------------------------------------------------------------------------------------------
# SE(2) alignment


def align_se2(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Least-squares rigid 2D transform (no scale) ``pose (3,)`` with ``R p + t ≈ q``.

    ``source, target: (P, 2)`` (or ``(P, 3)``; only x, y are used). Umeyama (1991) / Horn in 2D:
    the rotation is ``atan2`` of the cross/dot sums of the centred point sets.
    """
    p = np.asarray(source, dtype=np.float64)[:, :2]
    q = np.asarray(target, dtype=np.float64)[:, :2]
    if len(p) == 0:
        raise DataError("SE(2) alignment needs at least one matched pose, got none")
    mp, mq = p.mean(axis=0), q.mean(axis=0)
    a, b = p - mp, q - mq
    yaw = math.atan2(float((a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]).sum()), float((a * b).sum()))
    c, s = math.cos(yaw), math.sin(yaw)
    t = mq - np.array([c * mp[0] - s * mp[1], s * mp[0] + c * mp[1]])
    return np.array([t[0], t[1], yaw])


def _alignment(est: np.ndarray, ref: np.ndarray, align: str) -> np.ndarray:
    if align not in TRAJECTORY_ALIGNMENTS:
        raise ConfigError(f"align must be one of {TRAJECTORY_ALIGNMENTS}, got {align!r}")
    if align == "se2":
        return align_se2(est, ref)
    if align == "first":
        # T with T ⊕ est_0 = ref_0
        yaw = float(wrap_angle(ref[0, 2] - est[0, 2]))
        c, s = math.cos(yaw), math.sin(yaw)
        return np.array(
            [
                ref[0, 0] - (c * est[0, 0] - s * est[0, 1]),
                ref[0, 1] - (s * est[0, 0] + c * est[0, 1]),
                yaw,
            ]
        )
    return np.zeros(3)


# ---------------------------------------------------------------------------------------------
# ATE


@dataclass(frozen=True)
class AteResult:
    """Absolute trajectory error (m) over ``n_matched`` of ``n_estimate`` poses, after
    ``alignment`` ``(x, y, yaw)`` (estimate -> reference, method ``align``)."""

    rmse: float
    mean: float
    median: float
    max: float
    std: float
    rot_rmse_deg: float
    n_matched: int
    n_estimate: int
    alignment: tuple[float, float, float]
    align: str = "se2"
    max_dt: float = 0.05
    interpolated: bool = False

    def to_json(self) -> dict:
        """Plain-type dict (NaN as ``None``)."""
        d = dict(self.__dict__)
        for k in ("rmse", "mean", "median", "max", "std", "rot_rmse_deg"):
            d[k] = _opt(d[k])
        d["alignment"] = [float(v) for v in self.alignment]
        return d

    @classmethod
    def from_json(cls, d: dict) -> AteResult:
        """Inverse of ``to_json``."""
        d = dict(d)
        for k in ("rmse", "mean", "median", "max", "std", "rot_rmse_deg"):
            d[k] = _nan(d[k])
        d["alignment"] = tuple(float(v) for v in d["alignment"])
        return cls(**d)


def ate(
    estimate: Trajectory,
    reference: Trajectory,
    max_dt: float = 0.05,
    align: str = "se2",
    interpolate_reference: bool = False,
    odometry: Trajectory | None = None,
    propagate_from: str = "previous",
) -> AteResult:
    """Absolute trajectory error of ``estimate (T,)`` against ``reference (T',)`` (module doc).

    Raises ``DataError`` when no pose matches within ``max_dt``.
    """
    _, est, ref = matched_poses(
        estimate, reference, max_dt, interpolate_reference, odometry, propagate_from
    )
    if len(est) == 0:
        raise DataError(
            f"ATE: no estimate pose within max_dt={max_dt} s of the reference "
            f"(estimate {len(estimate)} poses, reference {len(reference)})"
        )
    pose = _alignment(est, ref, align)
    aligned = compose(np.broadcast_to(pose, est.shape), est)
    err = np.linalg.norm(aligned[:, :2] - ref[:, :2], axis=1)
    rot = wrap_angle(aligned[:, 2] - ref[:, 2])
    return AteResult(
        rmse=float(np.sqrt(np.mean(err**2))),
        mean=float(err.mean()),
        median=float(np.median(err)),
        max=float(err.max()),
        std=float(err.std()),
        rot_rmse_deg=float(np.degrees(np.sqrt(np.mean(rot**2)))),
        n_matched=int(len(err)),
        n_estimate=int(len(estimate)),
        alignment=(float(pose[0]), float(pose[1]), float(pose[2])),
        align=align,
        max_dt=float(max_dt),
        interpolated=bool(interpolate_reference),
    )


# ---------------------------------------------------------------------------------------------
# RPE and relations


@dataclass(frozen=True)
class RelativeError:
    """Relative-pose error statistics: translational (m) and rotational (deg) over ``n`` pairs.

    ``*_sq_mean`` are the means of squares (Kümmerle et al.'s ε); ``n_skipped`` pairs/relations had
    no matching estimate pose.
    """

    trans_mean: float
    trans_std: float
    trans_rmse: float
    trans_max: float
    trans_sq_mean: float
    rot_mean_deg: float
    rot_std_deg: float
    rot_rmse_deg: float
    rot_max_deg: float
    rot_sq_mean_deg2: float
    n: int
    n_skipped: int = 0
    delta: float = math.nan
    unit: str = ""

    def to_json(self) -> dict:
        """Plain-type dict (NaN as ``None``)."""
        return {k: (_opt(v) if isinstance(v, float) else v) for k, v in self.__dict__.items()}

    @classmethod
    def from_json(cls, d: dict) -> RelativeError:
        """Inverse of ``to_json``."""
        out = {}
        for k, v in d.items():
            out[k] = v if k in ("n", "n_skipped", "unit") else _nan(v)
        return cls(**out)


def _relative_stats(
    rel_ref: np.ndarray, rel_est: np.ndarray, n_skipped: int, delta: float, unit: str
) -> RelativeError:
    e = relative(rel_ref, rel_est)
    t = np.linalg.norm(e[:, :2], axis=1)
    r = np.degrees(np.abs(wrap_angle(e[:, 2])))
    if len(t) == 0:
        nan = math.nan
        return RelativeError(
            nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, 0, n_skipped, delta, unit
        )
    return RelativeError(
        trans_mean=float(t.mean()),
        trans_std=float(t.std()),
        trans_rmse=float(np.sqrt(np.mean(t**2))),
        trans_max=float(t.max()),
        trans_sq_mean=float(np.mean(t**2)),
        rot_mean_deg=float(r.mean()),
        rot_std_deg=float(r.std()),
        rot_rmse_deg=float(np.sqrt(np.mean(r**2))),
        rot_max_deg=float(r.max()),
        rot_sq_mean_deg2=float(np.mean(r**2)),
        n=int(len(t)),
        n_skipped=int(n_skipped),
        delta=float(delta),
        unit=unit,
    )


def rpe(
    estimate: Trajectory,
    reference: Trajectory,
    delta: float = 1.0,
    unit: str = "m",
    max_dt: float = 0.05,
    interpolate_reference: bool = False,
    odometry: Trajectory | None = None,
    propagate_from: str = "previous",
) -> RelativeError:
    """Relative pose error over matched pairs ``delta`` apart (``unit``: ``frames`` of the matched
    sequence, ``m`` of reference travel, ``s``); each pair starts at every matched pose whose
    partner exists (module doc)."""
    if unit not in RPE_UNITS:
        raise ConfigError(f"rpe unit must be one of {RPE_UNITS}, got {unit!r}")
    stamps, est, ref = matched_poses(
        estimate, reference, max_dt, interpolate_reference, odometry, propagate_from
    )
    n = len(stamps)
    if unit == "frames":
        step = int(round(delta))
        if step < 1:
            raise ConfigError(f"rpe delta in frames must be >= 1, got {delta}")
        i = np.arange(max(0, n - step))
        j = i + step
    else:
        if unit == "m":
            along = np.concatenate(
                [[0.0], np.cumsum(np.linalg.norm(np.diff(ref[:, :2], axis=0), axis=1))]
            )
        else:
            along = stamps
        # first partner at least `delta` along; the tiny slack keeps exact multiples (1 m steps)
        j = np.searchsorted(along, along + delta * (1.0 - 1e-12), side="left")
        i = np.nonzero(j < n)[0]
        j = j[i]
    rel_ref = relative(ref[i], ref[j])
    rel_est = relative(est[i], est[j])
    return _relative_stats(rel_ref, rel_est, 0, delta, unit)


def relations_error(
    estimate: Trajectory, relations: Relations, max_dt: float = 0.05
) -> RelativeError:
    """Kümmerle et al.'s relative error of ``estimate`` against ``relations (R,)`` (module doc)."""
    i1, k1 = match_by_timestamp(relations.t1, estimate.stamps, max_dt)
    i2, k2 = match_by_timestamp(relations.t2, estimate.stamps, max_dt)
    e1 = np.full(len(relations), -1, dtype=np.int64)
    e2 = np.full(len(relations), -1, dtype=np.int64)
    e1[i1], e2[i2] = k1, k2
    ok = (e1 >= 0) & (e2 >= 0)
    rel_est = relative(estimate.poses[e1[ok]], estimate.poses[e2[ok]])
    return _relative_stats(relations.poses[ok], rel_est, int((~ok).sum()), math.nan, "relations")
