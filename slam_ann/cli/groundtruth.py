"""``slam-ann-groundtruth``: build a ground-truth map to score SLAM maps against.

    slam-ann-groundtruth method=world world=<name|map.yaml> out=<dir>
    slam-ann-groundtruth method=observed world=<name|map.yaml> input=<bag> out=<dir>
    slam-ann-groundtruth method=observed_processed world=<name|map.yaml> input=<bag> [slam=lds01] \
        out=<dir>
    slam-ann-groundtruth method=poses input=<bag|log> [poses=<trajectory.tum>] out=<dir>
    slam-ann-groundtruth method=slam input=<long multi-loop bag|log> slam.particles=100 out=<dir>

Methods (``method=auto`` picks ``observed`` for a world and a log with true poses, ``world`` for
a world alone, ``poses`` for a log with true poses (or ``poses=``), else ``slam``):

- ``world``: the simulator world's raster (every solid cell occupied, every reachable cell free);
- ``observed``: the world's raster restricted to the cells a noise-free laser saw from the log's
  true poses (``slam_ann.eval.groundtruth.observed_ground_truth``): what a map of that run could
  know, the default truth of ``slam-ann-evaluate gt=<world>``;
- ``observed_processed``: the same from only the scans the RBPF processes under ``slam``'s update
  gate, each beam as its map update uses it (no return: nothing;
  ``slam_ann.eval.groundtruth.observed_processed_ground_truth``): what the SLAM map can hold;
- ``poses``: the log's scans integrated at known poses (the log's ground truth or a TUM file)
  with GMapping's map update (``map_from_poses``);
- ``slam``: as the paper built its reference map: the best particle's map of the RBPF on a long
  multi-loop run, with many particles (``slam.particles``, default 100 here).

Writes ``<out>/gt_map.pgm`` + ``gt_map.yaml`` (map_server trinary), ``gt_map.png`` and
``groundtruth.json`` (method, source, cell counts); ``slam`` also ``trajectory.tum``.
"""

from __future__ import annotations

import json
import logging
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import hydra
import numpy as np
from omegaconf import DictConfig

from slam_ann.cli.common import cli_entry, register_schema, run_app, to_object
from slam_ann.cli.runs import normalise_overrides
from slam_ann.errors import ConfigError, DataError
from slam_ann.grid.spec import OccupancyMap
from slam_ann.io.config import InputConfig
from slam_ann.rbpf.config import GMappingConfig
from slam_ann.sim.config import MAP_WORLD, WorldConfig

log = logging.getLogger("slam_ann.groundtruth")

METHODS = ("auto", "world", "observed", "observed_processed", "poses", "slam")
OBSERVED = ("observed", "observed_processed")
# The world option a map path is loaded over (see normalise_world_overrides).
CARRIER_WORLD = "turtlebot3_world"


@dataclass(frozen=True)
class GroundTruthAppConfig:
    """``slam-ann-groundtruth``'s configuration (``configs/groundtruth.yaml``).

    ``method``: see the module doc. ``world``: the ``world`` config group (``world=<name>``, or
    ``world=<map.yaml>``, rewritten as for ``slam-ann-simulate``; its ``resolution`` and
    ``margin`` set the truth's grid) for ``world`` / ``observed``; ``input``: a log
    (``observed``, ``poses``, ``slam``); ``poses``: a TUM trajectory of the base for ``poses``
    (null: the log's ground truth), interpolated at the scan stamps. ``slam``: the RBPF parameters
    (``poses`` uses its cell size, ranges and ``occ_thresh``); ``seed``: the RBPF's seed.
    """

    method: str = "auto"
    world: WorldConfig | None = None
    input: str | None = None
    poses: str | None = None
    slam: GMappingConfig = field(default_factory=GMappingConfig)
    input_opts: InputConfig = field(default_factory=InputConfig)
    seed: int = 0
    device: str = "auto"
    backend: str = "auto"
    threads: int | None = None
    progress: bool = True
    out: str = "outputs/groundtruth/${now:%Y-%m-%d_%H-%M-%S}"

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ConfigError(f"method must be one of {list(METHODS)}, got {self.method!r}")
        needs_world = self.method in ("world", *OBSERVED)
        needs_input = self.method in (*OBSERVED, "poses", "slam")
        if needs_world and self.world is None:
            raise ConfigError(f"method={self.method} needs world=<name|map.yaml>")
        if needs_input and not self.input:
            raise ConfigError(f"method={self.method} needs input=<bag|log>")
        if self.method == "auto" and self.world is None and not self.input:
            raise ConfigError("give world=<name|map.yaml> and/or input=<bag|log>")
        if self.threads is not None and self.threads < 1:
            raise ConfigError(f"threads must be >= 1 or null, got {self.threads}")


