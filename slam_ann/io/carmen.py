"""CARMEN logs (``.clf`` / ``.log``, gzip or plain), read the way GMapping reads them.

Messages used (one per line, fields separated by blanks; ``#`` lines are comments):

* ``FLASER n r1..rn x y theta odom_x odom_y odom_theta ipc_timestamp ipc_hostname
  logger_timestamp``: ``x y theta`` is the laser pose, ``odom_*`` the robot's odometry pose;
* ``ROBOTLASER1 laser_type start_angle fov angular_resolution max_range accuracy remission_mode
  n r1..rn m rem1..remm laser_x laser_y laser_theta robot_x robot_y robot_theta tv rv
  forward_safety_dist side_safety_dist turn_axis ipc_timestamp ipc_hostname logger_timestamp``
  (read only when the log has no FLASER line);
* ``ODOM x y theta tv rv accel ipc_timestamp ipc_hostname logger_timestamp``;
* ``TRUEPOS true_x true_y true_theta odom_x odom_y odom_theta ipc_timestamp ipc_hostname
  logger_timestamp`` (simulated logs: becomes the ground truth);
* ``PARAM name value ...`` (``robot_frontlaser_offset`` etc. give the laser mount).

Other message types (RAWLASER*, RLASER, NEFF, SYNC, ...) are counted in ``meta["skipped"]``.

Beam angles of a FLASER line follow GMapping's CARMEN reader: ``n`` odd (181, 361)
is ``n`` even steps over [-90°, +90°]; ``n`` even (180, 360) is laid out symmetrically skipping 0°,
i.e. ``±res, ±2 res, ..., ±90°`` with ``res = 180° / n``. Readings above ``max_range`` (81.91 m
means "no return" on a SICK LMS) become 0.0, invalid.

Odometry (``odometry=``): ``"flaser"`` (default, as GMapping) takes the robot pose fields of each
laser line and its ipc timestamp; ``"odom"`` interpolates the ``ODOM`` lines at the scan stamps.
``time_offset`` (s) is how far the odometry lags the laser: the pose of scan ``t`` is the raw
odometry at ``stamps[t] + time_offset``, interpolated (positive = odometry stamps are late, i.e.
the odometry is shifted earlier; the CSAIL log needs about -0.1 s); ``"auto"`` estimates it from
the log (``slam_ann.sync.lag``). With ``"flaser"``
every scan is kept and a query past either end of the stream takes the end pose (clamped);
with ``"odom"`` scans outside the ODOM time span are dropped (counted in ``meta``).
"""

from __future__ import annotations

import gzip
import logging
import math
import os
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from slam_ann.errors import ConfigError, LogFormatError
from slam_ann.geometry import interpolate_poses, relative
from slam_ann.io.log import LaserInfo, ScanLog
from slam_ann.sync.lag import LagOptions
from slam_ann.sync.offset import resolve_time_offset

log = logging.getLogger(__name__)

ODOMETRY_SOURCES = ("flaser", "odom")
OUT_OF_ORDER = ("error", "drop")
GZIP_MAGIC = b"\x1f\x8b"
FLASER_FORMAT = (
    "FLASER n r1..rn x y theta odom_x odom_y odom_theta ipc_timestamp ipc_hostname logger_timestamp"
)
ROBOTLASER1_FORMAT = (
    "ROBOTLASER1 laser_type start_angle fov angular_resolution max_range accuracy "
    "remission_mode n r1..rn m rem1..remm laser_x laser_y laser_theta robot_x robot_y "
    "robot_theta tv rv forward_safety_dist side_safety_dist turn_axis ipc_timestamp "
    "ipc_hostname logger_timestamp"
)
POSE_LINE_FORMATS = {
    "ODOM": "ODOM x y theta tv rv accel ipc_timestamp ipc_hostname logger_timestamp",
    "TRUEPOS": (
        "TRUEPOS true_x true_y true_theta odom_x odom_y odom_theta ipc_timestamp ipc_hostname "
        "logger_timestamp"
    ),
}
POSE_LINE_FIELDS = 10  # both ODOM and TRUEPOS lines hold 10 fields
LASER_FRAME = "laser"


