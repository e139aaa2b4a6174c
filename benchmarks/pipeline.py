"""Wall time of ``slam-ann-pipeline`` (the default, or with overrides) and of each stage; JSON.

    python benchmarks/pipeline.py                          # the default pipeline, fresh folder
    python benchmarks/pipeline.py --out runs/bench         # keep the run folder
    python benchmarks/pipeline.py trials=2 duration_s=200  # pipeline overrides, a quick check

Runs the pipeline from scratch (``force=true``) in a temporary folder unless ``--out`` is given,
then prints ``{"total_s", "stages": {stage: seconds}, "target_s", "within_target", "threads",
"cpus", "config": {...}, "result": {...}}``. The target is the issue's: the default pipeline
under 10 minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

TARGET_S = 600.0  # issue: "the whole default pipeline under 10 minutes on 2 cores"


def compose_pipeline(out: Path, overrides: list[str]):
    """The pipeline's ``PipelineConfig`` for ``overrides`` (Hydra's compose API)."""
    from hydra import compose, initialize_config_module

    import slam_ann_training.pipeline  # noqa: F401 - registers the schema
    from slam_ann.cli.common import to_object

    with initialize_config_module(config_module="slam_ann_configs", version_base=None):
        cfg = compose("pipeline", overrides=[f"out={out}", "force=true", *overrides])
    return to_object(cfg)


def main(argv: list[str] | None = None) -> int:
    """Run the pipeline once and print the timings as JSON."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", help="run folder (default: a temporary folder, removed afterwards)")
    p.add_argument("overrides", nargs="*", help="pipeline overrides, e.g. trials=2")
    args = p.parse_args(argv)

    import torch

    from slam_ann_training.pipeline import run_pipeline
    from slam_ann_training.run import quiet_lightning

    quiet_lightning()
    with tempfile.TemporaryDirectory(prefix="slam-ann-pipeline-") as tmp:
        out = Path(args.out) if args.out else Path(tmp) / "run"
        cfg = compose_pipeline(out, ["progress=false", *args.overrides])
        t0 = time.perf_counter()
        res = run_pipeline(cfg, out)
        total = time.perf_counter() - t0
        ev = res.stages["evaluate"].outputs
        sim = res.stages["simulate"].outputs
    doc = {
        "benchmark": "pipeline",
        "total_s": round(total, 2),
        "stages": {n: round(r.wall_s, 2) for n, r in res.stages.items()},
        "evaluate_steps_s": {k: round(v, 2) for k, v in ev["timings_s"].items()},
        "target_s": TARGET_S,
        "within_target": total < TARGET_S,
        "threads": torch.get_num_threads(),
        "cpus": os.cpu_count(),
        "machine": platform.processor() or platform.machine(),
        "config": {
            "overrides": args.overrides,
            "widths": list(cfg.widths),
            "world": cfg.world.name,
            "sensor": cfg.sensor.name,
            "trials": cfg.trials,
            "particles": cfg.slam.particles,
            "scans": sim["scans"],
            "distance_m": round(sim["distance_m"], 1),
        },
        "result": {
            name: {
                "mapscore_overall": c["mapscore"]["overall"]["mean"],
                "mapscore_occupied": c["mapscore"]["occupied"]["mean"],
                "loop_closures": f"{c['loop_closures']['closed']}/{c['loop_closures']['total']}",
                "ate_rmse_m": c["ate_rmse"]["mean"],
            }
            for name, c in ev["conditions"].items()
        },
    }
    print(json.dumps(doc, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
