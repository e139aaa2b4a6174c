"""``slam-ann-simulate``: drive a simulated Turtlebot3 through a world and record the run.

    slam-ann-simulate world=<name|map.yaml> [route=<route.yaml>] sensor=<gazebo|lds01> \\
        duration_s=<float> seed=<int> out=<dir> [bag_format=ros1]

Writes ``<out>/bag/`` (ROS 2; ``bag_format=ros1``: ``<out>/run.bag``), ``<out>/gt_map.pgm`` +
``gt_map.yaml`` (map_server, world frame) and ``<out>/gt_trajectory.tum``. ``world`` is a config
group (``configs/world/``); a value that is a path to a map_server YAML is rewritten to
``world.name=map world.map=<absolute path>`` before Hydra sees it
(``slam_ann.cli.runs.normalise_overrides``).
"""

from __future__ import annotations

import sys
from pathlib import Path

import hydra
from omegaconf import DictConfig

from slam_ann.cli.common import cli_entry, progress, register_schema, run_app, to_object
from slam_ann.cli.runs import normalise_overrides, remove_failed_run
from slam_ann.device import resolve_device
from slam_ann.sim.config import SimulateAppConfig

register_schema("simulate_schema", SimulateAppConfig)


class _Bars:
    """One tqdm bar per simulation stage, over simulated seconds."""

    def __init__(self, enabled: bool):
        self.enabled = enabled
        self.bars: dict[str, object] = {}

    def __call__(self, stage: str, done: float, total: float) -> None:
        if not self.enabled:
            return
        bar = self.bars.get(stage)
        if bar is None:
            desc = {"drive": "driving", "scan": "ray casting"}.get(stage, stage)
            bar = progress(
                total=None if total != total else round(total, 1),
                desc=desc,
                unit="sim s",
                leave=False,
            )
            self.bars[stage] = bar
        bar.n = round(done, 1)
        bar.refresh()

    def close(self) -> None:
        for bar in self.bars.values():
            bar.close()


def simulate(cfg: DictConfig) -> dict[str, Path]:
    """The app's body: compose -> validate -> simulate -> record. Returns the written paths."""
    from slam_ann.sim.config import load_route
    from slam_ann.sim.record import simulate_run, write_run
    from slam_ann.sim.world import load_world

    out = Path(str(cfg.out))
    bars = _Bars(bool(cfg.progress))
    try:
        c: SimulateAppConfig = to_object(cfg)
        device = resolve_device(c.device)
        world = load_world(c.world)
        route = load_route(c.route) if c.route else None
        run = simulate_run(
            world, route, c.sensor, c.drive, c.duration_s, c.seed, c.start_stamp, device, bars
        )
        bars.close()
        paths = write_run(run, out, c.bag_format, c.world.resolution, c.world.margin)
    except BaseException:  # whatever failed, leave no run folder that holds only Hydra's files
        bars.close()
        remove_failed_run(out)
        raise
    log = run.log
    kind = "ROS 1 bag" if c.bag_format == "ros1" else "ROS 2 bag"
    ended = "route completed" if run.completed else f"stopped at duration_s={c.duration_s}"
    print(
        f"simulated {run.world.name}: {run.drive.duration:.1f} s, "
        f"{log.num_scans} scans, {run.truth.path_length()[-1]:.1f} m driven ({ended})"
    )
    print(f"wrote {paths['bag']} ({kind}: /scan /odom /ground_truth /tf)")
    print(f"wrote {paths['gt_map_image']} + {paths['gt_map'].name} (ground truth, world frame)")
    print(f"wrote {paths['gt_trajectory']} (TUM: true base pose per scan)")
    return paths


_task = run_app(simulate)


@hydra.main(version_base=None, config_path="pkg://slam_ann_configs", config_name="simulate")
def _hydra_main(cfg: DictConfig) -> None:
    _task(cfg)


@cli_entry
def main() -> None:
    """Console entry point (``slam-ann-simulate``)."""
    sys.argv = [sys.argv[0], *normalise_overrides(sys.argv[1:])]
    _hydra_main()


if __name__ == "__main__":
    main()
