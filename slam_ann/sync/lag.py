"""Laser-odometry lag estimation: find ``time_offset`` from the log itself.

A log's odometry and laser clocks can disagree (on the MIT CSAIL log the pose of scan ``t`` is the
odometry about 0.1 s before the scan's stamp). The lag shows where the robot's rotation rate
changes (starting or stopping a turn): the odometry's rotation between two scans then disagrees
with the rotation the scans themselves see, unless the odometry is read at the right offset.
``estimate_time_offset`` therefore

1. estimates the rotation between consecutive scans from the scans alone, by circular
   cross-correlation of their *angle histograms* (the directions of short segments between
   neighbouring beam endpoints; Hinkel & Knieriemen 1988, Weiss, Wetzler & von Puttkamer 1994):
   a rotation of the robot by ``d`` shifts every direction seen in the laser frame by ``-d``, and a
   translation shifts none, so no pose guess and no ICP are needed;
2. for every candidate offset ``c`` on a grid over ``[-search_s, +search_s]`` re-interpolates the
   *raw* odometry yaw at ``stamps + c`` and scores the disagreement of the two rotation
   increments with a Huber loss;
3. takes the best candidate and refines it by a parabola through it and its two neighbours;
4. applies it only when it is distinguishable from 0: ``|estimate| > z * standard error``, the
   standard error a block bootstrap over the informative scan pairs plus the estimator's own
   bias floor; else 0.0 is applied and the raw estimate is recorded.

The sign is that of ``InputConfig.time_offset``: the pose of scan ``t`` is the odometry at
``stamps[t] + time_offset``. Pure numpy. How the defaults were chosen: docs/inputs.md and
docs/benchmarks.md ("Lag estimation").
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from slam_ann.errors import ConfigError, ShapeError

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LagOptions:
    """Tunables of ``estimate_time_offset`` (the ``input_opts.lag`` config block).

    Search: candidate offsets every ``step_s`` over ``[-search_s, +search_s]`` (s). Histograms:
    ``bin_deg`` bins smoothed by a Gaussian of ``smooth_deg`` (std), over segments spanning
    ``segment_deg`` and shorter than ``max_segment_m``; rotations up to ``max_rotation_deg``
    between scans at most ``max_gap_s`` apart, from pairs whose correlation peak reaches
    ``min_peak``. Loss: Huber, quadratic up to ``huber_deg``. At least ``min_informative_pairs``
    pairs must depend on the offset. ``window_s``: windows estimated alone, to report the spread.
    Significance: blocks of ``block_s`` s, ``bootstrap_samples`` resamples (``bootstrap_seed``),
    ``systematic_s`` added in quadrature, applied above ``z`` standard errors with at least
    ``min_blocks`` blocks. Why each default: docs/inputs.md.
    """

    # Real logs lag by a few tenths of a second at most; the parabola refines below step_s.
    search_s: float = 0.3
    step_s: float = 0.01
    # Smoothing makes the correlation peak a hump a parabola can place between bins.
    bin_deg: float = 0.5
    smooth_deg: float = 1.0
    # A segment spanning 6 degrees of beams averages the ~1 cm range noise of a 1-degree LDS-01;
    # a longer one joins two different surfaces (docs/inputs.md).
    segment_deg: float = 6.0
    max_segment_m: float = 0.5
    # A Turtlebot3 turning at 1.5 rad/s turns 17 degrees in the 0.2 s between scans; a pair
    # further apart than max_gap_s straddles a gap in the log.
    max_rotation_deg: float = 30.0
    max_gap_s: float = 1.0
    # About the noise of one scan pair's rotation estimate; also the least change of an odometry
    # increment over the candidates that makes a pair informative.
    huber_deg: float = 0.5
    min_peak: float = 0.3
    min_informative_pairs: int = 20
    window_s: float = 60.0
    # Significance: the no-lag simulated bags stay below 1.5 standard errors and CSAIL's lag is
    # ~10 above, so z = 3 separates them; systematic_s, the RMS of the no-lag bags' estimates,
    # is the estimator's own bias, which no bootstrap of one log shows (docs/benchmarks.md).
    z: float = 3.0
    systematic_s: float = 0.0125
    # A block is about one turn in place (start, turn, stop), whose neighbouring pairs share
    # their errors; corridor_loop's four corners give 4-5 blocks.
    block_s: float = 5.0
    bootstrap_samples: int = 200
    bootstrap_seed: int = 0
    min_blocks: int = 4

    def __post_init__(self) -> None:
        positive = (
            "search_s",
            "step_s",
            "bin_deg",
            "smooth_deg",
            "segment_deg",
            "max_segment_m",
            "max_rotation_deg",
            "max_gap_s",
            "huber_deg",
            "window_s",
            "z",
            "block_s",
        )
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigError(f"input_opts.lag.{name} must be a number > 0, got {value!r}")
        if self.step_s > self.search_s:
            raise ConfigError(
                f"input_opts.lag.step_s ({self.step_s}) must not exceed search_s ({self.search_s})"
            )
        if not 0 <= self.min_peak < 1:
            raise ConfigError(f"input_opts.lag.min_peak must be in [0, 1), got {self.min_peak}")
        if self.min_informative_pairs < 3:
            raise ConfigError(
                "input_opts.lag.min_informative_pairs must be >= 3 (a parabola needs three), got "
                f"{self.min_informative_pairs}"
            )
        if not (math.isfinite(self.systematic_s) and self.systematic_s >= 0):
            raise ConfigError(
                f"input_opts.lag.systematic_s must be a number >= 0, got {self.systematic_s!r}"
            )
        for name, least in (("bootstrap_samples", 10), ("min_blocks", 3)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < least:
                raise ConfigError(
                    f"input_opts.lag.{name} must be an integer >= {least}, got {value!r}"
                )
        if isinstance(self.bootstrap_seed, bool) or not isinstance(self.bootstrap_seed, int):
            raise ConfigError(
                f"input_opts.lag.bootstrap_seed must be an integer, got {self.bootstrap_seed!r}"
            )


@dataclass(frozen=True)
class LagEstimate:
    """What ``estimate_time_offset`` found (times in s, sign of ``InputConfig.time_offset``).

    ``value_s`` the offset applied: ``best_s`` (the refined minimum, None when the log could not
    be scored) when ``applied``, else 0.0 with ``fallback`` saying why. ``standard_error_s``: the
    block bootstrap's ``bootstrap_error_s`` and ``LagOptions.systematic_s`` in quadrature, over
    ``blocks`` blocks. ``pairs`` scored, ``informative_pairs`` depending on the offset;
    ``cost_best`` / ``cost_zero`` the mean Huber loss (rad) at the estimate and at 0; ``at_bound``
    the minimum is on the search range's edge; ``window_*`` per-window estimates, their median
    and MAD; ``seconds`` the time taken.
    """

    value_s: float
    best_s: float | None
    standard_error_s: float | None
    bootstrap_error_s: float | None
    blocks: int
    applied: bool
    pairs: int
    informative_pairs: int
    cost_best: float | None
    cost_zero: float | None
    at_bound: bool
    window_s_values: list[float]
    window_median_s: float | None
    window_mad_s: float | None
    fallback: str | None
    seconds: float

    def to_meta(self) -> dict[str, Any]:
        """``ScanLog.meta["time_offset"]``: ``{"mode": "auto", "value_s": ..., diagnostics}``."""
        out = {"mode": "auto", **asdict(self)}
        out["window_s_values"] = [round(v, 4) for v in self.window_s_values]
        return out


def angle_histograms(
    ranges: np.ndarray, valid: np.ndarray, angles: np.ndarray, options: LagOptions
) -> tuple[np.ndarray, np.ndarray]:
    """``(T, nbins)`` circular histograms of segment directions (laser frame), Gaussian-smoothed
    and normalised to zero mean and unit norm (so a dot product is a correlation coefficient), and
    ``(T,)`` the mean beam index of the segments of each scan (NaN for none): for a spinning
    head, the moment the histogram stands for.

    ``ranges (T, B)`` m, ``valid (T, B)`` bool, ``angles (B,)`` rad increasing. A segment joins
    the endpoints of beams ``b`` and ``b + k`` (``k`` beams span ``segment_deg``) when both are
    valid and closer than ``max_segment_m``; its direction is soft-binned into ``bin_deg`` bins.
    """
    T, B = ranges.shape
    nbins = int(round(360.0 / options.bin_deg))
    # The median spacing, so one odd beam angle (a driver's rounding) does not change k.
    res = float(np.median(np.diff(angles))) if B > 1 else 1.0
    k = max(1, int(round(math.radians(options.segment_deg) / abs(res))))
    if k >= B:
        raise ShapeError(f"a scan of {B} beams is too narrow for segments of {k} beams")
    # Endpoints in the laser frame: no pose is needed, a translation moves no direction.
    x = ranges * np.cos(angles)[None, :]
    y = ranges * np.sin(angles)[None, :]
    dx, dy = x[:, k:] - x[:, :-k], y[:, k:] - y[:, :-k]
    ok = valid[:, k:] & valid[:, :-k] & (np.hypot(dx, dy) < options.max_segment_m)
    direction = np.arctan2(dy, dx)  # (T, B - k) rad
    # Soft binning (each direction split between its two nearest bins by distance): a hard bin
    # edge would make the histogram, and the correlation peak, jump as a wall turns across it.
    pos = (direction % (2 * math.pi)) / (2 * math.pi) * nbins
    lo = np.floor(pos).astype(np.int64)
    frac = pos - lo
    row = np.broadcast_to(np.arange(T)[:, None] * nbins, lo.shape)
    w = ok.astype(np.float64)
    # One flat array of T histograms, so one np.add.at call bins every scan (no Python loop).
    flat = np.zeros(T * nbins)
    np.add.at(flat, (row + lo % nbins)[ok], (w * (1 - frac))[ok])
    np.add.at(flat, (row + (lo + 1) % nbins)[ok], (w * frac)[ok])
    hist = flat.reshape(T, nbins)
    count = ok.sum(axis=1)
    centre = np.arange(B - k) + 0.5 * k  # beam index halfway along each segment
    mean_beam = np.divide(ok @ centre, count, out=np.full(T, np.nan), where=count > 0)
    # Circular Gaussian smoothing in the Fourier domain (a product with the Gaussian's
    # transform; the histogram wraps at 360 degrees, which the FFT's periodicity gives for free).
    freq = np.fft.rfftfreq(nbins, d=options.bin_deg)  # cycles per degree
    kernel = np.exp(-2.0 * (math.pi * options.smooth_deg * freq) ** 2)
    hist = np.fft.irfft(np.fft.rfft(hist, axis=1) * kernel, n=nbins, axis=1)
    # Zero mean and unit norm: a dot product of two histograms is then their correlation
    # coefficient, comparable between scans that see many walls and few.
    hist -= hist.mean(axis=1, keepdims=True)
    norm = np.linalg.norm(hist, axis=1, keepdims=True)
    return np.divide(hist, norm, out=np.zeros_like(hist), where=norm > 0), mean_beam


# Scans whose histograms are held at once by scan_rotations (results do not depend on it).
SCANS_PER_BLOCK = 128


def scan_rotations(
    ranges: np.ndarray, valid: np.ndarray, angles: np.ndarray, options: LagOptions
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rotation of the robot from scan ``t`` to scan ``t + 1`` seen by the scans alone.

    Returns ``rot (T-1,)`` rad (counter-clockwise positive, as odometry yaw), ``peak (T-1,)``,
    the normalised correlation at the best shift (1: identical histograms up to the shift), and
    ``mean_beam (T,)`` (see ``angle_histograms``). The best shift within ``max_rotation_deg`` is
    refined by a parabola through its neighbours.
    """
    T = ranges.shape[0]
    if T > SCANS_PER_BLOCK + 1:
        # Blocks of scans (overlapping by one, so every consecutive pair is seen once): the
        # (T, bins) histograms and spectra of a whole log held ~80 MiB on MIT CSAIL, more than
        # the SLAM run's maps (measured with tracemalloc on open_log).
        parts = [
            scan_rotations(
                ranges[a : a + SCANS_PER_BLOCK + 1], valid[a : a + SCANS_PER_BLOCK + 1], angles,
                options,
            )
            for a in range(0, T - 1, SCANS_PER_BLOCK)
        ]  # fmt: skip
        mean_beam = np.concatenate([parts[0][2]] + [p[2][1:] for p in parts[1:]])
        return (
            np.concatenate([p[0] for p in parts]),
            np.concatenate([p[1] for p in parts]),
            mean_beam,
        )
    hist, mean_beam = angle_histograms(ranges, valid, angles, options)
    nbins = hist.shape[1]
    spec = np.fft.rfft(hist, axis=1)
    # corr[t, s] = sum_j hist[t+1, j] hist[t, j - s]: hist[t+1] is hist[t] shifted by s bins
    corr = np.fft.irfft(spec[1:] * np.conj(spec[:-1]), n=nbins, axis=1)
    reach = min(nbins // 2 - 1, int(math.ceil(options.max_rotation_deg / options.bin_deg)))
    shifts = np.arange(-reach, reach + 1)
    window = corr[:, shifts % nbins]  # (T-1, 2 reach + 1)
    best = np.argmax(window, axis=1)
    rows = np.arange(len(best))
    peak = window[rows, best]
    # Sub-bin refinement by a parabola through the peak and its neighbours; a peak on the edge
    # of the window has only one neighbour and is taken as it is.
    inner = np.clip(best, 1, len(shifts) - 2)
    ym, y0, yp = window[rows, inner - 1], window[rows, inner], window[rows, inner + 1]
    sub = _parabola_vertex(ym, y0, yp)
    shift_bins = shifts[inner] + np.where(best == inner, sub, 0.0)
    # directions in the laser frame turn by minus the robot's rotation
    rot = -np.radians(shift_bins * options.bin_deg)
    return rot, peak, mean_beam


def _parabola_vertex(ym: np.ndarray, y0: np.ndarray, yp: np.ndarray) -> np.ndarray:
    """Offset (in steps, within [-0.5, 0.5]) of the extremum of the parabola through
    ``(-1, ym), (0, y0), (1, yp)``; 0 where the three are collinear."""
    # Vertex of y = a x^2 + b x + c through the three points: x = (ym - yp) / (2 (ym - 2 y0 + yp)).
    den = ym - 2 * y0 + yp
    off = np.divide(0.5 * (ym - yp), den, out=np.zeros_like(np.asarray(den, float)), where=den != 0)
    return np.clip(off, -0.5, 0.5)


def _huber(residual: np.ndarray, scale: float) -> np.ndarray:
    """Huber loss: ``r^2 / (2 s)`` for ``|r| < s``, else ``|r| - s / 2`` (same unit as ``r``)."""
    # Convex, so a wrong correlation peak costs linearly rather than quadratically, and unlike a
    # bounded loss its minimum does not move with the scale (docs/inputs.md).
    a = np.abs(residual)
    return np.where(a < scale, 0.5 * residual**2 / scale, a - 0.5 * scale)


def _minimise(costs: np.ndarray, candidates: np.ndarray, step: float) -> tuple[float, bool]:
    """Refined argmin of ``costs (C,)`` over ``candidates (C,)``; and whether it is on an edge."""
    i = int(np.argmin(costs))
    # A minimum on the edge of the search range is reported as such: the lag may be larger.
    if i == 0 or i == len(costs) - 1:
        return float(candidates[i]), True
    off = float(_parabola_vertex(costs[i - 1], costs[i], costs[i + 1]))
    return float(candidates[i] + off * step), False


def estimate_time_offset(
    stamps: np.ndarray,
    ranges: np.ndarray,
    valid: np.ndarray,
    angles: np.ndarray,
    odom_stamps: np.ndarray,
    odom_yaw: np.ndarray,
    beam_times: np.ndarray | None = None,
    options: LagOptions | None = None,
) -> LagEstimate:
    """Estimate ``time_offset`` (s) such that the odometry at ``stamps + time_offset`` best
    explains the rotation between consecutive scans (see the module docstring).

    ``stamps (T,)`` s increasing, ``ranges (T, B)`` m, ``valid (T, B)`` bool, ``angles (B,)`` rad;
    ``odom_stamps (M,)`` s increasing and ``odom_yaw (M,)`` rad: the *raw* odometry stream (not yet
    interpolated at the scans); ``beam_times (B,)`` s after the stamp of each beam (None: all at
    the stamp). Returns a ``LagEstimate``; a log with too little rotation to show a lag gives
    ``value_s = 0.0`` with ``fallback`` saying why (and a warning).
    """
    t_start = time.perf_counter()
    options = options or LagOptions()
    stamps = np.asarray(stamps, dtype=np.float64)
    odom_stamps = np.asarray(odom_stamps, dtype=np.float64)
    T, B = np.shape(ranges)
    if stamps.shape != (T,) or np.shape(valid) != (T, B) or np.shape(angles) != (B,):
        raise ShapeError(
            f"estimate_time_offset: stamps {stamps.shape}, ranges {(T, B)}, valid "
            f"{np.shape(valid)}, angles {np.shape(angles)} do not match (T,), (T, B), (T, B), (B,)"
        )
    if odom_stamps.shape != np.shape(odom_yaw) or odom_stamps.ndim != 1:
        raise ShapeError(
            f"estimate_time_offset: odom_stamps {odom_stamps.shape} and odom_yaw "
            f"{np.shape(odom_yaw)} must both be (M,)"
        )
    n = int(round(options.search_s / options.step_s))
    candidates = np.arange(-n, n + 1) * options.step_s

    def give_up(reason: str, pairs: int = 0, informative_pairs: int = 0) -> LagEstimate:
        log.warning("time_offset=auto: %s; using 0.0 s", reason)
        return LagEstimate(
            value_s=0.0,
            best_s=None,
            standard_error_s=None,
            bootstrap_error_s=None,
            blocks=0,
            applied=False,
            pairs=pairs,
            informative_pairs=informative_pairs,
            cost_best=None,
            cost_zero=None,
            at_bound=False,
            window_s_values=[],
            window_median_s=None,
            window_mad_s=None,
            fallback=reason,
            seconds=time.perf_counter() - t_start,
        )

    if T < 3 or len(odom_stamps) < 2:
        return give_up(f"{T} scans and {len(odom_stamps)} odometry samples are too few")

    valid = np.asarray(valid, dtype=bool)
    rot, peak, mean_beam = scan_rotations(
        np.asarray(ranges, dtype=np.float64), valid, angles, options
    )
    # The moment a scan's histogram stands for: the mean time of its segments after the stamp.
    # A spinning head's rotation estimate refers to the middle of its sweep, not its first beam
    # (the mean time of all valid beams instead left a bias: docs/inputs.md).
    if beam_times is None or not np.any(beam_times):
        mid = np.zeros(T)
    else:
        at = np.nan_to_num(mean_beam, nan=0.5 * (B - 1))
        mid = np.interp(at, np.arange(B), np.asarray(beam_times, dtype=np.float64))
    t0, t1 = stamps[:-1] + mid[:-1], stamps[1:] + mid[1:]
    # only pairs whose every candidate query lies inside the odometry stream (no clamping)
    lo, hi = odom_stamps[0] + options.search_s, odom_stamps[-1] - options.search_s
    use = (peak >= options.min_peak) & (t1 - t0 <= options.max_gap_s) & (t0 >= lo) & (t1 <= hi)
    if use.sum() < options.min_informative_pairs:
        return give_up(f"only {int(use.sum())} usable scan pairs", pairs=int(use.sum()))
    t0, t1, rot = t0[use], t1[use], rot[use]
    # The raw odometry, re-read at every candidate: (C, P) queries in two np.interp calls.
    # Unwrapped first, so a difference across +-pi is the small rotation it is.
    yaw = np.unwrap(np.asarray(odom_yaw, dtype=np.float64))
    q0 = np.interp(t0[None, :] + candidates[:, None], odom_stamps, yaw)
    q1 = np.interp(t1[None, :] + candidates[:, None], odom_stamps, yaw)
    odom_rot = q1 - q0  # (C, P) rad, unwrapped yaw: no wrap needed
    # a pair informs only if its odometry increment changes with the offset by a visible amount
    spread = odom_rot.max(axis=0) - odom_rot.min(axis=0)
    informative = spread > math.radians(options.huber_deg)
    n_inf = int(informative.sum())
    if n_inf < options.min_informative_pairs:
        return give_up(
            f"only {n_inf} scan pairs where the rotation rate changes (need "
            f"{options.min_informative_pairs})",
            pairs=int(use.sum()),
            informative_pairs=n_inf,
        )
    # A pair during a constant turn agrees at every offset and only adds noise to the
    # objective; the lag shows only where the rotation rate changes.
    residual = odom_rot[:, informative] - rot[None, informative]  # (C, P') rad
    cost = _huber(residual, math.radians(options.huber_deg))
    total = cost.mean(axis=1)
    best, at_bound = _minimise(total, candidates, options.step_s)
    zero = int(np.argmin(np.abs(candidates)))

    # the same estimate in windows of the log, to show how consistent the lag is
    when = t0[informative]
    edges = np.arange(when[0], when[-1] + options.window_s, options.window_s)
    per_window: list[float] = []
    for a in edges:
        sel = (when >= a) & (when < a + options.window_s)
        if sel.sum() >= options.min_informative_pairs:
            per_window.append(_minimise(cost[:, sel].mean(axis=1), candidates, options.step_s)[0])
    med = mad = None
    if len(per_window) >= 2:
        med = float(np.median(per_window))
        mad = float(np.median(np.abs(np.asarray(per_window) - med)))
    if at_bound:
        log.warning(
            "time_offset=auto: the best offset %.3f s lies on the edge of the search range "
            "+-%.3f s (input_opts.lag.search_s); the lag may be larger",
            best,
            options.search_s,
        )
    # The bootstrap's spread is the estimate's noise; the systematic floor is the estimator's
    # own bias, independent of it, so the two add in quadrature.
    boot, blocks = _bootstrap_standard_error(cost, when, candidates, options)
    se = None if boot is None else math.hypot(boot, options.systematic_s)
    fallback = None
    if blocks < options.min_blocks or se is None:
        fallback = (
            f"the informative scan pairs fall in only {blocks} blocks of {options.block_s:g} s "
            f"(need {options.min_blocks}, input_opts.lag.min_blocks)"
        )
    elif not abs(best) > options.z * se:
        fallback = (
            f"the estimate {best:+.4f} s is within {options.z:g} standard errors "
            f"({se:.4f} s) of 0 (input_opts.lag.z)"
        )
    if fallback is not None:
        log.info("time_offset=auto: %s; using 0.0 s", fallback)
    return LagEstimate(
        value_s=best if fallback is None else 0.0,
        best_s=best,
        standard_error_s=se,
        bootstrap_error_s=boot,
        blocks=blocks,
        applied=fallback is None,
        pairs=int(use.sum()),
        informative_pairs=n_inf,
        cost_best=float(np.interp(best, candidates, total)),
        cost_zero=float(total[zero]),
        at_bound=at_bound,
        window_s_values=per_window,
        window_median_s=med,
        window_mad_s=mad,
        fallback=fallback,
        seconds=time.perf_counter() - t_start,
    )


def _bootstrap_standard_error(
    cost: np.ndarray, when: np.ndarray, candidates: np.ndarray, options: LagOptions
) -> tuple[float | None, int]:
    """Block-bootstrap standard error (s) of the minimum of ``cost (C, P).mean(axis=1)`` over
    ``candidates (C,)``, the informative pairs taken at times ``when (P,)`` s (increasing), and the
    number of blocks of ``block_s`` that hold pairs. None with fewer than two blocks."""
    # Neighbouring pairs of one turn's start or stop share their errors, so whole blocks of
    # block_s are resampled, not single pairs (which would understate the spread).
    index = np.floor((when - when[0]) / options.block_s).astype(np.int64)
    _, block = np.unique(index, return_inverse=True)
    nb = int(block.max()) + 1
    if nb < 2:
        return None, nb
    # Per-block sums of the loss at every candidate: a resample's mean loss is then a weighted
    # sum of blocks (weights = how often each was drawn), with no pair-level copying.
    sums = np.zeros((nb, cost.shape[0]))
    np.add.at(sums, block, cost.T)
    counts = np.bincount(block, minlength=nb).astype(np.float64)
    # Seeded: the same log gives the same record, bit for bit.
    rng = np.random.default_rng(options.bootstrap_seed)
    draw = rng.multinomial(nb, np.full(nb, 1.0 / nb), size=options.bootstrap_samples)  # (S, nb)
    totals = (draw @ sums) / (draw @ counts)[:, None]  # (S, C) mean loss of each resample
    i = np.clip(np.argmin(totals, axis=1), 1, len(candidates) - 2)
    rows = np.arange(len(i))
    off = _parabola_vertex(totals[rows, i - 1], totals[rows, i], totals[rows, i + 1])
    inner = np.argmin(totals, axis=1) == i  # a minimum on the edge is taken as it is
    minima = candidates[np.argmin(totals, axis=1)] + np.where(inner, off * options.step_s, 0.0)
    # Half the central 68.3 % spread: the standard error of a Gaussian, robust to a few resamples
    # whose minimum jumps to another valley.
    lo, hi = np.percentile(minima, [15.87, 84.13])
    return float(0.5 * (hi - lo)), nb