@dataclass(frozen=True, eq=False)
class CarmenRecords:
    """The raw streams of a CARMEN log, before they become a ``ScanLog``.

    Laser (``T`` lines of one type, ``laser_type`` ``"FLASER"`` or ``"ROBOTLASER1"``):
    ``stamps (T,)`` ipc timestamps, ``ranges (T, B)`` m as written, ``angles (B,)``,
    ``laser_poses (T, 3)`` and ``robot_poses (T, 3)`` (the odometry fields), ``lines (T,)``
    1-based line numbers. ``odom_*``: the ``ODOM`` lines ``(M,)`` / ``(M, 3)``; ``truepos_*``
    the ``TRUEPOS`` lines. ``params``: ``PARAM`` name -> value. ``skipped``: counts of other
    message types.
    """

    path: str
    laser_type: str
    stamps: np.ndarray
    ranges: np.ndarray
    angles: np.ndarray
    laser_poses: np.ndarray
    robot_poses: np.ndarray
    lines: np.ndarray
    odom_stamps: np.ndarray
    odom_poses: np.ndarray
    odom_lines: np.ndarray
    truepos_stamps: np.ndarray
    truepos_poses: np.ndarray
    params: dict[str, str] = field(default_factory=dict)
    skipped: dict[str, int] = field(default_factory=dict)
    remissions: np.ndarray | None = None


