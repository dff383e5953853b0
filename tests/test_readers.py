"""Tests of softobs.io.readers: Motive, Vicon Nexus and C3D exports (docs/formats.md).

The samples in tests/data/ come from tests/data/make_samples.py: marker i (1, 2, 3) at
frame k is at x = 10 i + k, y = 100 + 10 i, z = 5 + 0.5 k mm; the pressure file has
p = 1 + 10 t psi over 0..0.2 s.
"""

from __future__ import annotations

import gzip
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from softobs.errors import DataError
from softobs.io.logs import Log
from softobs.io.readers import FORMATS, detect_format, load_marker_map, read_any
from softobs.units import PSI as PSI_TO_PA

DATA = Path(__file__).resolve().parent / "data"
MOTIVE = DATA / "motive_sample.csv"
VICON = DATA / "vicon_sample.csv"
C3D = DATA / "c3d_sample.c3d"
PRESSURE = DATA / "pressure_sample.csv"
VICON_MAP = DATA / "vicon_map.yaml"
NAMES = ["m1", "m2", "m3"]
N = 12

sys.path.insert(0, str(DATA))
import make_samples  # noqa: E402


def expected_m(k: int, i: int) -> np.ndarray:
    """Marker i (1-based) at frame k, in m."""
    return np.array(make_samples.pos(i, k)) * 1e-3


def check_positions(log: Log, gaps: set[tuple[int, int]]) -> None:
    """Every (frame, marker index) not in `gaps` at its true position; gaps NaN."""
    assert log.markers.shape == (N, 3, 3)
    for k in range(N):
        for j in range(3):
            if (k, j) in gaps:
                assert np.isnan(log.markers[k, j]).all(), (k, j)
            else:
                np.testing.assert_allclose(log.markers[k, j], expected_m(k, j + 1), atol=1e-9)
    assert log.missing.sum() == len(gaps)


def text_of(path: Path) -> str:
    return path.read_text(encoding="utf-8").replace("\r\n", "\n")


def write(tmp_path: Path, text: str, name: str) -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def read(path, **kw) -> Log:
    kw.setdefault("pressure_path", PRESSURE)
    return read_any(path, NAMES, **kw)


# ---------------------------------------------------------------------------------------
# Detection
# ---------------------------------------------------------------------------------------
def test_detect_format_of_the_samples(tmp_path):
    assert detect_format(MOTIVE) == "motive"
    assert detect_format(VICON) == "vicon"
    assert detect_format(C3D) == "c3d"
    assert detect_format(PRESSURE) == "softobs"
    # C3D by its magic byte, whatever the name
    odd = tmp_path / "capture.dat"
    shutil.copy(C3D, odd)
    assert detect_format(odd) == "c3d"
    # a gzip-compressed softobs log
    gz = tmp_path / "log.csv.gz"
    gz.write_bytes(gzip.compress(b"time,pressure\n0,1\n1,1\n"))
    assert detect_format(gz) == "softobs"
    # a Vicon export that starts with its Devices section
    assert detect_format(write(tmp_path, "Devices\n1000\n", "v.csv")) == "vicon"
    # a quoted header whose second byte is 'P' is text, not C3D
    assert detect_format(write(tmp_path, '"Pressure",time\n', "q.csv")) == "softobs"
    assert FORMATS == ("auto", "softobs", "motive", "vicon", "c3d")


def test_detect_format_missing_file(tmp_path):
    with pytest.raises(DataError, match=r"nope\.csv: file not found"):
        detect_format(tmp_path / "nope.csv")


def test_unknown_format_is_an_error():
    with pytest.raises(DataError, match=r"unknown log format 'trc'.*auto, softobs, motive"):
        read(MOTIVE, fmt="trc")


# ---------------------------------------------------------------------------------------
# Motive
# ---------------------------------------------------------------------------------------
def test_motive_values_units_gaps_and_time():
    log = read(MOTIVE)
    assert log.path == str(MOTIVE)
    assert log.marker_names == tuple(NAMES)
    np.testing.assert_allclose(log.time, np.round(np.arange(N) / 120.0, 6))
    # labelled markers, not the rigid-body solver's ideal positions (0.25 mm off);
    # M2 occluded at frames 3 and 4; mm -> m from 'Length Units,Millimeters'
    check_positions(log, {(3, 1), (4, 1)})
    np.testing.assert_allclose(log.pressure, (1.0 + 10.0 * log.time) * PSI_TO_PA, rtol=1e-9)
    assert log.warnings == ()  # the rigid body and 'Unlabeled 1000' are not worth a warning