register_schema("groundtruth_schema", GroundTruthAppConfig)


def _pick_method(cfg: GroundTruthAppConfig, scan_log) -> str:
    if cfg.method != "auto":
        return cfg.method
    has_truth = scan_log is not None and scan_log.gt_poses is not None
    if cfg.world is not None:
        return "observed" if has_truth else "world"
    return "poses" if (has_truth or cfg.poses) else "slam"


def _known_poses(cfg: GroundTruthAppConfig, scan_log) -> tuple[np.ndarray, str]:
    from slam_ann.io.tum import read_tum

    if cfg.poses:
        traj = read_tum(cfg.poses)
        lo, hi = traj.stamps[0], traj.stamps[-1]
        inside = (scan_log.stamps >= lo) & (scan_log.stamps <= hi)
        if not inside.all():
            raise DataError(
                f"{cfg.poses}: the trajectory spans {lo:.3f}..{hi:.3f} s but "
                f"{int((~inside).sum())} of {scan_log.num_scans} scans of {scan_log.source} lie "
                "outside it"
            )
        return traj.at(scan_log.stamps), f"poses from {cfg.poses}"
    if scan_log.gt_poses is None:
        raise DataError(
            f"{scan_log.source}: method=poses needs the log's ground-truth poses or "
            "poses=<trajectory.tum>; the log has none"
        )
    return scan_log.gt_poses, "the log's ground-truth poses"


def build_ground_truth(cfg: GroundTruthAppConfig) -> tuple[OccupancyMap, dict, object]:
    """The truth map ``(H, W)`` (1 occupied, 0 free, NaN unknown), a description, and the SLAM
    result for ``method=slam`` (else None)."""
    import torch

    from slam_ann.eval.groundtruth import (
        map_from_poses,
        observed_ground_truth,
        observed_processed_ground_truth,
    )
    from slam_ann.io.open import open_log
    from slam_ann.rbpf.result import gmapping_trinary
    from slam_ann.sim.world import load_world

    if cfg.threads is not None:
        torch.set_num_threads(cfg.threads)
    scan_log = open_log(cfg.input, cfg.input_opts) if cfg.input else None
    method = _pick_method(cfg, scan_log)
    info: dict = {
        "method": method,
        "world": None if cfg.world is None else cfg.world.name,
        "input": cfg.input,
    }
    result = None
    if method in ("world", *OBSERVED):
        world = load_world(cfg.world)  # a WorldConfig: built-in, corridor parameters or map
        info["source"] = f"world {world.name} ({world.source})"
        if method == "world":
            truth = world.rasterise(cfg.world.resolution, cfg.world.margin)
        else:
            if scan_log.gt_poses is None:
                raise DataError(
                    f"{scan_log.source}: method={method} needs ground-truth poses in the log; "
                    "use method=world"
                )
            res, margin = cfg.world.resolution, cfg.world.margin
            if method == "observed":
                truth = observed_ground_truth(world, scan_log, res, margin)
            else:
                truth, frames = observed_processed_ground_truth(
                    world, scan_log, cfg.slam, res, margin
                )
                info["processed_scans"] = int(len(frames))
    elif method == "poses":
        poses, where = _known_poses(cfg, scan_log)
        info["source"] = f"{scan_log.source} integrated at {where}"
        truth = map_from_poses(scan_log, poses, cfg.slam, backend=cfg.backend)
    else:
        from slam_ann.rbpf.filter import RBPF

        rbpf = RBPF(
            cfg.slam,
            scan_log.laser,
            scan_log.angles,
            trials=1,
            seed=cfg.seed,
            device=cfg.device,
            backend=cfg.backend,
        )
        log.info(
            "%s: %d scans; RBPF with %d particles (%s kernels)",
            scan_log.source,
            scan_log.num_scans,
            cfg.slam.particles,
            rbpf.backend,
        )
        result = rbpf.run(scan_log, progress=cfg.progress)
        truth = gmapping_trinary(result.maps[0], cfg.slam.occ_thresh)
        info["source"] = (
            f"best particle of {cfg.slam.particles} (seed {cfg.seed}) on {scan_log.source}"
        )
        info["processed_scans"] = int(result.processed)
    return truth, info, result


