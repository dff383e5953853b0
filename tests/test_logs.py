"""Tests of softobs.io.logs: reading and validating input logs (FORMATS.md "Input logs")."""

from __future__ import annotations

import gzip
import os
import string

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from softobs.atomic import write_csv
from softobs.errors import DataError
from softobs.io.logs import (
    Log,
    length_factor,
    log_from_arrays,
    pressure_factor,
    read_log,
)
from softobs.units import PSI as PSI_TO_PA

MARKERS = ["m1", "m2"]
HEADER = "time,pressure,m1_x,m1_y,m1_z,m2_x,m2_y,m2_z"


def row(t, p=1.0, m1=("0.01", "0.1", "0.05"), m2=("0.02", "0.15", "0.06")) -> str:
    return ",".join([str(t), str(p), *m1, *m2])


def good_text(n: int = 4) -> str:
    return HEADER + "\n" + "\n".join(row(0.1 * i, 1.0 + 0.5 * i) for i in range(n)) + "\n"


def write(tmp_path, text: str, name: str = "log.csv"):
    p = tmp_path / name
    p.write_text(text, encoding="utf-8", newline="")
    return str(p)


def sample_frame(n: int = 50, seed: int = 0) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.005, 0.02, n))
    df = pd.DataFrame({"time": t, "pressure": rng.uniform(0.0, 3.5, n)})
    for k, m in enumerate(["m1", "m2", "m3"]):
        df[f"{m}_x"] = rng.normal(0.0, 0.02, n)
        df[f"{m}_y"] = 0.1 + 0.01 * k + rng.normal(0.0, 0.01, n)
        df[f"{m}_z"] = 0.05 * (k + 1) + rng.normal(0.0, 0.01, n)
    df.loc[[3, 7], "m2_y"] = np.nan  # occluded
    df["true_q_alpha1"] = rng.normal(size=n)
    df["true_subsystem"] = rng.integers(1, 5, n)
    df.loc[5, "true_q_alpha1"] = np.nan
    df["note"] = "ok"
    return df