def test_motive_explicit_format_and_kpa_pressure(tmp_path):
    p = write(tmp_path, "time,pressure\n0,10\n1,20\n", "p.csv")
    log = read(MOTIVE, fmt="motive", pressure_path=p, pressure_unit="kPa")
    np.testing.assert_allclose(log.pressure, (10.0 + 10.0 * log.time) * 1e3)


def test_motive_rigid_body_marker_when_no_labelled_marker(tmp_path):
    # Drop the labelled-marker columns: the solver's positions are read instead.
    lines = text_of(MOTIVE).split("\n")
    keep = 22  # Frame, Time, 8 rigid-body columns, 3 x 4 rigid-body-marker columns
    cut = "\n".join(",".join(ln.split(",")[:keep]) if i else ln for i, ln in enumerate(lines))
    log = read(write(tmp_path, cut, "rbm.csv"))
    np.testing.assert_allclose(log.markers[0, 0], expected_m(0, 1) + [0.25e-3, 0, 0])


@pytest.mark.parametrize(("units", "factor"), [("Centimeters", 10.0), ("Millimeters", 1.0),
                                              ("millimetres", 1.0)])
def test_motive_length_units(tmp_path, units, factor):
    text = text_of(MOTIVE).replace("Length Units,Millimeters", f"Length Units,{units}")
    log = read(write(tmp_path, text, "u.csv"))
    np.testing.assert_allclose(log.markers[0, 0], expected_m(0, 1) * factor)


def test_motive_metres_scale_check(tmp_path):
    # the mm numbers declared as Meters are 100 m away: the scale check says so
    text = text_of(MOTIVE).replace("Length Units,Millimeters", "Length Units,Meters")
    with pytest.raises(DataError, match=r"u\.csv: the markers' median distance .* wrong unit.*"
                                        r"--marker-unit mm"):
        read(write(tmp_path, text, "u.csv"))


def test_motive_marker_unit_overrides_with_a_warning():
    log = read(MOTIVE, marker_unit="cm")
    np.testing.assert_allclose(log.markers[0, 0], expected_m(0, 1) * 10)
    assert any("--marker-unit cm overrides" in w and "Millimeters" in w for w in log.warnings)


def test_motive_without_length_units_needs_marker_unit(tmp_path):
    text = text_of(MOTIVE).replace(",Length Units,Millimeters", "")
    p = write(tmp_path, text, "nounit.csv")
    with pytest.raises(DataError, match=r"nounit\.csv: .*does not say its length unit.*"
                                         r"--marker-unit m\|cm\|mm"):
        read(p)
    log = read(p, marker_unit="mm")
    check_positions(log, {(3, 1), (4, 1)})


def test_motive_unknown_length_unit(tmp_path):
    text = text_of(MOTIVE).replace("Length Units,Millimeters", "Length Units,Inches")
    with pytest.raises(DataError, match=r"line 1, 'Length Units': unknown length unit "
                                        r"'Inches'.*Re-export in mm or m"):
        read(write(tmp_path, text, "in.csv"))


def test_motive_older_header_without_row_labels(tmp_path):
    # Motive 1.x: ',,Marker,...' rows without the Type/Name/ID labels
    text = "\n".join([
        "Format Version,1.10,Take Name,old,Length Units,Meters",
        "",
        ",,Marker,Marker,Marker,Marker,Marker,Marker",
        ",,m1,m1,m1,Robot:M2,Robot:M2,Robot:M2",
        ",,1,1,1,2,2,2",
        ",,Position,Position,Position,Position,Position,Position",
        "Frame,Time,X,Y,Z,X,Y,Z",
        "0,0.00,0.01,0.11,0.005,0.02,0.12,0.005",
        "1,0.01,0.011,0.11,0.0055,,,",
    ])
    p = write(tmp_path, text, "old.csv")
    log = read_any(p, ["m1", "m2"], pressure_path=PRESSURE)
    np.testing.assert_allclose(log.markers[0], [[0.01, 0.11, 0.005], [0.02, 0.12, 0.005]])
    assert np.isnan(log.markers[1, 1]).all()


def test_motive_bad_cell_names_line_and_column(tmp_path):
    lines = text_of(MOTIVE).split("\n")
    cells = lines[9].split(",")  # frame 2
    cells[25] = "oops"  # Robot:M2 X of the labelled markers, column 26
    lines[9] = ",".join(cells)
    with pytest.raises(DataError, match=r"bad\.csv: line 10, column 26 \(Robot:M2 X\): 'oops' "
                                        r"is not a finite number.*leave it empty"):
        read(write(tmp_path, "\n".join(lines), "bad.csv"))


