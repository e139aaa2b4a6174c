"""Calibration tables: readings of a wall at known distances, as CSV (or Parquet) + JSON sidecar.

Columns: ``true_distance`` (m, along the beam), ``reading`` (m, 0.0 = invalid, as the driver
reports), ``beam_angle`` (rad), ``profile`` (sensor profile name), ``unit`` (sensor unit id). The
sidecar ``<stem>.json`` holds how the table was made (sensor config, seed, protocol).
"""

from __future__ import annotations

import csv
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from slam_ann.errors import DataError, LogFormatError, MissingDependencyError, ShapeError
from slam_ann.io.atomic import atomic_path, write_text_atomic

COLUMNS = ("true_distance", "reading", "beam_angle", "profile", "unit")


@dataclass(frozen=True, eq=False)
class CalibrationTable:
    """``M`` calibration readings. ``true_distance, reading, beam_angle: (M,)`` float64."""

    true_distance: np.ndarray
    reading: np.ndarray
    beam_angle: np.ndarray
    profile: str
    unit: int
    meta: dict[str, Any] = field(default_factory=dict)
    source: str = "<memory>"

    def __post_init__(self) -> None:
        for name in ("true_distance", "reading", "beam_angle"):
            object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=np.float64))
        m = self.true_distance.shape
        if len(m) != 1 or self.reading.shape != m or self.beam_angle.shape != m:
            raise ShapeError(
                f"{self.source}: calibration columns must be equal-length vectors, got "
                f"true_distance {self.true_distance.shape}, reading {self.reading.shape}, "
                f"beam_angle {self.beam_angle.shape}"
            )

    def __len__(self) -> int:
        return int(self.true_distance.shape[0])

    @property
    def distances(self) -> np.ndarray:
        """The distinct true distances (m), sorted."""
        return np.unique(np.round(self.true_distance, 6))

    def subset(self, mask: np.ndarray) -> CalibrationTable:
        """Rows where ``mask (M,)`` is true."""
        return CalibrationTable(
            self.true_distance[mask],
            self.reading[mask],
            self.beam_angle[mask],
            self.profile,
            self.unit,
            dict(self.meta),
            self.source,
        )


def sidecar_path(path: str | Path) -> Path:
    """The JSON sidecar next to a table: ``calibration.csv`` -> ``calibration.json``."""
    return Path(path).with_suffix(".json")


def write_calibration_table(
    table: CalibrationTable,
    path: str | Path,
    extra: Mapping[str, np.ndarray] | None = None,
) -> Path:
    """Write ``table`` as CSV or Parquet (by suffix) plus its JSON sidecar, atomically.

    ``extra``: more numeric columns ``{name: (M,)}`` after ``COLUMNS`` (e.g. a self-calibration's
    incidence angle); ``read_calibration_table`` reads tables by column name and skips them.
    """
    path = Path(path)
    extra = {k: np.asarray(v, dtype=np.float64) for k, v in (extra or {}).items()}
    for name, col in extra.items():
        if name in COLUMNS or col.shape != (len(table),):
            raise ShapeError(
                f"{path}: extra column {name!r} must be a new name with {len(table)} rows, "
                f"got shape {col.shape}"
            )
    columns = [*COLUMNS, *extra]
    if path.suffix == ".parquet":
        pa, pq = _pyarrow()
        data = pa.table(
            {
                "true_distance": table.true_distance,
                "reading": table.reading,
                "beam_angle": table.beam_angle,
                "profile": [table.profile] * len(table),
                "unit": np.full(len(table), table.unit, dtype=np.int64),
                **extra,
            }
        )
        with atomic_path(path) as tmp:
            pq.write_table(data, tmp)
    else:
        with atomic_path(path) as tmp:
            with open(tmp, "w", newline="") as f:
                f.write(",".join(columns) + "\n")
                tail = f",{table.profile},{table.unit}"
                rows = np.stack([table.true_distance, table.reading, table.beam_angle], axis=1)
                if not extra:
                    f.writelines(f"{d:.6f},{r:.6f},{a:.6f}{tail}\n" for d, r, a in rows)
                else:
                    more = np.stack(list(extra.values()), axis=1)
                    f.writelines(
                        f"{d:.6f},{r:.6f},{a:.6f}{tail},{','.join(f'{v:.6g}' for v in m)}\n"
                        for (d, r, a), m in zip(rows, more, strict=True)
                    )
    meta = {
        "columns": columns,
        "rows": len(table),
        "profile": table.profile,
        "unit": table.unit,
        **table.meta,
    }
    write_text_atomic(sidecar_path(path), json.dumps(meta, indent=2, default=str) + "\n")
    return path


