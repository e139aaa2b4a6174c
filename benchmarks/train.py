"""Benchmark the corrector's training; prints one JSON object.

- LM (trainlm defaults) fitting H=20 on a 70,000-reading lds01 calibration table (35 stands of
  2,000 readings, 0.1..3.5 m) plus held-out distances: wall time, epochs, final MSEs.
  Target: under 10 s on 2 cores.
- Adam at the same wall-clock budget as LM's fit (does LM reach a lower test MSE?), and Adam with
  its own stopping rule (capped by ``--adam-max-time``).
- The 12-width sweep (H = 5..60) as a Hydra multirun with the joblib launcher and 2 workers.

    python benchmarks/train.py                       # the full benchmark (a few minutes)
    python benchmarks/train.py --readings 7000 --skip-sweep --adam-max-time 5   # a quick look
    python benchmarks/train.py --sweep-readings 7000   # full fits, the sweep on a smaller table
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

from slam_ann.io.calibration import write_calibration_table
from slam_ann_training.config import ModelConfig, OptimConfig, TrainConfig, TrainerConfig
from slam_ann_training.run import run_training
from slam_ann_training.synthetic import grid, load_sensor_profile, wall_table

QUIET = TrainerConfig(tensorboard=False, figures=False, progress=False)


def _summary(m: dict) -> dict:
    floor = m.get("noise_floor") or {}
    return {
        "fit_time_s": round(m["fit_time_s"], 3),
        "wall_time_s": round(m["wall_time_s"], 3),
        "epochs": m["epochs"],
        "stop_reason": m["stop_reason"],
        "test_raw_mse": m["test"]["raw_mse"],
        "test_corrected_mse": m["test"]["corrected_mse"],
        "heldout_raw_mse": (m["heldout"] or {}).get("raw_mse"),
        "heldout_corrected_mse": (m["heldout"] or {}).get("corrected_mse"),
        "test_noise_ratio": floor.get("test_ratio"),
    }


def main() -> None:
    """Run the benchmark and print its JSON."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--readings", type=int, default=70_000, help="calibration readings in all")
    p.add_argument("--profile", default="lds01")
    p.add_argument("--hidden", type=int, default=20)
    p.add_argument("--threads", type=int, default=2, help="torch threads for the single fits")
    p.add_argument("--workers", type=int, default=2, help="joblib workers for the sweep")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--adam-max-time",
        type=float,
        default=60.0,
        help="cap (s) on Adam's own-stopping fit; 0 skips it",
    )
    p.add_argument("--skip-sweep", action="store_true")
    p.add_argument(
        "--sweep-readings",
        type=int,
        default=None,
        help="readings of the sweep's table (default: --readings)",
    )
    p.add_argument("--out", default=None, help="work folder (default: a temporary one)")
    args = p.parse_args()

    torch.set_num_threads(args.threads)
    work = Path(args.out or tempfile.mkdtemp(prefix="slam_ann_bench_train_"))
    distances = grid(0.1, 3.5, 0.1)
    per = max(1, args.readings // len(distances))
    sensor = load_sensor_profile(args.profile)
    g = torch.Generator().manual_seed(args.seed)
    table = wall_table(sensor, distances, per, g)
    heldout = wall_table(sensor, grid(0.15, 3.45, 0.1), max(1, per // 4), g)
    write_calibration_table(table, work / "calibration.csv")
    write_calibration_table(heldout, work / "heldout.csv")

    def fit(name: str, optim: OptimConfig) -> dict:
        cfg = TrainConfig(
            model=ModelConfig(hidden=args.hidden), optim=optim, trainer=QUIET, seed=args.seed
        )
        return run_training(cfg, work / name, table=table, heldout=heldout)

    result: dict = {
        "benchmark": "training",
        "machine": {
            "cpu": platform.processor() or platform.machine(),
            "cores": os.cpu_count(),
            "torch": torch.__version__,
        },
        "threads": args.threads,
        "profile": args.profile,
        "hidden": args.hidden,
        "readings": len(table),
    }
    lm = fit("lm", OptimConfig(name="lm"))
    result["clean_readings"] = lm["cleaning"]["kept"]
    result["train_readings"] = lm["train"]["n"]
    result["lm"] = _summary(lm)
    budget = lm["fit_time_s"]
    adam_eq = fit("adam_budget", OptimConfig(name="adam", time=budget, max_fail=20))
    result["adam_equal_budget"] = {"budget_s": round(budget, 3), **_summary(adam_eq)}
    result["lm_beats_adam_at_equal_budget"] = (
        lm["test"]["corrected_mse"] < adam_eq["test"]["corrected_mse"]
    )
    if args.adam_max_time > 0:
        adam = fit("adam", OptimConfig(name="adam", max_fail=20, time=args.adam_max_time))
        result["adam"] = _summary(adam)
    result["target_lm_fit_under_10s"] = lm["fit_time_s"] < 10.0
    if args.threads != 1:  # the same fit on one core (small problems gain little from two)
        torch.set_num_threads(1)
        result["lm_1_thread"] = _summary(fit("lm_1thread", OptimConfig(name="lm")))
        torch.set_num_threads(args.threads)

    if not args.skip_sweep:
        exe = Path(sys.executable).parent / "slam-ann-train"
        out = work / "width"
        cmd = [
            str(exe),
            "-m",
            f"data.path={work / 'calibration.csv'}",
            "sweep=width",
            f"hydra.launcher.n_jobs={args.workers}",
            "trainer=quiet",
            f"seed={args.seed}",
            f"out={out}",
        ]
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        sweep = {
            "wall_time_s": round(wall, 2),
            "widths": 12,
            "workers": args.workers,
            "returncode": proc.returncode,
        }
        summary_path = out / "summary.json"
        if summary_path.is_file():
            s = json.loads(summary_path.read_text())
            sweep.update(
                finished=s["finished"],
                failed=s["failed"],
                best_hidden=s["best"]["hidden"],
                best_test_corrected_mse=s["best"]["test_corrected_mse"],
                best_by_heldout=s["best_by_heldout"],
                per_width={
                    r["hidden"]: {
                        "test": r["test_corrected_mse"],
                        "heldout": r["heldout_corrected_mse"],
                        "epochs": r["epochs"],
                        "fit_time_s": r["fit_time_s"],
                    }
                    for r in s["rows"]
                    if r["status"] == "finished"
                },
            )
        else:
            sweep["stderr_tail"] = proc.stderr[-1500:]
        result["sweep"] = sweep
    result["work_dir"] = str(work)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
