"""Simulator timing: ray-cast throughput and the wall time to simulate and record a run; JSON.

    python benchmarks/sim.py                     # 10 minutes of driving in corridor_loop, 3 runs
    python benchmarks/sim.py --minutes 1 --repeats 1   # a quick check
    python benchmarks/sim.py --device cuda

Ray casting: 360-beam lds01 scans along corridor_loop's default route (the poses of a real run,
so the beams see what the robot sees), cast in the simulator's batches, beams per second.
Simulate + record: ``simulate_run`` then ``write_run`` (ROS 2 bag, ground-truth map, TUM) for
``--minutes`` of driving with the lds01 profile. Each figure is the median of ``--repeats`` runs
(``*_best``: the fastest, a guide on a shared machine whose load varies).
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import tempfile
import time

import numpy as np
import torch

from slam_ann.sensor.spec import SensorConfig
from slam_ann.sim.config import DriveConfig, builtin_config
from slam_ann.sim.record import beam_rays, simulate_run, true_ranges, write_run
from slam_ann.sim.world import load_world
from slam_ann.trajectory import Trajectory


def main() -> None:
    """Run the benchmark and print one JSON object."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0, help="simulated driving per run")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--scans", type=int, default=1500, help="scans in the ray-cast timing")
    ap.add_argument("--world", default="corridor_loop")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    world = load_world(args.world)
    sensor = builtin_config(SensorConfig, "sensor", "lds01")
    drive = builtin_config(DriveConfig, "drive", "turtlebot3_burger")
    world.rasterise()  # built once per world (cached); not part of either timing

    # Ray casting on the poses of a real run (one drive, noiseless: the geometry only).
    probe = simulate_run(
        world, None, sensor, drive, duration_s=args.scans * sensor.scan_time, seed=0
    )
    truth = Trajectory(probe.truth.stamps - probe.truth.stamps[0], probe.truth.poses)
    scan_times = np.arange(args.scans) * sensor.scan_time
    origins, angles = beam_rays(truth, scan_times, sensor)
    true_ranges(world, origins[:64], angles[:64], sensor.range_max, args.device)  # warm-up
    cast_s = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        true_ranges(world, origins, angles, sensor.range_max, args.device)
        if args.device.startswith("cuda"):
            torch.cuda.synchronize()
        cast_s.append(time.perf_counter() - t0)
    beams = args.scans * sensor.beams

    sim_s, rec_s, scans = [], [], 0
    for k in range(args.repeats):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            run = simulate_run(
                world,
                None,
                sensor,
                drive,
                duration_s=args.minutes * 60.0,
                seed=k,
                device=args.device,
            )
            t1 = time.perf_counter()
            write_run(run, tmp, "ros2")
            t2 = time.perf_counter()
        sim_s.append(t1 - t0)
        rec_s.append(t2 - t1)
        scans = run.log.num_scans
    med = statistics.median
    totals = [a + b for a, b in zip(sim_s, rec_s, strict=True)]
    print(
        json.dumps(
            {
                "benchmark": "sim",
                "world": args.world,
                "segments": int(len(world.segments)),
                "device": args.device,
                "torch_threads": torch.get_num_threads(),
                "raycast": {
                    "scans": args.scans,
                    "beams": beams,
                    "seconds": round(med(cast_s), 4),
                    "beams_per_s": round(beams / med(cast_s)),
                    "beams_per_s_best": round(beams / min(cast_s)),
                },
                "simulate_and_record": {
                    "simulated_minutes": args.minutes,
                    "scans": scans,
                    "simulate_s": round(med(sim_s), 3),
                    "record_s": round(med(rec_s), 3),
                    "total_s": round(med(totals), 3),
                    "total_s_best": round(min(totals), 3),
                },
                "repeats": args.repeats,
                "python": platform.python_version(),
                "torch": torch.__version__,
                "machine": platform.machine(),
            }
        )
    )


if __name__ == "__main__":
    main()