def read_calibration_table(path: str | Path) -> CalibrationTable:
    """Read a table written by ``write_calibration_table`` (or by hand, same columns).

    Raises ``LogFormatError`` for a missing file, missing columns or a row whose field count is
    not the header's, and ``DataError`` for rows that are not finite numbers and for a table
    that mixes profiles or units, naming the file, the row or line, the column and the values.
    """
    path = Path(path)
    if not path.is_file():
        raise LogFormatError(f"{path}: calibration table not found")
    if path.suffix == ".parquet":
        _, pq = _pyarrow()
        t = pq.read_table(path)
        cols = {name: t.column(name).to_pylist() for name in t.column_names}
        header = list(cols)
        rows = None
    else:
        header, rows = _read_csv(path)  # every row has the header's fields
    missing = [c for c in ("true_distance", "reading") if c not in header]
    if missing:
        raise LogFormatError(
            f"{path}: calibration table lacks column(s) {missing}; found {header}, "
            f"expected {list(COLUMNS)}"
        )
    if rows is not None:
        cols = {name: _column(rows, j) for j, name in enumerate(header)}
    numeric = {}
    for name in ("true_distance", "reading", "beam_angle"):
        if name not in cols:
            numeric[name] = np.zeros(len(cols["true_distance"]))
            continue
        numeric[name] = _float_column(path, name, cols[name])
    profile, unit = _table_identity(path, cols, csv_rows=rows is not None)
    meta = {}
    side = sidecar_path(path)
    if side.is_file():
        try:
            meta = json.loads(side.read_text())
        except (OSError, ValueError) as err:  # ValueError: bad JSON, or bytes that are not UTF-8
            raise LogFormatError(
                f"{side}: unreadable calibration sidecar ({_one_line(err)}); fix or delete it"
            ) from None
        if not isinstance(meta, dict):
            raise LogFormatError(
                f"{side}: calibration sidecar must be a JSON object, got {type(meta).__name__}"
            )
    return CalibrationTable(
        numeric["true_distance"],
        numeric["reading"],
        numeric["beam_angle"],
        profile,
        unit,
        meta,
        str(path),
    )


def read_csv_header(path: str | Path) -> list[str] | None:
    """The stripped header of a CSV table; ``[]`` for an empty file, ``None`` for a Parquet
    table or a missing file (callers then rely on the columns ``read_calibration_table`` gave)."""
    path = Path(path)
    if path.suffix == ".parquet" or not path.is_file():
        return None
    with open(path, newline="") as f:
        try:
            return [h.strip() for h in next(csv.reader(f))]
        except StopIteration:
            return []


def read_csv_column(path: str | Path, name: str) -> np.ndarray:
    """Column ``name`` of a CSV calibration table as ``(M,)`` float64 (any extra feature column,
    e.g. an intensity). Raises ``LogFormatError`` for a missing column and ``DataError`` for a
    value that is not a finite number, naming the file, the row and the column."""
    path = Path(path)
    header, rows = _read_csv(path)
    if name not in header:
        raise LogFormatError(f"{path}: calibration table lacks column {name!r}; found {header}")
    return _float_column(path, name, _column(rows, header.index(name)))