def carmen_beam_angles(n: int) -> np.ndarray:
    """``(n,)`` beam angles (rad) of an ``n``-beam FLASER line over 180°, as GMapping lays them
    out: odd ``n`` evenly from -90° to +90°; even ``n`` symmetric about 0° skipping it
    (±1°, ±2°, ... ±90° for 180 beams)."""
    if n < 1:
        raise LogFormatError(f"a FLASER line needs at least one reading, got {n}")
    if n == 1:
        return np.zeros(1)
    if n % 2:
        return np.linspace(-0.5 * math.pi, 0.5 * math.pi, n)
    res = math.pi / n
    half = np.arange(1, n // 2 + 1, dtype=np.float64) * res
    return np.concatenate([-half[::-1], half])


def _open_text(path: Path):
    with open(path, "rb") as f:
        magic = f.read(2)
    if magic == GZIP_MAGIC or path.suffix == ".gz":
        return gzip.open(path, "rt", encoding="latin-1")
    return open(path, encoding="latin-1")


def _numbered_lines(path: Path) -> Iterator[tuple[int, str]]:
    lineno = 0
    try:
        with _open_text(path) as f:
            for lineno, line in enumerate(f, start=1):  # noqa: B007 (used after the loop)
                yield lineno, line
    except (EOFError, zlib.error, gzip.BadGzipFile) as err:
        raise LogFormatError(
            f"{path}: compressed stream broken after line {lineno} ({err}); the file is "
            "truncated or corrupt"
        ) from err


def _floats(path: Path, lineno: int, kind: str, tokens: list[str], start: int, what: str):
    try:
        return np.array(tokens, dtype=np.float64)
    except ValueError:
        for j, tok in enumerate(tokens):
            try:
                float(tok)
            except ValueError:
                raise LogFormatError(
                    f"{path}: line {lineno}: {kind} field {start + j} ({what}) is not a number: "
                    f"{tok!r}"
                ) from None
        raise


def _need(path: Path, lineno: int, kind: str, tokens: list[str], count: int, fmt: str, n=None):
    if len(tokens) != count:
        state = "truncated" if len(tokens) < count else "too long"
        with_n = f" with {n} readings" if n is not None else ""
        raise LogFormatError(
            f"{path}: line {lineno}: {kind} line{with_n} is {state}: expected {count} fields "
            f"({fmt}), found {len(tokens)}"
        )


def _count(path: Path, lineno: int, kind: str, tokens: list[str], index: int, what: str) -> int:
    if len(tokens) <= index:
        raise LogFormatError(
            f"{path}: line {lineno}: {kind} line is truncated: no field {index} ({what})"
        )
    try:
        n = int(tokens[index])
    except ValueError:
        raise LogFormatError(
            f"{path}: line {lineno}: {kind} field {index} ({what}) must be an integer, found "
            f"{tokens[index]!r}"
        ) from None
    if n < 0:
        raise LogFormatError(f"{path}: line {lineno}: {kind} {what} is negative: {n}")
    return n


def parse_carmen(path: str | os.PathLike) -> CarmenRecords:
    """Parse a CARMEN log (gzip by magic bytes or ``.gz`` suffix) into its raw streams.

    Raises ``LogFormatError`` naming the file and 1-based line number for a truncated or
    malformed line (what was expected and what was found), a changing beam count, or a log with
    no laser line.
    """
    path = Path(path)
    if not path.is_file():
        raise LogFormatError(f"{path}: CARMEN log not found")
    laser: dict[str, list[Any]] = {k: [] for k in ("FLASER", "ROBOTLASER1")}
    pose_lines: dict[str, list[tuple[int, np.ndarray, float]]] = {"ODOM": [], "TRUEPOS": []}
    params: dict[str, str] = {}
    skipped: dict[str, int] = {}
    first_n: dict[str, tuple[int, int]] = {}
    for lineno, line in _numbered_lines(path):
        tokens = line.split()
        if not tokens or tokens[0].startswith("#"):
            continue
        kind = tokens[0]
        if kind == "FLASER":
            n = _count(path, lineno, kind, tokens, 1, "num_readings")
            _need(path, lineno, kind, tokens, n + 11, FLASER_FORMAT, n)
            _same_beams(path, lineno, kind, n, first_n)
            ranges = _floats(path, lineno, kind, tokens[2 : 2 + n], 2, "range reading")
            poses = _floats(path, lineno, kind, tokens[2 + n : 9 + n], 2 + n, "pose/timestamp")
            laser[kind].append((lineno, ranges, poses[0:3], poses[3:6], poses[6], None, None))
        elif kind == "ROBOTLASER1":
            n = _count(path, lineno, kind, tokens, 8, "num_readings")
            m = _count(path, lineno, kind, tokens, 9 + n, "num_remissions")
            _need(path, lineno, kind, tokens, n + m + 24, ROBOTLASER1_FORMAT, n)
            _same_beams(path, lineno, kind, n, first_n)
            head = _floats(path, lineno, kind, tokens[2:7], 2, "scan geometry")
            ranges = _floats(path, lineno, kind, tokens[9 : 9 + n], 9, "range reading")
            rem = _floats(path, lineno, kind, tokens[10 + n : 10 + n + m], 10 + n, "remission")
            tail = _floats(
                path,
                lineno,
                kind,
                tokens[10 + n + m : 22 + n + m],
                10 + n + m,
                "pose/velocity/timestamp",
            )
            laser[kind].append((lineno, ranges, tail[0:3], tail[3:6], tail[11], head, rem))
        elif kind in pose_lines:
            _need(path, lineno, kind, tokens, POSE_LINE_FIELDS, POSE_LINE_FORMATS[kind])
            vals = _floats(path, lineno, kind, tokens[1:8], 1, "pose/timestamp")
            pose_lines[kind].append((lineno, vals[0:3], float(vals[6])))
        elif kind == "PARAM":
            if len(tokens) >= 3:
                params[tokens[1]] = tokens[2]
        else:
            skipped[kind] = skipped.get(kind, 0) + 1

    laser_type = "FLASER" if laser["FLASER"] else "ROBOTLASER1"
    rows = laser[laser_type]
    if not rows:
        found = sorted(set(skipped) | {k for k, v in pose_lines.items() if v})
        raise LogFormatError(
            f"{path}: no FLASER or ROBOTLASER1 line in the log; message types found: {found}"
        )
    if laser["FLASER"] and laser["ROBOTLASER1"]:
        skipped["ROBOTLASER1"] = len(laser["ROBOTLASER1"])
    if laser_type == "FLASER":
        angles = carmen_beam_angles(len(rows[0][1]))
        remissions = None
    else:
        start, _, res = rows[0][5][0], rows[0][5][1], rows[0][5][2]
        angles = start + res * np.arange(len(rows[0][1]), dtype=np.float64)
        nrem = {len(r[6]) for r in rows}
        remissions = np.stack([r[6] for r in rows]) if nrem == {len(angles)} else None

    def poses_of(kind: str):
        items = pose_lines[kind]
        if not items:
            return np.zeros(0), np.zeros((0, 3)), np.zeros(0, np.int64)
        return (
            np.array([s for _, _, s in items]),
            np.stack([p for _, p, _ in items]),
            np.array([ln for ln, _, _ in items], dtype=np.int64),
        )

    odom_s, odom_p, odom_l = poses_of("ODOM")
    true_s, true_p, _ = poses_of("TRUEPOS")
    return CarmenRecords(
        path=str(path),
        laser_type=laser_type,
        stamps=np.array([r[4] for r in rows], dtype=np.float64),
        ranges=np.stack([r[1] for r in rows]),
        angles=angles,
        laser_poses=np.stack([r[2] for r in rows]),
        robot_poses=np.stack([r[3] for r in rows]),
        lines=np.array([r[0] for r in rows], dtype=np.int64),
        odom_stamps=odom_s,
        odom_poses=odom_p,
        odom_lines=odom_l,
        truepos_stamps=true_s,
        truepos_poses=true_p,
        params=params,
        skipped=skipped,
        remissions=remissions,
    )


def _same_beams(path: Path, lineno: int, kind: str, n: int, first: dict) -> None:
    if kind not in first:
        first[kind] = (n, lineno)
    elif first[kind][0] != n:
        n0, l0 = first[kind]
        raise LogFormatError(
            f"{path}: line {lineno}: {kind} has {n} readings, but the first {kind} (line {l0}) "
            f"has {n0}; the beam count must not change"
        )


def _increasing(stamps: np.ndarray) -> np.ndarray:
    """Mask of samples whose stamp exceeds every earlier one (drops resets and repeats)."""
    if len(stamps) == 0:
        return np.zeros(0, dtype=bool)
    prev_max = np.maximum.accumulate(np.concatenate([[-np.inf], stamps[:-1]]))
    return stamps > prev_max


def read_carmen(
    path: str | os.PathLike,
    max_range: float = 80.0,
    odometry: str = "flaser",
    time_offset: float | str = 0.0,
    laser_profile: str = "sick_lms",
    out_of_order: str = "error",
    lag: LagOptions | None = None,
) -> ScanLog:
    """Load a CARMEN log as a ``ScanLog`` (see the module docstring for conventions).

    ``max_range`` (m): readings above it become 0.0 (invalid) and it is the laser's
    ``range_max``. ``odometry``: ``"flaser"`` or ``"odom"``. ``time_offset`` (s): odometry lag,
    positive reads the odometry that much later than each scan stamp; ``"auto"`` estimates it
    from the log (``slam_ann.sync.lag``, tuned by ``lag``; ``meta["time_offset"]`` records how it
    was set). ``out_of_order``: what to do
    with a laser line whose timestamp does not exceed every earlier one: ``"error"`` (default) or
    ``"drop"`` (counted in ``meta``). Shapes: ``stamps (T,)``, ``ranges (T, B)``, ``angles (B,)``,
    ``odom (T, 3)``, ``gt_poses (T, 3)`` from TRUEPOS lines or None.
    """
    if odometry not in ODOMETRY_SOURCES:
        raise ConfigError(
            f"CARMEN odometry must be one of {list(ODOMETRY_SOURCES)}, got {odometry!r}"
        )
    if out_of_order not in OUT_OF_ORDER:
        raise ConfigError(f"out_of_order must be one of {list(OUT_OF_ORDER)}, got {out_of_order!r}")
    if not max_range > 0:
        raise ConfigError(f"CARMEN max_range must be > 0, got {max_range}")
    rec = parse_carmen(path)
    path = Path(path)
    meta: dict[str, Any] = {
        "format": "carmen",
        "laser_type": rec.laser_type,
        "laser_lines": len(rec.stamps),
        "odom_lines": len(rec.odom_stamps),
        "truepos_lines": len(rec.truepos_stamps),
        "skipped": dict(rec.skipped),
        "odometry": odometry,
        "max_range": float(max_range),
    }

    bad = ~np.isfinite(rec.ranges) | (rec.ranges < 0)
    if bad.any():
        t, b = (int(v) for v in np.argwhere(bad)[0])
        raise LogFormatError(
            f"{path}: line {rec.lines[t]}: {rec.laser_type} reading {b} is "
            f"{float(rec.ranges[t, b])!r}; ranges must be finite and >= 0"
        )
    keep = _increasing(rec.stamps)
    if not keep.all():
        i = int(np.argmax(~keep))
        if out_of_order == "error":
            prev = rec.stamps[:i].max()
            raise LogFormatError(
                f"{path}: line {rec.lines[i]}: {rec.laser_type} timestamp "
                f"{float(rec.stamps[i])!r} is not after an earlier scan's {float(prev)!r}; pass "
                "out_of_order=drop to skip such scans"
            )
        log.warning("%s: dropped %d out-of-order laser line(s)", path, int((~keep).sum()))
    meta["scans_dropped_out_of_order"] = int((~keep).sum())

    stamps = rec.stamps
    if odometry == "flaser":
        raw_s, raw_p = stamps[keep], rec.robot_poses[keep]
        time_offset = _time_offset(time_offset, rec, keep, max_range, raw_s, raw_p, lag, meta)
        query = stamps + time_offset
        if time_offset == 0.0:
            odom = rec.robot_poses
        else:
            odom = interpolate_poses(raw_s, raw_p, query)
        outside = (query < raw_s[0]) | (query > raw_s[-1])
        meta["scans_odom_clamped"] = int((outside & keep).sum())
    else:
        ok = _increasing(rec.odom_stamps)
        meta["odom_lines_dropped_out_of_order"] = int((~ok).sum())
        raw_s, raw_p = rec.odom_stamps[ok], rec.odom_poses[ok]
        if len(raw_s) == 0:
            raise LogFormatError(
                f"{path}: odometry=odom, but the log has no ODOM line (use odometry=flaser to "
                "take the pose fields of each laser line)"
            )
        time_offset = _time_offset(time_offset, rec, keep, max_range, raw_s, raw_p, lag, meta)
        query = stamps + time_offset
        inside = (query >= raw_s[0]) & (query <= raw_s[-1])
        meta["scans_dropped_outside_odom"] = int((keep & ~inside).sum())
        if meta["scans_dropped_outside_odom"]:
            log.warning(
                "%s: dropped %d scan(s) outside the ODOM time span",
                path,
                meta["scans_dropped_outside_odom"],
            )
        keep = keep & inside
        if not keep.any():
            raise LogFormatError(
                f"{path}: no scan lies inside the ODOM time span {raw_s[0]:.6f} .. "
                f"{raw_s[-1]:.6f} s (time_offset {time_offset} s)"
            )
        odom = interpolate_poses(raw_s, raw_p, query)

    gt = None
    if len(rec.truepos_stamps):
        ok = _increasing(rec.truepos_stamps)
        gt = interpolate_poses(rec.truepos_stamps[ok], rec.truepos_poses[ok], stamps)

    ranges = np.where(rec.ranges > max_range, 0.0, rec.ranges).astype(np.float32)
    meta["readings_above_max_range"] = int((rec.ranges > max_range).sum())
    laser = LaserInfo(
        range_min=0.0,  # CARMEN logs do not state one; a SICK LMS reports down to ~0
        range_max=float(max_range),
        time_increment=0.0,  # one timestamp per scan: no per-beam timing in the log
        scan_time=0.0,
        mount=_mount(rec),
        frame_id=LASER_FRAME,
        profile=laser_profile,
    )
    meta["mount_source"] = (
        "ROBOTLASER1 laser pose relative to robot pose (first line)"
        if rec.laser_type == "ROBOTLASER1"
        else "PARAM robot_frontlaser_*"
        if _front_params(rec)
        else "none (no PARAM): zeros"
    )
    intens = None
    if rec.remissions is not None:
        intens = rec.remissions[keep].astype(np.float32)
    return ScanLog(
        stamps=stamps[keep],
        ranges=ranges[keep],
        angles=rec.angles,
        odom=odom[keep],
        laser=laser,
        gt_poses=None if gt is None else gt[keep],
        intensities=intens,
        source=str(path),
        meta=meta,
    )


def _time_offset(time_offset, rec, keep, max_range, raw_s, raw_p, lag, meta) -> float:
    """The offset to apply (estimated for ``"auto"``), recorded in ``meta["time_offset"]``."""
    valid = (rec.ranges > 0) & (rec.ranges <= max_range)
    value, meta["time_offset"] = resolve_time_offset(
        time_offset,
        rec.stamps[keep],
        rec.ranges[keep],
        valid[keep],
        rec.angles,
        raw_s,
        raw_p[:, 2],
        beam_times=None,  # one timestamp per scan: the SICK sweeps 180 deg in ~7 ms
        options=lag,
        source=rec.path,
    )
    return value


def _front_params(rec: CarmenRecords) -> dict[str, float]:
    out = {}
    for name in ("offset", "side_offset", "angular_offset"):
        key = f"robot_frontlaser_{name}"
        if key in rec.params:
            try:
                out[name] = float(rec.params[key])
            except ValueError:
                out[name] = math.nan
            if not math.isfinite(out[name]):
                raise LogFormatError(
                    f"{rec.path}: PARAM {key} must be a finite number, found {rec.params[key]!r}"
                )
    return out


def _mount(rec: CarmenRecords) -> tuple[float, float, float]:
    if rec.laser_type == "ROBOTLASER1":
        m = relative(rec.robot_poses[0], rec.laser_poses[0])
        if not np.all(np.isfinite(m)):
            raise LogFormatError(
                f"{rec.path}: line {rec.lines[0]}: ROBOTLASER1 laser pose "
                f"{rec.laser_poses[0].tolist()} relative to the robot pose "
                f"{rec.robot_poses[0].tolist()} is not finite ({m.tolist()}); it gives the mount"
            )
        return (float(m[0]), float(m[1]), float(m[2]))
    p = _front_params(rec)
    return (p.get("offset", 0.0), p.get("side_offset", 0.0), p.get("angular_offset", 0.0))
