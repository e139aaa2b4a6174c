"""``slam-ann-slam``: run the batched RBPF on a bag or CARMEN log and save maps and paths.

``slam-ann-slam input=<bag dir|.bag|.clf[.gz]> out=<dir> [slam=<config>] [slam.particles=N]
[trials=K] [corrector=<model.onnx>] [seed=S] [device=auto]`` writes ``<dir>/map.pgm`` +
``map.yaml``, ``trajectory.tum``, ``scans.csv`` and ``map.png`` for the best particle of trial 0,
``<dir>/trial_<k>/`` with the same for each trial when K > 1, ``slam.json`` (timings, counts) and
TensorBoard logs under ``<dir>/tensorboard``.
"""

from __future__ import annotations

import dataclasses
import gc
import logging
from dataclasses import dataclass, field
from pathlib import Path

import hydra
from omegaconf import DictConfig

from slam_ann.cli.common import cli_entry, register_schema, run_app, to_object
from slam_ann.cli.runs import launcher_threads
from slam_ann.errors import ConfigError
from slam_ann.io.config import InputConfig
from slam_ann.rbpf.batches import check_batch_pool, check_trial_batch
from slam_ann.rbpf.config import GMappingConfig

log = logging.getLogger("slam_ann.slam")


@dataclass(frozen=True)
class SlamAppConfig:
    """``slam-ann-slam``'s configuration (``configs/slam_app.yaml``).

    ``input``: the log; ``corrector``: an exported range corrector (``.onnx``) or a training
    checkpoint (``.ckpt``) applied to every beam first, or null; ``trials``: K filters (seeds
    ``seed .. seed+K-1``); ``trial_batch``: trials per RBPF batch (null: auto, 4 on CPU and all K
    on CUDA; ``slam_ann.rbpf.batches``: the results are the same, memory grows with the batch);
    ``batch_pool_mib``: auto batches on CPU take fewer trials where their map tiles would pass
    this many MiB (null: no limit);
    ``device``: auto|cpu|cuda; ``backend``: auto|native|torch|compile
    (see ``slam_ann.rbpf.filter.RBPF``); ``threads``: torch/OpenMP threads (null: torch's default);
    ``progress``: a progress bar; ``tensorboard``: write TensorBoard logs.
    """

    input: str = "???"
    out: str = "outputs/slam/${now:%Y-%m-%d_%H-%M-%S}"
    slam: GMappingConfig = field(default_factory=GMappingConfig)
    input_opts: InputConfig = field(default_factory=InputConfig)
    corrector: str | None = None
    trials: int = 1
    trial_batch: int | None = None
    batch_pool_mib: float | None = 512.0
    seed: int = 0
    device: str = "auto"
    backend: str = "auto"
    threads: int | None = None
    progress: bool = True
    tensorboard: bool = True

    def __post_init__(self) -> None:
        if self.trials < 1:
            raise ConfigError(f"trials must be >= 1, got {self.trials}")
        check_trial_batch(self.trial_batch)
        check_batch_pool(self.batch_pool_mib)
        if self.threads is not None and self.threads < 1:
            raise ConfigError(f"threads must be >= 1 or null, got {self.threads}")


register_schema("slam_app_schema", SlamAppConfig)


def release_memory() -> None:
    """Collect garbage, free the native kernels' per-thread scratch, and hand freed heap pages
    back to the OS (``slam_ann.heap.trim_heap``), so what the outputs allocate next starts from
    the live data, not from the filter's high-water mark."""
    from slam_ann.heap import trim_heap
    from slam_ann.rbpf import native

    gc.collect()
    native.release_scratch()
    trim_heap()


def run_slam(cfg: SlamAppConfig):
    """Load the log, apply the corrector, run the filter, save the results; returns the result."""
    import torch

    from slam_ann.device import resolve_device
    from slam_ann.gc_scope import frozen_survivors
    from slam_ann.io.open import open_log
    from slam_ann.rbpf.batches import run_trials
    from slam_ann.rbpf.kernels import check_cuda_graphs
    from slam_ann.rbpf.output import save_trials
    from slam_ann.sensor.apply import correct_log

    # A device the filter cannot run on is said before the log is read.
    check_cuda_graphs(cfg.slam, torch.device(resolve_device(cfg.device)))
    if cfg.threads is not None:
        torch.set_num_threads(cfg.threads)
    scan_log = open_log(cfg.input, cfg.input_opts)
    if cfg.corrector:
        scan_log = correct_log(scan_log, cfg.corrector)
    with frozen_survivors():  # the collector skips the modules and the log during the run
        result, _ = run_trials(cfg, scan_log, cfg.input, progress=cfg.progress)
    result.input_meta = scan_log.meta  # lands in slam.json as "input" (time offset etc.)
    # The filters' tile pools are gone and the log is done with: release it before the outputs
    # load matplotlib and render maps, so the process peak is the filter's, not filter + outputs.
    del scan_log
    release_memory()
    out = Path(cfg.out)
    save_trials(result, out)
    if cfg.tensorboard:
        write_tensorboard(result, out / "tensorboard")
    return result


# TensorBoard shows a map image a few hundred pixels wide: 1024 pixels keep the PNG small (and
# the figure light) for any map.
TENSORBOARD_MAP_PIXELS = 1024


def write_tensorboard(result, log_dir: Path) -> Path:
    """Per-scan Neff, best weight, match score, resampling and hill-climb rounds of trial 0, and
    every trial's map (the map preview's uint8 pixels: a float image of a building-sized map
    would hold over 100 MiB), through ``torch.utils.tensorboard``; returns ``log_dir``."""
    from slam_ann.io.map_server import preview_pixels
    from slam_ann.io.tensorboard import summary_writer

    with summary_writer(log_dir) as writer:
        for i, rec in enumerate(result.records):
            writer.add_scalar("slam/neff", float(rec.neff[0]), i)
            writer.add_scalar("slam/best_weight", float(rec.best_weight[0]), i)
            writer.add_scalar("slam/match_score", float(rec.match_score[0]), i)
            writer.add_scalar("slam/resampled", float(rec.resampled[0]), i)
            writer.add_scalar("slam/hill_climb_rounds", rec.rounds, i)
        for k in range(result.trials):
            img, _ = preview_pixels(result.trinary_map(k).occupancy, TENSORBOARD_MAP_PIXELS)
            writer.add_image(f"map/trial_{k}", img[::-1], 0, dataformats="HW")
    return Path(log_dir)


@cli_entry
@hydra.main(version_base=None, config_path="pkg://slam_ann_configs", config_name="slam_app")
@run_app
def main(cfg: DictConfig) -> None:
    """Console entry point ``slam-ann-slam``."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    app = to_object(cfg)
    hc = HydraConfig.get()
    if hc.mode == RunMode.MULTIRUN:
        # Each job writes into its own folder of the sweep (``out`` is the sweep's folder), with
        # one torch thread under a launcher that runs jobs side by side.
        app = dataclasses.replace(
            app, out=str(hc.runtime.output_dir), threads=launcher_threads(hc, app.threads)
        )
    result = run_slam(app)
    per_scan = 1000 * result.wall_time / max(1, result.processed)
    print(
        f"processed {result.processed} of {result.readings} scans in {result.wall_time:.1f} s "
        f"({per_scan:.1f} ms per processed scan); wrote {app.out}/map.yaml, trajectory.tum"
    )


if __name__ == "__main__":
    main()