def _read_csv(path: Path) -> tuple[list[str], list[list[str]]]:
    try:
        with open(path, newline="", encoding="utf-8") as f:
            reader = csv.reader(f)
            try:
                header = [h.strip() for h in next(reader)]
            except StopIteration:
                raise LogFormatError(f"{path}: empty calibration table (no header)") from None
            rows = list(reader)
    except (UnicodeDecodeError, csv.Error) as err:
        raise LogFormatError(f"{path}: not a CSV calibration table ({_one_line(err)})") from None
    # A field too many or too few shifts every later column of the row (a reading read as its
    # angle): refuse it rather than guess which field is the stray one.
    n = len(header)
    bad = next((i for i, r in enumerate(rows) if len(r) != n), None)
    if bad is not None:
        r = rows[bad]
        raise LogFormatError(
            f"{path}: line {_csv_line(path, bad)}: expected {n} fields ({','.join(header)}), "
            f"found {len(r)}: {','.join(r)!r}"
        )
    return header, rows


def _csv_line(path: Path, i: int) -> int:
    # The file line data row i ends on (a quoted field may span lines); read again only for a
    # message, so the common path keeps list(reader)'s speed.
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.reader(f)
        for k, _ in enumerate(reader):
            if k == i + 1:  # row 0 is the header
                return reader.line_num
    return i + 2


def _table_identity(path: Path, cols: dict[str, list], csv_rows: bool) -> tuple[str, int]:
    """``(profile, unit)`` of a table, the same on every row (``"unknown"``, 0 without the
    columns); a corrector is trained for one sensor unit, so a mixed table is refused."""

    def where(i: int) -> str:
        # CSV: the file line; Parquet: the row as _float_column counts it (header = row 1)
        return f"line {_csv_line(path, i)}" if csv_rows else f"row {i + 2}"

    profile = "unknown"
    if "profile" in cols and len(cols["profile"]):
        values = [str(v) for v in cols["profile"]]
        profile = values[0]
        bad = next((i for i, v in enumerate(values) if v != profile), None)
        if bad is not None:
            raise DataError(
                f"{path}: {where(bad)}: profile {values[bad]!r} differs from {profile!r} on "
                f"{where(0)}; a calibration table holds one sensor profile"
            )
    unit = 0
    if "unit" in cols and len(cols["unit"]):
        values = cols["unit"]
        whole = {v: _whole_number(v) for v in set(values)}  # a few distinct texts, many rows
        bad = next((i for i, v in enumerate(values) if whole[v] is None), None)
        if bad is not None:
            raise DataError(
                f"{path}: {where(bad)} column 'unit' is not a whole number: {values[bad]!r}"
            )
        unit = whole[values[0]]
        bad = next((i for i, v in enumerate(values) if whole[v] != unit), None)
        if bad is not None:
            raise DataError(
                f"{path}: {where(bad)}: unit {values[bad]!r} differs from {values[0]!r} on "
                f"{where(0)}; a calibration table holds one sensor unit"
            )
    return profile, unit


def _whole_number(v: Any) -> int | None:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return int(f) if f.is_integer() else None  # is_integer: False for NaN and inf


def _column(rows: list[list[str]], j: int) -> list[str]:
    return [r[j] for r in rows]  # _read_csv checked every row's field count


def _float_column(path: Path, name: str, values: list) -> np.ndarray:
    # Data rows start on file row 2 (after the header): the messages count as a spreadsheet does.
    try:
        out = np.array([float(v) for v in values], dtype=np.float64)
    except ValueError:
        bad = next(i for i, v in enumerate(values) if not _is_float(v))
        raise DataError(
            f"{path}: row {bad + 2} column {name!r} is not a number: {values[bad]!r}"
        ) from None
    nonfinite = ~np.isfinite(out)
    if nonfinite.any():
        bad = int(np.argmax(nonfinite))
        raise DataError(
            f"{path}: {int(nonfinite.sum())} row(s) have non-finite {name!r}, first at row "
            f"{bad + 2} (value {out[bad]!r}); drop or fix them"
        )
    return out


def _one_line(err: BaseException) -> str:
    return f"{type(err).__name__}: {' '.join(str(err).split())}"


def _is_float(v: str) -> bool:
    try:
        float(v)
        return True
    except ValueError:
        return False


def _pyarrow():
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise MissingDependencyError(
            "Parquet tables need pyarrow: pip install pyarrow (or write .csv instead)"
        ) from None
    return pa, pq