def test_motive_time_not_increasing(tmp_path):
    lines = text_of(MOTIVE).split("\n")
    lines[10] = lines[10].replace("0.025000", "0.010000", 1)
    with pytest.raises(DataError, match=r"line 11, column 2 \(Time \(Seconds\)\): time 0\.01 s "
                                        r"is not after 0\.016667 s on line 10"):
        read(write(tmp_path, "\n".join(lines), "t.csv"))


def test_motive_truncated_last_line(tmp_path):
    text = text_of(MOTIVE).rstrip("\n")
    text = text[: text.rfind(",") - 30]
    with pytest.raises(DataError, match=r"line 19: has \d+ fields .* looks truncated"):
        read(write(tmp_path, text, "trunc.csv"))


def test_motive_damaged_line(tmp_path):
    lines = text_of(MOTIVE).split("\n")
    lines[12] += ",1,2"
    with pytest.raises(DataError, match=r"line 13: has 36 fields but the column header \(line "
                                        r"7\) has 34; the line is damaged"):
        read(write(tmp_path, "\n".join(lines), "long.csv"))
    lines = text_of(MOTIVE).split("\n")
    lines[12] += ",,"  # trailing empty cells are harmless
    check_positions(read(write(tmp_path, "\n".join(lines), "ok.csv")), {(3, 1), (4, 1)})


def test_motive_without_frame_line(tmp_path):
    text = "\n".join(text_of(MOTIVE).split("\n")[:6])
    with pytest.raises(DataError, match=r"no 'Frame,Time \(Seconds\),X,Y,Z,\.\.\.' line"):
        read(write(tmp_path, text, "h.csv"))


def test_motive_explicit_format_on_a_softobs_log():
    with pytest.raises(DataError, match=r"line 1: expected 'Format Version,\.\.\.'.*--format"):
        read(PRESSURE, fmt="motive")


# ---------------------------------------------------------------------------------------
# Marker mapping
# ---------------------------------------------------------------------------------------
def test_missing_marker_lists_the_labels():
    with pytest.raises(DataError) as err:
        read_any(MOTIVE, ["m1", "m4"], pressure_path=PRESSURE)
    msg = str(err.value)
    assert "motive_sample.csv: no label of the Motive export matches the robot's marker 'm4'" \
        in msg
    assert "Labels found (line 4): 'Robot', 'Robot:M1', 'Robot:M2', 'Robot:M3', " \
        "'Unlabeled 1000'" in msg
    assert "--marker-map" in msg


def test_marker_map_from_yaml_and_dict():
    log = read(VICON, marker_map=VICON_MAP)
    check_positions(log, {(4, 2), (6, 1)})
    as_dict = {"m1": "Robot:base", "m2": "Robot:mid", "m3": "Robot:tip"}
    for mm in (as_dict, {"markers": as_dict}):
        np.testing.assert_array_equal(read(VICON, marker_map=mm).markers, log.markers)


def test_marker_map_partial_and_reordering():
    # m2 mapped explicitly (to M3's label), m1 and m3 by name
    log = read_any(MOTIVE, ["m1", "m2"], marker_map={"m2": "robot:m3"}, pressure_path=PRESSURE)
    np.testing.assert_allclose(log.markers[0, 1], expected_m(0, 3))
    np.testing.assert_allclose(log.markers[0, 0], expected_m(0, 1))


def test_marker_map_label_not_in_export():
    with pytest.raises(DataError) as err:
        read(VICON, marker_map={"m1": "Robot:bse", "m2": "Robot:mid", "m3": "Robot:tip"})
    msg = str(err.value)
    assert "vicon_sample.csv: the marker map marker_map gives 'Robot:bse' for the marker 'm1'" \
        in msg
    assert "Labels found (line 3): 'Robot:base', 'Robot:mid', 'Robot:tip'" in msg
    assert "Did you mean 'Robot:base'?" in msg and "Correct markers.m1" in msg