# ---------------------------------------------------------------------------------------
# Bad inputs: one DataError, naming the file, the line and the column
# ---------------------------------------------------------------------------------------
BAD = [
    # id, file text, read_log kwargs, substrings the message must contain
    ("empty", "", {}, ["empty"]),
    ("blank", "\n  \n\n", {}, ["empty"]),
    ("header-only", HEADER + "\n", {}, ["line 1", "no data lines", "at least 2"]),
    (
        "no-time",
        "pressure,m1_x,m1_y,m1_z,m2_x,m2_y,m2_z\n1,1,1,1,1,1,1\n",
        {},
        ["missing column(s) time", "Found columns: pressure, m1_x"],
    ),
    (
        "no-pressure",
        "time,m1_x,m1_y,m1_z,m2_x,m2_y,m2_z\n0,1,1,1,1,1,1\n",
        {},
        ["missing column(s) pressure", "--pressure"],
    ),
    (
        "no-marker-cols",
        "time,pressure,m1_x,m1_y,m1_z,m2_x\n0,1,0.1,0.1,0.1,0.1\n",
        {},
        ["missing column(s) m2_y, m2_z", "m1, m2", "Found columns: time, pressure, m1_x"],
    ),
    (
        "case-hint",
        "Time,pressure,m1_x,m1_y,m1_z,m2_x,m2_y,m2_z\n0,1,1,1,1,1,1,1\n",
        {},
        ["missing column(s) time", "'Time' for 'time'"],
    ),
    (
        "semicolons",
        "time;pressure;m1_x;m1_y;m1_z;m2_x;m2_y;m2_z\n0;1;1;1;1;1;1;1\n",
        {},
        ["missing column(s)", "';'", "comma-separated"],
    ),
    (
        "dup-column",
        HEADER + ",time\n" + row(0) + ",0\n" + row(1) + ",1\n",
        {},
        ["line 1", "'time' appears 2 times", "columns 1 and 9"],
    ),
    (
        "non-numeric",
        HEADER
        + "\n"
        + row(0)
        + "\n"
        + row(0.1)
        + "\n"
        + row(0.2, m1=("0.01", "abc", "0.05"))
        + "\n",
        {},
        ["line 4", "column 'm1_y'", "'abc'", "expected a marker coordinate in m"],
    ),
    (
        "first-bad-cell-by-line",
        HEADER
        + "\n"
        + row(0)
        + "\n"
        + row(0.1, m2=("x2", "0.1", "0.1"))
        + "\n"
        + row("t3", m1=("y1", "0", "0"))
        + "\n",
        {},
        ["line 3", "column 'm2_x'", "'x2'"],
    ),
    (
        "first-bad-cell-leftmost",
        HEADER
        + "\n"
        + row(0)
        + "\n"
        + row(0.1, m1=("0.1", "0.1", "zz"), m2=("x2", "0", "0"))
        + "\n",
        {},
        ["line 3", "column 'm1_z'", "'zz'"],
    ),
    (
        "bad-time-cell",
        HEADER + "\n" + row(0) + "\n" + row("1.0.1") + "\n",
        {},
        ["line 3", "column 'time'", "'1.0.1'", "a time in s"],
    ),
    (
        "bad-pressure-cell",
        HEADER + "\n" + row(0) + "\n" + row(0.1, p="2psi") + "\n",
        {},
        ["line 3", "column 'pressure'", "'2psi'", "a pressure in psi"],
    ),
    (
        "inf-cell",
        HEADER + "\n" + row(0) + "\n" + row(0.1, m2=("inf", "0", "0")) + "\n",
        {},
        ["line 3", "column 'm2_x'", "inf", "finite"],
    ),
    (
        "bool-cell",
        HEADER + "\n" + row(0) + "\n" + row(0.1, p="True") + "\n",
        {},
        ["line 3", "'True'"],
    ),
    (
        "time-empty",
        HEADER + "\n" + row(0) + "\n" + row("") + "\n" + row(0.2) + "\n",
        {},
        ["line 3", "column 'time'", "empty"],
    ),
    (
        "time-nan",
        HEADER + "\n" + row(0) + "\n" + row(0.1) + "\n" + row("NaN") + "\n",
        {},
        ["line 4", "column 'time'", "empty or NaN"],
    ),
    (
        "time-decreasing",
        HEADER + "\n" + row(0) + "\n" + row(0.2) + "\n" + row(0.1) + "\n",
        {},
        ["line 4", "0.1 s is not after 0.2 s on line 3", "strictly increasing"],
    ),
    (
        "time-duplicated",
        HEADER + "\n" + row(0) + "\n" + row(0.1) + "\n" + row(0.1) + "\n",
        {},
        ["line 4", "duplicated", "line 3", "strictly increasing"],
    ),
    (
        "pressure-empty",
        HEADER + "\n" + row(0) + "\n" + row(0.1) + "\n" + row(0.2, p="") + "\n" + row(0.3) + "\n",
        {},
        ["line 4", "column 'pressure'", "empty"],
    ),
    (
        "pressure-negative",
        HEADER + "\n" + row(0) + "\n" + row(0.1, p=-0.25) + "\n",
        {},
        ["line 3", "column 'pressure'", "-0.25 psi is negative", "--pressure-unit"],
    ),
    (
        "pressure-negative-kpa",
        HEADER + "\n" + row(0) + "\n" + row(0.1, p=-3) + "\n",
        {"pressure_unit": "kPa"},
        ["line 3", "-3 kPa is negative"],
    ),
    ("one-sample", HEADER + "\n" + row(0) + "\n", {}, ["only 1 sample", "line 2", "at least 2"]),
    (
        "too-many-fields",
        HEADER + "\n" + row(0) + "\n" + row(0.1) + ",7\n" + row(0.2) + "\n",
        {},
        ["line 3", "has 9 fields", "header (line 1) has 8"],
    ),
    (
        "truncated",
        HEADER + "\n" + row(0) + "\n" + row(0.1) + "\n0.2,1,0.01,0.1",
        {},
        ["line 4", "has 4 fields", "truncated"],
    ),
    (
        "blank-lines-keep-line-numbers",
        "\n" + HEADER + "\n\n" + row(0) + "\n   \n" + row(0.1, p="bad") + "\n",
        {},
        ["line 6", "column 'pressure'", "'bad'"],
    ),
    (
        "crlf-line-numbers",
        (HEADER + "\n" + row(0) + "\n" + row(0.1) + "\n" + row(0.05) + "\n").replace("\n", "\r\n"),
        {},
        ["line 4", "strictly increasing"],
    ),
    (
        "markers-in-mm",
        HEADER
        + "\n"
        + row(0, m1=("10", "100", "50"), m2=("20", "150", "60"))
        + "\n"
        + row(0.1, m1=("10", "100", "50"), m2=("20", "150", "60"))
        + "\n",
        {},
        ["median distance", "--marker-unit mm"],
    ),
    (
        "markers-in-cm",
        HEADER
        + "\n"
        + row(0, m1=("1", "10", "5"), m2=("2", "15", "6"))
        + "\n"
        + row(0.1, m1=("1", "10", "5"), m2=("2", "15", "6"))
        + "\n",
        {},
        ["--marker-unit cm"],
    ),
    (
        "markers-in-m-declared-mm",
        HEADER
        + "\n"
        + row(0, m1=("0.01", "0.05", "0.02"), m2=("0.02", "0.06", "0.03"))
        + "\n"
        + row(0.1, m1=("0.01", "0.05", "0.02"), m2=("0.02", "0.06", "0.03"))
        + "\n",
        {"marker_unit": "mm"},
        ["less than 0.1 mm", "--marker-unit m "],
    ),
    (
        "markers-absurd",
        HEADER
        + "\n"
        + row(0, m1=("1e9", "0", "0"), m2=("1e9", "0", "0"))
        + "\n"
        + row(0.1, m1=("1e9", "0", "0"), m2=("1e9", "0", "0"))
        + "\n",
        {},
        ["more than 5 m", "Check the marker columns"],
    ),
    (
        "unknown-pressure-unit",
        good_text(),
        {"pressure_unit": "bar"},
        ["unknown pressure unit 'bar'", "psi, kPa, Pa"],
    ),
    (
        "unknown-marker-unit",
        good_text(),
        {"marker_unit": "inch"},
        ["unknown marker unit 'inch'", "m, cm, mm"],
    ),
]


