"""Import a real calibration recording: a bag of ``/scan`` plus a CSV of time spans, each with the
true distance to a flat wall, into the same ``CalibrationTable`` the simulated protocol makes.

Protocol (the paper's): the robot faces a flat wall squarely and stands still at several known
distances ``D`` (m, measured from the laser centre perpendicular to the wall); the CSV gives,
per stand, the time span it was held and ``D``. Every scan whose stamp lies in a span gives one
row per chosen beam: beam ``b`` at angle ``a_b`` (laser frame, 0 = straight at the wall, wrapped to
[-pi, pi)) sees the wall at ``D / cos(a_b)``; ``beam_angle`` in the table is that wrapped angle.

CSV columns (a header row is required): ``start,end,true_distance`` with bag (header) times in
seconds, or ``start_rel,end_rel,true_distance`` with seconds after the first scan's stamp.
"""

from __future__ import annotations

import csv
import math
import os
from pathlib import Path

import numpy as np

from slam_ann.errors import ConfigError, DataError, LogFormatError
from slam_ann.geometry import wrap_angle
from slam_ann.io.calibration import CalibrationTable
from slam_ann.io.rosbag import BagTopics, read_bag

ABSOLUTE_COLUMNS = ("start", "end", "true_distance")
RELATIVE_COLUMNS = ("start_rel", "end_rel", "true_distance")


def read_spans(spans_csv: str | os.PathLike) -> tuple[np.ndarray, bool, np.ndarray]:
    """``(spans (S, 3) [start, end, true_distance], relative, csv_lines (S,))`` from a spans CSV.

    Raises ``LogFormatError`` naming the file and line for a missing header or column, a row
    with more or fewer fields than the header, a value that is not a finite number,
    ``end <= start`` or ``true_distance <= 0``, and ``DataError`` for overlapping spans.
    """
    path = Path(spans_csv)
    if not path.is_file():
        raise LogFormatError(f"{path}: spans CSV not found")
    try:
        with open(path, newline="", encoding="utf-8") as f:
            reader = csv.reader(f)
            # reader.line_num: the file line a row ends on (a quoted field may span lines)
            rows = [(reader.line_num, r) for r in reader]
    except (UnicodeDecodeError, csv.Error) as err:
        detail = " ".join(str(err).split())
        raise LogFormatError(f"{path}: not a spans CSV ({type(err).__name__}: {detail})") from None
    rows = [(n, r) for n, r in rows if r and not r[0].strip().startswith("#")]
    if not rows:
        raise LogFormatError(f"{path}: spans CSV is empty (expected a header {ABSOLUTE_COLUMNS})")
    header = [h.strip() for h in rows[0][1]]
    if all(c in header for c in ABSOLUTE_COLUMNS):
        names, relative = ABSOLUTE_COLUMNS, False
    elif all(c in header for c in RELATIVE_COLUMNS):
        names, relative = RELATIVE_COLUMNS, True
    else:
        raise LogFormatError(
            f"{path}: line {rows[0][0]}: header {header} needs columns {list(ABSOLUTE_COLUMNS)} "
            f"(bag times) or {list(RELATIVE_COLUMNS)} (seconds after the first scan)"
        )
    idx = [header.index(c) for c in names]
    spans, lines = [], []
    for lineno, r in rows[1:]:
        # An extra field is a misplaced comma as surely as a missing one: refuse both.
        if len(r) != len(header):
            raise LogFormatError(
                f"{path}: line {lineno}: expected {len(header)} fields ({','.join(header)}), "
                f"found {len(r)}: {','.join(r)!r}"
            )
        vals = []
        for j, name in zip(idx, names, strict=True):
            try:
                v = float(r[j])
            except ValueError:
                raise LogFormatError(
                    f"{path}: line {lineno}: {name} is not a number: {r[j]!r}"
                ) from None
            if not math.isfinite(v):
                raise LogFormatError(f"{path}: line {lineno}: {name} is not finite: {r[j]!r}")
            vals.append(v)
        start, end, dist = vals
        if not end > start:
            raise LogFormatError(
                f"{path}: line {lineno}: span end {end} must be after its start {start}"
            )
        if not dist > 0:
            raise LogFormatError(f"{path}: line {lineno}: true_distance must be > 0, got {dist}")
        spans.append(vals)
        lines.append(lineno)
    if not spans:
        raise LogFormatError(f"{path}: spans CSV has a header but no span")
    spans_a = np.asarray(spans, dtype=np.float64)
    lines_a = np.asarray(lines, dtype=np.int64)
    order = np.argsort(spans_a[:, 0], kind="stable")
    for a, b in zip(order[:-1], order[1:], strict=True):
        if spans_a[b, 0] < spans_a[a, 1]:
            raise DataError(
                f"{path}: spans on lines {lines_a[a]} ({spans_a[a, 0]}..{spans_a[a, 1]} s) and "
                f"{lines_a[b]} ({spans_a[b, 0]}..{spans_a[b, 1]} s) overlap"
            )
    return spans_a, relative, lines_a


