"""CSV reader: column mapping, units, time scale and offset, the four covariance sources, and
the one-line errors for a missing file, a missing column and bad values."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from roamfree.io import CsvSpec, ReadError, read_csv


def write(tmp_path, text: str, name: str = "log.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_columns_units_and_constant_covariance(tmp_path):
    path = write(tmp_path, "# a gyro log\ntime,wz_dps,wx_dps,wy_dps,extra\n1.0,90,0,180,x\n2.0,-45,9,0,y\n")
    s = read_csv(
        CsvSpec(path, "Gyro", time="time", z=["wx_dps", "wy_dps", "wz_dps"], units=["deg/s"] * 3, cov=[1e-4] * 3)
    )
    np.testing.assert_array_equal(s.t, [1.0, 2.0])
    np.testing.assert_allclose(s.z, [[0, math.pi, math.pi / 2], [9 * math.pi / 180, 0, -math.pi / 4]], rtol=1e-15)
    np.testing.assert_array_equal(s.cov, np.diag([1e-4] * 3))  # a constant cov is SI already
    assert len(s) == 2 and s.sensor == "Gyro" and s.source == str(path)
    first = s[0]
    assert first.sensor == "Gyro" and first.t == 1.0 and first.cov.shape == (3, 3)
    assert [r.t for r in s] == [1.0, 2.0]


def test_time_scale_and_offset_are_exact_for_nanosecond_stamps(tmp_path):
    # 19-digit nanosecond stamps: float64 of the raw value would lose ~100 ns
    path = write(tmp_path, "t_ns,v\n1432235498039089918,1\n1432235498439201104,2\n")
    s = read_csv(CsvSpec(path, "V", time="t_ns", z=["v"], cov=[1.0], time_scale=1e-9, time_offset=-1432235498.0))
    assert s.t[0] == 0.039089918 and s.t[1] == 0.439201104
    path = write(tmp_path, "t,v\n1432235498.039089918,1\n", "s.csv")
    s = read_csv(CsvSpec(path, "V", time="t", z=["v"], cov=[1.0], time_offset=-1432235498.0))
    assert s.t[0] == 0.039089918


def test_per_row_variances_std_and_full_covariances_with_units(tmp_path):
    path = write(
        tmp_path,
        "t,x_mm,y_mm,vx,vy,sx,sy,c00,c01,c10,c11\n0.5,1000,-2000,4,9,2,3,4,1,1,9\n0.1,10,20,1,1,1,1,1,0,0,1\n",
    )
    common = dict(path=path, sensor="P", time="t", z=["x_mm", "y_mm"], units=["mm", "mm"])
    var = read_csv(CsvSpec(**common, variance_columns=["vx", "vy"]))
    # rows sorted by time; mm → m and mm² → m²
    np.testing.assert_array_equal(var.t, [0.1, 0.5])
    np.testing.assert_allclose(var.z, [[0.01, 0.02], [1.0, -2.0]], rtol=1e-15)
    np.testing.assert_allclose(var.cov[1], np.diag([4e-6, 9e-6]), rtol=1e-12)
    std = read_csv(CsvSpec(**common, std_columns=["sx", "sy"]))
    np.testing.assert_allclose(std.cov[1], np.diag([4e-6, 9e-6]), rtol=1e-12)
    full = read_csv(CsvSpec(**common, covariance_columns=["c00", "c01", "c10", "c11"]))
    np.testing.assert_allclose(full.cov[1], [[4e-6, 1e-6], [1e-6, 9e-6]], rtol=1e-12)
    # cov_units override: the columns are already in m²
    si = read_csv(CsvSpec(**common, variance_columns=["vx", "vy"], cov_units=["m", "m"]))
    np.testing.assert_array_equal(si.cov[1], np.diag([4.0, 9.0]))


def test_quaternion_columns_in_roamfree_order(tmp_path):
    """The mapping picks the order: a file in (x, y, z, w) read as (w, x, y, z); its covariance
    has 3 axes (rotation vector), so z's units do not apply to it."""
    path = write(tmp_path, "t,qx,qy,qz,qw\n0,0,0,0.6,0.8\n")
    s = read_csv(CsvSpec(path, "AHRS", time="t", z=["qw", "qx", "qy", "qz"], variance_columns=["qx", "qy", "qz"]))
    np.testing.assert_array_equal(s.z[0], [0.8, 0, 0, 0.6])


def test_missing_file_and_missing_column_are_one_line_errors(tmp_path):
    with pytest.raises(ReadError) as e:
        read_csv(CsvSpec(tmp_path / "nope.csv", "GPS", time="t", z=["x"], cov=[1.0]))
    assert str(e.value) == f"{tmp_path / 'nope.csv'}: no such file (sensor 'GPS')"
    path = write(tmp_path, "stamp,x,y\n0,1,2\n")
    with pytest.raises(ReadError) as e:
        read_csv(CsvSpec(path, "GPS", time="stamp", z=["x", "y", "z"], cov=[1.0] * 3))
    assert str(e.value) == f"{path}: no column 'z' (sensor 'GPS'; columns: stamp, x, y)"
    with pytest.raises(ReadError, match=r"no column 'time' \(sensor 'GPS'; columns: stamp, x, y\)"):
        read_csv(CsvSpec(path, "GPS", time="time", z=["x"], cov=[1.0]))
    with pytest.raises(ReadError, match=r"no column 'vz'"):
        read_csv(CsvSpec(path, "GPS", time="stamp", z=["x"], variance_columns=["vz"]))


