"""What a self-calibration learned: its bias curve against the true one and the wall model's.

``curve_report`` compares each model's learned bias with the simulated sensor's true bias, part
by part (offset, slope, wave: ``slam_ann.selfcal.components``); ``wall_mse`` scores the raw
readings and each model on a wall-calibration table; ``observability`` sums up which parts the
last iteration recovered.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from slam_ann_training.selfcal_config import SelfcalConfig, band_cleaning

#: report.json's words for what a map can and cannot show of a range bias.
OBSERVABILITY_NOTE = (
    "a constant offset moves every wall of the map by the same amount, so SLAM cannot "
    "see it; a range scale factor scales the map and only odometry contradicts it; the "
    "wave bends walls seen from different distances, which the map exposes; outside "
    "the distances the run saw walls at, nothing is observable"
)


def wall_mse(
    cfg: SelfcalConfig,
    data: str,
    models: dict[str, str],
    laser,
    spans: dict[str, tuple[float, float]],
    last_iteration: int | None = None,
) -> dict:
    """MSE (m^2) of the raw readings and of each model in ``models`` (name -> path) on the wall
    table ``data``, screened as training screens (dropouts, band, per-distance 5-MAD), over the
    rows whose true distance lies in each of ``spans`` (name -> (lo, hi) m). Per span: ``rows``,
    ``raw_mse``, ``<model>_mse`` and ``ratio_selfcal_to_wall`` (iteration ``last_iteration``'s,
    default ``cfg.iterations``, over the wall model's, when both are in ``models``)."""
    from slam_ann.io.calibration import read_calibration_table
    from slam_ann.selfcal.curves import corrected_readings
    from slam_ann_training.data import clean_mask

    table = read_calibration_table(data)
    cleaning = band_cleaning(cfg, laser).data.cleaning
    keep, _ = clean_mask(table, cleaning, (cleaning.range_min, cleaning.range_max))
    r, d = table.reading[keep], table.true_distance[keep]
    corrected = {name: corrected_readings(path, r) for name, path in models.items()}
    last = f"iteration_{last_iteration or cfg.iterations}"
    out: dict[str, Any] = {"table": data}
    for span_name, (lo, hi) in spans.items():
        s = (d >= lo - 1e-9) & (d <= hi + 1e-9)
        entry: dict[str, Any] = {"span_m": [lo, hi], "rows": int(s.sum())}
        if not s.any():
            out[span_name] = entry
            continue
        entry["raw_mse"] = float(np.mean((r[s] - d[s]) ** 2))
        for name, c in corrected.items():
            entry[f"{name}_mse"] = float(np.mean((c[s] - d[s]) ** 2))
        if "wall" in corrected and last in corrected:
            entry["ratio_selfcal_to_wall"] = entry[f"{last}_mse"] / entry["wall_mse"]
            entry["within_1_3x"] = bool(entry["ratio_selfcal_to_wall"] <= 1.3)
        out[span_name] = entry
    return out


def curve_report(cfg: SelfcalConfig, models: dict[str, str], supported: tuple[float, float]):
    """Per model (name -> path) the learned bias against the true one over the curve's
    distances, part by part (``slam_ann.selfcal.components.compare_curves``), also restricted to
    the ``supported`` span of expected ranges the pairs covered; without ``sensor`` the learned
    curve's own parts. Returns ``(report, true_curve or None)``."""
    from slam_ann.selfcal.components import compare_curves, decompose
    from slam_ann.selfcal.curves import learned_bias, true_curve

    c = cfg.curve
    d = np.arange(c.d_min, c.d_max + c.step / 2, c.step)
    report: dict[str, Any] = {"span_m": [c.d_min, c.d_max], "supported_span_m": list(supported)}
    if cfg.sensor is None:
        report["true_bias"] = None
        for name, path in models.items():
            report[name] = {"learned": decompose(d, learned_bias(path, d), c.pivot)[0].to_dict()}
        return report, None
    from slam_ann.sensor.lds01 import RangeErrorModel

    em = RangeErrorModel(cfg.sensor)
    tc = true_curve(em, d)
    inside = (d >= supported[0]) & (d <= supported[1])
    for name, path in models.items():
        lb = learned_bias(path, tc.reading)
        entry = compare_curves(d, lb, tc.bias, c.pivot, c.tolerance)
        entry["within_target"] = bool(entry["rmse_m"] <= c.target_rmse)
        if inside.sum() >= 3:
            entry["supported"] = compare_curves(
                d[inside], lb[inside], tc.bias[inside], c.pivot, c.tolerance
            )
        report[name] = entry
    report["true_bias"] = {
        "profile": cfg.sensor.name,
        "unit": cfg.sensor.unit,
        "bias_gain": em.bias_gain,
    }
    return report, tc


def observability(curves: dict, last: str) -> dict | None:
    """What the last iteration recovered of the true bias, in words and numbers."""
    entry = curves.get(last)
    if not entry or "components" not in entry:
        return None
    # Judged where the run observed walls (the corrector's band); outside it nothing is learned.
    judged = entry.get("supported") or entry
    parts = judged["components"]
    return {
        "judged_over_m": curves["supported_span_m"] if "supported" in entry else curves["span_m"],
        "recovered": [k for k, v in parts.items() if v["recovered"]],
        "not_recovered": [k for k, v in parts.items() if not v["recovered"]],
        "rmse_m": judged["rmse_m"],
        "rmse_up_to_offset_m": judged["rmse_up_to_offset_m"],
        "rmse_up_to_line_m": judged["rmse_up_to_line_m"],
        "full_span_rmse_m": entry["rmse_m"],
        "note": OBSERVABILITY_NOTE,
    }
