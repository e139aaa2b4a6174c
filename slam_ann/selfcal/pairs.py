"""(reading, expected range) pairs from a SLAM run, each rejection counted by name.

For every beam of every processed scan: the laser pose at the beam's own time (the best
particle's pose at the scan's stamp, de-skewed as the filter does:
``slam_ann.rbpf.scan.beam_offsets``), the beam cast into the best particle's map
(``slam_ann.selfcal.raycast``) to its first occupied cell, and the expected range where the ray
meets the local wall line there (``slam_ann.selfcal.surface``: the endpoints pooled over a
window of occupied cells, with this beam's own endpoint left out so a rarely seen wall does not
simply echo the reading back). A pair is kept only when that range is well defined; the first
failed test names the reason, in ``REASONS`` order:

``invalid_reading`` (0.0, out of the band or at ``max_urange``: the map holds no hit for it),
``map_edge`` (the ray leaves the map), ``unknown_before_hit`` (it enters a never-seen cell
first), ``no_hit`` (free cells up to the range limit), ``no_free_run`` (fewer than
``min_free_cells`` free cells before the hit: the laser sits at or in a wall),
``rarely_seen`` (the hit cell has endpoints from fewer than ``min_scans`` scans),
``surface_edge`` (fewer than ``min_support`` occupied cells with endpoints in the window: a wall's
end or a thin object), ``not_flat`` (spread across / along the local line above
``max_flatness``: a corner), ``grazing`` (angle between the beam and the wall normal above
``max_incidence_deg``: a pose error of e moves the range by e tan(angle)), ``surface_miss`` (the
line is met outside the window), ``out_of_band`` (expected range outside the laser's band),
``gross_residual`` (|reading - expected| above ``max_residual``: another surface), ``tail``
(outside median ± ``tail_k`` x 1.4826 MAD of the residuals in its ``tail_bin`` range bin).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from slam_ann.errors import ConfigError, ShapeError
from slam_ann.geometry import compose, relative
from slam_ann.grid.spec import GridSpec, OccupancyMap
from slam_ann.io.log import ScanLog
from slam_ann.selfcal.raycast import HIT, NO_HIT, OUTSIDE, UNKNOWN, cast_grid
from slam_ann.selfcal.surface import endpoint_moments, fit_lines, point_moments, pool_window

REASONS = (
    "invalid_reading",
    "map_edge",
    "unknown_before_hit",
    "no_hit",
    "no_free_run",
    "rarely_seen",
    "surface_edge",
    "not_flat",
    "grazing",
    "surface_miss",
    "out_of_band",
    "gross_residual",
    "tail",
)
KEPT = -1
#: The per-pair arrays of a ``PairSet``, all ``(M,)``.
PAIR_ARRAYS = (
    "reading",
    "used",
    "expected",
    "beam_angle",
    "incidence",
    "frame",
    "beam",
    "scans_seen",
)
#: Consistency constant of the MAD for Gaussian noise: 1.4826 MAD estimates the std.
MAD_TO_STD = 1.4826


@dataclass(frozen=True)
class PairConfig:
    """Which pairs count (see the module docstring for each test). Lengths in m.

    ``occ_thresh``: a map cell is occupied above this probability (None: the SLAM config's
    ``occ_thresh``, slam_gmapping's 0.25). ``window``: radius in cells of the local line fit.
    ``tail_min_rows``: a range bin with fewer pairs is judged by the median and MAD of all bins;
    ``tail_floor``: the robust std is never taken below it (1 mm: a noiseless bin would cut
    float rounding).
    ``leave_one_out``: drop the beam's own endpoint from its line fit.
    """

    min_free_cells: int = 2
    min_scans: int = 3
    window: int = 1
    min_support: int = 3
    max_flatness: float = 0.5
    max_incidence_deg: float = 60.0
    max_residual: float = 0.2
    tail_k: float = 3.5
    tail_bin: float = 0.1
    tail_min_rows: int = 20
    tail_floor: float = 0.001
    leave_one_out: bool = True
    occ_thresh: float | None = None

    def __post_init__(self) -> None:
        for key in ("min_free_cells", "min_scans", "min_support", "tail_min_rows"):
            if getattr(self, key) < 0:
                raise ConfigError(f"pairs.{key} must be >= 0, got {getattr(self, key)}")
        if self.window < 1:
            raise ConfigError(f"pairs.window must be >= 1 cell, got {self.window}")
        if not 0 < self.max_incidence_deg < 90:
            raise ConfigError(
                f"pairs.max_incidence_deg must be in (0, 90), got {self.max_incidence_deg}"
            )
        for key in ("max_flatness", "max_residual", "tail_k", "tail_bin"):
            if not getattr(self, key) > 0:
                raise ConfigError(f"pairs.{key} must be > 0, got {getattr(self, key)}")
        if self.tail_floor < 0:
            raise ConfigError(f"pairs.tail_floor must be >= 0 m, got {self.tail_floor}")
        if self.occ_thresh is not None and not 0 < self.occ_thresh < 1:
            raise ConfigError(f"pairs.occ_thresh must be in (0, 1) or null, got {self.occ_thresh}")


@dataclass(frozen=True, eq=False)
class PairSet:
    """The ``M`` kept pairs and what happened to every candidate beam.

    ``reading (M,)`` the raw reading (m, what the corrector will see), ``used (M,)`` the reading
    the map was built with (the previous corrector's output, or the raw reading), ``expected
    (M,)`` the range to the map's wall (m), ``beam_angle (M,)`` rad in the laser frame,
    ``incidence (M,)`` rad between beam and wall normal, ``frame (M,)`` scan index in the log,
    ``beam (M,)`` beam index, ``scans_seen (M,)`` scans with endpoints in the hit cell.
    ``counts``: beams per outcome, ``REASONS`` order then ``kept``; ``beams`` all beams looked at;
    ``reason (F, B)`` int8 per beam of the scans looked at: the index in ``REASONS`` of its
    rejection, ``KEPT`` (-1) for a kept pair.
    """

    reading: np.ndarray
    used: np.ndarray
    expected: np.ndarray
    beam_angle: np.ndarray
    incidence: np.ndarray
    frame: np.ndarray
    beam: np.ndarray
    scans_seen: np.ndarray
    counts: dict[str, int] = field(default_factory=dict)
    beams: int = 0
    reason: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.expected.shape[0])


def beam_laser_poses(
    log: ScanLog, frames: np.ndarray, poses: np.ndarray, deskew: bool
) -> np.ndarray:
    """``(F, B, 3)`` laser pose of every beam of scans ``frames (F,)`` whose base poses at their
    stamps are ``poses (F, 3)``: constant velocity over the preceding odometry interval, as the
    filter de-skews (``slam_ann.rbpf.scan.beam_offsets``), then the laser mount."""
    from slam_ann.rbpf.scan import beam_offsets

    frames = np.asarray(frames, dtype=np.int64)
    poses = np.asarray(poses, dtype=np.float64)
    if poses.shape != (frames.shape[0], 3):
        raise ShapeError(f"need poses (F, 3) for {frames.shape[0]} frames, got {poses.shape}")
    B = log.num_beams
    mount = np.asarray(log.laser.mount, dtype=np.float64)
    out = np.empty((frames.shape[0], B, 3))
    # One Python step per processed scan (a few hundred), each vectorised over its beams.
    for i, t in enumerate(frames):
        velocity = None
        # The velocity over the odometry interval before the scan, as the filter de-skews: the
        # map was built from beams placed this way, so they must be cast from the same poses.
        if t > 0:
            dt = log.stamps[t] - log.stamps[t - 1]
            if dt > 0:
                velocity = relative(log.odom[t - 1], log.odom[t]) / dt
        # Beam offsets are in the base frame at the stamp; the mount then takes each to the laser.
        offs = beam_offsets(B, log.laser.time_increment, velocity, deskew)
        out[i] = compose(poses[i][None, :], compose(offs, mount[None, :]))
    return out


def mad_tails(
    expected: np.ndarray,
    residual: np.ndarray,
    bin_width: float,
    k: float,
    min_rows: int,
    floor: float = 0.0,
) -> np.ndarray:
    """``(M,)`` bool: residuals outside median ± k * max(1.4826 MAD, floor) of their
    ``bin_width`` bin of ``expected (M,)`` (bins with fewer than ``min_rows`` use all rows'
    median and MAD; ``floor`` (m) keeps a near-noiseless bin from cutting rounding errors)."""
    out = np.zeros(expected.shape[0], dtype=bool)
    if not expected.size:
        return out
    # Per range bin, because the noise grows with range (the LDS-01's std is 0.007 + 0.0015 d m):
    # one cut for all ranges would trim the far bins' honest noise or keep the near bins' outliers.
    b = np.floor(expected / bin_width).astype(np.int64)
    gmed = np.median(residual)
    gmad = np.median(np.abs(residual - gmed))
    for v in np.unique(b):
        s = b == v
        med, mad = gmed, gmad
        if s.sum() >= min_rows:
            med = np.median(residual[s])
            mad = np.median(np.abs(residual[s] - med))
        # The floor keeps a near-noiseless bin (simulated, rounded to 1 mm) from cutting rounding.
        out[s] = np.abs(residual[s] - med) > k * max(MAD_TO_STD * mad, floor)
    return out


def select_pairs(
    raw: ScanLog,
    used: ScanLog,
    occupancy: OccupancyMap,
    frames: np.ndarray,
    poses: np.ndarray,
    cfg: PairConfig,
    *,
    max_range: float,
    max_urange: float,
    occ_thresh: float,
    deskew: bool = True,
    tails: bool = True,
    laser_poses: np.ndarray | None = None,
) -> PairSet:
    """Pairs from the scans ``frames (F,)`` at base poses ``poses (F, 3)`` (a SLAM path) and
    the map ``occupancy`` built from ``used`` (the log SLAM ran on: ``raw``, or ``raw``
    corrected). ``max_range`` / ``max_urange``: the SLAM config's (readings at or beyond
    ``max_urange`` made no hit in the map). ``occ_thresh``: used when ``cfg.occ_thresh`` is None.
    ``tails=False`` leaves the last test (``tail``) to the caller (``cut_tails``), for pairs
    pooled from several maps. ``laser_poses (F, B, 3)``: ``beam_laser_poses`` of these scans,
    when the caller has them already.
    """
    if raw.ranges.shape != used.ranges.shape:
        raise ShapeError(f"raw {raw.ranges.shape} and used {used.ranges.shape} logs differ")
    grid = occupancy.grid
    frames = np.asarray(frames, dtype=np.int64)
    F, B = frames.shape[0], used.num_beams
    # Every beam's laser pose (F, B, 3) and its world direction: the geometry the map was built
    # with. Ranges: the log SLAM ran on places the endpoints, the raw log gives the reading.
    lp = beam_laser_poses(used, frames, poses, deskew) if laser_poses is None else laser_poses
    ang = lp[..., 2] + used.angles[None, :]
    r_used = used.ranges[frames].astype(np.float64)
    r_raw = raw.ranges[frames].astype(np.float64)
    lo = used.laser.range_min
    hi = min(used.laser.range_max, max_range) if used.laser.range_max > 0 else max_range
    # The map update's rule (slam_ann.rbpf.scan.prepare_scan): only these beams left a hit.
    valid = (r_used > 0) & (r_used >= lo) & (r_used <= hi) & (r_used < max_urange)
    valid &= (r_raw > 0) & np.isfinite(r_raw)
    u = np.stack([np.cos(ang), np.sin(ang)], axis=-1)
    ends = lp[..., :2] + r_used[..., None] * u
    scan_ids = np.broadcast_to(np.arange(F)[:, None], (F, B))

    # Per cell: how many scans ended a beam in it and the moments of those endpoints, the raw
    # material of the local line fits (slam_ann.selfcal.surface).
    stats = endpoint_moments(grid, ends[valid], scan_ids[valid])
    thresh = occ_thresh if cfg.occ_thresh is None else cfg.occ_thresh
    p = occupancy.occupancy
    known = ~np.isnan(p)
    occupied = known & (np.nan_to_num(p, nan=0.0) > thresh)
    # A surface cell is occupied in the map and holds endpoints; the window pools its
    # neighbours' moments so one line is fitted to a few cells of wall, not to one cell's points.
    surface = occupied & (stats.hits > 0)
    pooled = pool_window(stats.moments, surface, cfg.window)
    support = pool_window(np.ones(grid.shape + (1,)), surface, cfg.window)[..., 0]

    # One reason per beam; the first test a beam fails names it, so the tests run in REASONS
    # order and each touches only the beams no earlier test rejected (reject() below).
    reason = np.full(F * B, len(REASONS), dtype=np.int64)  # "not yet judged"
    code = {name: i for i, name in enumerate(REASONS)}
    vflat = valid.reshape(-1)
    reason[~vflat] = code["invalid_reading"]
    idx = np.flatnonzero(vflat)
    o = lp[..., :2].reshape(-1, 2)[idx]
    a = ang.reshape(-1)[idx]
    # Cast 4 cells past the band's end: the wall cell of a reading near the band's end can lie a
    # cell or two beyond it in the map (cells, pose error), and missing it would read as no_hit.
    rays = cast_grid(grid, occupied, known, o, a, hi + 4 * grid.resolution)

    def reject(mask: np.ndarray, name: str) -> None:
        open_ = reason[idx] == len(REASONS)
        reason[idx[open_ & mask]] = code[name]

    reject(rays.status == OUTSIDE, "map_edge")
    reject(rays.status == UNKNOWN, "unknown_before_hit")
    reject(rays.status == NO_HIT, "no_hit")
    hit = rays.status == HIT
    hx = np.where(hit, rays.cell[:, 0], 0)
    hy = np.where(hit, rays.cell[:, 1], 0)
    reject(hit & (rays.free_cells < cfg.min_free_cells), "no_free_run")
    reject(hit & (stats.scans[hy, hx] < cfg.min_scans), "rarely_seen")
    reject(hit & (support[hy, hx] < cfg.min_support), "surface_edge")

    # Moments are about the map origin, as slam_ann.selfcal.surface keeps them: the covariance
    # sum(x^2)/n - mean^2 loses precision when the coordinates are large.
    origin = np.array([grid.origin_x, grid.origin_y])
    mom = pooled[hy, hx].copy()
    if cfg.leave_one_out:
        # This beam's own endpoint is in the pooled sums when its cell is a surface cell of the
        # window: take it out, so the expected range is judged by the other beams alone.
        own = ends.reshape(-1, 2)[idx]
        ex, ey = grid.world_to_cell(own[:, 0], own[:, 1])
        inside = grid.in_bounds(ex, ey)
        exc, eyc = np.where(inside, ex, 0), np.where(inside, ey, 0)
        mine = (
            hit
            & inside
            & surface[eyc, exc]
            & (np.abs(ex - hx) <= cfg.window)
            & (np.abs(ey - hy) <= cfg.window)
        )
        mom[mine] -= point_moments(own[mine] - origin)
    # Total least squares: the line through the pooled endpoints' mean along the principal
    # direction of their scatter; a line needs 3 points to say anything about its spread.
    fit = fit_lines(mom)
    reject(hit & ~(fit.n >= 3), "surface_edge")
    # Spread across the line over spread along it: near 0 on a wall, near 1 at a corner or a
    # round pillar, where no single line gives the expected range.
    with np.errstate(invalid="ignore", divide="ignore"):
        flat = fit.spread[:, 1] / fit.spread[:, 0]
    reject(hit & ~(flat <= cfg.max_flatness), "not_flat")
    uu = np.stack([np.cos(a), np.sin(a)], axis=1)
    nu = np.sum(fit.normal * uu, axis=1)
    # |cos| of the angle between beam and normal: the line's normal has no preferred sign.
    incidence = np.arccos(np.clip(np.abs(nu), 0.0, 1.0))
    reject(hit & ~(incidence <= np.deg2rad(cfg.max_incidence_deg)), "grazing")
    # Ray meets line: n . (o + t u - p) = 0  ->  t = n . (p - o) / (n . u), in metres along the
    # beam from the laser (o and p both relative to the map origin).
    with np.errstate(invalid="ignore", divide="ignore"):
        expected = np.sum(fit.normal * (fit.point - (o - origin)), axis=1) / nu
    ok = np.isfinite(expected)
    expected = np.where(ok, expected, -1.0)  # no line (NaN fit): fails every test below
    meet = o + expected[:, None] * uu
    mx, my = grid.world_to_cell(meet[:, 0], meet[:, 1])
    # The meeting point must lie in the window the line was fitted on: a line extrapolated
    # beyond its cells says nothing about where this ray ends.
    near = (np.abs(mx - hx) <= cfg.window) & (np.abs(my - hy) <= cfg.window) & (expected > 0)
    reject(hit & ~near, "surface_miss")
    reject(hit & ~((expected >= lo) & (expected <= hi)), "out_of_band")
    # The residual is of the reading the map was built with: a previous iteration's corrector
    # already moved it, and the tail cut judges what is left.
    r_u = r_used.reshape(-1)[idx]
    residual = r_u - expected
    reject(hit & ~(np.abs(residual) <= cfg.max_residual), "gross_residual")
    # The tail cut runs last and only over the survivors: its median and MAD must describe the
    # pairs that are kept, not the gross misses already rejected.
    still = reason[idx] == len(REASONS)
    cut = np.zeros(idx.size, dtype=bool)
    if tails:
        cut[still] = mad_tails(
            expected[still],
            residual[still],
            cfg.tail_bin,
            cfg.tail_k,
            cfg.tail_min_rows,
            cfg.tail_floor,
        )
    reject(cut, "tail")
    keep_local = reason[idx] == len(REASONS)
    reason[idx[keep_local]] = KEPT

    counts = {name: int(np.sum(reason == i)) for i, name in enumerate(REASONS)}
    counts["kept"] = int(keep_local.sum())
    k = idx[keep_local]
    fr, bm = np.divmod(k, B)
    return PairSet(
        reading=r_raw.reshape(-1)[k],
        used=r_u[keep_local],
        expected=expected[keep_local],
        beam_angle=used.angles[bm].astype(np.float64),
        incidence=incidence[keep_local],
        frame=frames[fr],
        beam=bm.astype(np.int64),
        scans_seen=stats.scans[hy, hx][keep_local].astype(np.int64),
        counts=counts,
        beams=int(F * B),
        reason=reason.reshape(F, B).astype(np.int8),
    )


def merge(parts: list[PairSet]) -> PairSet:
    """One ``PairSet`` of ``parts`` taken in order (their scans consecutive and disjoint)."""
    counts = {k: sum(p.counts.get(k, 0) for p in parts) for k in (*REASONS, "kept")}
    return PairSet(
        **{k: np.concatenate([getattr(p, k) for p in parts]) for k in PAIR_ARRAYS},
        counts=counts,
        beams=sum(p.beams for p in parts),
        reason=np.concatenate([p.reason for p in parts], axis=0),
    )


def cut_tails(pairs: PairSet, cfg: PairConfig) -> PairSet:
    """``pairs`` without the ``tail`` test's rejects (``mad_tails`` over all of them): the cut
    ``select_pairs(..., tails=False)`` left out, run once over pairs pooled from several maps."""
    residual = pairs.used - pairs.expected
    cut = mad_tails(
        pairs.expected, residual, cfg.tail_bin, cfg.tail_k, cfg.tail_min_rows, cfg.tail_floor
    )
    keep = ~cut
    reason = pairs.reason.copy()
    # PairSet rows follow the kept beams in (scan, beam) order, as flatnonzero lists them.
    kept_at = np.flatnonzero(reason.reshape(-1) == KEPT)
    reason.reshape(-1)[kept_at[cut]] = REASONS.index("tail")
    counts = dict(pairs.counts)
    counts["tail"] += int(cut.sum())
    counts["kept"] -= int(cut.sum())
    return PairSet(
        **{k: getattr(pairs, k)[keep] for k in PAIR_ARRAYS},
        counts=counts,
        beams=pairs.beams,
        reason=reason,
    )


def submap_pairs(
    raw: ScanLog,
    used: ScanLog,
    grid: GridSpec,
    frames: np.ndarray,
    poses: np.ndarray,
    cfg: PairConfig,
    travel: float,
    min_scans: int,
    *,
    max_range: float,
    max_urange: float,
    occ_thresh: float,
    deskew: bool = True,
) -> PairSet:
    """``select_pairs`` per stretch of ``travel`` m of the path ``poses (F, 3)`` at ``frames
    (F,)``, each into a map of that stretch's scans alone (``slam_ann.selfcal.submap``) on
    ``grid``'s lattice, then one ``tail`` cut over all stretches' pairs."""
    from slam_ann.selfcal.submap import local_map, windows

    frames = np.asarray(frames, dtype=np.int64)
    poses = np.asarray(poses, dtype=np.float64)
    lo = used.laser.range_min
    hi = min(used.laser.range_max, max_range) if used.laser.range_max > 0 else max_range
    parts = []
    for w in windows(poses, travel, min_scans):
        lp = beam_laser_poses(used, frames[w], poses[w], deskew)  # (Fw, B, 3)
        r = used.ranges[frames[w]].astype(np.float64)
        # The map update's beams (slam_ann.rbpf.scan.prepare_scan): in the band; those at or
        # beyond max_urange clear cells but leave no hit.
        ok = np.isfinite(r) & (r > 0) & (r >= lo) & (r <= hi)
        occ = local_map(
            grid, lp[..., :2][ok], r[ok], (lp[..., 2] + used.angles[None, :])[ok], max_urange
        )
        parts.append(
            select_pairs(
                raw,
                used,
                occ,
                frames[w],
                poses[w],
                cfg,
                max_range=max_range,
                max_urange=max_urange,
                occ_thresh=occ_thresh,
                deskew=deskew,
                tails=False,
                laser_poses=lp,
            )
        )
    return cut_tails(merge(parts), cfg)


def pairs_from_result(
    raw: ScanLog,
    used: ScanLog,
    result,
    slam_cfg,
    cfg: PairConfig,
    travel: float = 0.0,
    min_scans: int = 10,
) -> PairSet:
    """``select_pairs`` for trial 0 of a ``SlamResult``: its best particle's map and path (one
    pose per processed scan, ``result.records`` giving the frames); ``slam_cfg`` the
    ``GMappingConfig`` it ran with. ``travel > 0``: into local maps of that many metres of the
    path each instead of the final map (``submap_pairs``)."""
    frames = np.array([r.frame for r in result.records], dtype=np.int64)
    opts = {
        "max_range": slam_cfg.max_range,
        "max_urange": slam_cfg.max_urange,
        "occ_thresh": slam_cfg.occ_thresh,
        "deskew": slam_cfg.deskew,
    }
    poses = result.trajectories[0].poses
    if travel > 0:
        grid = result.maps[0].grid
        return submap_pairs(raw, used, grid, frames, poses, cfg, travel, min_scans, **opts)
    return select_pairs(raw, used, result.maps[0], frames, poses, cfg, **opts)
