"""The tensor RBPF on a device, in one short run: wall time, operations and host synchronisations
per processed scan, peak device memory and trial 0's ATE against the CPU tensor path's; JSON.

    bash benchmarks/gpu_check.sh                 # on a machine with CUDA: pytest -m gpu, then this
    python benchmarks/gpu_check.py --dry-run     # the same steps on the CPU, small K and log

Input: the first ``--readings`` laser readings of MIT CSAIL (``--csail``, default
``../shared/datasets/mit-csail.clf.gz``; a device machine gets only the repository's tree, so
copy the file in and pass its path), ``slam=gmapping_carmen``, ``time_offset: 0.0``.

Steps, in order (each prints one JSON line to stderr as it ends; the whole report goes to
stdout):

1. ``reference``: ``slam-ann-slam ... device=cpu backend=torch trials=1``, the CPU tensor path;
2. ``run`` per K in ``--trials``: ``slam-ann-slam ... device=<device> backend=torch trials=K``,
   each measured as a whole process (wall, CPU, peak RSS: ``benchmarks/_process.py``), with
   trial 0's ATE against the reference poses and its difference from step 1's;
3. ``count`` per K: the same filter in this process over the first ``--count-readings``
   readings under a ``TorchDispatchMode`` (``benchmarks/tensor_ops.py``): aten operations per
   processed scan, the host-synchronising ones among them (``HOST_SYNC_OPS``: a value the host
   must read), on CUDA also the synchronisations ``torch.cuda.set_sync_debug_mode`` reports, and
   the device's peak allocated memory.

Steps 2 and 3 run twice per K: eager, and with ``slam.cuda_graphs=true`` (each scan match one
replayed CUDA graph, ``slam_ann.rbpf.graphs``). A dry run on the CPU skips the graph processes
(the option needs CUDA) and counts the graph path's static buffers uncaptured.
"""

from __future__ import annotations

import argparse
import gzip
import json
import sys
import tempfile
import time
import warnings
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from _process import measure_process  # noqa: E402
from parity import CSAIL, CSAIL_REFERENCE  # noqa: E402
from tensor_ops import OpCounter  # noqa: E402

#: aten operations whose result the host must read, so each one waits for the device.
HOST_SYNC_OPS = ("_local_scalar_dense", "nonzero", "masked_select", "unique", "_unique2", "equal")
PRESET = "gmapping_carmen"
LASER_TAGS = ("FLASER", "ROBOTLASER1")


def cut_log(src: Path, readings: int, dst: Path) -> Path:
    """The CARMEN log ``src`` up to its ``readings``-th laser line, written to ``dst``."""
    opener = gzip.open if src.suffix == ".gz" else open
    n = 0
    with opener(src, "rt") as fin, open(dst, "w") as fout:
        for line in fin:
            fout.write(line)
            n += line.split(" ", 1)[0] in LASER_TAGS
            if n >= readings:
                break
    return dst


def slam_process(
    log: Path, out: Path, device: str, trials: int, particles: int, graphs: bool = False
) -> dict:
    """One ``slam-ann-slam`` process (``graphs``: with ``slam.cuda_graphs=true``); its figures
    and trial 0's ATE (m) against the reference."""
    cmd = [
        str(Path(sys.executable).with_name("slam-ann-slam")),
        f"input={log}",
        f"out={out}",
        f"slam={PRESET}",
        f"slam.particles={particles}",
        "input_opts.time_offset=0.0",
        f"device={device}",
        "backend=torch",
        f"trials={trials}",
        "progress=false",
        "tensorboard=false",
        f"slam.cuda_graphs={str(graphs).lower()}",
    ]
    with open(out.with_suffix(".log"), "w") as fh:
        code, usage = measure_process(cmd, fh, fh)
    if code != 0:
        tail = out.with_suffix(".log").read_text()[-1500:]
        raise SystemExit(f"error: slam-ann-slam failed ({out.with_suffix('.log')}):\n{tail}")
    summary = json.loads((out / "slam.json").read_text())
    return {"process": usage, "processed": summary.get("processed"), "ate_m": trial0_ate(out)}


def trial0_ate(out: Path) -> float | None:
    """Trial 0's ATE RMSE (m) against MIT CSAIL's reference poses; None without the file."""
    from slam_ann.eval.trajectory_metrics import ate
    from slam_ann.io.reference import read_reference_trajectory
    from slam_ann.io.tum import read_tum

    if not CSAIL_REFERENCE.is_file():
        return None
    ref = read_reference_trajectory(CSAIL_REFERENCE)
    est = read_tum(out / "trajectory.tum")
    return ate(est, ref, max_dt=0.05, align="se2", interpolate_reference=True).rmse


