"""The one in-memory log type every reader returns and every consumer (SLAM, eval) takes."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from slam_ann.errors import LogFormatError, ShapeError


@dataclass(frozen=True)
class LaserInfo:
    """What a consumer must know about the laser that produced a log.

    ``range_min``/``range_max``: the driver's valid band (m); readings outside it are stored as 0.0.
    ``time_increment``: seconds between consecutive beams (LaserScan ``time_increment``); beam ``b``
    of scan ``t`` was taken at ``stamps[t] + b * time_increment``. 0 for a laser that fires at once.
    ``scan_time``: seconds per scan (one revolution for a spinning head).
    ``mount``: the laser's pose ``(x, y, yaw)`` in the robot base frame.
    ``profile``: the sensor profile or model name (``lds01``, ``gazebo``, ``sick_lms``, ...).
    """

    range_min: float
    range_max: float
    time_increment: float = 0.0
    scan_time: float = 0.0
    mount: tuple[float, float, float] = (0.0, 0.0, 0.0)
    frame_id: str = "base_scan"
    profile: str = "unknown"

    def to_dict(self) -> dict[str, Any]:
        """Plain-type dict (JSON/YAML friendly)."""
        return {
            "range_min": float(self.range_min),
            "range_max": float(self.range_max),
            "time_increment": float(self.time_increment),
            "scan_time": float(self.scan_time),
            "mount": [float(v) for v in self.mount],
            "frame_id": self.frame_id,
            "profile": self.profile,
        }


@dataclass(frozen=True, eq=False)
class ScanLog:
    """A recorded or simulated run: scans, odometry and (optionally) ground truth, frame by frame.

    Shapes (see ``slam_ann.types``):
      ``stamps (T,)`` float64 s, time of each scan's first beam, finite, strictly increasing;
      ``ranges (T, B)`` float32 m, 0.0 marks an invalid reading or no return (the LDS-01 driver's
      convention; readers convert at the boundary);
      ``angles (B,)`` float64 rad, beam directions in the laser frame;
      ``odom (T, 3)`` float64, odometry pose of the robot base at each stamp (odom frame);
      ``gt_poses (T, 3)`` float64 or None, true base pose at each stamp (world frame);
      ``intensities (T, B)`` float32 or None.
    Every value is finite (``LogFormatError`` naming ``source``, the scan and the value if not).
    ``source`` names where the log came from, for error messages.
    """

    stamps: np.ndarray
    ranges: np.ndarray
    angles: np.ndarray
    odom: np.ndarray
    laser: LaserInfo
    gt_poses: np.ndarray | None = None
    intensities: np.ndarray | None = None
    source: str = "<memory>"
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        where = self.source
        ranges = np.asarray(self.ranges)
        if ranges.ndim != 2:
            raise ShapeError(f"{where}: ranges must be (T, B), got shape {ranges.shape}")
        T, B = ranges.shape
        checks = {
            "stamps": (self.stamps, (T,)),
            "angles": (self.angles, (B,)),
            "odom": (self.odom, (T, 3)),
        }
        if self.gt_poses is not None:
            checks["gt_poses"] = (self.gt_poses, (T, 3))
        if self.intensities is not None:
            checks["intensities"] = (self.intensities, (T, B))
        for name, (arr, shape) in checks.items():
            if np.shape(arr) != shape:
                raise ShapeError(
                    f"{where}: {name} must have shape {shape} to match ranges {ranges.shape}, "
                    f"got {np.shape(arr)}"
                )
        object.__setattr__(self, "ranges", ranges.astype(np.float32, copy=False))
        object.__setattr__(self, "stamps", np.asarray(self.stamps, dtype=np.float64))
        object.__setattr__(self, "angles", np.asarray(self.angles, dtype=np.float64))
        object.__setattr__(self, "odom", np.asarray(self.odom, dtype=np.float64))
        if self.gt_poses is not None:
            object.__setattr__(self, "gt_poses", np.asarray(self.gt_poses, dtype=np.float64))
        if T == 0:
            raise LogFormatError(f"{where}: the log holds no scans")
        if not np.all(np.isfinite(self.ranges)) or np.any(self.ranges < 0):
            bad = np.argwhere(~np.isfinite(self.ranges) | (self.ranges < 0))[0]
            raise LogFormatError(
                f"{where}: scan {bad[0]} beam {bad[1]} has range {self.ranges[tuple(bad)]!r}; "
                "ranges must be finite and >= 0 (0.0 marks an invalid reading)"
            )
        if not np.all(np.isfinite(self.odom)):
            t = int(np.argwhere(~np.isfinite(self.odom))[0, 0])
            raise LogFormatError(f"{where}: odometry of scan {t} is not finite: {self.odom[t]}")
        # NaN or inf anywhere else would pass every later check and poison what reads it (a
        # trailing inf stamp still "increases"; a NaN intensity turns a corrected range NaN).
        if self.gt_poses is not None and not np.all(np.isfinite(self.gt_poses)):
            t = int(np.argwhere(~np.isfinite(self.gt_poses))[0, 0])
            raise LogFormatError(
                f"{where}: ground-truth pose of scan {t} is not finite: {self.gt_poses[t]}"
            )
        if self.intensities is not None and not np.all(np.isfinite(self.intensities)):
            t, b = (int(v) for v in np.argwhere(~np.isfinite(self.intensities))[0])
            raise LogFormatError(
                f"{where}: scan {t} beam {b} has intensity {float(self.intensities[t, b])!r}; "
                "intensities must be finite"
            )
        if not np.all(np.isfinite(self.angles)):
            b = int(np.argwhere(~np.isfinite(self.angles))[0, 0])
            raise LogFormatError(
                f"{where}: angle of beam {b} is not finite: {float(self.angles[b])!r}"
            )
        if not np.all(np.isfinite(self.stamps)):
            t = int(np.argwhere(~np.isfinite(self.stamps))[0, 0])
            raise LogFormatError(
                f"{where}: stamp of scan {t} is not finite: {float(self.stamps[t])!r}"
            )
        if T > 1 and not np.all(np.diff(self.stamps) > 0):
            t = int(np.argwhere(np.diff(self.stamps) <= 0)[0, 0]) + 1
            raise LogFormatError(
                f"{where}: scan stamps must increase; scan {t} at {self.stamps[t]:.6f} s "
                f"follows {self.stamps[t - 1]:.6f} s"
            )

    @property
    def num_scans(self) -> int:
        """T, the number of scans."""
        return int(self.ranges.shape[0])

    @property
    def num_beams(self) -> int:
        """B, the beams per scan."""
        return int(self.ranges.shape[1])

    @property
    def duration(self) -> float:
        """Seconds from the first to the last scan."""
        return float(self.stamps[-1] - self.stamps[0])

    def valid_mask(self) -> np.ndarray:
        """``(T, B)`` bool: readings inside the laser's valid band (0.0 and out-of-band are not)."""
        r = self.ranges
        return (r >= self.laser.range_min) & (r <= self.laser.range_max) & (r > 0)

    def beam_times(self) -> np.ndarray:
        """``(B,)`` seconds of each beam after its scan's stamp."""
        return np.arange(self.num_beams, dtype=np.float64) * self.laser.time_increment

    def select(self, index: slice | np.ndarray) -> ScanLog:
        """A new log holding only the frames ``index`` picks (a slice or an index/bool array)."""

        def pick(a):
            return None if a is None else np.asarray(a)[index]

        return replace(
            self,
            stamps=self.stamps[index],
            ranges=self.ranges[index],
            odom=self.odom[index],
            gt_poses=pick(self.gt_poses),
            intensities=pick(self.intensities),
        )

    def with_ranges(self, ranges: np.ndarray) -> ScanLog:
        """The same log with ``ranges (T, B)`` replaced (e.g. by corrected readings); the copy has
        its own ``meta``."""
        return replace(self, ranges=ranges, meta=dict(self.meta))
