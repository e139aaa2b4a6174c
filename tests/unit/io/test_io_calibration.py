"""slam_ann.io.calibration: one CSV column parser for the table and for extra feature columns."""

import numpy as np
import pytest

from slam_ann.errors import DataError, LogFormatError
from slam_ann.io.calibration import (
    CalibrationTable,
    read_calibration_table,
    read_csv_column,
    read_csv_header,
    write_calibration_table,
)


def _csv(path, text):
    path.write_text(text)
    return path


def test_round_trip_and_extra_column(tmp_path):
    t = CalibrationTable([1.0, 2.0], [1.01, 2.02], [0.0, 0.1], "lds01", 3)
    back = read_calibration_table(write_calibration_table(t, tmp_path / "c.csv"))
    np.testing.assert_allclose(back.reading, [1.01, 2.02])
    assert (back.profile, back.unit) == ("lds01", 3)
    p = _csv(tmp_path / "i.csv", "true_distance,reading, intensity\n1,1.1,100\n2,2.1,7.5\n")
    assert read_csv_header(p) == ["true_distance", "reading", "intensity"]
    np.testing.assert_array_equal(read_csv_column(p, "intensity"), [100.0, 7.5])
    assert read_csv_header(tmp_path / "none.csv") is None
    assert read_csv_header(_csv(tmp_path / "e.csv", "")) == []


@pytest.mark.parametrize(
    ("body", "match"),
    [
        ("1,1.1,x\n", r"row 2 column 'intensity' is not a number: 'x'"),
        ("1,1.1,5\n2,2.1,\n", r"row 3 column 'intensity' is not a number: ''"),
        ("1,1.1,5\n2,2.1,inf\n", r"1 row\(s\) have non-finite 'intensity', first at row 3"),
    ],
)
def test_bad_column_values_name_file_row_column_and_value(tmp_path, body, match):
    p = _csv(tmp_path / "bad.csv", "true_distance,reading,intensity\n" + body)
    with pytest.raises(DataError, match=rf"bad.csv: {match}"):
        read_csv_column(p, "intensity")


def test_table_and_column_share_the_messages(tmp_path):
    p = _csv(tmp_path / "t.csv", "true_distance,reading\n1,1.0\n2,nan\n")
    with pytest.raises(
        DataError, match=r"t.csv: 1 row\(s\) have non-finite 'reading', first at row 3"
    ):
        read_calibration_table(p)
    with pytest.raises(
        DataError, match=r"t.csv: 1 row\(s\) have non-finite 'reading', first at row 3"
    ):
        read_csv_column(p, "reading")
    with pytest.raises(LogFormatError, match=r"t.csv: calibration table lacks column 'gain'"):
        read_csv_column(p, "gain")


HEADER = "true_distance,reading,beam_angle,profile,unit\n"


@pytest.mark.parametrize(
    ("body", "line", "found"),
    [
        ("1,1.0,0,lds01,0\n2,2.0,0,9,lds01,0\n", 3, 6),  # a stray field shifts profile/unit
        ("1,1.0,0,lds01,0\n2,2.0,lds01,0\n", 3, 4),
        ("1,1.0,0,lds01,0\n\n2,2.0,0,lds01,0\n", 3, 0),
        ('1,1.0,0,"lds\n01",0\n2,2.0,0,lds01\n', 4, 4),  # a quoted field spans two lines
    ],
)
def test_rows_with_another_field_count_than_the_header_are_refused(tmp_path, body, line, found):
    p = _csv(tmp_path / "f.csv", HEADER + body)
    for read in (read_calibration_table, lambda q: read_csv_column(q, "reading")):
        with pytest.raises(LogFormatError) as err:
            read(p)
        msg = str(err.value)
        assert msg.startswith(f"{p}: line {line}: expected 5 fields ") and "\n" not in msg
        assert f"found {found}" in msg


@pytest.mark.parametrize(
    ("body", "match"),
    [
        (
            "1,1.0,0,lds01,0\n2,2.0,0,lds01,0\n3,3.0,0,gazebo,0\n",
            r"line 4: profile 'gazebo' differs from 'lds01' on line 2",
        ),
        (
            "1,1.0,0,lds01,3\n2,2.0,0,lds01,3.0\n3,3.0,0,lds01,4\n",
            r"line 4: unit '4' differs from '3' on line 2",
        ),
        ("1,1.0,0,lds01,3\n2,2.0,0,lds01,3.5\n", r"line 3 column 'unit' is not a whole number"),
        ("1,1.0,0,lds01,x\n", r"line 2 column 'unit' is not a whole number: 'x'"),
    ],
)
def test_profile_and_unit_are_checked_on_every_row(tmp_path, body, match):
    p = _csv(tmp_path / "m.csv", HEADER + body)
    with pytest.raises(DataError, match=rf"m.csv: {match}") as err:
        read_calibration_table(p)
    assert "\n" not in str(err.value)


def test_parquet_tables_check_profile_and_unit_on_every_row(tmp_path):
    pa = pytest.importorskip("pyarrow")
    import pyarrow.parquet as pq

    t = CalibrationTable([1.0, 2.0], [1.01, 2.02], [0.0, 0.1], "lds01", 3)
    back = read_calibration_table(write_calibration_table(t, tmp_path / "ok.parquet"))
    assert (back.profile, back.unit) == ("lds01", 3)
    cols = {"true_distance": [1.0, 2.0], "reading": [1.0, 2.0], "profile": ["a", "a"]}
    pq.write_table(pa.table({**cols, "unit": [3, 7]}), tmp_path / "m.parquet")
    with pytest.raises(DataError, match=r"m.parquet: row 3: unit 7 differs from 3 on row 2"):
        read_calibration_table(tmp_path / "m.parquet")