def test_bad_values_name_the_line_and_the_column(tmp_path):
    path = write(tmp_path, "t,x\n0,1\n1,abc\n")
    with pytest.raises(ReadError, match=r"log\.csv: line 3, column 'x': 'abc' is not a number"):
        read_csv(CsvSpec(path, "S", time="t", z=["x"], cov=[1.0]))
    path = write(tmp_path, "t,x\n0,1\nsoon,2\n", "t.csv")
    with pytest.raises(ReadError, match=r"t\.csv: line 3, column 't': 'soon' is not a time stamp"):
        read_csv(CsvSpec(path, "S", time="t", z=["x"], cov=[1.0]))
    path = write(tmp_path, "t,x\n0,1\n1,2,3\n", "f.csv")
    with pytest.raises(ReadError, match=r"f\.csv: line 3 has 3 fields, the header 2"):
        read_csv(CsvSpec(path, "S", time="t", z=["x"], cov=[1.0]))
    path = write(tmp_path, "t,x,x\n0,1,2\n", "d.csv")
    with pytest.raises(ReadError, match=r"column 'x' appears twice"):
        read_csv(CsvSpec(path, "S", time="t", z=["x"], cov=[1.0]))
    path = write(tmp_path, "# only a comment\n", "e.csv")
    with pytest.raises(ReadError, match=r"empty file, no header row"):
        read_csv(CsvSpec(path, "S", time="t", z=["x"], cov=[1.0]))


def test_non_finite_rows_are_an_error_or_counted_when_skipped(tmp_path):
    path = write(tmp_path, "t,x,v\n0,1,1\n1,nan,1\n2,3,inf\n3,4,1\n")
    with pytest.raises(
        ReadError, match=r"line 3: time, z or covariance is not a finite number \(sensor 'S'; set skip_invalid"
    ):
        read_csv(CsvSpec(path, "S", time="t", z=["x"], variance_columns=["v"]))
    s = read_csv(CsvSpec(path, "S", time="t", z=["x"], variance_columns=["v"], skip_invalid=True))
    np.testing.assert_array_equal(s.t, [0.0, 3.0])
    assert s.skipped == {"not a finite number": 2}


def test_covariance_source_and_unit_errors(tmp_path):
    path = write(tmp_path, "t,x,v\n0,1,1\n")
    with pytest.raises(
        ReadError, match=r"give exactly one of cov, variance_columns, std_columns, covariance_columns \(none given\)"
    ):
        read_csv(CsvSpec(path, "S", time="t", z=["x"]))
    with pytest.raises(ReadError, match=r"\(constant, variance given\)"):
        read_csv(CsvSpec(path, "S", time="t", z=["x"], cov=[1.0], variance_columns=["v"]))
    with pytest.raises(ReadError, match=r"unknown unit 'furlong'"):
        read_csv(CsvSpec(path, "S", time="t", z=["x"], cov=[1.0], units=["furlong"]))
    with pytest.raises(ReadError, match=r"units needs 1 entries"):
        read_csv(CsvSpec(path, "S", time="t", z=["x"], cov=[1.0], units=["m", "m"]))
    with pytest.raises(ReadError, match=r"cov variances must be finite and positive"):
        read_csv(CsvSpec(path, "S", time="t", z=["x"], cov=[-1.0]))
    with pytest.raises(ReadError, match=r"geodetic z needs 3 columns"):
        read_csv(CsvSpec(path, "S", time="t", z=["x"], cov=[1.0] * 3, geodetic=True))


@settings(max_examples=40, deadline=None)
@given(
    rows=st.lists(
        st.tuples(
            st.floats(-1e6, 1e6, allow_nan=False),
            st.floats(-1e3, 1e3, allow_nan=False),
            st.floats(-1e3, 1e3, allow_nan=False),
            st.floats(1e-6, 1e3),
        ),
        min_size=1,
        max_size=30,
    )
)
def test_any_table_reads_back_sorted_and_exact(tmp_path_factory, rows):
    path = tmp_path_factory.mktemp("csv") / "r.csv"
    path.write_text("t,a,b,v\n" + "".join(f"{t!r},{a!r},{b!r},{v!r}\n" for t, a, b, v in rows))
    s = read_csv(CsvSpec(path, "S", time="t", z=["b", "a"], variance_columns=["v", "v"]))
    order = sorted(range(len(rows)), key=lambda i: rows[i][0])  # stable, like the reader
    np.testing.assert_array_equal(s.t, [rows[i][0] for i in order])
    np.testing.assert_array_equal(s.z, [[rows[i][2], rows[i][1]] for i in order])
    np.testing.assert_array_equal(s.cov[:, 0, 0], [rows[i][3] for i in order])
