"""Scoring one SLAM trial: its saved map against the truth, its trajectory against the reference.

``evaluate_trial`` reads the map back from disk (map_server PGM + YAML), aligns it to the truth,
and measures MapScore, coverage, occupied-cell P/R/F1 and, given trajectories, ATE, RPE, the
Kümmerle relation error and the loop-closure criterion; ``make_report`` gathers the trials.
"""

from __future__ import annotations

from pathlib import Path

from slam_ann.eval.align import Alignment, align_maps, alignment_from_initial_pose, score_alignment
from slam_ann.eval.config import EvalConfig
from slam_ann.eval.coverage import coverage
from slam_ann.eval.loop_closure import loop_closure
from slam_ann.eval.map_score import map_score
from slam_ann.eval.occupancy_metrics import occupancy_metrics
from slam_ann.eval.results import MapLoader, TrialResult, default_load_map
from slam_ann.eval.trajectory_metrics import Relations, ate, relations_error, rpe
from slam_ann.grid.spec import OccupancyMap
from slam_ann.trajectory import Trajectory


def evaluate_trial(
    name: str,
    map_yaml,
    truth: OccupancyMap,
    config: EvalConfig | None = None,
    *,
    seed: int | None = None,
    initial_pose=None,
    estimate_to_truth=None,
    estimate: Trajectory | None = None,
    reference: Trajectory | None = None,
    odometry: Trajectory | None = None,
    relations: Relations | None = None,
    extra: dict | None = None,
    load_map: MapLoader | None = None,
) -> TrialResult:
    """Score one trial from its *saved* map ``map_yaml`` against ``truth (H, W)``.

    Alignment: ``estimate_to_truth`` ``(x, y, yaw)`` if given (method ``given``), else the exact
    one from ``initial_pose`` (the robot's first pose in the truth frame), else ``align_maps``.
    ``estimate`` / ``reference`` trajectories (reference: ground-truth or reference poses) give ATE,
    RPE and the loop-closure criterion; ``relations`` give the Kümmerle relation error.
    """
    config = config or EvalConfig()
    load_map = load_map or default_load_map
    est_map = load_map(Path(map_yaml))
    msc = config.map_score
    if estimate_to_truth is not None:
        pose = tuple(float(v) for v in estimate_to_truth)
        alignment = Alignment(pose, score_alignment(est_map, truth, pose, msc), "given")
    elif initial_pose is not None:
        alignment = alignment_from_initial_pose(est_map, truth, initial_pose, msc)
    else:
        alignment = align_maps(est_map, truth, config.align, msc)
    score = map_score(est_map, truth, msc, alignment.pose)
    cov = coverage(est_map, truth, msc, alignment.pose)
    occ = occupancy_metrics(est_map, truth, config.occupancy, msc, alignment.pose)
    ate_res = rpe_res = lc_res = rel_res = None
    tr = config.trajectory
    if estimate is not None and reference is not None:
        ate_res = ate(
            estimate,
            reference,
            tr.max_dt,
            tr.align,
            tr.interpolate_reference,
            odometry,
            tr.propagate_from,
        )
        rpe_res = rpe(
            estimate,
            reference,
            tr.rpe_delta,
            tr.rpe_unit,
            tr.max_dt,
            tr.interpolate_reference,
            odometry,
            tr.propagate_from,
        )
        lc_res = loop_closure(estimate, reference, config.loop_closure)
    if estimate is not None and relations is not None:
        rel_res = relations_error(estimate, relations, tr.max_dt)
    return TrialResult(
        name=name,
        mapscore=score,
        seed=seed,
        map_yaml=str(map_yaml),
        alignment=alignment,
        occupancy=occ,
        ate=ate_res,
        rpe=rpe_res,
        relations=rel_res,
        loop_closure=lc_res,
        extra=dict(extra or {}),
        coverage=cov,
    )
