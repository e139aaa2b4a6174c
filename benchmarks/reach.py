"""Where a range corrector starts to matter: raw vs wall-calibrated vs self-calibrated, against
the size of the sensor's bias; prints JSON, writes a table and a plot.

    python benchmarks/reach.py --root runs/reach           # the study (~20 min on 2 cores)
    python benchmarks/reach.py --root runs/reach_small --gains 0 4 --trials 3 --worlds corridor_loop

For every ``bias_gain`` g (``sensor.noise.bias_gain`` of the lds01 unit ``--unit``; gains above
the datasheet envelope are clipped by the sensor model itself):

1. **wall**: the paper's wall protocol on that unit (``slam-ann-calibrate``), one LM corrector of
   the default width (``slam-ann-train``), exported (``slam-ann-export``);
2. **self**: a separate drive of the same unit (``corridor_loop``'s whole route, its own noise
   seed ``--selfcal-seed``) calibrated without a wall (``slam-ann-selfcal`` with its defaults:
   iterations until converged, the length reference chosen by evidence);
3. per world (``corridor_loop``, ``turtlebot3_house``): the evaluation drive (seed 0, the world's
   whole default route) and ``slam-ann-evaluate`` with ``correctors=[wall:..,self:..]``: three
   conditions (``without_corrector``, ``with_wall``, ``with_self``) of ``--trials`` paired trials
   each (``slam=lds01``, 30 particles, ground truth ``observed_processed``).

Every step is a console command, as a user runs it; a step whose output exists is skipped on a
re-run (``--force`` redoes all). Output: ``<root>/reach.json`` (every figure, per step wall
times, the total), ``<root>/reach.md`` (the table) and ``<root>/reach.png`` (loop-closure rate and
occupied MapScore vs bias_gain, one line per condition and world); ``--publish`` copies them to
``benchmarks/results/reach.json`` and ``benchmarks/figures/reach.png``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
CONDITIONS = ("without_corrector", "with_wall", "with_self")
LABELS = {
    "without_corrector": "raw",
    "with_wall": "wall-calibrated",
    "with_self": "self-calibrated",
}


def run(cmd: list[str], log: Path, what: str) -> float:
    """Run a console command with its output in ``log``; returns its wall time (s). A failure
    raises with the log's tail."""
    log.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with open(log, "w") as fh:
        proc = subprocess.run(cmd, stdout=fh, stderr=subprocess.STDOUT, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        tail = log.read_text()[-1500:]
        raise RuntimeError(f"{what} failed with exit status {proc.returncode} ({log}):\n{tail}")
    print(f"[reach] {what}: {wall:.1f} s", file=sys.stderr, flush=True)
    return wall


class Steps:
    """Resumable steps: a step runs when its ``done`` path is missing (or with ``force``)."""

    def __init__(self, force: bool):
        self.force = force
        self.times: dict[str, float] = {}

    def __call__(self, name: str, done: Path, cmd: list[str], log: Path) -> Path:
        if self.force or not done.exists():
            self.times[name] = run(cmd, log, name)
        else:
            self.times[name] = 0.0
        return done


def sensor_args(gain: float, unit: int) -> list[str]:
    """The lds01 unit at bias size ``gain``."""
    return ["sensor=lds01", f"sensor.unit={unit}", f"sensor.noise.bias_gain={gain}"]


def gain_dir(root: Path, gain: float) -> Path:
    return root / f"gain_{gain:g}"


def wall_corrector(steps: Steps, g: Path, sens: list[str], tag: str) -> Path:
    """The paper's wall protocol for the unit ``sens``, one LM corrector of the default width,
    exported: ``<g>/wall/model.onnx``."""
    wall = g / "wall"
    steps(
        f"{tag}/wall-calibrate",
        wall / "calibration.csv",
        ["slam-ann-calibrate", *sens, "seed=0", f"out={wall}"],
        wall / "calibrate.log",
    )
    steps(
        f"{tag}/wall-train",
        wall / "train" / "metrics.json",
        [
            "slam-ann-train",
            f"data.path={wall / 'calibration.csv'}",
            f"out={wall / 'train'}",
            "trainer.progress=false",
        ],
        wall / "train.log",
    )
    steps(
        f"{tag}/wall-export",
        wall / "model.onnx",
        ["slam-ann-export", f"checkpoint={wall / 'train'}", f"out={wall / 'model.onnx'}"],
        wall / "export.log",
    )
    return wall / "model.onnx"


def self_corrector(
    steps: Steps,
    g: Path,
    sens: list[str],
    tag: str,
    world: list[str],
    seed: int,
    duration: float | None = None,
    options: list[str] = (),
) -> Path:
    """A drive of ``world`` (``slam-ann-simulate`` overrides) by the unit ``sens`` with noise
    seed ``seed``, self-calibrated by ``slam-ann-selfcal`` (its defaults, then ``options``):
    ``<g>/selfcal/model.onnx``."""
    drive = g / "selfcal_drive"
    steps(
        f"{tag}/selfcal-drive",
        drive / "bag",
        [
            "slam-ann-simulate",
            *world,
            *sens,
            f"seed={seed}",
            *([f"duration_s={duration}"] if duration else []),
            f"out={drive}",
            "progress=false",
        ],
        drive / "simulate.log",
    )
    selfcal = g / "selfcal"
    steps(
        f"{tag}/selfcal",
        selfcal / "model.onnx",
        [
            "slam-ann-selfcal",
            f"input={drive / 'bag'}",
            f"out={selfcal}",
            "progress=false",
            *options,
        ],
        g / "selfcal.log",
    )
    return selfcal / "model.onnx"


def correctors(steps: Steps, root: Path, gain: float, args) -> dict[str, Path]:
    """The wall-trained and the self-calibrated model of the unit at ``gain``."""
    g = gain_dir(root, gain)
    sens = sensor_args(gain, args.unit)
    tag = f"g{gain:g}"
    iterations = [f"iterations={args.selfcal_iterations}"] if args.selfcal_iterations else []
    iterations += args.selfcal_extra.split()
    return {
        "wall": wall_corrector(steps, g, sens, tag),
        "self": self_corrector(
            steps,
            g,
            sens,
            tag,
            ["world=corridor_loop"],
            args.selfcal_seed,
            args.selfcal_duration,
            iterations,
        ),
    }


def evaluate_drive(
    steps: Steps,
    g: Path,
    tag: str,
    world: list[str],
    gt: str,
    sens: list[str],
    models: dict,
    trials: int,
) -> dict:
    """The evaluation drive of ``world`` (``slam-ann-simulate`` overrides, noise seed 0) and the
    three conditions on it against truth ``gt``, under ``<g>``; returns report.json."""
    steps(
        f"{tag}/drive",
        g / "sim" / "bag",
        ["slam-ann-simulate", *world, *sens, "seed=0", f"out={g / 'sim'}", "progress=false"],
        g / "simulate.log",
    )
    steps(
        f"{tag}/evaluate",
        g / "eval" / "report.json",
        [
            "slam-ann-evaluate",
            f"input={g / 'sim' / 'bag'}",
            f"gt={gt}",
            "slam=lds01",
            f"correctors=[wall:{models['wall']},self:{models['self']}]",
            f"trials={trials}",
            f"out={g / 'eval'}",
            "progress=false",
            "previews=false",
            "tensorboard=false",
        ],
        g / "evaluate.log",
    )
    return json.loads((g / "eval" / "report.json").read_text())


def evaluate(steps: Steps, root: Path, gain: float, world: str, models: dict, args) -> dict:
    """The three conditions on built-in ``world``'s evaluation drive; returns report.json."""
    return evaluate_drive(
        steps,
        gain_dir(root, gain) / world,
        f"g{gain:g}/{world}",
        [f"world={world}"],
        world,
        sensor_args(gain, args.unit),
        models,
        args.trials,
    )


def row(report: dict, condition: str) -> dict:
    """One condition's figures from a report.json."""
    c = report["conditions"][condition]
    ms, lc = c["mapscore"], c["loop_closures"]
    return {
        "overall": ms["overall"]["mean"],
        "free": ms["free"]["mean"],
        "occupied": ms["occupied"]["mean"],
        "occupied_std": ms["occupied"]["std"],
        "loops_closed": lc["closed"],
        "loops_total": lc["total"],
        "ate_mean": c["ate_rmse"]["mean"],
        "ate_std": c["ate_rmse"]["std"],
        "coverage_overall": c["coverage"]["overall"]["mean"],
        "trials": c["n_trials"],
    }


def fmt(x, spec: str) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def table(results: list[dict]) -> str:
    """The docs/benchmarks.md table: one row per (world, gain, condition)."""
    lines = [
        "| world | bias_gain | condition | MapScore overall | free | occupied | loops closed | "
        "ATE mean (m) | coverage |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        for cond in CONDITIONS:
            v = r["conditions"][cond]
            lines.append(
                f"| {r['world']} | {r['gain']:g} | {LABELS[cond]} | {fmt(v['overall'], '.4f')} | "
                f"{fmt(v['free'], '.4f')} | {fmt(v['occupied'], '.4f')} | "
                f"{v['loops_closed']}/{v['loops_total']} | {fmt(v['ate_mean'], '.3f')} | "
                f"{fmt(v['coverage_overall'], '.3f')} |"
            )
    return "\n".join(lines) + "\n"


def plot(results: list[dict], path: Path) -> None:
    """Loop-closure rate and occupied MapScore vs bias_gain, per condition (colour) and world
    (line style)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 4))
    FigureCanvasAgg(fig)
    ax_loop, ax_occ = fig.subplots(1, 2)
    styles = {"corridor_loop": "-", "turtlebot3_house": "--"}
    colours = {"without_corrector": "tab:gray", "with_wall": "tab:blue", "with_self": "tab:orange"}
    worlds = sorted({r["world"] for r in results})
    for world in worlds:
        rs = sorted((r for r in results if r["world"] == world), key=lambda r: r["gain"])
        gains = [r["gain"] for r in rs]
        for cond in CONDITIONS:
            vals = [r["conditions"][cond] for r in rs]
            rate = [
                v["loops_closed"] / v["loops_total"] if v["loops_total"] else math.nan for v in vals
            ]
            occ = [v["occupied"] for v in vals]
            kw = dict(color=colours[cond], ls=styles.get(world, ":"), marker="o")
            ax_loop.plot(gains, rate, label=f"{LABELS[cond]}, {world}", **kw)
            ax_occ.plot(gains, occ, **kw)
    ax_loop.set(xlabel="bias_gain", ylabel="loop-closure rate", ylim=(-0.05, 1.05))
    ax_occ.set(xlabel="bias_gain", ylabel="occupied-cell MapScore")
    for ax in (ax_loop, ax_occ):
        ax.grid(alpha=0.3)
    ax_loop.legend(fontsize=7, loc="lower left")
    fig.suptitle("lds01 unit: corrector benefit vs bias size (10 paired trials per point)")
    fig.tight_layout()
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=110)
    os.replace(tmp, path)


def main() -> None:
    """Run the study; print its JSON."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--root", type=Path, default=Path("runs/reach"))
    ap.add_argument("--gains", type=float, nargs="+", default=[0, 1, 2, 4, 8])
    ap.add_argument("--worlds", nargs="+", default=["corridor_loop", "turtlebot3_house"])
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--unit", type=int, default=0)
    ap.add_argument("--selfcal-seed", type=int, default=100)
    ap.add_argument(
        "--selfcal-duration", type=float, default=None, help="s; default: the whole route"
    )
    ap.add_argument(
        "--selfcal-iterations", type=int, default=None, help="the cap; default: the app's"
    )
    ap.add_argument("--selfcal-extra", default="", help="'key=value ...' for slam-ann-selfcal")
    ap.add_argument("--force", action="store_true")
    ap.add_argument("--publish", action="store_true", help="copy results into benchmarks/")
    args = ap.parse_args()
    for tool in ("slam-ann-evaluate", "slam-ann-selfcal", "slam-ann-simulate"):
        if shutil.which(tool) is None:
            sys.exit(f"error: {tool} is not on PATH (pip install -e . first)")
    root = args.root
    root.mkdir(parents=True, exist_ok=True)
    steps = Steps(args.force)
    t0 = time.perf_counter()
    results = []
    for gain in args.gains:
        models = correctors(steps, root, gain, args)
        for world in args.worlds:
            report = evaluate(steps, root, gain, world, models, args)
            results.append(
                {
                    "world": world,
                    "gain": gain,
                    "ground_truth": report.get("ground_truth", {}).get("mode"),
                    "conditions": {c: row(report, c) for c in CONDITIONS},
                }
            )
    total = time.perf_counter() - t0
    out = {
        "benchmark": "reach",
        "sensor": "lds01",
        "unit": args.unit,
        "trials": args.trials,
        "selfcal": {
            "world": "corridor_loop",
            "seed": args.selfcal_seed,
            "duration_s": args.selfcal_duration,
            "iterations": args.selfcal_iterations,
        },
        "results": results,
        "step_wall_s": steps.times,
        "total_wall_s": total,
        "cpu_count": os.cpu_count(),
    }
    (root / "reach.json").write_text(json.dumps(out, indent=2) + "\n")
    (root / "reach.md").write_text(table(results))
    plot(results, root / "reach.png")
    if args.publish:
        shutil.copy(root / "reach.json", HERE / "results" / "reach.json")
        (HERE / "figures").mkdir(exist_ok=True)
        shutil.copy(root / "reach.png", HERE / "figures" / "reach.png")
    print(json.dumps(out, indent=2))
    print(f"[reach] total {total:.0f} s ({total / 60:.1f} min)", file=sys.stderr)


if __name__ == "__main__":
    main()
