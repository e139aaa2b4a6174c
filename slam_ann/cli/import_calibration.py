"""``slam-ann-import-calibration``: a real wall-calibration recording -> a calibration table.

    slam-ann-import-calibration bag=<bag> spans=<spans.csv> out=<dir>
    slam-ann-import-calibration bag=wall.bag spans=spans.csv out=data beams=[358,359,0,1,2]
    slam-ann-import-calibration bag=wall2 spans=spans2.csv out=data name=heldout

Reads the scans of ``bag`` (a ROS 1 ``.bag`` or a ROS 2 bag; no odometry needed) and, for every
span of ``spans`` (CSV ``start,end,true_distance`` in bag time, or ``start_rel,end_rel,
true_distance`` in seconds after the first scan), one row per scan and beam: the table
``slam-ann-calibrate`` makes in simulation (``slam_ann.io.calibration_import``). Writes
``<out>/<name>.csv`` (or ``.parquet``) and its ``<name>.json`` sidecar, each under a temporary
name renamed into place; ``slam-ann-train data.path=<out>/calibration.csv`` trains on it (and
finds ``heldout.csv`` next to it). Prints one summary line; a bad input prints one ``error:``
line and exits 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from slam_ann.cli.common import cli_entry, register_schema, run_app, to_object
from slam_ann.errors import ConfigError

FORMATS = ("csv", "parquet")
USAGE = "slam-ann-import-calibration bag=<bag> spans=<spans.csv> out=<dir>"
#: The primary config (configs/import_calibration.yaml).
CONFIG = "import_calibration"


@dataclass(frozen=True)
class ImportCalibrationAppConfig:
    """``slam-ann-import-calibration`` (``configs/import_calibration.yaml``).

    ``bag``: the recording (ROS 1 ``.bag``, ROS 2 bag folder, ``.db3`` or ``.mcap``); ``spans``:
    the spans CSV; ``out``: the folder for ``<name>.<format>`` + ``<name>.json`` (``name``
    ``calibration``, or ``heldout`` for a held-out recording; ``format`` ``csv`` | ``parquet``).
    ``scan_topic``: the LaserScan topic; ``beams``: beam indices to take from each scan (LDS-01:
    0 looks straight ahead, 359 one degree to its right); ``max_beam_angle_deg``: the largest
    angle off the wall normal a beam may have; ``profile`` and ``unit``: the sensor profile name
    and unit id written into the table; ``overwrite``: replace an existing table.
    """

    bag: str = "???"
    spans: str = "???"
    out: str = "???"
    name: str = "calibration"
    format: str = "csv"
    scan_topic: str = "/scan"
    beams: tuple[int, ...] = (0,)
    max_beam_angle_deg: float = 60.0
    profile: str = "lds01"
    unit: int = 0
    overwrite: bool = False

    def __post_init__(self) -> None:
        if self.format not in FORMATS:
            raise ConfigError(f"format must be one of {list(FORMATS)}, got {self.format!r}")
        if not self.name or Path(self.name).name != self.name or self.name in (".", ".."):
            raise ConfigError(f"name must be a plain file stem (no folder), got {self.name!r}")
        if not self.beams:
            raise ConfigError("beams must name at least one beam index, got []")
        if any(b < 0 for b in self.beams):
            raise ConfigError(f"beams must be indices >= 0, got {list(self.beams)}")
        if not 0 < self.max_beam_angle_deg < 90:
            raise ConfigError(
                f"max_beam_angle_deg must be in (0, 90), got {self.max_beam_angle_deg}"
            )

    @property
    def table_path(self) -> Path:
        """``<out>/<name>.<format>``."""
        return Path(self.out) / f"{self.name}.{self.format}"


register_schema("import_calibration_schema", ImportCalibrationAppConfig)


def import_calibration_app(cfg: DictConfig) -> Path:
    """The app's body: check the output, import the recording, write the table and sidecar."""
    missing = [k for k in ("bag", "spans", "out") if OmegaConf.is_missing(cfg, k)]
    if missing:
        raise ConfigError(f"{', '.join(missing)} required: {USAGE}")
    c: ImportCalibrationAppConfig = to_object(cfg)
    from slam_ann.io.atomic import check_output_file
    from slam_ann.io.calibration import sidecar_path, write_calibration_table
    from slam_ann.io.calibration_import import import_calibration_recording
    from slam_ann.io.rosbag import BagTopics

    target = c.table_path
    # Before the bag is read: an unwritable or occupied output is the output's fault, said so.
    if (target.exists() or target.is_symlink()) and not c.overwrite:
        raise ConfigError(f"out: {target} exists; pass overwrite=true to replace it")
    check_output_file(target, "out")
    table = import_calibration_recording(
        c.bag,
        c.spans,
        BagTopics(scan=c.scan_topic),
        beams=tuple(int(b) for b in c.beams),
        profile=c.profile,
        unit=c.unit,
        max_beam_angle=math.radians(c.max_beam_angle_deg),
    )
    existed = target.exists()
    try:
        write_calibration_table(table, target)  # each file to a temporary name, then renamed
    except BaseException:
        if not existed:  # the table went in but its sidecar failed: no table without a sidecar
            target.unlink(missing_ok=True)
        raise
    spans = table.meta["spans"]
    d = sorted(s["true_distance"] for s in spans)
    print(
        f"wrote {target} + {sidecar_path(target).name} ({len(table)} rows: {len(spans)} spans, "
        f"{sum(s['scans'] for s in spans)} scans of {c.scan_topic}, beams {list(c.beams)}, "
        f"walls {d[0]:g}..{d[-1]:g} m)"
    )
    return target


_task = run_app(import_calibration_app)


@cli_entry
@hydra.main(version_base=None, config_path="pkg://slam_ann_configs", config_name=CONFIG)
def main(cfg: DictConfig) -> None:
    """Console entry point (``slam-ann-import-calibration``)."""
    _task(cfg)


if __name__ == "__main__":
    main()