@pytest.mark.parametrize("text,kwargs,needles", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_logs(tmp_path, text, kwargs, needles):
    path = write(tmp_path, text)
    with pytest.raises(DataError) as ei:
        read_log(path, MARKERS, **kwargs)
    msg = str(ei.value)
    if not kwargs.get("pressure_unit", "psi") == "bar" and kwargs.get("marker_unit") != "inch":
        assert msg.startswith(path + ":"), msg
    for needle in needles:
        assert needle in msg, f"{needle!r} not in {msg!r}"
    assert "\n" not in msg


BAD_BYTES = [
    ("gz-name-not-gzip", "log.csv.gz", good_text().encode(), ["ends in .gz", "not gzip"]),
    ("corrupt-gzip", "log.csv.gz", gzip.compress(good_text().encode())[:30], ["corrupt"]),
    ("binary", "log.csv", b"PK\x03\x04\x00\x00binary", ["NUL byte", "binary", "line 1"]),
    ("utf16", "log.csv", good_text().encode("utf-16"), ["UTF-16"]),
]


@pytest.mark.parametrize(
    "name,data,needles", [b[1:] for b in BAD_BYTES], ids=[b[0] for b in BAD_BYTES]
)
def test_bad_files(tmp_path, name, data, needles):
    p = tmp_path / name
    p.write_bytes(data)
    with pytest.raises(DataError) as ei:
        read_log(p, MARKERS)
    for needle in needles:
        assert needle in str(ei.value)


def test_missing_file(tmp_path):
    with pytest.raises(DataError, match=r"nope\.csv: file not found"):
        read_log(tmp_path / "nope.csv", MARKERS)


def test_directory_instead_of_file(tmp_path):
    with pytest.raises(DataError, match="is a folder"):
        read_log(tmp_path, MARKERS)


def test_bad_marker_names(tmp_path):
    path = write(tmp_path, good_text())
    with pytest.raises(DataError, match="duplicated marker name"):
        read_log(path, ["m1", "m1"])
    with pytest.raises(DataError, match="sequence of marker names"):
        read_log(path, "m1")


# ---------------------------------------------------------------------------------------
# Good inputs
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["log.csv", "log.csv.gz"])
def test_round_trip(tmp_path, name):
    df = sample_frame()
    path = tmp_path / name
    write_csv(path, df, float_format="%.17g")
    log = read_log(path, ["m1", "m2", "m3"])
    assert isinstance(log, Log)
    assert log.path == str(path)
    np.testing.assert_array_equal(log.time, df["time"].to_numpy())
    np.testing.assert_allclose(log.pressure, df["pressure"].to_numpy() * PSI_TO_PA, rtol=1e-15)
    assert log.markers.shape == (50, 3, 3)
    assert log.marker_names == ("m1", "m2", "m3")
    for k, m in enumerate(["m1", "m2", "m3"]):
        expect = df[[f"{m}_x", f"{m}_y", f"{m}_z"]].to_numpy()
        expect[np.isnan(expect).any(axis=1)] = np.nan
        np.testing.assert_array_equal(log.markers[:, k, :], expect)
    assert np.isnan(log.markers[[3, 7], 1, :]).all()
    assert log.missing.sum() == 2 and log.missing[3, 1] and log.missing[7, 1]
    assert set(log.truth) == {"true_q_alpha1", "true_subsystem"}
    np.testing.assert_array_equal(log.truth["true_q_alpha1"], df["true_q_alpha1"].to_numpy())
    np.testing.assert_array_equal(log.truth["true_subsystem"], df["true_subsystem"].to_numpy())
    assert log.truth["true_subsystem"].dtype == float
    assert log.warnings == ()
    assert log.markers_flat.shape == (50, 9)
    np.testing.assert_array_equal(log.markers_flat[:, 3:6], log.markers[:, 1, :])


