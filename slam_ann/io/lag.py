"""Laser-odometry lag estimation: find ``time_offset`` from the log itself.

A log's odometry and laser clocks can disagree: on the MIT CSAIL log the pose of scan ``t`` is the
odometry about 0.1 s before the scan's stamp (../shared/datasets/README.md). The lag shows where the
robot's rotation rate changes (starting or stopping a turn): the odometry's rotation between two
scans then disagrees with the rotation the scans themselves see, unless the odometry is read at the
right offset. ``estimate_time_offset`` therefore

1. estimates the rotation between consecutive scans from the scans alone, by circular
   cross-correlation of their *angle histograms* (the directions of short segments between
   neighbouring beam endpoints; Hinkel & Knieriemen 1988, Weiss, Wetzler & von Puttkamer 1994):
   a rotation of the robot by ``d`` shifts every direction seen in the laser frame by ``-d``, and a
   translation shifts none, so no pose guess and no ICP are needed;
2. for every candidate offset ``c`` on a grid over ``[-search_s, +search_s]`` re-interpolates the
   *raw* odometry yaw at ``stamps + c`` (plus the scan's mean beam time for a spinning head, whose
   rotation estimate refers to the middle of the sweep, not its first beam) and scores the
   disagreement of the two rotation increments with a Huber loss (convex, so a wrong correlation
   peak costs linearly, and the minimum does not move with the loss scale: on CSAIL -0.13 s for
   every scale from 0.25 to 4 deg, where a bounded Geman-McClure loss moved from -0.10 to -0.14 s
   with its scale);
3. takes the best candidate and refines it by a parabola through it and its two neighbours;
4. applies it only when it is distinguishable from 0: ``|estimate| > z * standard error``, the
   standard error a block bootstrap over the informative scan pairs plus the estimator's
   measured bias floor (``LagOptions``); else 0.0 is applied and the raw estimate is recorded.

The sign is that of ``InputConfig.time_offset``: the pose of scan ``t`` is the odometry at
``stamps[t] + time_offset`` (CSAIL: about -0.1 s). Pure numpy; a few tens of milliseconds on the
whole CSAIL log.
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

TIME_OFFSET_AUTO = "auto"


@dataclass(frozen=True)
class LagOptions:
    """Tunables of ``estimate_time_offset`` (the ``input_opts.lag`` config block).

    ``search_s`` (s): candidate offsets span ``[-search_s, +search_s]`` (issue 11: lags of real
    logs are a few tenths of a second at most). ``step_s`` (s): candidate spacing; the parabola
    refines below it. ``bin_deg``: angle-histogram bin width. ``smooth_deg``: Gaussian smoothing of
    the histogram (std), which makes the correlation peak smooth enough for a sub-bin parabola.
    ``segment_deg``: angular span between the two beams of one direction segment; a longer span
    averages range noise. Measured (benchmarks/lag.py's logs): 2 deg left the ~1 cm noise of a
    1-deg LDS-01 at 3 cm segments and the simulated bags at -0.02..-0.03 s; 6 deg brings every
    simulated bag within 0.015 s of 0, while CSAIL stays at -0.127..-0.130 s for 2..6 deg.
    ``max_segment_m``: segments longer
    than this join two different surfaces and are dropped. ``max_rotation_deg``: the largest
    rotation between two scans searched for (a Turtlebot3 turning at 1.5 rad/s turns 17 deg in
    0.2 s). ``max_gap_s``: scan pairs further apart in time are skipped (a gap in the log).
    ``huber_deg``: where the Huber loss turns from quadratic to linear (about the noise of one
    scan-pair rotation: the histogram estimate differs from a point-to-line ICP's by 0.43 deg
    median on CSAIL); also the smallest change of an odometry increment over the candidates that
    makes a pair informative. ``min_peak``: a scan
    pair whose normalised correlation peak is below it is skipped (too little structure).
    ``min_informative_pairs``: below this many pairs whose odometry increment changes with the
    offset, the log cannot show a lag and 0.0 is used (with a warning). ``window_s`` (s): the log
    is also split into windows of this length, each estimated alone; their spread is reported.

    Significance (is the estimate distinguishable from 0?): the standard error of the minimum is
    a block bootstrap over the informative pairs: the pairs are grouped into blocks of
    ``block_s`` (s; one turn's start or stop gives several neighbouring pairs whose errors are
    not independent, so they are resampled together), ``bootstrap_samples`` resamples of the
    blocks (with replacement, seeded by ``bootstrap_seed``: the same log gives the same record)
    are minimised like the whole log, and the standard error is half the 15.9..84.1 % spread of
    their minima. The estimate is applied only when ``|estimate| > z * standard error`` and at
    least ``min_blocks`` blocks hold informative pairs; otherwise 0.0 is used (INFO). The
    standard error adds ``systematic_s`` in quadrature to the bootstrap's: the estimator's own bias,
    which no resampling of one log shows. Measured (benchmarks/lag.py, seed 0): the no-lag
    simulated bags estimate -0.0196 s (corridor_loop lds01), +0.0074 s (corridor_loop gazebo),
    -0.0088 s (turtlebot3_world lds01), -0.0114 s (turtlebot3_world gazebo) and -0.0121 s (the
    60-s turtlebot3_world gazebo bag of tests/integration), with bootstrap errors of only
    0.002..0.008 s; the same offsets come back when the *true* poses replace the odometry, so they
    are the histogram rotations' bias, not odometry error, and grow significant on a long enough
    log. ``systematic_s`` = 0.0125 s is their RMS. ``z`` = 3: every no-lag bag then stays below
    1.5 standard errors, and CSAIL (-0.127 s, bootstrap 0.004 s, 80 blocks) is 9.6 above; lags
    injected into the simulated bags' odometry (-0.1, +0.07 s) are applied on every bag with
    enough blocks; the price is that a lag below about 0.04 s is not applied. ``block_s`` = 5 s:
    about one turn-in-place of a Turtlebot3 (start, turn, stop). ``min_blocks`` = 4: the
    corridor_loop routes (four corners in 900 s) give 4-5 blocks and a clearly estimated
    injected lag (-0.099 / -0.117 s for -0.1 s); fewer blocks leave a bootstrap without a spread
    (3 blocks have 10 distinct resamples). ``bootstrap_samples`` = 200: a percentile spread to a
    few per cent, in about 10 ms on CSAIL.
    """

    search_s: float = 0.3
    step_s: float = 0.01
    bin_deg: float = 0.5
    smooth_deg: float = 1.0
    segment_deg: float = 6.0
    max_segment_m: float = 0.5
    max_rotation_deg: float = 30.0
    max_gap_s: float = 1.0
    huber_deg: float = 0.5
    min_peak: float = 0.3
    min_informative_pairs: int = 20
    window_s: float = 60.0
    z: float = 3.0  # applied when |estimate| > z * standard error (no-lag bags: below 1.5)
    systematic_s: float = 0.0125  # s, RMS of the no-lag simulated bags' estimates (bias floor)
    block_s: float = 5.0  # s, bootstrap block: about one turn-in-place (start, turn, stop)
    bootstrap_samples: int = 200
    bootstrap_seed: int = 0
    min_blocks: int = 4  # corridor_loop's four corners give 4-5 blocks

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
    """What ``estimate_time_offset`` found.

    ``value_s``: the offset applied (s; sign of ``InputConfig.time_offset``): ``best_s`` when
    ``applied``, else 0.0. ``best_s``: the raw estimate, the refined minimum of the objective
    (None when the log could not be scored). ``standard_error_s``: its standard error,
    ``bootstrap_error_s`` (the block bootstrap's) and ``LagOptions.systematic_s`` added in
    quadrature (both None with fewer than two blocks or no estimate); ``blocks``: blocks of
    informative pairs. ``applied``: the estimate is significant
    (``|best_s| > z * standard_error_s``, at least ``min_blocks`` blocks; ``LagOptions``) and used.
    ``pairs``: scan pairs scored; ``informative_pairs``: those whose odometry increment depends on
    the offset. ``cost_best`` / ``cost_zero``: mean Huber loss (rad) at the estimate and at
    offset 0 (None without an estimate).
    ``at_bound``: the minimum lies on the edge of the search range (the lag may be larger).
    ``window_s_values``: per-window estimates; ``window_median_s`` / ``window_mad_s`` their median
    and median absolute deviation (None with fewer than two windows). ``fallback``: why 0.0 was
    used instead of an estimate (None when the estimate is applied). ``seconds``: time taken.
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


def fixed_time_offset_meta(value_s: float) -> dict[str, Any]:
    """``ScanLog.meta["time_offset"]`` for a configured number: ``{"mode": "fixed", ...}``."""
    return {"mode": "fixed", "value_s": float(value_s)}


def parse_time_offset(value: Any, where: str = "input_opts.time_offset") -> float | str:
    """``"auto"`` or a finite float from a config value (a number or its string); else a one-line
    ``ConfigError`` naming ``where`` and the value."""
    if isinstance(value, str):
        text = value.strip()
        if text.lower() == TIME_OFFSET_AUTO:
            return TIME_OFFSET_AUTO
        try:
            number = float(text)
        except ValueError:
            number = math.nan
    elif isinstance(value, (int, float)) and not isinstance(value, bool):
        number = float(value)
    else:
        number = math.nan
    if not math.isfinite(number):
        raise ConfigError(f"{where} must be 'auto' or a finite number of seconds, got {value!r}")
    return number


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
    res = float(np.median(np.diff(angles))) if B > 1 else 1.0
    k = max(1, int(round(math.radians(options.segment_deg) / abs(res))))
    if k >= B:
        raise ShapeError(f"a scan of {B} beams is too narrow for segments of {k} beams")
    x = ranges * np.cos(angles)[None, :]
    y = ranges * np.sin(angles)[None, :]
    dx, dy = x[:, k:] - x[:, :-k], y[:, k:] - y[:, :-k]
    ok = valid[:, k:] & valid[:, :-k] & (np.hypot(dx, dy) < options.max_segment_m)
    direction = np.arctan2(dy, dx)  # (T, B - k) rad
    pos = (direction % (2 * math.pi)) / (2 * math.pi) * nbins
    lo = np.floor(pos).astype(np.int64)
    frac = pos - lo
    row = np.broadcast_to(np.arange(T)[:, None] * nbins, lo.shape)
    w = ok.astype(np.float64)
    flat = np.zeros(T * nbins)
    np.add.at(flat, (row + lo % nbins)[ok], (w * (1 - frac))[ok])
    np.add.at(flat, (row + (lo + 1) % nbins)[ok], (w * frac)[ok])
    hist = flat.reshape(T, nbins)
    count = ok.sum(axis=1)
    centre = np.arange(B - k) + 0.5 * k  # beam index halfway along each segment
    mean_beam = np.divide(ok @ centre, count, out=np.full(T, np.nan), where=count > 0)
    # circular Gaussian smoothing in the Fourier domain
    freq = np.fft.rfftfreq(nbins, d=options.bin_deg)  # cycles per degree
    kernel = np.exp(-2.0 * (math.pi * options.smooth_deg * freq) ** 2)
    hist = np.fft.irfft(np.fft.rfft(hist, axis=1) * kernel, n=nbins, axis=1)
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
    den = ym - 2 * y0 + yp
    off = np.divide(0.5 * (ym - yp), den, out=np.zeros_like(np.asarray(den, float)), where=den != 0)
    return np.clip(off, -0.5, 0.5)


def _huber(residual: np.ndarray, scale: float) -> np.ndarray:
    """Huber loss: ``r^2 / (2 s)`` for ``|r| < s``, else ``|r| - s / 2`` (same unit as ``r``)."""
    a = np.abs(residual)
    return np.where(a < scale, 0.5 * residual**2 / scale, a - 0.5 * scale)


def _minimise(costs: np.ndarray, candidates: np.ndarray, step: float) -> tuple[float, bool]:
    """Refined argmin of ``costs (C,)`` over ``candidates (C,)``; and whether it is on an edge."""
    i = int(np.argmin(costs))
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
    # the moment a scan's histogram stands for: the mean time of its segments after the stamp
    # (measured on a synthetic spinning head: the mean time of all valid beams left 0.006 s)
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
    index = np.floor((when - when[0]) / options.block_s).astype(np.int64)
    _, block = np.unique(index, return_inverse=True)
    nb = int(block.max()) + 1
    if nb < 2:
        return None, nb
    sums = np.zeros((nb, cost.shape[0]))
    np.add.at(sums, block, cost.T)
    counts = np.bincount(block, minlength=nb).astype(np.float64)
    rng = np.random.default_rng(options.bootstrap_seed)
    draw = rng.multinomial(nb, np.full(nb, 1.0 / nb), size=options.bootstrap_samples)  # (S, nb)
    totals = (draw @ sums) / (draw @ counts)[:, None]  # (S, C) mean loss of each resample
    i = np.clip(np.argmin(totals, axis=1), 1, len(candidates) - 2)
    rows = np.arange(len(i))
    off = _parabola_vertex(totals[rows, i - 1], totals[rows, i], totals[rows, i + 1])
    inner = np.argmin(totals, axis=1) == i  # a minimum on the edge is taken as it is
    minima = candidates[np.argmin(totals, axis=1)] + np.where(inner, off * options.step_s, 0.0)
    lo, hi = np.percentile(minima, [15.87, 84.13])
    return float(0.5 * (hi - lo)), nb


def resolve_time_offset(
    time_offset: float | str,
    stamps: np.ndarray,
    ranges: np.ndarray,
    valid: np.ndarray,
    angles: np.ndarray,
    odom_stamps: np.ndarray,
    odom_yaw: np.ndarray,
    beam_times: np.ndarray | None = None,
    options: LagOptions | None = None,
    source: str = "<memory>",
) -> tuple[float, dict[str, Any]]:
    """The offset (s) a reader applies and its ``ScanLog.meta["time_offset"]`` record.

    ``time_offset``: a number (used as is, ``mode: fixed``) or ``"auto"`` (estimated by
    ``estimate_time_offset`` from the other arguments, whose shapes it documents, and logged at
    INFO with ``source``). Raises ``ConfigError`` for any other value.
    """
    value = parse_time_offset(time_offset)
    if value != TIME_OFFSET_AUTO:
        return float(value), fixed_time_offset_meta(float(value))
    est = estimate_time_offset(
        stamps, ranges, valid, angles, odom_stamps, odom_yaw, beam_times, options
    )
    log.info(
        "%s: time_offset=auto: %+.4f s applied (scan t takes the odometry at its stamp %+.4f s; "
        "estimate %s, standard error %s, %d informative scan pairs in %d blocks, window median "
        "%s, MAD %s; %.2f s)%s",
        source,
        est.value_s,
        est.value_s,
        "n/a" if est.best_s is None else f"{est.best_s:+.4f} s",
        "n/a" if est.standard_error_s is None else f"{est.standard_error_s:.4f} s",
        est.informative_pairs,
        est.blocks,
        "n/a" if est.window_median_s is None else f"{est.window_median_s:+.4f} s",
        "n/a" if est.window_mad_s is None else f"{est.window_mad_s:.4f} s",
        est.seconds,
        f"; fallback: {est.fallback}" if est.fallback else "",
    )
    return est.value_s, est.to_meta()