def test_marker_map_file_errors(tmp_path):
    bad = write(tmp_path, "markers: {m1: [unclosed\n", "bad.yaml")
    with pytest.raises(DataError, match=r"bad\.yaml: line \d+, column \d+: not valid YAML"):
        read(VICON, marker_map=bad)
    nokey = write(tmp_path, "m1: Robot:base\n", "nokey.yaml")
    with pytest.raises(DataError, match=r"nokey\.yaml: expected a mapping with the key 'markers'"):
        read(VICON, marker_map=nokey)
    extra = write(tmp_path, "markers: {m1: a}\nunits: mm\n", "extra.yaml")
    with pytest.raises(DataError, match=r"extra\.yaml: unknown key\(s\) units"):
        read(VICON, marker_map=extra)
    foreign = write(tmp_path, "markers: {m9: Robot:base}\n", "foreign.yaml")
    with pytest.raises(DataError, match=r"foreign\.yaml: markers\.m9: the robot has no marker "
                                        r"'m9' \(its markers: m1, m2, m3\)"):
        read(VICON, marker_map=foreign)
    number = write(tmp_path, "markers: {m1: 17}\n", "number.yaml")
    with pytest.raises(DataError, match=r"number\.yaml: markers\.m1: expected the export's "
                                        r"marker label as a non-empty string, got 17; quote it"):
        read(VICON, marker_map=number)
    twice = write(tmp_path, "markers: {m1: Robot:mid, m2: Robot:mid}\n", "twice.yaml")
    with pytest.raises(DataError, match=r"markers\.m1 and markers\.m2 both map to 'Robot:mid'"):
        read(VICON, marker_map=twice)
    with pytest.raises(DataError, match=r"nothere\.yaml: file not found"):
        read(VICON, marker_map=tmp_path / "nothere.yaml")


def test_load_marker_map_returns_the_entries():
    assert load_marker_map(VICON_MAP, NAMES) == {
        "m1": "Robot:base", "m2": "Robot:mid", "m3": "Robot:tip"}


def test_ambiguous_label_needs_a_map(tmp_path):
    text = text_of(VICON).replace("Robot:base", "A:m1").replace("Robot:mid", "B:m1")
    p = write(tmp_path, text, "amb.csv")
    with pytest.raises(DataError, match=r"marker 'm1' matches several labels of the Vicon "
                                        r"Nexus export: 'A:m1', 'B:m1'.*marker map"):
        read_any(p, ["m1"], pressure_path=PRESSURE)
    log = read_any(p, ["m1"], marker_map={"m1": "B:m1"}, pressure_path=PRESSURE)
    np.testing.assert_allclose(log.markers[0, 0], expected_m(0, 2))


def test_two_markers_on_one_label(tmp_path):
    with pytest.raises(DataError, match=r"markers 'm1' and 'm2' both read the label 'Robot:M1'"):
        read_any(MOTIVE, ["m1", "m2"], marker_map={"m2": "Robot:M1"}, pressure_path=PRESSURE)


def test_softobs_log_with_marker_map(tmp_path):
    p = write(tmp_path, "time,pressure,tip_x,tip_y,tip_z\n0,1,0.01,0.1,0.05\n0.1,2,0.02,0.1,"
              "0.05\n", "log.csv")
    log = read_any(p, ["m1"], marker_map={"m1": "tip"})
    assert log.marker_names == ("m1",)
    np.testing.assert_allclose(log.markers[:, 0, 0], [0.01, 0.02])
    np.testing.assert_allclose(log.pressure, [PSI_TO_PA, 2 * PSI_TO_PA])
    with pytest.raises(DataError, match=r"missing column\(s\) m1_x"):
        read_any(p, ["m1"], fmt="softobs")


def test_softobs_log_delegates_to_read_log(tmp_path):
    p = write(tmp_path, "time,pressure,m1_x,m1_y,m1_z\n0,1,10,100,50\n0.1,2,20,100,50\n",
              "log.csv")
    log = read_any(p, ["m1"], marker_unit="mm")
    np.testing.assert_allclose(log.markers[:, 0, 0], [0.01, 0.02])


# ---------------------------------------------------------------------------------------
# Pressure
# ---------------------------------------------------------------------------------------
def test_export_needs_a_pressure_file():
    with pytest.raises(DataError, match=r"motive_sample\.csv: a Motive export has no pressure; "
                                        r"give the pressure file .* --pressure P\.csv"):
        read_any(MOTIVE, NAMES)


def test_pressure_never_extrapolated_unless_held(tmp_path):
    p = write(tmp_path, "time,pressure\n0.02,1\n0.05,2\n", "short.csv")
    with pytest.raises(DataError, match=r"short\.csv: covers 0\.02 s to 0\.05 s but the log "
                                        r".*vicon_sample\.csv.*--hold-pressure"):
        read(VICON, marker_map=VICON_MAP, pressure_path=p)
    log = read(VICON, marker_map=VICON_MAP, pressure_path=p, hold_pressure=True)
    assert log.pressure[0] == pytest.approx(PSI_TO_PA)
    assert log.pressure[-1] == pytest.approx(2 * PSI_TO_PA)
    assert log.pressure[3] == pytest.approx((1 + (0.03 - 0.02) / 0.03) * PSI_TO_PA)


