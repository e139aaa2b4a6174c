"""``slam-ann-calibrate``: record a wall-calibration table in simulation.

    slam-ann-calibrate sensor=<gazebo|lds01> seed=<int> out=<dir> [device=auto] \\
        [calibration.distances=grid|heldout|both] [calibration.readings_per_distance=N]

Writes ``<out>/calibration.csv`` (or ``.parquet``) with its ``calibration.json`` sidecar and, with
``calibration.write_heldout`` (default), ``<out>/heldout.csv`` + ``heldout.json``: the held-out
distances 0.15, 0.25, ..., 3.45 m, an independent draw, which training finds next to the table.
"""

from __future__ import annotations

from pathlib import Path

import hydra
from omegaconf import DictConfig

from slam_ann.cli.common import cli_entry, register_schema, run_app, to_object
from slam_ann.cli.runs import remove_failed_run
from slam_ann.device import resolve_device
from slam_ann.sim.config import CalibrateAppConfig

register_schema("calibrate_schema", CalibrateAppConfig)


def calibrate(cfg: DictConfig) -> dict[str, Path]:
    """The app's body: compose -> simulate the protocol -> write the table(s)."""
    from slam_ann.io.calibration import sidecar_path, write_calibration_table
    from slam_ann.sim.calibration import simulate_calibration

    out = Path(str(cfg.out))
    written: dict[str, Path] = {}
    try:
        c: CalibrateAppConfig = to_object(cfg)
        resolve_device(c.device)  # checked like every app's; the draws run on the CPU (schema)
        suffix = ".parquet" if c.calibration.format == "parquet" else ".csv"
        table = simulate_calibration(c.sensor, c.calibration, c.seed, "main")
        written["calibration"] = write_calibration_table(table, out / f"calibration{suffix}")
        if c.calibration.write_heldout and c.calibration.distances != "heldout":
            held = simulate_calibration(c.sensor, c.calibration, c.seed, "heldout")
            written["heldout"] = write_calibration_table(held, out / f"heldout{suffix}")
    except BaseException:  # whatever failed, no half of the tables and no empty run folder
        for p in written.values():
            p.unlink(missing_ok=True)
            sidecar_path(p).unlink(missing_ok=True)
        remove_failed_run(out)
        raise
    cal = c.calibration
    for name, path in written.items():
        d = cal.selected_distances() if name == "calibration" else cal.heldout_distances()
        print(
            f"wrote {path} + {sidecar_path(path).name} ({c.sensor.name}, {len(d)} distances "
            f"{d[0]:g}..{d[-1]:g} m, {cal.readings_per_distance} readings each)"
        )
    return written


_task = run_app(calibrate)


@cli_entry
@hydra.main(version_base=None, config_path="pkg://slam_ann_configs", config_name="calibrate")
def main(cfg: DictConfig) -> None:
    """Console entry point (``slam-ann-calibrate``)."""
    _task(cfg)


if __name__ == "__main__":
    main()
