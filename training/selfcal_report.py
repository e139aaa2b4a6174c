"""``slam-ann-selfcal``'s outputs for people: the correction figure and the closing summary."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def write_figure(cfg, iterations, models, wall_model, tc, out: Path) -> Path:
    """``out/selfcal.png``: the learned correction vs reading per iteration (``models``: their
    paths), the wall-calibrated curve of ``wall_model`` and the true curve ``tc`` when given, and
    the last iteration's pair readings as a histogram below."""
    from slam_ann.selfcal.curves import corrected_readings
    from slam_ann.selfcal.figure import Curve, plot_corrections

    c = cfg.curve
    lo = max(0.05, c.d_min - 0.1)
    r = np.arange(lo, c.d_max + 0.15, c.step)
    learned = [
        Curve(f"self-calibrated, iteration {it['iteration']}", r, corrected_readings(p, r) - r)
        for it, p in zip(iterations, models, strict=True)
    ]
    wall = None
    if wall_model is not None:
        wall = Curve("wall-calibrated", r, corrected_readings(wall_model, r) - r)
    true = None
    if tc is not None:
        g = cfg.sensor.noise.bias_gain
        true = Curve(f"true (unit {cfg.sensor.unit}, bias_gain {g:g})", tc.reading, -tc.bias)
    readings = iterations[-1]["pair_readings"]
    edges = np.arange(lo, c.d_max + 0.2, 0.05)
    counts, _ = np.histogram(readings, edges)
    return plot_corrections(
        learned, out / "selfcal.png", wall, true, (c.d_min, c.d_max), (edges, counts)
    )


def summary_lines(report: dict) -> list[str]:
    """What the app prints at the end: pairs and error per iteration, the wall comparison."""
    lines = []
    curves = report["curves"]
    for it in report["iterations"]:
        name = f"iteration_{it['iteration']}"
        p = it["pairs"]
        line = f"{name}: {p['kept']} of {p['beams']} beams kept"
        entry = curves.get(name) or {}
        if "rmse_m" in entry:
            line += (
                f"; RMSE vs true bias {1000 * entry['rmse_m']:.1f} mm over "
                f"{curves['span_m'][0]:g}-{curves['span_m'][1]:g} m "
                f"({1000 * entry['rmse_up_to_offset_m']:.1f} mm up to an offset)"
            )
        lines.append(line)
    for it in report["iterations"]:
        entry = (curves.get(f"iteration_{it['iteration']}") or {}).get("supported")
        if entry:
            lo, hi = curves["supported_span_m"]
            lines.append(
                f"iteration_{it['iteration']} within the pairs' span {lo:.2f}-{hi:.2f} m: RMSE "
                f"{1000 * entry['rmse_m']:.1f} mm ({1000 * entry['rmse_up_to_offset_m']:.1f} mm "
                "up to an offset)"
            )
    obs = report.get("observability")
    if obs:
        lines.append(
            f"recovered: {', '.join(obs['recovered']) or 'none'}; not recovered: "
            f"{', '.join(obs['not_recovered']) or 'none'}"
        )
    wall = report.get("wall") or {}
    last = f"iteration_{len(report['iterations'])}_mse"
    for span_name, m in (wall.get("mse") or {}).items():
        if not isinstance(m, dict) or "ratio_selfcal_to_wall" not in m:
            continue
        lo, hi = m["span_m"]
        lines.append(
            f"wall data MSE over {lo:.2f}-{hi:.2f} m ({span_name}): raw {m['raw_mse']:.3e}, "
            f"wall-trained {m['wall_mse']:.3e}, self-calibrated {m[last]:.3e} m^2 "
            f"(ratio {m['ratio_selfcal_to_wall']:.2f})"
        )
    lines.append(
        f"wrote {report['outputs']['calibration']}, {report['outputs']['model']}, "
        f"{report['outputs']['figure']}, report.json in {report['wall_time_s']:.1f} s"
    )
    return lines