# ---------------------------------------------------------------------------------------
# Vicon Nexus
# ---------------------------------------------------------------------------------------
def test_vicon_values_rate_and_gaps():
    log = read(VICON, marker_map=VICON_MAP)
    np.testing.assert_allclose(log.time, np.arange(N) / 100.0)  # (Frame - 1) / 100
    # Robot:tip (m3) blank at frame 5; Robot:mid (m2) missing its Z at frame 7
    check_positions(log, {(4, 2), (6, 1)})
    np.testing.assert_allclose(log.pressure, (1.0 + 10.0 * log.time) * PSI_TO_PA, rtol=1e-9)


def test_vicon_after_a_devices_section_and_other_rate(tmp_path):
    devices = "\n".join([
        "Devices", "1000", ",,Imported Analog - Voltage,", "Frame,Sub Frame,Pressure", ",,V",
        *[f"{f},{s},0.5" for f in (1, 2) for s in range(10)], "",
    ])
    text = devices + "\n" + text_of(VICON).replace("Trajectories\n100\n", "Trajectories\n200\n")
    p = write(tmp_path, text, "nexus.csv")
    assert detect_format(p) == "vicon"
    log = read(p, marker_map=VICON_MAP)
    np.testing.assert_allclose(log.time, np.arange(N) / 200.0)
    check_positions(log, {(4, 2), (6, 1)})


def test_vicon_units_row(tmp_path):
    text = text_of(VICON).replace(",,mm,mm,mm,mm,mm,mm,mm,mm,mm", ",,cm,cm,cm,mm,mm,mm,mm,mm,mm")
    log = read(write(tmp_path, text, "cm.csv"), marker_map=VICON_MAP)
    np.testing.assert_allclose(log.markers[0, 0], expected_m(0, 1) * 10)  # base in cm
    np.testing.assert_allclose(log.markers[0, 1], expected_m(0, 2))
    bad = text_of(VICON).replace(",,mm,mm,mm,", ",,deg,deg,deg,")
    with pytest.raises(DataError, match=r"line 5 \(units\): unknown length unit 'deg' for "
                                        r"'Robot:base'"):
        read(write(tmp_path, bad, "deg.csv"), marker_map=VICON_MAP)


def test_vicon_without_units_row_is_mm(tmp_path):
    text = text_of(VICON).replace(",,mm,mm,mm,mm,mm,mm,mm,mm,mm\n", "")
    log = read(write(tmp_path, text, "nounits.csv"), marker_map=VICON_MAP)
    check_positions(log, {(4, 2), (6, 1)})


def test_vicon_section_stops_at_blank_line(tmp_path):
    text = text_of(VICON) + "Model Outputs\n100\n,,Robot:Angles\nFrame,Sub Frame,X\n1,0,junk\n"
    log = read(write(tmp_path, text, "more.csv"), marker_map=VICON_MAP)
    assert log.n_samples == N


def test_vicon_errors(tmp_path):
    with pytest.raises(DataError, match=r"no 'Trajectories' section \(found 'Devices' "
                                        r"\(line 1\)\).*Export the trajectories"):
        read(write(tmp_path, "Devices\n1000\n,,a\nFrame,Sub Frame,V\n1,0,1\n", "d.csv"))
    rate = text_of(VICON).replace("Trajectories\n100\n", "Trajectories\nfast\n")
    with pytest.raises(DataError, match=r"line 2: expected the trajectories' frame rate in Hz"):
        read(write(tmp_path, rate, "r.csv"), marker_map=VICON_MAP)
    axis = text_of(VICON).replace("Frame,Sub Frame,", "Frame,Time,")
    with pytest.raises(DataError, match=r"line 4: expected 'Frame,Sub Frame,X,Y,Z,\.\.\.'"):
        read(write(tmp_path, axis, "a.csv"), marker_map=VICON_MAP)
    dup = text_of(VICON).replace("\n3,0,", "\n2,0,")
    with pytest.raises(DataError, match=r"line 8, column 1 \(Frame\): time 0\.01 s is not after "
                                        r"0\.01 s on line 7"):
        read(write(tmp_path, dup, "dup.csv"), marker_map=VICON_MAP)
    cell = text_of(VICON).replace("\n4,0,13.00000", "\n4,0,1e999")
    with pytest.raises(DataError, match=r"line 9, column 3 \(Robot:base X\): '1e999' is not a "
                                        r"finite number"):
        read(write(tmp_path, cell, "inf.csv"), marker_map=VICON_MAP)
    sub = text_of(VICON).replace("\n4,0,", "\n4,1,")
    with pytest.raises(DataError, match=r"line 9, column 2 \(Sub Frame\): 1; the Trajectories "
                                        r"section has one line per frame"):
        read(write(tmp_path, sub, "sub.csv"), marker_map=VICON_MAP)


