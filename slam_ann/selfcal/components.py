"""A bias curve as offset + slope * (d - pivot) + a residual wave, and which parts were recovered.

The sensor model draws each unit's bias as exactly these three parts (``slam_ann.sensor.lds01``:
``offset + scale (d - pivot) + amp sin(...)``, squashed into the datasheet envelope), and they are
observable to different degrees without a wall: a constant offset moves every wall by the same
amount, so the map absorbs it; a pure scale factor scales the map, which only odometry contradicts;
the wave bends walls seen from different distances, which the map's consistency exposes. Fitting
both the learned and the true curve the same way (least squares on the same distances) says how
much of each part was recovered. Each part's error is stated as its RMS over the distances (m),
so the three add in quadrature to (almost exactly) the curve's RMSE.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from slam_ann.errors import ShapeError


@dataclass(frozen=True)
class Components:
    """One curve's parts over its distances: ``offset`` (m, the linear fit at ``pivot``),
    ``slope`` (m/m), ``wave_rms`` (m, RMS of what the line leaves), ``rms`` (m, of the curve)."""

    pivot: float
    offset: float
    slope: float
    wave_rms: float
    rms: float

    def to_dict(self) -> dict[str, float]:
        """Plain floats."""
        return asdict(self)


def decompose(d: np.ndarray, curve: np.ndarray, pivot: float) -> tuple[Components, np.ndarray]:
    """Least-squares ``curve (G,) ≈ offset + slope (d - pivot)`` over ``d (G,)`` (m); returns
    the ``Components`` and the wave ``(G,)`` (the residual)."""
    d = np.asarray(d, dtype=np.float64)
    c = np.asarray(curve, dtype=np.float64)
    if d.ndim != 1 or c.shape != d.shape or d.size < 3:
        raise ShapeError(f"need d (G,) and curve (G,) with G >= 3, got {d.shape}, {c.shape}")
    A = np.stack([np.ones_like(d), d - pivot], axis=1)
    (offset, slope), *_ = np.linalg.lstsq(A, c, rcond=None)
    wave = c - A @ np.array([offset, slope])
    rms = float(np.sqrt(np.mean(c * c)))
    return Components(float(pivot), float(offset), float(slope), _rms(wave), rms), wave


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def compare_curves(
    d: np.ndarray, learned: np.ndarray, true: np.ndarray, pivot: float, tolerance: float
) -> dict:
    """How well ``learned (G,)`` matches ``true (G,)`` over ``d (G,)`` (m), part by part.

    ``rmse``: of the difference; ``rmse_up_to_offset``: after removing its mean (what is left if
    the offset is unobservable); ``rmse_up_to_line``: after removing its best line (offset and
    slope both unobservable). Per part (``offset``, ``slope``, ``wave``): the true and learned
    values, the error's RMS contribution over ``d`` (m; the slope's is ``|Δslope| rms(d -
    pivot)``, the wave's the RMS of the wave difference) and ``recovered`` = that contribution
    <= ``tolerance`` (m) and below half the true part's own RMS (a part too small to matter
    counts as recovered when its error is within ``tolerance``).
    """
    d = np.asarray(d, dtype=np.float64)
    lc, lw = decompose(d, learned, pivot)
    tc, tw = decompose(d, true, pivot)
    diff = np.asarray(learned, dtype=np.float64) - np.asarray(true, dtype=np.float64)
    lever = _rms(d - pivot)
    parts = {
        "offset": (tc.offset, lc.offset, abs(lc.offset - tc.offset), abs(tc.offset)),
        "slope": (tc.slope, lc.slope, abs(lc.slope - tc.slope) * lever, abs(tc.slope) * lever),
        "wave": (tc.wave_rms, lc.wave_rms, _rms(lw - tw), tc.wave_rms),
    }
    out_parts = {}
    for name, (t, val, err, size) in parts.items():
        small = size <= tolerance
        out_parts[name] = {
            "true": t,
            "learned": val,
            "error_rms_m": err,
            "true_rms_m": size,
            "recovered": bool(err <= tolerance and (small or err <= 0.5 * size)),
        }
    return {
        "rmse_m": _rms(diff),
        "rmse_up_to_offset_m": float(np.std(diff)),
        "rmse_up_to_line_m": float(decompose(d, diff, pivot)[0].wave_rms),
        "max_abs_error_m": float(np.max(np.abs(diff))),
        "tolerance_m": float(tolerance),
        "pivot_m": float(pivot),
        "true": tc.to_dict(),
        "learned": lc.to_dict(),
        "components": out_parts,
    }
