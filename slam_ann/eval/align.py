"""Alignment of an estimated map (SLAM frame: the first pose) to the ground-truth frame.

The result is a pose ``estimate_to_truth = (x, y, yaw)``: a point ``p`` of the estimate's frame is
``compose(estimate_to_truth, p)`` in the truth's frame. Two ways to get it:

* ``alignment_from_initial_pose``: the robot's initial pose in the truth's frame is known
  (simulation, or given by the user); the SLAM frame *is* that pose, so the map is transformed
  exactly.
* ``align_maps``: an automatic search maximising the agreement of occupied cells, coarse to fine:
  (1) every ``coarse_step_deg`` of yaw, the best translation by FFT cross-correlation of the
  estimate's occupied cells with the (blurred) truth occupied mask on a grid ``coarse_factor`` times
  coarser; (2) around the best ``candidates`` coarse yaws, yaw steps of ``fine_step_deg`` with the
  translation searched exhaustively within ``fine_window_cells`` at full resolution; (3) a pattern
  search on the bilinearly interpolated blurred truth to sub-cell / sub-step precision. Rotations
  are about the centroid of the estimate's occupied cells, so yaw and translation decouple.
  Deterministic (no randomness; ties go to the first candidate).

``Alignment.score`` is the fraction of the estimate's occupied cells that land within one truth
cell of a truth occupied cell after the transform (the same for both methods, so they compare).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from slam_ann.errors import DataError
from slam_ann.eval.config import AlignConfig, MapScoreConfig
from slam_ann.eval.occupancy_metrics import dilate
from slam_ann.geometry import wrap_angle
from slam_ann.grid.spec import OccupancyMap

# Tolerance (cells) of the reported agreement score: the same one-cell tolerance as the
# occupied-cell precision/recall of the issue.
AGREEMENT_TOLERANCE_CELLS = 1
# Hard cap on pattern-search iterations (each halves a step or moves); it converges far sooner.
_MAX_REFINE_ITERATIONS = 500


@dataclass(frozen=True)
class Alignment:
    """``pose`` ``(x, y, yaw)`` estimate -> truth (m, rad), ``score`` in [0, 1] (module doc),
    ``method`` ``"initial_pose"`` | ``"automatic"`` | ``"identity"``, ``objective`` the search's
    own value (mean blurred-truth value at the estimate's occupied cells; NaN if not searched)."""

    pose: tuple[float, float, float]
    score: float
    method: str
    objective: float = math.nan

    @property
    def yaw_deg(self) -> float:
        """The yaw in degrees."""
        return math.degrees(self.pose[2])

    def to_json(self) -> dict:
        """Plain-type dict (NaN as ``None``)."""
        return {
            "pose": [float(v) for v in self.pose],
            "yaw_deg": self.yaw_deg,
            "score": None if math.isnan(self.score) else float(self.score),
            "method": self.method,
            "objective": None if math.isnan(self.objective) else float(self.objective),
        }

    @classmethod
    def from_json(cls, d: dict) -> Alignment:
        """Inverse of ``to_json``."""
        return cls(
            pose=tuple(float(v) for v in d["pose"]),
            score=math.nan if d.get("score") is None else float(d["score"]),
            method=str(d["method"]),
            objective=math.nan if d.get("objective") is None else float(d["objective"]),
        )


def _occupied_points(occ_map: OccupancyMap, occupied_thresh: float) -> np.ndarray:
    with np.errstate(invalid="ignore"):
        iy, ix = np.nonzero(occ_map.occupancy > occupied_thresh)
    x, y = occ_map.grid.cell_to_world(ix, iy)
    return np.stack([x, y], axis=1).astype(np.float64)


def _gaussian_blur(a: np.ndarray, sigma: float) -> np.ndarray:
    # Separable, unnormalised peak 1 (an isolated cell keeps value 1 at its centre), zero outside.
    r = max(1, int(math.ceil(3.0 * sigma)))
    w = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    out = a.astype(np.float64)
    for axis in (0, 1):
        src = out
        out = w[r] * src
        for k in range(1, r + 1):
            sh = np.zeros_like(src)
            if axis == 0:
                sh[k:] += src[:-k]
                sh[:-k] += src[k:]
            else:
                sh[:, k:] += src[:, :-k]
                sh[:, :-k] += src[:, k:]
            out = out + w[r + k] * sh
    return out


def _max_pool(mask: np.ndarray, f: int) -> np.ndarray:
    h, w = mask.shape
    hp, wp = -(-h // f) * f, -(-w // f) * f
    pad = np.zeros((hp, wp), dtype=mask.dtype)
    pad[:h, :w] = mask
    return pad.reshape(hp // f, f, wp // f, f).max(axis=(1, 3))


def _fast_len(n: int) -> int:
    # Smallest 2^a 3^b 5^c >= n: FFT sizes numpy transforms quickly.
    best = 1 << max(0, (n - 1).bit_length())
    p5 = 1
    while p5 < best:
        p35 = p5
        while p35 < best:
            p = p35
            while p < n:
                p *= 2
            best = min(best, p)
            p35 *= 3
        p5 *= 5
    return best


def _rotate(q: np.ndarray, yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.stack([c * q[:, 0] - s * q[:, 1], s * q[:, 0] + c * q[:, 1]], axis=1)


def _bilinear(field: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    # field sampled at continuous cell coordinates (u along x, v along y; cell centres at k + 0.5),
    # zero outside the grid.
    h, w = field.shape
    x, y = u - 0.5, v - 0.5
    x0, y0 = np.floor(x).astype(np.int64), np.floor(y).astype(np.int64)
    fx, fy = x - x0, y - y0
    out = np.zeros(u.shape, dtype=np.float64)
    for dy, wy in ((0, 1.0 - fy), (1, fy)):
        for dx, wx in ((0, 1.0 - fx), (1, fx)):
            xi, yi = x0 + dx, y0 + dy
            ok = (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
            out[ok] += (wx * wy)[ok] * field[yi[ok], xi[ok]]
    return out


def score_alignment(
    estimate: OccupancyMap,
    truth: OccupancyMap,
    pose,
    map_config: MapScoreConfig | None = None,
) -> float:
    """Fraction of the estimate's occupied cells within one truth cell of a truth occupied cell
    after ``pose`` ``(x, y, yaw)`` (estimate -> truth); NaN when the estimate has none."""
    map_config = map_config or MapScoreConfig()
    pts = _occupied_points(estimate, map_config.occupied_thresh)
    if len(pts) == 0:
        return math.nan
    with np.errstate(invalid="ignore"):
        tmask = dilate(truth.occupancy > map_config.occupied_thresh, AGREEMENT_TOLERANCE_CELLS)
    x, y, yaw = (float(v) for v in pose)
    q = _rotate(pts, yaw) + np.array([x, y])
    ix, iy = truth.grid.world_to_cell(q[:, 0], q[:, 1])
    ok = truth.grid.in_bounds(ix, iy)
    return float(tmask[iy[ok], ix[ok]].sum()) / len(pts)


def alignment_from_initial_pose(
    estimate: OccupancyMap,
    truth: OccupancyMap,
    initial_pose,
    map_config: MapScoreConfig | None = None,
) -> Alignment:
    """The exact alignment when the robot's initial pose ``(x, y, yaw)`` in the truth's frame is
    known: the SLAM frame is the first pose, so ``estimate_to_truth = initial_pose``."""
    pose = tuple(float(v) for v in initial_pose)
    return Alignment(pose, score_alignment(estimate, truth, pose, map_config), "initial_pose")


def align_maps(
    estimate: OccupancyMap,
    truth: OccupancyMap,
    config: AlignConfig | None = None,
    map_config: MapScoreConfig | None = None,
) -> Alignment:
    """Automatic estimate -> truth alignment by a coarse-to-fine search (module doc).

    ``estimate (H', W')`` and ``truth (H, W)`` may have different grids. Raises ``DataError`` when
    either map has fewer than ``config.min_occupied_cells`` occupied cells.
    """
    config = config or AlignConfig()
    map_config = map_config or MapScoreConfig()
    pts = _occupied_points(estimate, map_config.occupied_thresh)
    with np.errstate(invalid="ignore"):
        tmask = truth.occupancy > map_config.occupied_thresh
    if len(pts) < config.min_occupied_cells or int(tmask.sum()) < config.min_occupied_cells:
        raise DataError(
            f"map alignment needs >= {config.min_occupied_cells} occupied cells in each map, "
            f"found {len(pts)} in the estimate and {int(tmask.sum())} in the truth"
        )
    grid = truth.grid
    res = grid.resolution
    origin = np.array([grid.origin_x, grid.origin_y])
    centroid = pts.mean(axis=0)
    q = pts - centroid
    m = len(q)
    radius = float(np.sqrt((q**2).sum(axis=1)).max())

    # --- (1) coarse: FFT cross-correlation per yaw on a coarse_factor-times coarser grid.
    f = config.coarse_factor
    coarse = _gaussian_blur(_max_pool(tmask, f).astype(np.float64), config.blur_sigma_cells)
    hc, wc = coarse.shape
    span = 2 * int(math.ceil(radius / (res * f))) + 3  # rotated point cloud's extent, coarse cells
    ph, pw = _fast_len(hc + span), _fast_len(wc + span)
    coarse_fft = np.fft.rfft2(coarse, s=(ph, pw))
    if config.yaw_range_deg >= 180.0:
        n_yaw = int(round(360.0 / config.coarse_step_deg))
        yaws_deg = -180.0 + config.coarse_step_deg * np.arange(n_yaw)
        circular = True
    else:
        n_yaw = int(math.floor(2 * config.yaw_range_deg / config.coarse_step_deg)) + 1
        yaws_deg = -config.yaw_range_deg + config.coarse_step_deg * np.arange(n_yaw)
        circular = False
    coarse_scores = np.empty(n_yaw)
    coarse_shift = np.empty((n_yaw, 2))  # translation (m) in x, y
    for k, yaw_deg in enumerate(yaws_deg):
        pr = _rotate(q, math.radians(yaw_deg)) + centroid
        cx = np.floor((pr[:, 0] - origin[0]) / (res * f)).astype(np.int64)
        cy = np.floor((pr[:, 1] - origin[1]) / (res * f)).astype(np.int64)
        x0, y0 = cx.min(), cy.min()
        hb, wb = int(cy.max() - y0 + 1), int(cx.max() - x0 + 1)
        b = np.bincount((cy - y0) * wb + (cx - x0), minlength=hb * wb).reshape(hb, wb)
        corr = np.fft.irfft2(coarse_fft * np.conj(np.fft.rfft2(b, s=(ph, pw))), s=(ph, pw))
        kk = int(np.argmax(corr))
        sy, sx = divmod(kk, pw)
        # circular index -> signed shift (no aliasing, since ph >= hc + hb - 1)
        sy = sy - ph if sy >= hc else sy
        sx = sx - pw if sx >= wc else sx
        coarse_scores[k] = corr.flat[kk] / m
        coarse_shift[k] = ((sx - x0) * res * f, (sy - y0) * res * f)

    # Best coarse yaws: local maxima of the score over yaw, highest first.
    left = np.roll(coarse_scores, 1) if circular else np.r_[-np.inf, coarse_scores[:-1]]
    right = np.roll(coarse_scores, -1) if circular else np.r_[coarse_scores[1:], -np.inf]
    peaks = np.nonzero((coarse_scores >= left) & (coarse_scores >= right))[0]
    peaks = peaks[np.argsort(-coarse_scores[peaks], kind="stable")][: config.candidates]

    # --- (2) fine: yaw steps within one coarse step, translation within a window, full resolution.
    fine = _gaussian_blur(tmask.astype(np.float64), config.blur_sigma_cells)
    h, w = fine.shape
    win = config.fine_window_cells
    pad = 2 * win  # points kept up to `win` outside the grid, shifted by up to `win` more
    padded = np.zeros((h + 2 * pad, w + 2 * pad))
    padded[pad : pad + h, pad : pad + w] = fine
    flat_field = padded.ravel()
    wp = w + 2 * pad
    offsets = np.arange(-win, win + 1)
    n_fine = int(math.ceil(config.coarse_step_deg / config.fine_step_deg))
    best = (-math.inf, 0.0, np.zeros(2))
    for p in peaks:
        for j in range(-n_fine, n_fine + 1):
            yaw = math.radians(yaws_deg[p] + j * config.fine_step_deg)
            pr = _rotate(q, yaw) + centroid + coarse_shift[p]
            ix = np.floor((pr[:, 0] - origin[0]) / res).astype(np.int64)
            iy = np.floor((pr[:, 1] - origin[1]) / res).astype(np.int64)
            # Points that cannot reach the grid within the window contribute nothing.
            keep = (ix >= -win) & (ix < w + win) & (iy >= -win) & (iy < h + win)
            base = (iy[keep] + pad) * wp + (ix[keep] + pad)
            for dy in offsets:
                for dx in offsets:
                    s = float(flat_field[base + (dy * wp + dx)].sum()) / m
                    if s > best[0]:
                        best = (s, yaw, coarse_shift[p] + np.array([dx, dy]) * res)

    # --- (3) pattern search on the bilinear blurred truth, continuous (yaw, tx, ty).
    def objective(yaw: float, t: np.ndarray) -> float:
        pr = _rotate(q, yaw) + centroid + t
        return (
            float(_bilinear(fine, (pr[:, 0] - origin[0]) / res, (pr[:, 1] - origin[1]) / res).sum())
            / m
        )

    yaw, t = best[1], best[2].copy()
    val = objective(yaw, t)
    step_t, step_r = 0.5 * res, math.radians(0.5 * config.fine_step_deg)
    min_t, min_r = config.refine_min_step_cells * res, math.radians(config.refine_min_step_deg)
    for _ in range(_MAX_REFINE_ITERATIONS):
        moved = False
        for dyaw, dtx, dty in (
            (step_r, 0.0, 0.0),
            (-step_r, 0.0, 0.0),
            (0.0, step_t, 0.0),
            (0.0, -step_t, 0.0),
            (0.0, 0.0, step_t),
            (0.0, 0.0, -step_t),
        ):
            cand_t = t + np.array([dtx, dty])
            v = objective(yaw + dyaw, cand_t)
            if v > val:
                yaw, t, val, moved = yaw + dyaw, cand_t, v, True
        if not moved:
            if step_t < min_t and step_r < min_r:
                break
            step_t, step_r = step_t / 2, step_r / 2

    # truth = R (p - c) + c + t = R p + (c + t - R c)
    rc = _rotate(centroid[None, :], yaw)[0]
    trans = centroid + t - rc
    yaw_w = wrap_angle(yaw)
    pose = (float(trans[0]), float(trans[1]), float(yaw_w))
    return Alignment(pose, score_alignment(estimate, truth, pose, map_config), "automatic", val)