# ---------------------------------------------------------------------------------------
# C3D
# ---------------------------------------------------------------------------------------
def test_c3d_values_rate_units_and_residual_gaps():
    log = read(C3D)
    np.testing.assert_allclose(log.time, np.arange(N) / 100.0)
    check_positions(log, {(6, 0)})  # Robot:M1 residual -1 at frame index 6
    assert any("'Robot:Extra'" in w for w in log.warnings)


def test_c3d_units_parameter_and_override(tmp_path):
    p = tmp_path / "metres.c3d"
    make_samples.c3d_file(p, units="m", scale=1e-3, rate=250.0, gap=False)
    log = read(p)
    np.testing.assert_allclose(log.time, np.arange(N) / 250.0)
    check_positions(log, set())
    log = read(C3D, marker_unit="cm")  # override (wrong on purpose): values x 10
    np.testing.assert_allclose(log.markers[0, 1], expected_m(0, 2) * 10)
    assert any("POINT:UNITS: mm" in w for w in log.warnings)
    bad = tmp_path / "furlong.c3d"
    make_samples.c3d_file(bad, units="ft")
    with pytest.raises(DataError, match=r"POINT:UNITS: unknown length unit 'ft'"):
        read(bad)


def test_c3d_time_keeps_the_first_frame(tmp_path):
    # a trimmed trial starting at frame 101: its time starts at (101 - 1) / 100 s, so
    # that it stays in step with a pressure file timed from the capture's start
    p = tmp_path / "trimmed.c3d"
    make_samples.c3d_file(p, first_frame=101)
    long_p = write(tmp_path, "time,pressure\n0,1\n2,1\n", "p.csv")
    log = read(p, pressure_path=long_p)
    np.testing.assert_allclose(log.time, 1.0 + np.arange(N) / 100.0)


def test_c3d_magic_byte_without_extension(tmp_path):
    odd = tmp_path / "capture.bin"
    shutil.copy(C3D, odd)
    check_positions(read(odd), {(6, 0)})


def test_c3d_damaged_and_truncated(tmp_path):
    junk = tmp_path / "junk.c3d"
    junk.write_bytes(b"not a c3d file at all\n" * 40)
    with pytest.raises(DataError, match=r"junk\.c3d: not a C3D file"):
        read(junk)
    raw = C3D.read_bytes()
    broken = tmp_path / "broken.c3d"
    broken.write_bytes(raw[:512] + b"\xff" * 64)
    with pytest.raises(DataError, match=r"broken\.c3d: cannot be read as a C3D file"):
        read(broken)
    long = tmp_path / "long.c3d"
    make_samples.c3d_file(long, n=200)
    short = tmp_path / "short.c3d"
    short.write_bytes(long.read_bytes()[:-1500])
    with pytest.raises(DataError, match=r"short\.c3d: the header announces 200 frames but only "
                                        r"\d+ could be read; the file is truncated"):
        read(short)


def test_c3d_missing_marker_lists_point_labels():
    with pytest.raises(DataError, match=r"Labels found \(POINT:LABELS\): 'Robot:M1', "
                                        r"'Robot:M2', 'Robot:M3', 'Robot:Extra'"):
        read_any(C3D, ["m1", "tip"], pressure_path=PRESSURE)


def test_samples_are_reproducible(tmp_path, monkeypatch):
    """make_samples.py writes exactly the shipped text samples."""
    monkeypatch.setattr(make_samples, "HERE", tmp_path)
    make_samples.motive()
    make_samples.vicon()
    make_samples.pressure()
    make_samples.marker_map()
    for name in ("motive_sample.csv", "vicon_sample.csv", "pressure_sample.csv",
                 "vicon_map.yaml"):
        assert (tmp_path / name).read_bytes() == (DATA / name).read_bytes(), name
