"""Ground-truth maps to score against.

* ``observed_ground_truth``: a simulator world restricted to what the run's laser could see. The
  world's raster (``World.rasterise``) marks whole solids occupied and every reachable cell free,
  but no SLAM map can know a wall's interior or a room the robot never looked into, so scoring
  against the raster measures coverage, not mapping error. Here noise-free beams are cast from the
  true pose at each beam's time (a spinning head included); every cell they cross or end in is
  known and takes the raster's value there. This is the paper's "map from a run with known poses",
  with a perfect sensor.
* ``observed_processed_ground_truth``: the same, from only the scans the RBPF processes under the
  run's config (``slam_ann.rbpf.gate.processed_frames``: the gate depends on odometry alone, so
  the set is fixed per config), each beam used as the RBPF's map update uses it (a beam with no
  return clears nothing; ``max_range`` / ``max_urange``). The SLAM map is built from exactly
  those beams, so this truth holds what a map of the run can hold; ``observed`` also counts cells
  seen only between processed scans and along beams that returned nothing.
* ``map_from_poses``: a GMapping-rule map of any log integrated at given poses (e.g. the
  ground-truth poses of a long multi-loop run), for real data without a world.
* ``resolve_ground_truth``: which of these an evaluation scores against (``gt_mode``), and
  ``write_truth``: the truth written as the trinary map it is scored as.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from slam_ann.errors import ConfigError, DataError
from slam_ann.grid.spec import GridSpec, OccupancyMap
from slam_ann.io.log import ScanLog

# Scans cast and rasterised per batch (bounds the (scans x beams x samples) temporaries).
SCANS_PER_BATCH = 64
# What gt_mode=auto picks for a world and a log with true poses: observed_processed, because
# `observed` marks known cells no map of the run can hold (seen only along no-return beams or
# between processed scans), whose unknown penalty then dominates the free-cell MapScore error
# (docs/evaluation.md measures both truths on one run).
AUTO_OBSERVED_MODE = "observed_processed"
GT_NOTE = (
    "a simulator world's raw raster marks solid interiors and unseen rooms occupied/free, which "
    "no map can observe; 'observed' keeps only cells a noise-free laser saw along the true "
    "trajectory (every scan), 'observed_processed' only those seen from the scans the filter "
    "processes under this run's slam gate"
)


def _mark_rays(
    visited: np.ndarray,
    hit: np.ndarray,
    grid: GridSpec,
    origins: np.ndarray,
    ends: np.ndarray,
    is_hit: np.ndarray,
) -> None:
    # Sample every ray at one point per cell length (origin included, end excluded), as the map
    # update does, and mark the end cell of rays that hit something.
    length = np.hypot(*(ends - origins).T)
    n = np.ceil(length / grid.resolution).astype(np.int64)
    ray = np.repeat(np.arange(len(n)), n)
    j = np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n)
    t = j / np.maximum(n[ray], 1)
    pts = origins[ray] + t[:, None] * (ends[ray] - origins[ray])
    for p, target in ((pts, visited), (ends[is_hit], hit)):
        ix, iy = grid.world_to_cell(p[:, 0], p[:, 1])
        ok = grid.in_bounds(ix, iy)
        target[iy[ok], ix[ok]] = True


def observed_ground_truth(
    world,
    log: ScanLog,
    resolution: float = 0.05,
    margin: float = 0.5,
    frames: np.ndarray | None = None,
    slam_cfg=None,
) -> OccupancyMap:
    """The world's raster where the run's noise-free laser saw it, unknown (NaN) elsewhere.

    ``world``: a ``slam_ann.sim.world.World``; ``log`` must carry ground-truth poses; ``frames
    (P,)``: indices of the scans to cast (None: every scan). Beams, by default: a return within
    the laser's band marks the cells it crosses and its end; a beam with no return clears up to
    ``range_max``. With ``slam_cfg`` (a ``GMappingConfig``) the beams follow the RBPF's map update
    instead (``slam_ann.rbpf.scan.prepare_scan``): only returns up to ``min(max_range,
    range_max)`` count, cleared up to ``max_urange``, their end marked only when shorter; a beam
    with no return (the driver's 0.0) marks nothing.
    """
    from slam_ann.sim.beams import beam_poses
    from slam_ann.sim.raycast import cast_scans

    if log.gt_poses is None:
        raise DataError(
            f"{log.source}: the log has no ground-truth poses (give poses=<trajectory.tum>, or "
            "a log recorded with /ground_truth)"
        )
    raster = world.rasterise(resolution, margin)
    grid = raster.grid
    visited = np.zeros(grid.shape, dtype=bool)
    hit = np.zeros(grid.shape, dtype=bool)
    lo, hi = log.laser.range_min, log.laser.range_max
    segments = torch.as_tensor(world.segments, dtype=torch.float64)
    circles = None
    if getattr(world, "circles", None) is not None and len(world.circles):
        circles = torch.as_tensor(world.circles, dtype=torch.float64)
    frames = np.arange(log.num_scans) if frames is None else np.asarray(frames, dtype=np.int64)
    for t0 in range(0, len(frames), SCANS_PER_BATCH):
        # Beam poses interpolate over the whole log (a spinning head's last beams lie between
        # this scan and the next one, processed or not).
        batch = frames[t0 : t0 + SCANS_PER_BATCH]
        lp = beam_poses(
            log.stamps, log.gt_poses, log.stamps[batch], log.beam_times(), log.laser.mount
        )  # (F, B, 3)
        ang = lp[..., 2] + log.angles[None, :]
        dist = cast_scans(
            torch.as_tensor(lp[..., :2]), torch.as_tensor(ang), segments, hi, circles
        ).numpy()
        ok = np.isfinite(dist) & (dist >= lo)
        if slam_cfg is None:
            # A beam that hits nothing within range still clears space up to range_max.
            reach = np.where(np.isfinite(dist), dist, hi)
            keep = ok | ~np.isfinite(dist)
            ends = ok
        else:
            ok &= dist <= min(slam_cfg.max_range, hi)
            reach = np.minimum(np.where(ok, dist, 0.0), slam_cfg.max_urange)
            keep = ok
            ends = ok & (dist < slam_cfg.max_urange)
        o = lp[..., :2][keep]
        e = o + reach[keep][:, None] * np.stack([np.cos(ang[keep]), np.sin(ang[keep])], 1)
        _mark_rays(visited, hit, grid, o, e, ends[keep])
    known = (visited | hit) & ~np.isnan(raster.occupancy)
    occ = np.where(known, raster.occupancy, np.nan).astype(np.float32)
    return OccupancyMap(occ, grid)


def observed_processed_ground_truth(
    world, log: ScanLog, slam_cfg, resolution: float = 0.05, margin: float = 0.5
) -> tuple[OccupancyMap, np.ndarray]:
    """``observed_ground_truth`` from only the scans the RBPF processes under ``slam_cfg`` (a
    ``GMappingConfig``: its ``linear_update`` / ``angular_update`` / ``temporal_update`` gate on
    ``log.odom`` and ``log.stamps``), their beams taken as the RBPF's map update takes them (no
    return: nothing; ``max_range``, ``max_urange``). Returns the truth map and the processed
    frames ``(P,)``."""
    from slam_ann.rbpf.gate import processed_frames

    frames = processed_frames(log.odom, log.stamps, slam_cfg)
    truth = observed_ground_truth(world, log, resolution, margin, frames, slam_cfg)
    return truth, frames


def map_from_poses(
    log: ScanLog, poses: np.ndarray, cfg, grid: GridSpec | None = None, backend: str = "auto"
) -> OccupancyMap:
    """Integrate every scan of ``log`` at ``poses (T, 3)`` (base poses at the stamps) with the
    RBPF's map update (one particle, no matching) and return the slam_gmapping trinary map.
    ``cfg``: a ``GMappingConfig`` (cell size, ranges, occupancy threshold)."""
    from dataclasses import replace

    from slam_ann.rbpf.filter import RBPF
    from slam_ann.rbpf.result import gmapping_trinary

    fixed = replace(
        cfg,
        particles=1,
        srr=0.0,
        srt=0.0,
        str=0.0,
        stt=0.0,
        linear_update=0.0,
        angular_update=0.0,
        temporal_update=-1.0,
        minimum_score=float("inf"),
    )
    truth_log = replace(log, odom=np.asarray(poses, dtype=np.float64))
    rbpf = RBPF(fixed, log.laser, log.angles, grid=grid, backend=backend)
    result = rbpf.run(truth_log)
    return gmapping_trinary(result.maps[0], cfg.occ_thresh)


# ---------------------------------------------------------------------------------------------
# The truth an evaluation scores against


def _is_map_yaml(text: str) -> bool:
    return text.endswith((".yaml", ".yml"))


def resolve_ground_truth(cfg, scan_log, world=None) -> tuple[OccupancyMap, dict]:
    """The truth map ``(H, W)`` (0 free, 1 occupied, NaN unknown) and a description of it
    (``mode``, ``source``, ``cells``: known / free / occupied counts, and for
    ``observed_processed`` the ``scans`` cast).

    ``cfg``: a config with ``gt`` (a map YAML or a world), ``gt_mode`` (``auto``, ``observed``,
    ``observed_processed``, ``raster``, ``map``), ``gt_resolution`` / ``gt_margin`` (m) and ``slam``
    (the RBPF's update gate, for ``observed_processed``), such as ``EvaluateAppConfig``.
    ``world`` (a ``slam_ann.sim.world.World``) replaces loading ``cfg.gt`` as a world."""
    truth, info = _resolve_ground_truth(cfg, scan_log, world)
    info["cells"] = truth_cells(truth)
    return truth, info


def truth_cells(truth: OccupancyMap) -> dict[str, int]:
    """``{"known", "free", "occupied"}`` cell counts of a 0 / 1 / NaN truth map."""
    occ = truth.occupancy
    return {
        "known": int(np.isfinite(occ).sum()),
        "free": int((occ == 0.0).sum()),
        "occupied": int((occ == 1.0).sum()),
    }


def _resolve_ground_truth(cfg, scan_log, world) -> tuple[OccupancyMap, dict]:
    from slam_ann.io.map_server import read_map
    from slam_ann.sim.world import load_world

    mode = cfg.gt_mode
    is_yaml = world is None and _is_map_yaml(cfg.gt)
    if mode == "auto":
        if is_yaml:
            mode = "map"
        else:
            mode = AUTO_OBSERVED_MODE if scan_log.gt_poses is not None else "raster"
    if mode == "map":
        if world is not None or not is_yaml:
            raise ConfigError(f"gt_mode=map needs gt=<map.yaml>, got gt={cfg.gt!r}")
        truth = read_map(cfg.gt)
        return truth, {"mode": "map", "source": str(cfg.gt)}
    w = world if world is not None else load_world(cfg.gt)
    info = {"mode": mode, "source": f"world {w.name} ({w.source})", "note": GT_NOTE}
    if mode in ("observed", "observed_processed") and scan_log.gt_poses is None:
        raise DataError(
            f"{scan_log.source}: gt_mode={mode} needs ground-truth poses in the log "
            f"(topic input_opts.topics.ground_truth), found none; use gt_mode=raster"
        )
    if mode == "observed":
        truth = observed_ground_truth(w, scan_log, cfg.gt_resolution, cfg.gt_margin)
        info["scans"] = f"all {scan_log.num_scans}"
    elif mode == "observed_processed":
        truth, frames = observed_processed_ground_truth(
            w, scan_log, cfg.slam, cfg.gt_resolution, cfg.gt_margin
        )
        info["scans"] = f"{len(frames)} processed of {scan_log.num_scans}"
    else:
        truth = w.rasterise(cfg.gt_resolution, cfg.gt_margin)
    return truth, info


def write_truth(truth: OccupancyMap, path: Path, cfg) -> OccupancyMap:
    """Write the truth as a trinary map_server map under the eval thresholds of ``cfg`` (an
    ``EvalConfig``; which is how the truth is read for scoring, so nothing changes) and return it
    as read back from disk."""
    from slam_ann.io.map_server import read_map, write_map

    msc = cfg.map_score
    tri = OccupancyMap(truth.trinary(msc.occupied_thresh, msc.free_thresh), truth.grid)
    write_map(tri, path, "trinary", msc.occupied_thresh, msc.free_thresh)
    return read_map(path)
