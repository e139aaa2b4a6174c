"""K trials run as consecutive batches of trials, merged into one ``SlamResult``.

Trial ``k`` draws from its own counter-based stream (seed ``seed + k``), so any split of the K
trials into consecutive batches gives the same per-trial maps, paths and per-scan records as one
batch of K (``tests/unit/rbpf/test_rbpf_batches.py``). A split changes only memory and speed:
trials share no map tiles, so a batch's tile pool grows with its trials; on CPU a few trials
already keep every core busy; on CUDA one batch of all K fills the device.

``trial_batch`` (an app option): null = auto, or a number of trials per batch. Auto on CPU takes
``CPU_TRIAL_BATCH`` trials per batch, fewer where their tiles would pass ``batch_pool_mib`` (null:
no limit): the first batch is sized from the log's map extent (``POOL_PER_FULL_MAP`` full maps
per trial), later ones from what earlier trials measured where that is more. On CUDA auto is all
K in one batch. The measurements behind both constants: docs/benchmarks.md ("Memory").
"""

from __future__ import annotations

import gc
from dataclasses import replace
from types import SimpleNamespace

import numpy as np

from slam_ann.errors import ConfigError
from slam_ann.grid.packed import PackedMaps
from slam_ann.rbpf.result import ScanRecord, SlamResult

#: Trials per batch on CPU with ``trial_batch: null``: per-trial filter time is flat from 3 trials
#: per batch on, and smaller batches cost more CPU (docs/benchmarks.md).
CPU_TRIAL_BATCH = 4
#: A trial's tile-pool peak in full maps of the log's extent (``tiles_per_map`` x 4 KiB), before
#: a batch has measured it: above what every measured log took (docs/benchmarks.md), so a first
#: batch errs on the small side.
POOL_PER_FULL_MAP = 3.0


def check_trial_batch(value: int | None) -> None:
    """Raise ``ConfigError`` unless ``value`` is null or a positive number of trials."""
    if value is not None and (isinstance(value, bool) or int(value) != value or value < 1):
        raise ConfigError(f"trial_batch must be >= 1 or null (auto), got {value!r}")


def check_batch_pool(value: float | None) -> None:
    """Raise ``ConfigError`` unless ``value`` (MiB) is null or positive."""
    if value is not None and (isinstance(value, bool) or not value > 0):
        raise ConfigError(f"batch_pool_mib must be > 0 or null (no limit), got {value!r}")


