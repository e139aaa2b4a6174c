"""Peak memory of ``slam-ann-slam`` as a user runs it, K = 1 and K = 10 trials; JSON.

    python benchmarks/memory.py                        # csail, intel, hall100; K = 1 and 10
    python benchmarks/memory.py --cases csail --trials 1 --repeats 3

Every figure is a whole ``slam-ann-slam`` process (``os.wait4`` rusage: peak RSS, user + sys CPU,
wall), with the app's defaults (TensorBoard logs, map previews; trials in batches of
``trial_batch``, auto: 4 on CPU, fewer where their tiles would pass ``batch_pool_mib``;
``--trial-batch 10`` runs K = 10 as one), not a library call, each under
``_process.measure_process``'s launcher, so this benchmark's own peak is not in the figures.
Next to it, ``post_import_rss_mib`` is the peak RSS of a process that only imports what the
command needs to run the filter (torch, Hydra, the app, the RBPF, the readers) and exits, so
``peak_minus_post_import_mib`` is what the run itself adds. Inputs:

- ``csail``: ``../shared/datasets/mit-csail.clf.gz``, ``slam=gmapping_carmen input_opts=carmen``
  (GMapping's whole process: 97.8 MiB, 50.96 s CPU on this machine kind);
- ``intel``: ``../shared/datasets/intel-corrected.log.gz`` read as a CARMEN log (its poses are
  GMapping's corrected ones: fine for memory and speed, not for accuracy);
- ``hall100``: a generated 100 x 100 m floor (3 m corridors on a 32 m grid, two open halls with
  pillars), driven at 1 m/s along a 600 m serpentine with a 30 m, 360-beam laser (the gazebo
  noise model with a longer range), recorded as a ROS 2 bag.

A missing dataset is skipped with its file name in the output.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from _process import measure_process  # benchmarks/ is on sys.path when a script runs

HERE = Path(__file__).resolve().parent
SHARED = HERE.parent.parent / "shared" / "datasets"
LOGS = {"csail": SHARED / "mit-csail.clf.gz", "intel": SHARED / "intel-corrected.log.gz"}
# gfs2log wrote the Intel log with a few FLASER stamps out of order: skip those scans, as a user
# must (the reader says so).
LOG_OPTIONS = {"intel": ["input_opts.carmen.out_of_order=drop"]}
ANCHOR_GMAPPING_CSAIL = {"peak_rss_mib": 97.8, "cpu_s_median": 50.96, "wall_s": 53.1}
IMPORTS = (
    "import torch, hydra, slam_ann.cli.slam, slam_ann.rbpf.filter, slam_ann.io.open, "
    "slam_ann.sensor.apply"
)
HALL_SIZE_M = 100.0
HALL_CORRIDOR_M = 3.0
HALL_PITCH_M = 32.0  # corridor centre lines every 32 m: 3 x 3 blocks
HALL_OPEN_BLOCKS = ((0, 1), (2, 1))  # blocks left out: open halls with pillars
HALL_PILLAR_PITCH_M = 6.0
HALL_PILLAR_RADIUS_M = 0.3
HALL_RANGE_M = 30.0
HALL_SPEED_MS = 1.0


def wait4(cmd: list[str], cwd: str | None = None) -> dict:
    """Run ``cmd`` (output to a file); its peak RSS (MiB), CPU and wall seconds, of its process
    alone (``_process.measure_process``: not this benchmark's own high-water mark)."""
    with tempfile.TemporaryFile("w+") as out:
        code, usage = measure_process(cmd, out, subprocess.STDOUT, cwd=cwd)
        out.seek(0)
        text = out.read()
    if code != 0:
        raise RuntimeError(f"{' '.join(cmd[:3])} ... failed ({code}): {text.strip()[-1500:]}")
    return {k: usage[k] for k in ("peak_rss_mib", "cpu_s", "wall_s")}


def slam_command() -> list[str]:
    """The console script next to this interpreter (what a user runs), else the module."""
    exe = Path(sys.executable).with_name("slam-ann-slam")
    return [str(exe)] if exe.is_file() else [sys.executable, "-m", "slam_ann.cli.slam"]


def hall_world():
    """The generated 100 x 100 m floor and its serpentine route."""
    import numpy as np

    from slam_ann.sim.config import RouteConfig
    from slam_ann.sim.world import World, box

    s, c, pitch = HALL_SIZE_M, HALL_CORRIDOR_M, HALL_PITCH_M
    t = 0.3
    polys = [box(-t, -t, s + t, 0), box(-t, s, s + t, s + t), box(-t, 0, 0, s), box(s, 0, s + t, s)]
    pillars = []
    n = int(round((s - c) / pitch))
    for i in range(n):
        for j in range(n):
            x0, y0 = c + i * pitch, c + j * pitch
            x1, y1 = x0 + pitch - c, y0 + pitch - c
            if (i, j) in HALL_OPEN_BLOCKS:
                for px in np.arange(x0 + 3.0, x1 - 2.0, HALL_PILLAR_PITCH_M):
                    for py in np.arange(y0 + 3.0, y1 - 2.0, HALL_PILLAR_PITCH_M):
                        pillars.append((px, py, HALL_PILLAR_RADIUS_M))
            else:
                polys.append(box(x0, y0, x1, y1))
    lanes = [c / 2 + k * pitch for k in range(n + 1)]  # corridor centre lines
    west, east = lanes[0], lanes[-1]
    wps = []
    for k, y in enumerate(lanes):  # serpentine along every east-west corridor ...
        wps += [(west, y), (east, y)] if k % 2 == 0 else [(east, y), (west, y)]
    wps = wps[1:] + [(west, lanes[0])]  # ... then back down the west corridor: a loop
    route = RouteConfig((lanes[0], lanes[0], 0.0), tuple(wps), source="hall100 serpentine")
    world = World(
        "hall100",
        polygons=tuple(polys),
        circles=np.array(pillars).reshape(-1, 3),
        spawn_points=np.array([[lanes[0], lanes[0]]]),
        source="benchmarks/memory.py hall100",
    )
    return world, route


def make_hall_bag(folder: Path) -> Path:
    """Simulate the hall drive and write it as a ROS 2 bag; returns the bag path."""
    from slam_ann.sensor.spec import SensorConfig
    from slam_ann.sim.config import DriveConfig, builtin_config
    from slam_ann.sim.record import simulate_run, write_run

    world, route = hall_world()
    sensor = builtin_config(SensorConfig, "sensor", "gazebo")
    sensor = dataclasses.replace(sensor, range_max=HALL_RANGE_M)
    drive = builtin_config(DriveConfig, "drive", "turtlebot3_burger")
    drive = dataclasses.replace(
        drive, cruise_speed=HALL_SPEED_MS, max_linear_speed=1.2 * HALL_SPEED_MS
    )
    run = simulate_run(world, route, sensor, drive, None, seed=0)
    paths = write_run(run, folder)
    return Path(paths.get("bag", folder / "bag"))


def measure_case(
    name: str, source: Path, trials: int, repeats: int, tmp: Path, trial_batch: int | None = None
) -> dict:
    """``slam-ann-slam`` on ``source`` with K = ``trials``: medians over ``repeats`` runs
    (``trial_batch``: trials per RBPF batch; None: the app's default)."""
    opts = ["slam=gmapping_carmen"]
    if trial_batch is not None:
        opts.append(f"trial_batch={trial_batch}")
    if source.suffix in (".gz", ".clf", ".log"):
        opts.append("input_opts=carmen")
    opts += LOG_OPTIONS.get(name, [])
    runs = []
    for r in range(repeats):
        out = tmp / f"{name}_k{trials}_{r}"
        cmd = [
            *slam_command(),
            f"input={source}",
            *opts,
            f"trials={trials}",
            f"out={out}",
            "progress=false",
        ]
        res = wait4(cmd)
        summary = json.loads((out / "slam.json").read_text())
        res["memory"] = summary.get("memory", {})
        res["processed"] = summary["processed"]
        runs.append(res)
        shutil.rmtree(out, ignore_errors=True)
    med = {k: statistics.median(r[k] for r in runs) for k in ("peak_rss_mib", "cpu_s", "wall_s")}
    mem = runs[-1]["memory"]
    return {
        **med,
        "runs": len(runs),
        "cpu_s_all": [round(r["cpu_s"], 2) for r in runs],
        "processed": runs[-1]["processed"],
        "pool_peak_mib": mem.get("peak_bytes", 0) / 2**20,
        "owned_equivalent_mib": mem.get("owned_equivalent_bytes", 0) / 2**20,
        "memory": mem,
    }


def main() -> None:
    """Run the chosen cases and print one JSON object."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="+", default=["csail", "intel", "hall100"])
    ap.add_argument("--trials", nargs="+", type=int, default=[1, 10])
    ap.add_argument("--repeats", type=int, default=1, help="runs per case (medians reported)")
    ap.add_argument(
        "--trial-batch",
        type=int,
        default=None,
        help="trial_batch= for every run (default: the app's, auto); e.g. 10 keeps K = 10 in one",
    )
    args = ap.parse_args()
    floor = [wait4([sys.executable, "-c", IMPORTS])["peak_rss_mib"] for _ in range(3)]
    post_import = statistics.median(floor)
    report: dict = {
        "post_import_rss_mib": post_import,
        "machine_cpus": os.cpu_count(),
        "trial_batch": "auto (app default)" if args.trial_batch is None else args.trial_batch,
    }
    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = Path(tmpdir)
        for name in args.cases:
            if name == "hall100":
                source = make_hall_bag(tmp / "hall100")
            else:
                source = LOGS[name]
                if not source.is_file():
                    report[name] = {"skipped": f"missing {source}"}
                    continue
            case: dict = {"input": str(source) if name != "hall100" else "generated hall100"}
            for k in args.trials:
                res = measure_case(name, source, k, args.repeats, tmp, args.trial_batch)
                res["peak_minus_post_import_mib"] = res["peak_rss_mib"] - post_import
                case[f"k{k}"] = res
            if "k1" in case and "k10" in case:
                case["k10_over_k1_peak"] = case["k10"]["peak_rss_mib"] / case["k1"]["peak_rss_mib"]
                case["k10_over_k1_run_mib"] = case["k10"]["peak_minus_post_import_mib"] / max(
                    1e-9, case["k1"]["peak_minus_post_import_mib"]
                )
            report[name] = case
            print(json.dumps({name: case}), file=sys.stderr, flush=True)
    if "csail" in report and "k1" in report["csail"]:
        report["csail"]["anchor_gmapping"] = ANCHOR_GMAPPING_CSAIL
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
