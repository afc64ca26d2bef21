"""Reading and checking time-series tables (flexdesign.timeseries): CSV and Parquet round trips,
and every bad file refused naming its row and column."""

from __future__ import annotations

import numpy as np
import pytest

from flexdesign.errors import ParameterError
from flexdesign.timeseries import check_time, column_name, read_table


def _csv(tmp_path, text: str, name: str = "ref.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_csv_round_trip_with_units_comments_and_optional_columns(tmp_path):
    t = np.linspace(0.0, 1.0, 11)
    theta = np.sin(t)
    lines = ["# logged on the rig", "t [s],theta_d [rad],other", ""]
    lines += [f"{float(a)!r},{float(b)!r},x" for a, b in zip(t, theta, strict=True)]
    path = _csv(tmp_path, "\n".join(lines) + "\n")
    out = read_table(path, columns=("t", "theta_d"), optional=("theta_d_dot",), what="ref",
                     units={"t": "s", "theta_d": "rad"})
    assert set(out) == {"t", "theta_d"}  # the optional column is absent, "other" is not read
    np.testing.assert_array_equal(out["t"], t)
    np.testing.assert_array_equal(out["theta_d"], theta)


def test_semicolon_separated_csv_is_read(tmp_path):
    path = _csv(tmp_path, "t;u\n0;1.5\n0.001;-2\n")
    out = read_table(path, columns=("t", "u"), what="--voltage")
    np.testing.assert_array_equal(out["u"], [1.5, -2.0])


def test_parquet_round_trip_whatever_the_file_name(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    t = np.arange(5) * 1e-3
    path = tmp_path / "log.dat"  # recognised by its magic bytes, not by its name
    pq.write_table(pa.table({"t [s]": t, "u": np.arange(5, dtype=np.int64)}), path)
    out = read_table(path, columns=("t", "u"), what="log")
    np.testing.assert_array_equal(out["t"], t)
    np.testing.assert_array_equal(out["u"], np.arange(5.0))


def test_parquet_null_names_row_and_column(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = tmp_path / "log.parquet"
    pq.write_table(pa.table({"t": [0.0, 0.1, 0.2], "u": [1.0, None, 2.0]}), path)
    with pytest.raises(ParameterError, match=r"log: .*log.parquet: row 2, column 'u': null"):
        read_table(path, columns=("t", "u"), what="log")


def test_column_name_splits_the_unit():
    assert column_name(" t [s] ") == ("t", "s")
    assert column_name("theta_d") == ("theta_d", None)


@pytest.mark.parametrize(("text", "match"), [
    ("t,theta_d\n0,0\n0.1,nan\n", r"row 2 \(line 3\), column 'theta_d': NaN"),
    ("t,theta_d\n0,0\n0.1,inf\n", r"row 2 \(line 3\), column 'theta_d': inf"),
    ("t,theta_d\n0,0\n0.1,abc\n", r"row 2 \(line 3\), column 'theta_d': 'abc' is not a number"),
    ("t,theta_d\n0,0\n0.1,\n", r"row 2 \(line 3\), column 'theta_d': empty"),
    ("t,theta_d\n0,0\n0.2,1\n0.1,2\n", r"row 3 \(line 4\), column 't': time 0.1 s is not after"),
    ("t,theta_d\n0,0\n0,1\n", r"row 2 \(line 3\), column 't': time 0 s is not after"),
    ("t,theta_d\n0,0\n", r"too short: 1 row, a time series needs at least 2"),
    ("t,theta_d\n", r"too short: 0 rows"),
    ("", r"empty: no header row"),
    ("t,angle\n0,0\n1,1\n", r"missing column 'theta_d' \(the file has: 't', 'angle'"),
    ("t,theta_d\n0,0,1\n1,1\n", r"row 1 \(line 2\): 3 fields, the header has 2"),
    ("t,theta_d [deg]\n0,0\n1,1\n", r"column 'theta_d' is in \[deg\] by its header, expected "
                                    r"\[rad\]"),
])
def test_bad_csv_names_the_problem(tmp_path, text, match):
    path = _csv(tmp_path, text)
    with pytest.raises(ParameterError, match=r"^trajectory.file: .*ref.csv: " + ".*" + match):
        read_table(path, columns=("t", "theta_d"), what="trajectory.file",
                   units={"theta_d": "rad"})


def test_unreadable_and_binary_files(tmp_path):
    with pytest.raises(ParameterError, match=r"ref: .*missing.csv: cannot read the file"):
        read_table(tmp_path / "missing.csv", columns=("t",), what="ref")
    with pytest.raises(ParameterError, match=r"cannot read the file"):
        read_table(tmp_path, columns=("t",), what="ref")
    bad = tmp_path / "x.csv"
    bad.write_bytes(b"t,u\n\xff\xfe\n")
    with pytest.raises(ParameterError, match=r"not UTF-8 text \(byte 0xff at offset 4\)"):
        read_table(bad, columns=("t",), what="ref")
    broken = tmp_path / "y.parquet"
    broken.write_bytes(b"PAR1 not really")
    with pytest.raises(ParameterError, match=r"not a readable Parquet file"):
        read_table(broken, columns=("t",), what="ref")


def test_check_time_span_and_rows():
    check_time([0.0, 1e-3], what="x", period=1e-3)  # exactly one period is enough
    with pytest.raises(ParameterError, match=r"x: too short: it spans 0.0005 s, less than one "
                                             r"sampling period \(0.001 s\)"):
        check_time([0.0, 5e-4], what="x", period=1e-3)
    with pytest.raises(ParameterError, match=r"x: row 3: time 0.5 s is not after the previous "
                                             r"row's 1 s"):
        check_time([0.0, 1.0, 0.5], what="x")
    with pytest.raises(ParameterError, match=r"x: row 2: time is nan"):
        check_time([0.0, np.nan], what="x")