def write_ground_truth(truth: OccupancyMap, info: dict, out: Path, result=None) -> dict[str, Path]:
    """Write ``gt_map.pgm/.yaml``, ``gt_map.png``, ``groundtruth.json`` (and ``trajectory.tum``
    for a SLAM-built truth) into ``out``; returns the paths by kind."""
    from slam_ann.eval.groundtruth import truth_cells
    from slam_ann.io.atomic import write_text_atomic
    from slam_ann.io.map_server import save_map_png, write_map
    from slam_ann.io.tum import write_tum

    out.mkdir(parents=True, exist_ok=True)
    paths = {"gt_map": write_map(truth, out / "gt_map.yaml", mode="trinary")}
    traj = result.trajectories[0] if result is not None else None
    paths["preview"] = save_map_png(truth, out / "gt_map.png", traj, title=info["method"])
    if traj is not None:
        paths["trajectory"] = write_tum(out / "trajectory.tum", traj)
    doc = {**info, "cells": truth_cells(truth), "grid": truth.grid.to_dict()}
    paths["json"] = write_text_atomic(out / "groundtruth.json", json.dumps(doc, indent=2) + "\n")
    return paths


def groundtruth(cfg: DictConfig) -> dict[str, Path]:
    """The app's body: compose -> build -> write; returns the written paths."""
    app: GroundTruthAppConfig = to_object(cfg)
    t0 = time.perf_counter()
    truth, info, result = build_ground_truth(app)
    paths = write_ground_truth(truth, info, Path(app.out), result)
    occ = truth.occupancy
    print(
        f"{info['method']}: {info['source']}: {int(np.isfinite(occ).sum())} known cells "
        f"({int((occ == 1.0).sum())} occupied) on a {truth.grid.width} x {truth.grid.height} grid "
        f"of {truth.grid.resolution} m in {time.perf_counter() - t0:.1f} s; wrote {paths['gt_map']}"
    )
    return paths


_task = run_app(groundtruth)


@hydra.main(version_base=None, config_path="pkg://slam_ann_configs", config_name="groundtruth")
def _hydra_main(cfg: DictConfig) -> None:
    _task(cfg)


def normalise_world_overrides(overrides: list[str]) -> list[str]:
    """``world=<map.yaml>`` -> a map world, as ``slam-ann-simulate`` reads it.

    The ``world`` group is null by default here, and Hydra cannot set ``world.name`` on a null
    node, so a map path first selects a built-in option (``CARRIER_WORLD``, for its grid
    ``resolution`` and ``margin``) that ``world.name=map world.map=<path>`` then replace."""
    out = normalise_overrides(overrides)
    if any(o.startswith(f"world.name={MAP_WORLD}") for o in out) and not any(
        o.startswith("world=") for o in out
    ):
        out.insert(0, f"world={CARRIER_WORLD}")
    return out


@cli_entry
def main() -> None:
    """Console entry point ``slam-ann-groundtruth`` (see the module docstring)."""
    sys.argv = [sys.argv[0], *normalise_world_overrides(sys.argv[1:])]
    _hydra_main()


if __name__ == "__main__":
    main()
