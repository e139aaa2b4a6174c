"""The MIT CSAIL log with GMapping's gfs defaults: CPU time, wall time, peak RSS and ATE; JSON.

    python benchmarks/csail.py                                  # seeds 0-4 and K=10, 2 threads
    python benchmarks/csail.py --log ../shared/datasets/mit-csail.clf.gz --seeds 0 1 --no-batch
    python benchmarks/csail.py --threads 1 --device cuda
    python benchmarks/csail.py --time-offset 0.0 --no-batch      # like for like with GMapping

Every run is a fresh Python process (``--child``), so its CPU time is the whole process's user +
sys (interpreter start, imports, reading the log, SLAM, writing nothing) and its peak RSS is the
process's own: the same measure as the anchor, the original C++ GMapping on this machine kind
(50.96 s CPU median, 53.1 s wall, 97.8 MiB, 430 of 1988 scans processed, ATE 0.186 +- 0.043 m).
ATE: RMSE against ``mit-csail-reference.txt`` after SE(2) alignment, poses matched within 0.05 s,
the reference interpolated between its poses with odometry (datasets/README.md).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

from _process import run_measured  # benchmarks/ is on sys.path when a script runs

HERE = Path(__file__).resolve().parent
DEFAULT_LOG = HERE.parent.parent / "shared" / "datasets" / "mit-csail.clf.gz"
ANCHOR = {
    "cpu_s_median": 50.96,
    "cpu_s_mean": 51.7,
    "cpu_s_std": 2.1,
    "wall_s": 53.1,
    "peak_rss_mib": 97.8,
    "processed": 430,
    "ate_rmse_m_mean": 0.186,
    "ate_rmse_m_std": 0.043,
    "source": "original C++ GMapping, 30 particles, gfs defaults",
}


def child(args) -> None:
    """One SLAM run in this process; prints a JSON line with its own figures."""
    import resource

    import torch

    if args.threads:
        torch.set_num_threads(args.threads)
    from slam_ann.eval.trajectory_metrics import ate
    from slam_ann.io.carmen import read_carmen
    from slam_ann.io.reference import read_reference_trajectory
    from slam_ann.rbpf.filter import RBPF
    from slam_ann.rbpf.presets import slam_config
    from slam_ann.trajectory import Trajectory

    t0 = time.perf_counter()
    log = read_carmen(args.log, max_range=80.0, time_offset=args.time_offset)
    overrides = dict(kv.split("=", 1) for kv in args.set)
    cfg = slam_config("gmapping_carmen", particles=args.particles, **overrides)
    rbpf = RBPF(
        cfg,
        log.laser,
        log.angles,
        trials=args.trials,
        seed=args.seed,
        device=args.device,
        backend=args.backend,
    )
    result = rbpf.run(log)
    wall = time.perf_counter() - t0
    out = {
        "seed": args.seed,
        "trials": args.trials,
        "processed": result.processed,
        "readings": result.readings,
        "slam_wall_s": result.wall_time,
        "wall_in_process_s": wall,
        "device": str(rbpf.device),
        "backend": rbpf.backend,
        "threads": torch.get_num_threads(),
        "ms_per_processed_scan": result.summary()["ms_per_processed_scan"],
    }
    ref = Path(args.reference)
    if ref.is_file():
        reference = read_reference_trajectory(ref)
        odom = Trajectory(log.stamps, log.odom)
        errs = [
            ate(t, reference, max_dt=0.05, align="se2", interpolate_reference=True, odometry=odom)
            for t in result.trajectories
        ]
        out["ate_rmse_m"] = [e.rmse for e in errs]
        out["ate_matched"] = [e.n_matched for e in errs]
    if args.save_map:
        result.save(args.save_map)
    out["child_peak_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print("RESULT " + json.dumps(out))


def run_child(args, seed: int, trials: int) -> dict:
    """Spawn one run and measure it from outside (user + sys CPU, wall, peak RSS)."""
    cmd = [
        sys.executable,
        str(Path(__file__).resolve()),
        "--child",
        "--seed",
        str(seed),
        "--trials",
        str(trials),
        "--log",
        str(args.log),
        "--reference",
        str(args.reference),
        "--particles",
        str(args.particles),
        "--device",
        args.device,
        "--backend",
        args.backend,
        "--time-offset",
        str(args.time_offset),
    ]
    if args.set:
        cmd += ["--set", *args.set]
    if args.threads:
        cmd += ["--threads", str(args.threads)]
    if args.save_map and seed == args.seeds[0]:
        cmd += ["--save-map", str(Path(args.save_map) / f"k{trials}_seed{seed}")]
    res = run_measured(cmd, f"run seed {seed}, K={trials}")
    # The anchor's figures are whole-process ones: report this run's the same way.
    res.update(wall_s=res["process_wall_s"], peak_rss_mib=res["process_peak_rss_mib"])
    return res


def summary(runs: list[dict]) -> dict:
    """Median and spread of the per-run figures."""

    def med(key):
        return statistics.median(r[key] for r in runs)

    ates = [a for r in runs for a in r.get("ate_rmse_m", [])]
    out = {
        "runs": len(runs),
        "cpu_s_median": med("cpu_s"),
        "wall_s_median": med("wall_s"),
        "peak_rss_mib_max": max(r["peak_rss_mib"] for r in runs),
        "processed": sorted({r["processed"] for r in runs}),
    }
    if ates:
        out.update(
            ate_rmse_m_mean=statistics.mean(ates),
            ate_rmse_m_max=max(ates),
            ate_rmse_m_std=statistics.stdev(ates) if len(ates) > 1 else 0.0,
        )
    return out


def main() -> None:
    """Run the benchmark and print one JSON object."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--log", type=Path, default=DEFAULT_LOG)
    ap.add_argument("--reference", type=Path, default=None)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    ap.add_argument("--batch-trials", type=int, default=10)
    ap.add_argument("--no-batch", action="store_true", help="skip the K-trials-in-one-batch run")
    ap.add_argument("--particles", type=int, default=30)
    ap.add_argument("--threads", type=int, default=None, help="torch/OpenMP threads (default all)")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--backend", default="auto")
    ap.add_argument(
        "--time-offset",
        type=lambda v: v if v == "auto" else float(v),
        default="auto",
        help="odometry lag (s), or auto (the default for CARMEN logs: estimated from the log, "
        "-0.127 s here); 0.0 is as GMapping ran; -0.1 is input_opts=mit_csail",
    )
    ap.add_argument("--save-map", default=None, help="folder for the first seed's map and path")
    ap.add_argument(
        "--set",
        nargs="*",
        default=[],
        metavar="KEY=VALUE",
        help="GMapping parameter overrides, e.g. --set match_target=mean_hits",
    )
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--seed", type=int, default=0, help=argparse.SUPPRESS)
    ap.add_argument("--trials", type=int, default=1, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.reference is None:
        args.reference = args.log.with_name("mit-csail-reference.txt")
    if args.child:
        child(args)
        return
    if not args.log.is_file():
        raise SystemExit(f"error: {args.log}: log not found (pass --log)")
    singles = [run_child(args, s, 1) for s in args.seeds]
    report = {
        "log": str(args.log),
        "anchor_gmapping": ANCHOR,
        "single": summary(singles),
        "single_runs": singles,
    }
    if not args.no_batch:
        batch = run_child(args, args.seeds[0], args.batch_trials)
        report["batch"] = batch
        report["batch_vs_single_wall"] = batch["wall_s"] / report["single"]["wall_s_median"]
        report["batch_vs_single_cpu"] = batch["cpu_s"] / report["single"]["cpu_s_median"]
    report["cpu_vs_anchor"] = report["single"]["cpu_s_median"] / ANCHOR["cpu_s_median"]
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
