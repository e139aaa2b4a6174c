"""Benchmark the robot-side corrector and the bag corrector; prints one JSON object.

- Median latency of ``OnnxRangeCorrector.correct`` (onnxruntime, one thread, I/O binding) for one
  360-beam scan and for one reading; the same for the torch module (eager, ``torch.no_grad``,
  one thread) and for a plain ``InferenceSession.run`` on the same graph (default session
  options and ours). Target: one scan under 20 us median with onnxruntime on one thread.
- Bag correction throughput (scans/s) of ``slam_ann.io.bag_rewrite.correct_bag`` on a simulated
  bag (360 beams with intensities, odometry, ground truth and /tf).

Latencies: ``--calls`` timed calls after ``--warmup`` untimed ones, each timed alone with
``time.perf_counter_ns``; median and 10th/90th percentiles, in microseconds.

    python benchmarks/runtime.py                          # H=20, 20,000 calls, a 2,000-scan bag
    python benchmarks/runtime.py --calls 3000 --scans 300  # a quick look
    python benchmarks/runtime.py --checkpoint runs/h20/model.ckpt --format ros1
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from slam_ann.geometry import wrap_angle
from slam_ann.io.bag_rewrite import correct_bag
from slam_ann.io.log import LaserInfo, ScanLog
from slam_ann.io.rosbag import write_bag
from slam_ann.runtime import OnnxRangeCorrector
from slam_ann.sensor.corrector import CorrectorInfo, load_corrector
from slam_ann.sensor.corrector import RangeCorrector as TorchCorrector
from slam_ann_export.onnx_export import export_corrector

BAND = (0.12, 3.5)  # m, LDS-01


def synthetic_model(hidden: int, seed: int) -> TorchCorrector:
    """A corrector shaped like an LM-trained one (|W1| ~ 15 on [-1, 1] inputs), LDS-01 band;
    latency does not depend on the weights' values."""
    g = torch.Generator().manual_seed(seed)
    info = CorrectorInfo(hidden=hidden, profile="lds01", range_min=BAND[0], range_max=BAND[1])
    m = TorchCorrector(hidden, info=info)
    with torch.no_grad():
        m.hidden.weight.copy_(torch.randn(hidden, 1, generator=g) * 15)
        m.hidden.bias.copy_(torch.randn(hidden, generator=g) * 15)
        m.output.weight.copy_(torch.randn(1, hidden, generator=g) * 0.5)
        m.output.bias.copy_(torch.randn(1, generator=g) * 0.1)
        m.set_normalisation(torch.tensor([[0.19], [3.45]]), torch.tensor([0.2, 3.4]))
    return m.eval()


def latency_us(fn: Callable[[], object], calls: int, warmup: int) -> dict[str, float]:
    """Median and 10th/90th percentile of ``calls`` single timed calls, microseconds."""
    for _ in range(warmup):
        fn()
    t = np.empty(calls, dtype=np.int64)
    clock = time.perf_counter_ns
    for i in range(calls):
        t0 = clock()
        fn()
        t[i] = clock() - t0
    q = np.percentile(t, [10, 50, 90]) / 1e3
    return {
        "median": round(float(q[1]), 3),
        "p10": round(float(q[0]), 3),
        "p90": round(float(q[2]), 3),
    }


def scan(beams: int, seed: int) -> np.ndarray:
    """``(beams,)`` float32 readings as an LDS-01 gives them (10 % dropouts at 0.0)."""
    rng = np.random.default_rng(seed)
    r = rng.uniform(0.1, 3.6, beams).astype(np.float32)
    r[rng.random(beams) < 0.1] = 0.0
    return r


def simulated_log(T: int, beams: int, seed: int) -> ScanLog:
    """A ``T``-scan log with odometry and ground truth for the bag benchmark."""
    rng = np.random.default_rng(seed)
    ranges = np.stack([scan(beams, seed + t) for t in range(T)])
    odom = np.cumsum(rng.normal(0, 0.02, (T, 3)), axis=0)
    odom[:, 2] = wrap_angle(odom[:, 2])
    laser = LaserInfo(
        range_min=BAND[0],
        range_max=BAND[1],
        time_increment=0.2 / beams,
        scan_time=0.2,
        mount=(-0.032, 0.0, 0.0),
        profile="lds01",
    )
    return ScanLog(
        stamps=1.7e9 + 0.2 * np.arange(T),
        ranges=ranges,
        angles=np.linspace(0, 2 * np.pi, beams, endpoint=False),
        odom=odom,
        laser=laser,
        gt_poses=odom.copy(),
        intensities=rng.uniform(0, 4000, (T, beams)).astype(np.float32),
    )