def test_round_trip_default_float_format(tmp_path):
    df = sample_frame()
    write_csv(tmp_path / "a.csv.gz", df)
    log = read_log(tmp_path / "a.csv.gz", ["m1", "m2", "m3"])
    np.testing.assert_allclose(log.time, df["time"], rtol=1e-8)
    np.testing.assert_allclose(log.markers[:, 0, 1], df["m1_y"], rtol=1e-8)


def test_same_data_same_gz_bytes(tmp_path):
    df = sample_frame()
    write_csv(tmp_path / "a.csv.gz", df)
    write_csv(tmp_path / "b.csv.gz", sample_frame())
    assert (tmp_path / "a.csv.gz").read_bytes() == (tmp_path / "b.csv.gz").read_bytes()


def test_gzip_recognized_by_content(tmp_path):
    p = tmp_path / "log.csv"
    p.write_bytes(gzip.compress(good_text().encode()))
    assert read_log(p, MARKERS).n_samples == 4


def test_log_arrays_read_only(tmp_path):
    log = read_log(write(tmp_path, good_text()), MARKERS)
    for a in (log.time, log.pressure, log.markers):
        with pytest.raises(ValueError):
            a[0] = 1.0


@pytest.mark.parametrize(
    "unit,factor",
    [("psi", 0.45359237 * 9.80665 / 0.0254**2), ("kPa", 1000.0), ("Pa", 1.0), ("KPA", 1000.0)]
)
def test_pressure_units(tmp_path, unit, factor):
    log = read_log(write(tmp_path, good_text()), MARKERS, pressure_unit=unit)
    np.testing.assert_allclose(log.pressure, np.array([1.0, 1.5, 2.0, 2.5]) * factor)
    assert pressure_factor(unit) == factor


@pytest.mark.parametrize("unit,factor", [("m", 1.0), ("cm", 0.01), ("mm", 0.001), ("MM", 0.001)])
def test_marker_units(tmp_path, unit, factor):
    vals = {"m": 0.1, "cm": 10.0, "mm": 100.0}[unit.lower()]
    s = str(vals)
    text = HEADER + "\n" + "\n".join(row(i, m1=(s, s, s), m2=(s, "0", "0")) for i in range(3))
    log = read_log(write(tmp_path, text), MARKERS, marker_unit=unit)
    np.testing.assert_allclose(log.markers[:, 0, :], 0.1)
    np.testing.assert_allclose(log.markers[:, 1, :], [[0.1, 0.0, 0.0]] * 3)
    assert length_factor(unit) == factor


def test_missing_marker_cells(tmp_path):
    text = (
        HEADER
        + "\n"
        + row(0.0)
        + "\n"
        + row(0.1, m1=("", "0.1", "0.05"))
        + "\n"  # one empty cell: m1 missing
        + row(0.2, m1=("0.01", "NaN", "0.05"))
        + "\n"  # NaN token
        + row(0.3, m2=("0.02", "  ", "0.06"))
        + "\n"  # blank cell
        + row(0.4, m2=(" nan ", "-nan", ""))
        + "\n"
        + row(0.5)
        + "\n"
    )
    log = read_log(write(tmp_path, text), MARKERS)
    expect = np.array([[0, 0], [1, 0], [1, 0], [0, 1], [0, 1], [0, 0]], dtype=bool)
    np.testing.assert_array_equal(log.missing, expect)
    assert np.isnan(log.markers[expect]).all()
    np.testing.assert_array_equal(log.markers[1, 1], [0.02, 0.15, 0.06])


def test_foreign_markers_warn(tmp_path):
    text = (
        HEADER
        + ",m9_x,m9_y,m9_z,m8_z,true_m1_x\n"
        + "\n".join(row(i) + ",1,2,3,4,5" for i in range(3))
    )
    log = read_log(write(tmp_path, text), MARKERS)
    (w,) = log.warnings
    assert "m9 (m9_x, m9_y, m9_z)" in w and "m8 (m8_z)" in w
    assert "true_m1_x" not in w
    assert "m1, m2" in w
    assert log.markers.shape == (3, 2, 3)


def test_marker_without_samples_warns(tmp_path):
    text = HEADER + "\n" + "\n".join(row(i, m2=("", "", "")) for i in range(3))
    log = read_log(write(tmp_path, text), MARKERS)
    assert any("'m2' has no valid sample" in w for w in log.warnings)
    assert log.missing[:, 1].all()


def test_other_columns_ignored_even_if_text(tmp_path):
    text = HEADER + ",note,extra\n" + "\n".join(row(i) + ",hello world,x;y" for i in range(3))
    log = read_log(write(tmp_path, text), MARKERS)
    assert log.n_samples == 3 and log.truth == {}