def import_calibration_recording(
    bag_path: str | os.PathLike,
    spans_csv: str | os.PathLike,
    topics: BagTopics | None = None,
    beams: tuple[int, ...] = (0,),
    profile: str = "lds01",
    unit: int = 0,
    max_beam_angle: float = math.pi / 3,
) -> CalibrationTable:
    """A ``CalibrationTable`` (``M`` rows) from a real recording of the wall protocol.

    Reads ``topics.scan`` of the bag (odometry is not needed: ``topics.odom`` is ignored; NaN/inf
    readings become 0.0, invalid, as the driver reports them) and, for each span of
    ``spans_csv`` and each scan in it, one row per beam index in ``beams`` with
    ``true_distance = D / cos(angle)``. ``max_beam_angle`` (rad) bounds ``|angle|``: further off
    the wall normal the flat-wall geometry is too sensitive to the robot's heading.

    Raises ``ConfigError`` for a beam index out of range or too far off-axis and ``DataError``
    for a span that holds no scan (naming the CSV line and the bag's time range).
    """
    topics = topics or BagTopics()
    scans = _read_scans(Path(bag_path), topics)
    spans, relative, lines = read_spans(spans_csv)
    B = scans.num_beams
    for b in beams:
        if not 0 <= b < B:
            raise ConfigError(f"calibration beam index {b} is outside the scan's {B} beams")
    # the LDS-01 scans 0..359 deg: beam 350 looks 10 deg to the right of the wall normal
    beams_a = np.asarray(beams, dtype=np.int64)
    angle = wrap_angle(scans.angles[beams_a])
    for b, a in zip(beams, angle, strict=True):
        if abs(a) > max_beam_angle:
            raise ConfigError(
                f"calibration beam {b} points {math.degrees(a):.1f} deg off the wall normal; at "
                f"most {math.degrees(max_beam_angle):.1f} deg is allowed"
            )
    t0 = float(scans.stamps[0])
    rel = scans.stamps - t0
    stamps = rel if relative else scans.stamps
    cols: dict[str, list[np.ndarray]] = {"d": [], "r": [], "a": []}
    per_span = []
    for (start, end, dist), lineno in zip(spans, lines, strict=True):
        sel = (stamps >= start) & (stamps <= end)
        n = int(sel.sum())
        if n == 0:
            raise DataError(
                f"{spans_csv}: line {lineno}: span {start}..{end} s holds no scan of "
                f"{topics.scan} in {bag_path} (scans span {stamps[0]:.3f}..{stamps[-1]:.3f} s"
                f"{' after the first scan' if relative else ''})"
            )
        readings = scans.ranges[sel][:, beams_a].astype(np.float64)  # (n, len(beams))
        cols["r"].append(readings.ravel())
        cols["d"].append(np.broadcast_to(dist / np.cos(angle), readings.shape).ravel())
        cols["a"].append(np.broadcast_to(angle, readings.shape).ravel())
        per_span.append({"csv_line": int(lineno), "true_distance": float(dist), "scans": n})
    meta = {
        "protocol": "real recording: wall at known distances, one span per distance",
        "bag": str(bag_path),
        "spans_csv": str(spans_csv),
        "scan_topic": topics.scan,
        "beams": [int(b) for b in beams],
        "time_base": "seconds after the first scan" if relative else "bag header time",
        "first_scan_stamp": t0,
        "spans": per_span,
        "laser": scans.laser.to_dict(),
    }
    return CalibrationTable(
        true_distance=np.concatenate(cols["d"]),
        reading=np.concatenate(cols["r"]),
        beam_angle=np.concatenate(cols["a"]),
        profile=profile,
        unit=unit,
        meta=meta,
        source=str(bag_path),
    )


def _read_scans(bag_path: Path, topics: BagTopics):
    # A robot standing at a wall needs no odometry: read the scans alone (read_bag checks the
    # scan topic, naming the bag, the topic and the topics the bag holds).
    return read_bag(bag_path, topics, nonfinite="invalid", require_odom=False)
