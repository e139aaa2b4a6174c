"""The paper's two findings, end to end through ``slam-ann-pipeline``; prints JSON.

    python benchmarks/findings.py --root runs/findings              # both, full size (10 + 10)
    python benchmarks/findings.py --root runs/findings_small --reduced   # a quick, smaller look
    python benchmarks/findings.py --root runs/f trials=5            # any pipeline override

1. ``experiment=finding_gazebo_world``: the Gazebo laser in turtlebot3_world. Claimed: with and
   without the corrector score the same within noise, both at least 0.99 overall MapScore.
   Checked: ``|Δ mean overall| <= 2 standard errors`` (Welch, over the trials of each condition)
   and both means ``>= 0.99``.
2. ``experiment=finding_lds01_corridor``: the lds01 unit on corridor_loop. Claimed: the
   corrector raises the occupied-cell MapScore and the loop-closure count. Checked: mean
   occupied MapScore with > without, and loops closed with > without.

Whatever comes out is printed (``reproduced`` true or false per claim, with the numbers); nothing
is tuned to it. Each pipeline resumes in ``<root>/<experiment>`` when run again.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

# Finding 1's floor on the mean overall MapScore (the paper's Table 1: >= 0.99 in simulation).
MIN_OVERALL = 0.99
# "Within noise": the difference of means within this many standard errors (~95 %).
NOISE_SE = 2.0
EXPERIMENTS = ("finding_gazebo_world", "finding_lds01_corridor")
REDUCED = ["trials=3", "widths=[5,10,20]"]


def _cond(report, name: str) -> dict:
    c = report.conditions[name]
    ms = c.mapscore_stats()
    return {
        "trials": len(c.trials),
        "mapscore": ms,
        "loop_closures": c.loop_closures(),
        "ate_rmse": c.ate_stats(),
        "occupied_f1": c.f1_stats(),
        "per_trial_overall": [t.mapscore.overall for t in c.trials],
        "per_trial_occupied": [t.mapscore.occupied for t in c.trials],
    }


def _difference(a: dict, b: dict) -> dict:
    """``b - a`` of two ``{"mean", "std", "n"}`` stats, its Welch standard error and z."""
    if a["mean"] is None or b["mean"] is None:
        return {"diff": None, "se": None, "z": None}
    var = sum((s["std"] or 0.0) ** 2 / s["n"] for s in (a, b))
    se = math.sqrt(var)
    diff = b["mean"] - a["mean"]
    return {"diff": diff, "se": se, "z": diff / se if se > 0 else None}


def check_gazebo(without: dict, with_: dict) -> dict:
    """Finding 1: same within noise and both >= MIN_OVERALL (overall MapScore)."""
    d = _difference(without["mapscore"]["overall"], with_["mapscore"]["overall"])
    same = d["diff"] is not None and abs(d["diff"]) <= NOISE_SE * (d["se"] or 0.0)
    means = [c["mapscore"]["overall"]["mean"] for c in (without, with_)]
    high = all(m is not None and m >= MIN_OVERALL for m in means)
    return {
        "claim": f"with == without within {NOISE_SE} SE, both >= {MIN_OVERALL} overall",
        "overall_difference": d,
        "same_within_noise": bool(same),
        f"both_at_least_{MIN_OVERALL}": bool(high),
        "reproduced": bool(same and high),
    }


def check_lds01(without: dict, with_: dict) -> dict:
    """Finding 2: the corrector raises the occupied MapScore and the loop-closure count."""
    d = _difference(without["mapscore"]["occupied"], with_["mapscore"]["occupied"])
    occ_up = d["diff"] is not None and d["diff"] > 0
    lw, lc = without["loop_closures"], with_["loop_closures"]
    loops_up = lc["closed"] > lw["closed"]
    return {
        "claim": "occupied MapScore and loops closed higher with the corrector",
        "occupied_difference": d,
        "occupied_raised": bool(occ_up),
        "loop_closures": {
            "without": f"{lw['closed']}/{lw['total']}",
            "with": f"{lc['closed']}/{lc['total']}",
        },
        "loop_closures_raised": bool(loops_up),
        "reproduced": bool(occ_up and loops_up),
    }


def run_experiment(name: str, out: Path, overrides: list[str]) -> dict:
    """Run (or resume) one pipeline experiment and return its numbers."""
    from hydra import compose, initialize_config_module

    import slam_ann_training.pipeline as pipeline
    from slam_ann.cli.common import to_object
    from slam_ann.eval.comparison import WITH, WITHOUT

    with initialize_config_module(config_module="slam_ann_configs", version_base=None):
        cfg = to_object(
            compose(
                "pipeline",
                overrides=[f"experiment={name}", f"out={out}", "progress=false", *overrides],
            )
        )
    t0 = time.perf_counter()
    res = pipeline.run_pipeline(cfg, out)
    from slam_ann.eval.results import Report

    report = Report.read(out)
    without, with_ = _cond(report, WITHOUT), _cond(report, WITH)
    check = check_gazebo if name == "finding_gazebo_world" else check_lds01
    return {
        "out": str(out),
        "wall_s": round(time.perf_counter() - t0, 1),
        "stages_s": {n: round(r.compute_s, 1) for n, r in res.stages.items()},
        "sensor": cfg.sensor.name,
        "world": cfg.world.name,
        "particles": cfg.slam.particles,
        "best_width": res.stages["sweep"].outputs.get("best_hidden"),
        "conditions": {WITHOUT: without, WITH: with_},
        "finding": check(without, with_),
        "table": res.table,
    }


def main(argv: list[str] | None = None) -> int:
    """Run both experiments and print their JSON."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--root", required=True, help="folder for the two pipeline runs")
    p.add_argument("--reduced", action="store_true", help=f"smaller runs: {' '.join(REDUCED)}")
    p.add_argument("--only", choices=EXPERIMENTS, help="run one experiment")
    p.add_argument("overrides", nargs="*", help="pipeline overrides for both experiments")
    args = p.parse_args(argv)
    from slam_ann_training.run import quiet_lightning

    quiet_lightning()
    overrides = (REDUCED if args.reduced else []) + list(args.overrides)
    root = Path(args.root)
    results = {}
    for name in EXPERIMENTS:
        if args.only and name != args.only:
            continue
        results[name] = run_experiment(name, root / name, overrides)
    doc = {
        "benchmark": "findings",
        "overrides": overrides,
        "experiments": results,
        "reproduced": {n: r["finding"]["reproduced"] for n, r in results.items()},
    }
    print(json.dumps(doc, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
