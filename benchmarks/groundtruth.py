"""``observed`` vs ``observed_processed`` ground truth on one simulated run; prints JSON.

    python benchmarks/groundtruth.py                       # the pipeline's corridor_loop run
    python benchmarks/groundtruth.py --duration 120 --trials 2   # a quick check

Simulates the world's default route with the lds01 unit, runs ``run_evaluate`` (no corrector,
``gt_mode=observed_processed``), then scores the same saved maps against the ``observed`` truth
with the same alignment: known cells, MapScore and coverage (overall / free / occupied, mean
over trials) under both truths. docs/evaluation.md quotes its output.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np


def main() -> None:
    """Parse the arguments, run, print JSON."""
    from hydra import compose, initialize_config_module

    import slam_ann.cli.evaluate  # noqa: F401 - registers evaluate_schema for compose
    from slam_ann.cli.common import to_object
    from slam_ann.eval.comparison import run_evaluate
    from slam_ann.eval.groundtruth import resolve_ground_truth, write_truth
    from slam_ann.eval.trial import evaluate_trial
    from slam_ann.sensor.spec import SensorConfig
    from slam_ann.sim.config import DriveConfig, builtin_config
    from slam_ann.sim.record import simulate_run
    from slam_ann.sim.world import load_world

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--world", default="corridor_loop")
    ap.add_argument("--duration", type=float, default=None, help="s (default: the whole route)")
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    t0 = time.perf_counter()
    world = load_world(args.world)
    sensor = builtin_config(SensorConfig, "sensor", "lds01")
    drive = builtin_config(DriveConfig, "drive", "turtlebot3_burger")
    log = simulate_run(
        world, None, sensor, drive, args.duration, seed=args.seed, start_stamp=1700000000.0
    ).log
    overrides = [
        "input=memory", f"gt={args.world}", f"trials={args.trials}", f"seed={args.seed}",
        "gt_mode=observed_processed", "progress=false", "previews=false", "tensorboard=false",
        "eval.report.figures=false",
    ]  # fmt: skip
    with initialize_config_module(config_module="slam_ann_configs", version_base=None):
        cfg = to_object(compose("evaluate", overrides=overrides))
    out = Path(tempfile.mkdtemp(prefix="gt_bench_"))
    res = run_evaluate(cfg, out, scan_log=log, world=world)
    every, _ = resolve_ground_truth(replace(cfg, gt_mode="observed"), log, world)
    every = write_truth(every, out / "gt_observed.yaml", cfg.eval)
    trials = res.report.conditions["without_corrector"].trials
    rows = {}
    for mode in ("observed_processed", "observed"):
        ts = trials
        if mode == "observed":
            ts = [
                evaluate_trial(
                    t.name, t.map_yaml, every, cfg.eval, estimate_to_truth=t.alignment.pose
                )
                for t in trials
            ]
        keys = ("overall", "free", "occupied")
        ms = np.array([[getattr(t.mapscore, k) for k in keys] for t in ts])
        cv = np.array([[getattr(t.coverage, k) for k in keys] for t in ts])
        c = ts[0].coverage
        rows[mode] = {
            "known_cells": {"overall": c.n_overall, "free": c.n_free, "occupied": c.n_occupied},
            "mapscore_mean": dict(zip(keys, ms.mean(0).tolist(), strict=True)),
            "coverage_mean": dict(zip(keys, cv.mean(0).tolist(), strict=True)),
        }
    result = {
        "world": args.world,
        "scans": log.num_scans,
        "ground_truth_scans": res.report.ground_truth_info().get("scans"),
        "trials": args.trials,
        "particles": cfg.slam.particles,
        "truths": rows,
        "wall_s": time.perf_counter() - t0,
        "out": str(out),
    }
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