def count(log, device: str, trials: int, particles: int, graphs: bool = False) -> dict:
    """Operations, host synchronisations and peak device memory of the filter over ``log``;
    ``graphs``: the scan match from ``slam_ann.rbpf.graphs`` (captured on CUDA; on the CPU the
    same buffers run uncaptured, so a dry run goes through every step)."""
    import torch

    from slam_ann.rbpf.filter import RBPF
    from slam_ann.rbpf.graphs import GraphedMatch
    from slam_ann.rbpf.presets import slam_config

    cuda = torch.device(device).type == "cuda"
    cfg = slam_config(PRESET, particles=particles, cuda_graphs=graphs and cuda)
    rbpf = RBPF(cfg, log.laser, log.angles, trials=trials, seed=0, device=device, backend="torch")
    if graphs and not cuda:
        rbpf.kernels.compact = False  # the masked climb, as on CUDA
        rbpf.kernels.graphs = GraphedMatch(rbpf.kernels, capture=False)
    if cuda:
        torch.cuda.reset_peak_memory_stats(rbpf.device)
        torch.cuda.set_sync_debug_mode("warn")
    counter = OpCounter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with counter.mode:
            result = rbpf.run(log)
    if cuda:
        torch.cuda.set_sync_debug_mode("default")
    processed = max(result.processed, 1)
    syncs = sum(counter.by_op.get(op, 0) for op in HOST_SYNC_OPS)
    reported = [w for w in caught if "synchroniz" in str(w.message).lower()]
    return {
        "trials": trials,
        "cuda_graphs": graphs,
        "graphs_captured": rbpf.kernels.graphs.captures if graphs else None,
        "update_graphs_captured": (
            rbpf.kernels.update.captures if graphs and rbpf.kernels.update else None
        ),
        "update_eager_finishes": (
            rbpf.kernels.update.eager_finishes if graphs and rbpf.kernels.update else None
        ),
        "readings": log.num_scans,
        "processed": result.processed,
        "ops_per_processed_scan": round(sum(counter.by_stage.values()) / processed, 1),
        "host_sync_ops_per_processed_scan": round(syncs / processed, 2),
        "cuda_reported_syncs_per_processed_scan": (
            round(len(reported) / processed, 2) if cuda else None
        ),
        "peak_device_mib": (torch.cuda.max_memory_allocated(rbpf.device) / 2**20 if cuda else None),
    }


def emit(report: dict, step: str, row: dict) -> None:
    """Record ``row`` under ``step`` and print it as one JSON line to stderr."""
    report["steps"].append({"step": step, **row})
    print(json.dumps({"step": step, **row}), file=sys.stderr, flush=True)


def main() -> None:
    """Run every step; print the JSON report."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--dry-run", action="store_true", help="the CPU device, K 1 and 2, 120 readings"
    )
    ap.add_argument("--device", default="cuda")
    ap.add_argument("--trials", type=int, nargs="+", default=[1, 10, 100])
    ap.add_argument("--particles", type=int, default=30)
    ap.add_argument("--readings", type=int, default=1000)
    ap.add_argument("--count-readings", type=int, default=300)
    ap.add_argument("--csail", type=Path, default=CSAIL)
    ap.add_argument("--work", type=Path, default=None, help="folder for the runs (default: temp)")
    args = ap.parse_args()
    if args.dry_run:
        args.device, args.trials = "cpu", [1, 2]
        args.readings, args.count_readings = 120, 120
    if not args.csail.is_file():
        raise SystemExit(f"error: --csail: {args.csail}: file not found")
    import torch

    if args.device.startswith("cuda") and not torch.cuda.is_available():
        raise SystemExit(f"error: --device {args.device}: torch sees no CUDA device here")
    from slam_ann.io.carmen import read_carmen

    work = args.work or Path(tempfile.mkdtemp(prefix="slam-ann-gpu-"))
    work.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    report: dict = {
        "device": args.device,
        "device_name": torch.cuda.get_device_name(args.device) if args.device != "cpu" else "cpu",
        "dry_run": args.dry_run,
        "input": str(args.csail),
        "readings": args.readings,
        "particles": args.particles,
        "steps": [],
    }
    log_path = cut_log(args.csail, args.readings, work / "csail.clf")
    ref = slam_process(log_path, work / "reference_cpu", "cpu", 1, args.particles)
    emit(report, "reference", ref)
    cuda = args.device.startswith("cuda")
    for k in args.trials:
        for graphs in (False, True):
            step = f"run K={k}" + (" cuda_graphs" if graphs else "")
            if graphs and not cuda:
                emit(report, step, {"skipped": "slam.cuda_graphs needs a CUDA device"})
                continue
            run_dir = work / (f"run_k{k}" + ("_graphs" if graphs else ""))
            row = slam_process(log_path, run_dir, args.device, k, args.particles, graphs)
            wall = row["process"]["wall_s"]
            row["wall_per_processed_scan_ms"] = 1000 * wall / max(row["processed"] or 1, 1)
            if row["ate_m"] is not None and ref["ate_m"] is not None:
                row["ate_minus_cpu_m"] = row["ate_m"] - ref["ate_m"]
            emit(report, step, row)
    short = read_carmen(
        cut_log(args.csail, args.count_readings, work / "short.clf"), time_offset=0.0
    )
    for k in args.trials:
        for graphs in (False, True):
            step = f"count K={k}" + (" cuda_graphs" if graphs else "")
            emit(report, step, count(short, args.device, k, args.particles, graphs))
    report["wall_s"] = time.perf_counter() - t0
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