def test_bad_truth_cell_is_error(tmp_path):
    text = HEADER + ",true_q_alpha1\n" + row(0) + ",1\n" + row(1) + ",oops\n"
    with pytest.raises(DataError, match=r"line 3, column 'true_q_alpha1': 'oops'"):
        read_log(write(tmp_path, text), MARKERS)


def test_bom_quotes_crlf_whitespace(tmp_path):
    header = ",".join(f'"{c}"' for c in HEADER.split(","))
    text = "\ufeff" + header + "\r\n" + " 0 , 1 ,0.01,0.1,0.05,0.02,0.15,0.06\r\n" + row(1) + "\r\n"
    log = read_log(write(tmp_path, text), MARKERS)
    np.testing.assert_array_equal(log.time, [0.0, 1.0])


def test_quoted_numbers(tmp_path):
    text = HEADER + "\n" + row(0) + '\n"1","1.5","0.01","0.1","0.05","0.02","0.15","0.06"\n'
    log = read_log(write(tmp_path, text), MARKERS)
    np.testing.assert_allclose(log.pressure, [PSI_TO_PA, 1.5 * PSI_TO_PA])


def test_irregular_times(tmp_path):
    text = HEADER + "\n" + "\n".join(row(t) for t in [0.0, 0.001, 0.5, 0.5001, 3.0])
    log = read_log(write(tmp_path, text), MARKERS)
    np.testing.assert_array_equal(log.time, [0.0, 0.001, 0.5, 0.5001, 3.0])


def test_zero_markers(tmp_path):
    log = read_log(write(tmp_path, good_text()), [])
    assert log.markers.shape == (4, 0, 3)


# ---------------------------------------------------------------------------------------
# Separate pressure file
# ---------------------------------------------------------------------------------------
MHEADER = "time,m1_x,m1_y,m1_z,m2_x,m2_y,m2_z"


def marker_file(tmp_path, times, extra_header="", extra=""):
    lines = [MHEADER + extra_header]
    lines += [f"{t},0.01,0.1,0.05,0.02,0.15,0.06{extra}" for t in times]
    return write(tmp_path, "\n".join(lines) + "\n", "markers.csv")


def pressure_file(tmp_path, times, values, name="pressure.csv"):
    text = "time,pressure\n" + "\n".join(
        f"{t:.17g},{v:.17g}" for t, v in zip(times, values, strict=True)
    )
    return write(tmp_path, text + "\n", name)


def test_pressure_interpolated(tmp_path):
    t_m = np.round(np.arange(11) * 0.1, 10)
    t_p = np.array([-0.05, 0.15, 0.35, 0.55, 0.75, 0.95, 1.05])
    mpath = marker_file(tmp_path, t_m)
    ppath = pressure_file(tmp_path, t_p, 2.0 + 3.0 * t_p)  # linear in t: exact
    log = read_log(mpath, MARKERS, pressure_path=ppath, pressure_unit="kPa")
    np.testing.assert_allclose(log.pressure, (2.0 + 3.0 * t_m) * 1e3, rtol=1e-12)
    assert log.path == mpath
    assert log.warnings == ()


def test_pressure_never_extrapolated(tmp_path):
    mpath = marker_file(tmp_path, [0.0, 0.5, 1.0])
    ppath = pressure_file(tmp_path, [0.2, 0.5, 0.8], [1.0, 2.0, 3.0])
    with pytest.raises(DataError) as ei:
        read_log(mpath, MARKERS, pressure_path=ppath)
    msg = str(ei.value)
    for needle in [
        ppath,
        "covers 0.2 s to 0.8 s",
        "runs from 0 s to 1 s",
        "starts 0.2 s after the first log sample",
        "ends 0.2 s before the last log sample",
        "--hold-pressure",
    ]:
        assert needle in msg, msg


def test_pressure_short_at_one_end(tmp_path):
    mpath = marker_file(tmp_path, [0.0, 0.5, 1.0])
    ppath = pressure_file(tmp_path, [0.0, 0.9], [1.0, 2.0])
    with pytest.raises(DataError, match=r"ends 0\.1 s before") as ei:
        read_log(mpath, MARKERS, pressure_path=ppath)
    assert "starts" not in str(ei.value)


def test_hold_pressure(tmp_path):
    mpath = marker_file(tmp_path, [0.0, 0.5, 1.0])
    ppath = pressure_file(tmp_path, [0.2, 0.5, 0.8], [1.0, 2.0, 3.0])
    log = read_log(mpath, MARKERS, pressure_path=ppath, hold_pressure=True)
    np.testing.assert_allclose(log.pressure, np.array([1.0, 2.0, 3.0]) * PSI_TO_PA)