def batch_size(
    left: int,
    trial_batch: int | None,
    device: str,
    pool_budget_mib: float | None = None,
    trial_pool_bytes: float = 0.0,
) -> int:
    """Trials in the next batch, ``left`` trials still to run: ``trial_batch`` if given; auto
    (null) on CUDA all of them; auto on CPU ``CPU_TRIAL_BATCH``, fewer (at least 1) where
    ``trial_pool_bytes`` (one trial's expected tile-pool peak) times the count would pass
    ``pool_budget_mib`` (null: no limit)."""
    check_trial_batch(trial_batch)
    check_batch_pool(pool_budget_mib)
    if trial_batch is not None:
        size = int(trial_batch)
    elif not str(device).startswith("cpu"):
        size = left
    else:
        size = CPU_TRIAL_BATCH
        if pool_budget_mib is not None and trial_pool_bytes > 0:
            size = min(size, int(pool_budget_mib * 2**20 // trial_pool_bytes))
    return max(1, min(size, left))


def full_map_bytes(grid) -> int:
    """Bytes of one map's tiles covering all of ``grid`` (a ``GridSpec``)."""
    from slam_ann.grid.cells import tiles_for
    from slam_ann.grid.pool import TILE_BYTES

    tw, th = tiles_for(grid.width, grid.height)
    return tw * th * TILE_BYTES


def merge_results(parts: list[SlamResult]) -> SlamResult:
    """One ``SlamResult`` of consecutive batches ``parts`` (trials in order): per-trial lists
    concatenated, per-scan records joined trial-wise (every batch processes the same scans: the
    gate reads only odometry), timings and wall time summed, and the memory accounting of the
    batch whose pool peaked highest, with the batch sizes (``trial_batches``). ``grid`` is the
    first batch's (each trial's map carries its own crop, which no split changes). Packed maps
    (``PackedMaps``) are joined packed; plain lists are concatenated."""
    if len(parts) == 1:
        return parts[0]
    first = parts[0]
    frames = [r.frame for r in first.records]
    for p in parts[1:]:
        if [r.frame for r in p.records] != frames:
            raise RuntimeError("internal error: trial batches processed different scans")
    records = []
    for i, r in enumerate(first.records):
        rs = [p.records[i] for p in parts]
        records.append(
            ScanRecord(
                frame=r.frame,
                stamp=r.stamp,
                neff=np.concatenate([x.neff for x in rs]),
                resampled=np.concatenate([x.resampled for x in rs]),
                best_weight=np.concatenate([x.best_weight for x in rs]),
                match_score=np.concatenate([x.match_score for x in rs]),
                accepted=np.concatenate([x.accepted for x in rs]),
                # hill-climb rounds run until the batch's last particle stops: the max over
                # batches is what one batch of all trials runs
                rounds=max(x.rounds for x in rs),
            )
        )
    timings: dict[str, float] = {}
    for p in parts:
        for key, value in p.timings.items():
            timings[key] = timings.get(key, 0.0) + value
    peak = max(parts, key=lambda p: p.memory.get("peak_bytes", 0))
    memory = {**peak.memory, "trial_batches": [p.trials for p in parts]}
    return replace(
        first,
        trajectories=[t for p in parts for t in p.trajectories],
        maps=(
            PackedMaps.join(p.maps for p in parts)
            if any(isinstance(p.maps, PackedMaps) for p in parts)
            else [m for p in parts for m in p.maps]
        ),
        best_particles=np.concatenate([np.asarray(p.best_particles) for p in parts]),
        records=records,
        timings=timings,
        wall_time=sum(p.wall_time for p in parts),
        seeds=[s for p in parts for s in p.seeds],
        memory=memory,
    )


def run_trials(cfg, scan_log, name: str, progress: bool = False) -> tuple[SlamResult, str]:
    """Run ``cfg.trials`` trials (seeds ``cfg.seed + k``) on ``scan_log`` in batches of
    ``batch_size`` (``cfg.trial_batch``; auto within ``cfg.batch_pool_mib``), one ``RBPF`` at a
    time, each released before the next is built; returns the merged result and the kernels'
    backend. Each batch's maps are packed (``slam_ann.grid.packed``) as it finishes, so the
    finished trials' maps held next to the next batch's pool, and all K while the outputs are
    written, take ~1/50 of their float32 size; ``result.maps[k]`` unpacks trial ``k`` exactly.
    ``cfg``: any app config with ``slam``, ``trials``, ``seed``, ``device``, ``backend``,
    ``trial_batch`` and ``batch_pool_mib``."""
    from slam_ann.device import resolve_device
    from slam_ann.rbpf.build import build_rbpf
    from slam_ann.rbpf.extent import extent_from_log

    device = resolve_device(cfg.device)
    trial_batch = getattr(cfg, "trial_batch", None)
    budget = getattr(cfg, "batch_pool_mib", None)
    # The extent every batch's filter would compute from the log (the same grid), once.
    grid = extent_from_log(scan_log, cfg.slam)
    trial_pool = POOL_PER_FULL_MAP * full_map_bytes(grid)
    parts: list[SlamResult] = []
    backend = ""
    first = 0
    while first < cfg.trials:
        count = batch_size(cfg.trials - first, trial_batch, device, budget, trial_pool)
        sub = SimpleNamespace(
            slam=cfg.slam,
            trials=count,
            seed=cfg.seed + first,
            device=cfg.device,
            backend=cfg.backend,
        )
        label = (
            name
            if count == cfg.trials
            else f"{name} (trials {first}-{first + count - 1} of {cfg.trials})"
        )
        rbpf = build_rbpf(sub, scan_log, label, grid=grid)
        backend = rbpf.backend
        part = rbpf.run(scan_log, progress=progress)
        parts.append(replace(part, maps=PackedMaps.of(part.maps)))
        del part
        # the batch's pool goes before the next one's grows (its pages are unmapped with it);
        # the kernels' per-thread scratch stays: the next batch needs the same sizes
        del rbpf
        gc.collect()
        first += count
        # a trial whose pool peaked above the estimate makes the batches after it smaller; one
        # below does not make them larger: the trials of a batch peak at different scans, so a
        # batch's peak over its trials under-predicts a larger batch (docs/benchmarks.md)
        measured = max(p.memory.get("peak_bytes", 0) / p.trials for p in parts)
        trial_pool = max(trial_pool, measured)
    return merge_results(parts), backend
