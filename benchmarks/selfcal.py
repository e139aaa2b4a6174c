"""Self-calibration as a user runs it: one drive per bias size, ``slam-ann-selfcal`` with its
defaults, the learned bias against the true one and the wall model's.

    python benchmarks/selfcal.py --gains 1 4 --root runs/selfcal_bench [--extra "scale=map"]

Per gain: the drive (``slam-ann-simulate world=corridor_loop``, lds01 unit 0, seed 0), the
unit's wall protocol (``slam-ann-calibrate``, seed 0), then ``slam-ann-selfcal`` on the drive
with ``wall=`` and ``sensor=`` for the comparisons, measured as a whole process (``os.wait4``).
Steps whose output exists are reused (``--force`` redoes them). Prints JSON per gain: the
iterations run and why they stopped, each iteration's length reference and path error, the last
model's RMSE against the true bias (over 0.2-3.3 m and over the pairs' span), its wall-data MSE
over the wall model's, and the selfcal process's CPU, wall time and peak RSS;
``--publish`` writes ``benchmarks/results/selfcal.json``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from _process import measure_process  # noqa: E402


def step(cmd: list[str], done: Path, log: Path, force: bool) -> dict | None:
    """Run ``cmd`` unless ``done`` exists; returns its process figures (None when reused)."""
    if done.exists() and not force:
        return None
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, "w") as fh:
        code, usage = measure_process(cmd, fh, fh)
    if code != 0:
        raise SystemExit(f"error: {' '.join(cmd[:2])} failed ({log}): {log.read_text()[-800:]}")
    return usage


def summary(report: dict, usage: dict | None) -> dict:
    """The figures of one ``report.json``."""
    its = report["iterations"]
    last = f"iteration_{report['stopped']['after']}"
    curve = report["curves"].get(last, {})
    mse = ((report.get("wall") or {}).get("mse") or {}).get("span") or {}
    return {
        "stopped": report["stopped"],
        "iterations": [
            {
                "iteration": it["iteration"],
                "scale_reference": it["scale"]["reference"],
                "scale_z": it["scale"].get("z"),
                "path_over_odometry": it["scale"]["ratio"],
                "path_ate_m": ((it["slam"].get("trajectory") or {}).get("ate_rmse_m")),
                "mean_match_score": it["mean_match_score"],
                "correction_moved_rms_m": it["convergence"]["curve_change_rms_m"],
                "rmse_vs_true_m": report["curves"]
                .get(f"iteration_{it['iteration']}", {})
                .get("rmse_m"),
            }
            for it in its
        ],
        "rmse_vs_true_m": curve.get("rmse_m"),
        "rmse_in_pairs_span_m": (curve.get("supported") or {}).get("rmse_m"),
        "wall_data_mse_over_wall_model": mse.get("ratio_selfcal_to_wall"),
        "process": usage,
    }


def main() -> None:
    """Run every gain and print the JSON."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gains", type=float, nargs="+", default=[1.0, 4.0])
    ap.add_argument("--root", type=Path, default=None, help="work folder (default: a temp one)")
    ap.add_argument("--extra", default="", help="'key=value ...' for slam-ann-selfcal")
    ap.add_argument("--force", action="store_true")
    ap.add_argument("--publish", action="store_true")
    args = ap.parse_args()
    for tool in ("slam-ann-simulate", "slam-ann-calibrate", "slam-ann-selfcal"):
        if shutil.which(tool) is None and not Path(sys.executable).with_name(tool).is_file():
            raise SystemExit(f"error: {tool} not found: install slam-ann (pip install -e .)")
    root = (args.root or Path(tempfile.mkdtemp(prefix="slam-ann-selfcal-"))).resolve()
    out: dict = {"benchmark": "selfcal", "world": "corridor_loop", "extra": args.extra}
    for gain in args.gains:
        g = root / f"gain_{gain:g}"
        sens = ["sensor=lds01", "sensor.unit=0", f"sensor.noise.bias_gain={gain}"]
        drive, wall, sc = g / "drive", g / "wall", g / "selfcal"
        step(
            ["slam-ann-simulate", "world=corridor_loop", *sens, "seed=0", f"out={drive}"],
            drive / "bag",
            g / "simulate.log",
            args.force,
        )
        step(
            ["slam-ann-calibrate", *sens, "seed=0", f"out={wall}"],
            wall / "calibration.csv",
            g / "calibrate.log",
            args.force,
        )
        usage = step(
            [
                "slam-ann-selfcal",
                f"input={drive / 'bag'}",
                f"out={sc}",
                f"wall={wall / 'calibration.csv'}",
                *sens,
                "progress=false",
                *args.extra.split(),
            ],
            sc / "report.json",
            g / "selfcal.log",
            args.force,
        )
        report = json.loads((sc / "report.json").read_text())
        out[f"gain_{gain:g}"] = summary(report, usage)
        print(f"selfcal: gain {gain:g} done", file=sys.stderr)
    text = json.dumps(out, indent=1)
    if args.publish:
        (HERE / "results" / "selfcal.json").write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