def test_marker_file_pressure_column_ignored(tmp_path):
    mpath = marker_file(tmp_path, [0.0, 1.0], extra_header=",pressure", extra=",9")
    ppath = pressure_file(tmp_path, [0.0, 1.0], [1.0, 1.0])
    log = read_log(mpath, MARKERS, pressure_path=ppath, pressure_unit="Pa")
    np.testing.assert_array_equal(log.pressure, [1.0, 1.0])
    assert any("'pressure' column is ignored" in w for w in log.warnings)


@pytest.mark.parametrize(
    "text,needles",
    [
        ("time,p\n0,1\n1,2\n", ["missing column(s) pressure", "time and pressure"]),
        ("time,pressure\n0,1\n1,-2\n", ["line 3", "negative"]),
        ("time,pressure\n0,1\n0,2\n", ["line 3", "duplicated"]),
        ("time,pressure\n0,1\n1,\n", ["line 3", "column 'pressure'", "empty"]),
        ("time,pressure\n0,1\n", ["only 1 sample"]),
        ("time,pressure\n0,1\nx,2\n", ["line 3", "column 'time'", "'x'"]),
        ("", ["empty"]),
    ],
)
def test_bad_pressure_file(tmp_path, text, needles):
    mpath = marker_file(tmp_path, [0.0, 1.0])
    ppath = write(tmp_path, text, "pressure.csv")
    with pytest.raises(DataError) as ei:
        read_log(mpath, MARKERS, pressure_path=ppath)
    msg = str(ei.value)
    assert msg.startswith(ppath + ":"), msg
    for needle in needles:
        assert needle in msg, msg


def test_marker_file_without_time_names_marker_file(tmp_path):
    mpath = write(tmp_path, "m1_x,m1_y,m1_z,m2_x,m2_y,m2_z\n1,1,1,1,1,1\n", "markers.csv")
    ppath = pressure_file(tmp_path, [0.0, 1.0], [1.0, 1.0])
    with pytest.raises(DataError) as ei:
        read_log(mpath, MARKERS, pressure_path=ppath)
    assert str(ei.value).startswith(mpath + ": line 1: missing column(s) time")
    assert "pressure comes from" in str(ei.value)


def test_missing_pressure_file(tmp_path):
    mpath = marker_file(tmp_path, [0.0, 1.0])
    with pytest.raises(DataError, match="p.csv: file not found"):
        read_log(mpath, MARKERS, pressure_path=tmp_path / "p.csv")


# ---------------------------------------------------------------------------------------
# log_from_arrays
# ---------------------------------------------------------------------------------------
def _arrays(n=4, nm=2):
    t = np.arange(n) * 0.1
    p = np.full(n, 1000.0)
    mk = np.tile(np.array([0.01, 0.1, 0.05]), (n, nm, 1))
    return t, p, mk


def test_log_from_arrays_ok():
    t, p, mk = _arrays()
    mk[1, 0, 2] = np.nan
    log = log_from_arrays(t, p, mk, ["m1", "m2"], truth={"true_q_alpha1": np.ones(4)})
    assert log.path == "<arrays>"
    assert np.isnan(log.markers[1, 0]).all() and not np.isnan(log.markers[1, 1]).any()
    assert mk[1, 0, 0] == 0.01  # the input is not modified
    np.testing.assert_array_equal(log.truth["true_q_alpha1"], np.ones(4))
    flat = log_from_arrays(t, p, mk.reshape(4, 6), ("m1", "m2"))
    np.testing.assert_array_equal(flat.markers, log.markers)


ARRAY_BAD = [
    ("time-2d", dict(time=np.zeros((4, 1))), ["time", "shape (T,)", "(4, 1)"]),
    ("time-short", dict(time=[0.0]), ["at least 2"]),
    ("time-nan", dict(time=[0.0, np.nan, 0.2, 0.3]), ["time[1]", "not finite"]),
    ("time-order", dict(time=[0.0, 0.2, 0.1, 0.3]), ["strictly increasing", "time[2]"]),
    ("time-text", dict(time=["a", "b", "c", "d"]), ["time", "float array"]),
    ("p-shape", dict(pressure_pa=np.zeros(3)), ["pressure_pa", "(T,) = (4,)", "(3,)"]),
    ("p-neg", dict(pressure_pa=[0.0, -1.0, 0.0, 0.0]), ["pressure_pa[1]", "negative"]),
    ("p-nan", dict(pressure_pa=[0.0, 0.0, np.nan, 0.0]), ["pressure_pa[2]", "not finite"]),
    ("mk-shape", dict(markers=np.zeros((4, 3, 3))), ["markers", "(4, 2, 3)", "(4, 3, 3)"]),
    ("mk-inf", dict(markers=np.full((4, 2, 3), np.inf)), ["markers[0, 0, 0]", "infinite"]),
    ("names-dup", dict(marker_names=["m1", "m1"]), ["duplicated marker name"]),
    ("names-bad", dict(marker_names=["m1", 3]), ["non-empty strings"]),
    ("truth-key", dict(truth={"q": np.zeros(4)}), ["truth keys", "'true_'"]),
    ("truth-shape", dict(truth={"true_x": np.zeros(5)}), ["truth['true_x']", "(4,)", "(5,)"]),
]


