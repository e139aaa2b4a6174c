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
        ("1,1.1,5\n2,2.1\n", r"row 3 column 'intensity' is not a number: ''"),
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
