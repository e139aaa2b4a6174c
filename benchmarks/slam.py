"""RBPF throughput and memory: corridor_loop at K = 1 and K = 10 trials, and MIT CSAIL; JSON.

    python benchmarks/slam.py                       # corridor_loop 600 s, 30 particles, + CSAIL
    python benchmarks/slam.py --duration 300 --no-csail --device cuda

The simulated run (lds01 profile, ``slam=lds01``) is generated once and saved as a ROS 2 bag in a
temporary folder; each measurement is a fresh process reading it, so peak RSS is that run's own.
``batching_gain`` = time(K=10) / (10 * time(K=1)): below 1 means batching trials pays (the issue's
target is < 0.3). ``scans_per_s`` counts processed scans of all trials per wall second. On CUDA,
``host_syncs_per_processed_scan`` counts the operations that made the host wait for the GPU
(``torch.cuda.set_sync_debug_mode``); it is null on CPU. ``memory`` is the map pool's accounting.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

from _process import run_measured  # benchmarks/ is on sys.path when a script runs

HERE = Path(__file__).resolve().parent


def child(args) -> None:
    """One RBPF run in this process; prints a RESULT JSON line."""
    import resource

    import torch

    if args.threads:
        torch.set_num_threads(args.threads)
    from slam_ann.io.open import open_log
    from slam_ann.rbpf.filter import RBPF
    from slam_ann.rbpf.presets import slam_config

    log = open_log(args.input)
    cfg = slam_config(args.slam, particles=args.particles)
    rbpf = RBPF(
        cfg,
        log.laser,
        log.angles,
        trials=args.trials,
        seed=0,
        device=args.device,
        backend=args.backend,
    )
    syncs = None
    if rbpf.device.type == "cuda":
        # CUDA's sync debug mode warns at every operation that makes the host wait for the
        # device: counted over the whole run, per processed scan.
        import warnings

        torch.cuda.set_sync_debug_mode("warn")
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            result = rbpf.run(log)
        torch.cuda.set_sync_debug_mode("default")
        syncs = sum("synchroniz" in str(w.message) for w in caught)
    else:
        result = rbpf.run(log)
    print(
        "RESULT "
        + json.dumps(
            {
                "trials": args.trials,
                "particles": args.particles,
                "processed": result.processed,
                "slam_wall_s": result.wall_time,
                "device": str(rbpf.device),
                "backend": rbpf.backend,
                "threads": torch.get_num_threads(),
                "scans_per_s": result.processed * args.trials / max(result.wall_time, 1e-9),
                "ms_per_processed_scan": result.summary()["ms_per_processed_scan"],
                "host_syncs_per_processed_scan": (
                    None if syncs is None else syncs / max(1, result.processed)
                ),
                "memory": result.memory,
                "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                "peak_cuda_mib": (
                    torch.cuda.max_memory_allocated() / 2**20 if torch.cuda.is_available() else None
                ),
            }
        )
    )


def measure(args, input_path: str, slam: str, trials: int) -> dict:
    """Run ``child`` in a subprocess and add its CPU time and wall time."""
    cmd = [
        sys.executable,
        str(Path(__file__).resolve()),
        "--child",
        "--input",
        input_path,
        "--slam",
        slam,
        "--trials",
        str(trials),
        "--particles",
        str(args.particles),
        "--device",
        args.device,
        "--backend",
        args.backend,
    ]
    if args.threads:
        cmd += ["--threads", str(args.threads)]
    return run_measured(cmd, f"{slam} K={trials}")


def main() -> None:
    """Run the benchmark and print one JSON object."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=600.0, help="corridor_loop seconds")
    ap.add_argument("--particles", type=int, default=30)
    ap.add_argument("--batch-trials", type=int, default=10)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--backend", default="auto")
    ap.add_argument(
        "--csail",
        type=Path,
        default=HERE.parent.parent / "shared" / "datasets" / "mit-csail.clf.gz",
    )
    ap.add_argument("--no-csail", action="store_true")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--input", help=argparse.SUPPRESS)
    ap.add_argument("--slam", default="lds01", help=argparse.SUPPRESS)
    ap.add_argument("--trials", type=int, default=1, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(args)
        return
    from slam_ann.sensor.spec import SensorConfig
    from slam_ann.sim.config import DriveConfig, builtin_config
    from slam_ann.sim.record import simulate_run, write_run
    from slam_ann.sim.world import load_world

    report: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        run = simulate_run(
            load_world("corridor_loop"),
            None,
            builtin_config(SensorConfig, "sensor", "lds01"),
            builtin_config(DriveConfig, "drive", "turtlebot3_burger"),
            args.duration,
            seed=0,
        )
        paths = write_run(run, tmp)
        bag = str(paths.get("bag", Path(tmp) / "bag"))
        one = measure(args, bag, "lds01", 1)
        many = measure(args, bag, "lds01", args.batch_trials)
        report["corridor_loop"] = {
            "duration_s": args.duration,
            "scans": run.log.num_scans,
            "k1": one,
            f"k{args.batch_trials}": many,
            "batching_gain": many["slam_wall_s"] / (args.batch_trials * one["slam_wall_s"]),
        }
    if not args.no_csail and args.csail.is_file():
        report["mit_csail"] = measure(args, str(args.csail), "gmapping_carmen", 1)
        report["mit_csail"]["anchor_gmapping"] = {
            "cpu_s": 50.96,
            "wall_s": 53.1,
            "peak_rss_mib": 97.8,
            "processed": 430,
        }
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