@pytest.mark.parametrize("over,needles", [b[1:] for b in ARRAY_BAD], ids=[b[0] for b in ARRAY_BAD])
def test_log_from_arrays_bad(over, needles):
    t, p, mk = _arrays()
    kw = dict(time=t, pressure_pa=p, markers=mk, marker_names=["m1", "m2"], truth=None)
    kw.update(over)
    with pytest.raises(DataError) as ei:
        log_from_arrays(**kw)
    for needle in needles:
        assert needle in str(ei.value), str(ei.value)


# ---------------------------------------------------------------------------------------
# Fuzzing: random and mangled CSV text gives a Log or one DataError, nothing else
# ---------------------------------------------------------------------------------------
def _check_log(log: Log) -> None:
    assert log.time.ndim == 1 and log.time.shape[0] >= 2
    assert np.all(np.diff(log.time) > 0)
    assert np.all(np.isfinite(log.pressure)) and np.all(log.pressure >= 0)
    assert log.markers.shape == (log.time.shape[0], 2, 3)
    nan = np.isnan(log.markers)
    assert np.array_equal(nan.any(axis=2), nan.all(axis=2))


def _try(path, **kw):
    try:
        log = read_log(path, MARKERS, **kw)
    except DataError as exc:
        assert str(exc)
        return
    _check_log(log)


CSV_ALPHABET = string.digits + ",.-+eE\n\r \t\"';naNifxyz_mtpresu\x00\u00e9"
TOKENS = [
    "time",
    "pressure",
    "m1_x",
    "m1_y",
    "m1_z",
    "m2_x",
    "m2_y",
    "m2_z",
    "true_q",
    ",",
    "\n",
    "0",
    "1",
    "0.1",
    "-1",
    "1e309",
    "nan",
    "NaN",
    "inf",
    "",
    " ",
    '"',
    "abc",
    "1e5",
    "0.05",
]


@pytest.fixture(scope="module")
def fuzz_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz")


# SOFTOBS_FUZZ_EXAMPLES=20000 pytest ... for a longer fuzzing run.
FUZZ = settings(
    max_examples=int(os.environ.get("SOFTOBS_FUZZ_EXAMPLES", "250")),
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)


@FUZZ
@given(text=st.text(alphabet=CSV_ALPHABET, max_size=300), header=st.booleans())
def test_fuzz_random_text(fuzz_dir, text, header):
    path = os.path.join(fuzz_dir, "r.csv")
    with open(path, "w", encoding="utf-8", newline="") as fh:
        fh.write((HEADER + "\n" if header else "") + text)
    _try(path)


@FUZZ
@given(parts=st.lists(st.sampled_from(TOKENS), max_size=120), header=st.booleans())
def test_fuzz_token_soup(fuzz_dir, parts, header):
    path = os.path.join(fuzz_dir, "t.csv")
    with open(path, "w", encoding="utf-8", newline="") as fh:
        fh.write((HEADER + "\n" if header else "") + "".join(parts))
    _try(path)


@FUZZ
@given(
    edits=st.lists(
        st.tuples(
            st.sampled_from(["del", "ins", "rep", "dupline", "swapline", "dropline"]),
            st.integers(0, 10_000),
            st.sampled_from(list(',.\n-e0 9"nanx')),
        ),
        min_size=1,
        max_size=8,
    ),
    gz=st.booleans(),
    separate=st.booleans(),
)
def test_fuzz_mangled_csv(fuzz_dir, edits, gz, separate):
    text = good_text(6)
    for op, pos, ch in edits:
        lines = text.split("\n")
        if op in ("dupline", "swapline", "dropline") and len(lines) > 1:
            i = pos % len(lines)
            j = (i + 1) % len(lines)
            if op == "dupline":
                lines.insert(i, lines[i])
            elif op == "swapline":
                lines[i], lines[j] = lines[j], lines[i]
            else:
                del lines[i]
            text = "\n".join(lines)
        elif text:
            i = pos % len(text)
            if op == "del":
                text = text[:i] + text[i + 1 :]
            elif op == "ins":
                text = text[:i] + ch + text[i:]
            else:
                text = text[:i] + ch + text[i + 1 :]
    name = "m.csv.gz" if gz else "m.csv"
    path = os.path.join(fuzz_dir, name)
    data = text.encode()
    with open(path, "wb") as fh:
        fh.write(gzip.compress(data, mtime=0) if gz else data)
    if separate:
        ppath = os.path.join(fuzz_dir, "p.csv")
        with open(ppath, "wb") as fh:
            fh.write(data)  # the same mangled text, read as a pressure file
        _try(path, pressure_path=ppath)
    else:
        _try(path)