def main() -> None:
    """Run the benchmark and print its JSON."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--hidden", type=int, default=20)
    p.add_argument("--checkpoint", default=None, help="a trained checkpoint (default: synthetic)")
    p.add_argument("--beams", type=int, default=360)
    p.add_argument("--calls", type=int, default=20_000)
    p.add_argument("--warmup", type=int, default=2_000)
    p.add_argument("--threads", type=int, default=1, help="onnxruntime and torch threads")
    p.add_argument("--fold", default="output", choices=["output", "all", "none"])
    p.add_argument("--scans", type=int, default=2_000, help="scans in the simulated bag")
    p.add_argument("--format", default="ros2", choices=["ros2", "ros1"])
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args()

    import onnxruntime as ort

    torch.set_num_threads(a.threads)
    model = load_corrector(a.checkpoint) if a.checkpoint else synthetic_model(a.hidden, a.seed)
    r = scan(a.beams, a.seed)
    one = r[:1].copy()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        exported = export_corrector(model, tmp / "model.onnx", fold=a.fold, sidecar=False)
        rc = OnnxRangeCorrector.from_onnx(exported.path, threads=a.threads)
        plain = ort.InferenceSession(str(exported.path), providers=["CPUExecutionProvider"])
        ours = rc._session
        feed, feed1 = {"ranges": r[:, None]}, {"ranges": one[:, None]}
        rt, rt1 = torch.from_numpy(r), torch.from_numpy(one)
        lat = {
            "onnxruntime_correct_scan": latency_us(lambda: rc.correct(r), a.calls, a.warmup),
            "onnxruntime_correct_reading": latency_us(lambda: rc.correct(one), a.calls, a.warmup),
            "onnxruntime_plain_session_run_scan": latency_us(
                lambda: plain.run(None, feed), a.calls, a.warmup
            ),
            "onnxruntime_tuned_session_run_scan": latency_us(
                lambda: ours.run(None, feed), a.calls, a.warmup
            ),
            "onnxruntime_tuned_session_run_reading": latency_us(
                lambda: ours.run(None, feed1), a.calls, a.warmup
            ),
            "torch_eager_correct_scan": latency_us(lambda: model.correct(rt), a.calls, a.warmup),
            "torch_eager_correct_reading": latency_us(
                lambda: model.correct(rt1), a.calls, a.warmup
            ),
        }

        log = simulated_log(a.scans, a.beams, a.seed)
        src = write_bag(tmp / ("in.bag" if a.format == "ros1" else "in"), log, fmt=a.format)
        dst = tmp / ("out.bag" if a.format == "ros1" else "out")
        res = correct_bag(src, dst, rc)
        size = sum(f.stat().st_size for f in src.rglob("*")) if src.is_dir() else src.stat().st_size

    scan_us = lat["onnxruntime_correct_scan"]["median"]
    print(
        json.dumps(
            {
                "benchmark": "runtime",
                "hidden": model.hidden_size,
                "beams": a.beams,
                "threads": a.threads,
                "fold": a.fold,
                "nodes": list(exported.nodes),
                "parity_max_abs_diff_m": exported.parity.max_abs_diff,
                "latency_us": lat,
                "scan_target_us": 20.0,
                "scan_meets_target": scan_us < 20.0,
                "reading_ns_per_beam_in_scan": round(1e3 * scan_us / a.beams, 2),
                "bag": {
                    "format": a.format,
                    "scans": res.scans,
                    "messages": res.messages,
                    "bytes": size,
                    "seconds": round(res.seconds, 3),
                    "scans_per_s": round(res.scans_per_s, 1),
                    "messages_per_s": round(res.messages / res.seconds, 1),
                },
                "env": {
                    "python": platform.python_version(),
                    "machine": platform.machine(),
                    "cpus": os.cpu_count(),
                    "onnxruntime": ort.__version__,
                    "torch": torch.__version__,
                    "numpy": np.__version__,
                },
                "calls": a.calls,
                "warmup": a.warmup,
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