@FUZZ
@given(data=st.binary(max_size=200), gz=st.booleans())
def test_fuzz_bytes(fuzz_dir, data, gz):
    path = os.path.join(fuzz_dir, "b.csv.gz" if gz else "b.csv")
    with open(path, "wb") as fh:
        fh.write(gzip.compress(HEADER.encode() + b"\n" + data) if gz else data)
    _try(path)


def test_gunzip_reads_every_member_and_refuses_damage_and_bombs():
    """The one-call gzip reader: as the gzip module on good data, an error on bad."""
    import gzip as gz
    import zlib

    from softobs.errors import LimitError
    from softobs.io.logs import _gunzip

    a, b = gz.compress(b"time,pressure\n"), gz.compress(b"0,1\n")
    assert _gunzip(a + b, 100, "x") == gz.decompress(a + b)
    assert _gunzip(a + b"\0" * 7, 100, "x") == b"time,pressure\n"    # zero padding
    with pytest.raises(EOFError):
        _gunzip(a[:-3], 100, "x")                                    # truncated
    with pytest.raises(zlib.error):
        _gunzip(a[:-1] + bytes([a[-1] ^ 1]), 100, "x")              # length/CRC
    with pytest.raises((zlib.error, OSError)):
        _gunzip(a + b"trailing text", 100, "x")
    many = b"".join(gz.compress(b"%d\n" % i) for i in range(3000))   # an appending logger
    assert _gunzip(many, 10**6, "x") == gz.decompress(many)
    with pytest.raises(LimitError):
        _gunzip(many, 100, "x")
    bomb = gz.compress(b"0" * 10_000)
    assert len(_gunzip(bomb, 10_000, "x")) == 10_000
    with pytest.raises(LimitError):
        _gunzip(bomb, 9_999, "x")


@pytest.mark.parametrize("unit, said", [
    ("m", "is 16.43 m, more than 5 m"), ("cm", "is 1643 cm = 16.43 m, more than 5 m")])
def test_the_marker_unit_message_gives_a_value_in_m_once(unit, said):
    """Markers about 16 m out: the value in the file's unit, and in m only if it is not m."""
    from softobs.io.logs import check_marker_range

    y = np.full((10, 2, 3), 16.43 / np.sqrt(3.0))
    with pytest.raises(DataError) as exc:
        check_marker_range("log.csv", y, unit)
    assert f"log.csv: the markers' median distance from the root-disc origin {said}; " \
        in str(exc.value), str(exc.value)


def test_input_files_are_those_there_in_one_order(tmp_path):
    """What --force keeps and the manifest hashes: existing paths, pipes too, no mapping."""
    import os

    from softobs.io.readers import input_files

    for name in ("log.csv", "p.csv", "t.npz", "robot.yaml"):
        (tmp_path / name).write_text("x")
    os.mkfifo(tmp_path / "map.yaml")
    got = input_files([tmp_path / "log.csv", tmp_path / "gone.csv"],
                      marker_map=tmp_path / "map.yaml", pressure_path=tmp_path / "p.csv",
                      tables_path=tmp_path / "t.npz",
                      configs=(tmp_path / "robot.yaml", "", tmp_path / "nope.yaml"))
    assert got == [str(tmp_path / n) for n in ("log.csv", "p.csv", "t.npz", "map.yaml",
                                                "robot.yaml")]
    assert input_files([tmp_path / "log.csv"], marker_map={"m1": "a"}) == [
        str(tmp_path / "log.csv")]


def test_a_pipe_is_read_once_as_a_pressure_file_but_refused_as_a_log(tmp_path):
    """A pressure file or marker map is read once: a stream will do; a log will not."""
    import os
    import threading

    from softobs.io.readers import check_inputs
    from softobs.io.text import check_file, read_bytes

    fifo = tmp_path / "p.csv"
    os.mkfifo(fifo)
    text = b"time,pressure\n0,3\n1,3\n"

    def write():
        with open(fifo, "wb") as fh:
            fh.write(text)

    writer = threading.Thread(target=write, daemon=True)
    writer.start()
    check_inputs(None, pressure_path=str(fifo), marker_map=str(fifo))   # not opened
    assert read_bytes(str(fifo)) == text
    writer.join(10)
    with pytest.raises(DataError, match=r"p\.csv: is a pipe, not a file \(a log is read"):
        check_inputs(str(fifo))
    with pytest.raises(DataError, match="is a pipe"):
        check_file(str(fifo), stream_ok=False)
