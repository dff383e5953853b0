"""The warnings about a log and its estimate, each threshold at and around its value (issue 19).

The documented thresholds: a marker gap of 0.5 s or more is reported, a measured sample
whose condition number is above 1e4 is reported, a pressure outside the operating range
(strictly below the lowest or above the highest operating point) is reported, and markers
more than 20 times larger or smaller than the robot's are a unit error. The literal values
are written here on purpose: a test that read them from the module could not notice a
changed threshold.
"""

import re
from types import SimpleNamespace

import numpy as np
import pytest

from softobs.errors import DataError
from softobs.io import checks
from softobs.series import true_runs
from softobs.units import PSI

DT = 1.0 / 1024.0           # binary-exact sample interval: durations compare exactly


def make_log(T=2048, n_markers=2, pressure=None, dt=DT):
    time = np.arange(T) * dt
    markers = np.ones((T, n_markers, 3)) * 0.1
    if pressure is None:
        pressure = np.full(T, 2.0 * PSI)
    return SimpleNamespace(path="run.csv", time=time, pressure=np.asarray(pressure, float),
                           markers=markers, marker_names=tuple(f"m{i + 1}"
                                                               for i in range(n_markers)))


def gap_log(spans, n_markers=2, marker=1, T=2048):
    log = make_log(T, n_markers)
    for a, length in spans:
        log.markers[a:a + length, marker, 1] = np.nan   # one coordinate is enough
    return log


# ----------------------------------------------------------------- marker gaps
@pytest.mark.parametrize("samples, reported", [
    (512, False),     # spans 511 / 1024 s: just below 0.5 s
    (513, True),      # spans exactly 0.5 s
    (514, True),      # just above
    (1025, True),     # 1 s (a doubled threshold would still report it; see the next ones)
])
def test_long_gap_threshold_at_and_around_half_a_second(samples, reported):
    out = checks.gap_warnings(gap_log([(300, samples)]))
    assert bool(out) is reported
    if reported:
        assert len(out) == 1 and "marker m2" in out[0] and "run.csv" in out[0]
        assert "more than 0.5 s" in out[0] and " 1 time(s)" in out[0]


@pytest.mark.parametrize("seconds", [0.5, 0.6, 0.75, 0.99])
def test_gaps_between_half_a_second_and_a_second_are_reported(seconds):
    """Catches a threshold moved upwards (e.g. doubled) as well as a strict comparison."""
    samples = int(round(seconds * 1024)) + 1
    out = checks.gap_warnings(gap_log([(100, samples)]))
    assert len(out) == 1
    longest = float(re.search(r"the longest ([0-9.]+) s", out[0]).group(1))
    assert longest == pytest.approx(seconds, abs=0.005)


@pytest.mark.parametrize("seconds", [0.1, 0.25, 0.4, 0.49])
def test_gaps_shorter_than_half_a_second_are_not_reported(seconds):
    samples = int(round(seconds * 1024)) + 1
    assert checks.gap_warnings(gap_log([(100, samples)])) == []


def test_gap_message_counts_the_long_gaps_and_names_the_first_and_longest():
    # three gaps of marker m2: 0.75 s at 0.25 s, 0.2 s (not counted), 0.5 s at 1.46 s
    spans = [(256, 769), (1100, 206), (1500, 513)]
    out = checks.gap_warnings(gap_log(spans))
    assert len(out) == 1
    msg = out[0]
    assert "marker m2" in msg and " 2 time(s)" in msg
    assert "the longest 0.75 s" in msg
    assert "first at t = 0.250 s" in msg


def test_longest_gap_is_first_to_last_missing_sample():
    """775 missing samples span 774 / 1024 = 0.7559 s: printed 0.76 (0.75 if one short)."""
    out = checks.gap_warnings(gap_log([(100, 775), (1200, 600)]))
    assert len(out) == 1 and "the longest 0.76 s" in out[0] and " 2 time(s)" in out[0]


def test_every_marker_is_checked_on_its_own():
    log = gap_log([(10, 600)], n_markers=3, marker=0)
    log.markers[1000:1700, 2, :] = np.nan
    log.markers[1800:1900, 1, :] = np.nan            # short: not reported
    out = checks.gap_warnings(log)
    assert len(out) == 2
    assert "marker m1" in out[0] and "marker m3" in out[1]
    assert "first at t = 0.010 s" in out[0]           # 10 / 1024 s
    assert "first at t = 0.977 s" in out[1]           # 1000 / 1024 s


def test_gaps_touching_the_ends_of_the_log_are_found():
    T = 2048
    log = gap_log([(0, 600), (T - 700, 700)], T=T)
    out = checks.gap_warnings(log)
    assert len(out) == 1 and " 2 time(s)" in out[0] and "first at t = 0.000 s" in out[0]
    longest = float(re.search(r"the longest ([0-9.]+) s", out[0]).group(1))
    assert longest == pytest.approx(699 / 1024, abs=0.005)
    # a marker missing throughout
    log = make_log(T)
    log.markers[:, 0, :] = np.nan
    out = checks.gap_warnings(log)
    assert len(out) == 1 and "marker m1" in out[0] and " 1 time(s)" in out[0]


def test_no_gaps_no_warning():
    assert checks.gap_warnings(make_log()) == []


def test_runs_of_a_mask():
    m = np.array([1, 1, 0, 0, 1, 0, 1, 1, 1], dtype=bool)
    assert [(int(a), int(b)) for a, b in true_runs(m)] == [(0, 2), (4, 5), (6, 9)]
    assert true_runs(np.zeros(5, dtype=bool)) == []


# ----------------------------------------------------------------- pressure range
TABLES = SimpleNamespace(pressures=np.array([1.5, 2.5, 3.0, 3.5]) * PSI)


def numbers(msg):
    """The duration, the total and the excursion (psi) of a pressure warning."""
    m = re.search(r"for ([0-9.]+) s of ([0-9.]+) s, by up to ([0-9.e+-]+) psi", msg)
    return tuple(float(x) for x in m.groups())


def test_pressure_on_the_range_ends_is_not_reported():
    P = np.full(2048, 1.5 * PSI)
    P[1000:] = 3.5 * PSI
    assert checks.pressure_warnings(make_log(pressure=P), TABLES) == []


def test_pressure_just_outside_the_range_is_reported():
    lo, hi = 1.5 * PSI, 3.5 * PSI
    P = np.full(2048, 2.0 * PSI)
    P[100] = np.nextafter(lo, -np.inf)
    assert len(checks.pressure_warnings(make_log(pressure=P), TABLES)) == 1
    P = np.full(2048, 2.0 * PSI)
    P[100] = np.nextafter(hi, np.inf)
    out = checks.pressure_warnings(make_log(pressure=P), TABLES)
    assert len(out) == 1 and "above" in out[0]


def test_pressure_below_and_above_the_range_with_duration_and_excursion():
    T = 2049                                          # 2 s at 1024 Hz
    P = np.full(T, 2.0 * PSI)
    P[100:356] = 1.0 * PSI                            # 256 samples = 0.25 s below
    P[200] = 0.75 * PSI                               # worst: 0.75 psi below 1.5
    P[1000:1512] = 3.7 * PSI                          # 512 samples = 0.5 s above
    P[1300] = 4.5 * PSI                               # worst: 1 psi above 3.5
    out = checks.pressure_warnings(make_log(T=T, pressure=P), TABLES)
    assert len(out) == 2
    below, above = out
    assert "below" in below and "(1.5 psi)" in below and "run.csv" in below
    assert "above" in above and "(3.5 psi)" in above
    dur, total, far = numbers(below)
    assert (dur, total) == (0.25, 2.0) and far == pytest.approx(0.75, rel=1e-3)
    dur, total, far = numbers(above)
    assert (dur, total) == (0.5, 2.0) and far == pytest.approx(1.0, rel=1e-3)


def test_pressure_warning_durations_use_each_samples_own_interval():
    """Irregular samples: a sample outside the range counts until the next sample."""
    time = 10.0 + np.array([0.0, 0.5, 0.75, 2.0, 4.0])            # a log not starting at 0
    P = np.array([2.0, 1.0, 1.0, 2.0, 1.0]) * PSI
    log = SimpleNamespace(path="x.csv", time=time, pressure=P, markers=np.zeros((5, 1, 3)),
                          marker_names=("m1",))
    (msg,) = checks.pressure_warnings(log, TABLES)
    dur, total, far = numbers(msg)
    assert (dur, total) == (1.5, 4.0)                 # 0.25 + 1.25 + 0 (the last sample)
    assert far == pytest.approx(0.5, rel=1e-3)


# ----------------------------------------------------------------- the estimate
def est_of(measured, cond):
    return SimpleNamespace(measured=np.asarray(measured, bool), cond=np.asarray(cond, float))


def test_conditioning_threshold_at_and_around_1e4():
    log = make_log(T=6)
    ok = np.ones(6, bool)
    assert checks.estimate_warnings(log, est_of(ok, np.full(6, 1e4))) == []
    assert checks.estimate_warnings(log, est_of(ok, np.full(6, 9.9e3))) == []
    cond = np.full(6, 10.0)
    cond[[1, 4]] = np.nextafter(1e4, np.inf), 3.5e4
    (msg,) = checks.estimate_warnings(log, est_of(ok, cond))
    assert "poorly conditioned" in msg and "cond > 10000" in msg
    assert "at 2 sample(s)" in msg and "worst 3.5e+04" in msg
    cond[[1, 4]] = 1.2e4, 1.5e4
    (msg,) = checks.estimate_warnings(log, est_of(ok, cond))
    assert "at 2 sample(s)" in msg and "worst 1.5e+04" in msg


def test_unmeasured_samples_are_reported_but_not_as_poorly_conditioned():
    log = make_log(T=10)
    measured = np.array([1, 0, 0, 1, 1, 0, 1, 1, 1, 0], dtype=bool)
    cond = np.where(measured, 5.0, np.inf)
    out = checks.estimate_warnings(log, est_of(measured, cond))
    assert len(out) == 1
    msg = out[0]
    assert "could not determine q at 4 sample(s) in 3 stretch(es)" in msg
    assert f"first at t = {1 / 1024:.3f} s" in msg and "measured = 0" in msg
    # both kinds together, in that order
    cond[3] = 2e4
    out = checks.estimate_warnings(log, est_of(measured, cond))
    assert len(out) == 2 and "could not determine" in out[0] and "at 1 sample(s)" in out[1]


def test_a_fully_measured_well_conditioned_estimate_gives_no_warning():
    assert checks.estimate_warnings(make_log(T=4), est_of(np.ones(4), np.full(4, 3.0))) == []


# ----------------------------------------------------------------- marker scale
# the check compares distances between markers (the same in any frame): marker i sits at
# `size` along axis i, so the two markers are size * sqrt(2) apart in the robot and the log
def scale_tables(ref=0.125, n_points=3, n_markers=2):
    y = np.zeros((n_points, n_markers, 3))
    for i in range(n_markers):
        y[:, i, i % 3] = ref
    return SimpleNamespace(y=y.reshape(n_points, -1), n_points=n_points,
                           marker_names=tuple(f"m{i + 1}" for i in range(n_markers)))


def scaled_log(distance, T=20):
    log = make_log(T=T)
    log.markers[:] = 0.0
    for i in range(log.markers.shape[1]):
        log.markers[:, i, i % 3] = distance
    log.markers[3, 0, :] = np.nan                     # missing markers are ignored
    return log


@pytest.mark.parametrize("ratio", [1.0, 19.5, 1 / 19.5, 5.0, 0.1])
def test_marker_scale_within_a_factor_20_passes(ratio):
    assert checks.check_marker_scale(scaled_log(0.125 * ratio), scale_tables(), "m") is None


@pytest.mark.parametrize("ratio", [20.0, 1 / 20, 20.5, 1 / 20.5, 1000.0, 1e-3])
def test_marker_scale_beyond_a_factor_20_is_a_data_error(ratio):
    with pytest.raises(DataError, match=r"run.csv: the markers are .* times this robot's"):
        checks.check_marker_scale(scaled_log(0.125 * ratio), scale_tables(), "m")


@pytest.mark.parametrize("ratio, unit, hint", [
    (1000.0, "m", "mm"),      # millimetre numbers read as metres
    (100.0, "m", "cm"),
    (1e-3, "mm", "m"),        # metre numbers read as millimetres
    (0.01, "cm", "m"),
    (0.04, "mm", "cm"),       # 0.04 x 1000 = 40: closest to a centimetre reading
    (300.0, "m", "cm"),       # nearest in log scale: 3 (cm) beats 0.3 (mm) ...
    (330.0, "m", "mm"),       # ... and 0.33 (mm) beats 3.3 (cm): the midpoint is 316
])
def test_marker_scale_error_names_the_likely_unit(ratio, unit, hint):
    with pytest.raises(DataError) as exc:
        checks.check_marker_scale(scaled_log(0.125 * ratio), scale_tables(), unit)
    msg = str(exc.value)
    assert f"with --marker-unit {unit} (a marker unit error);" in msg
    assert msg.endswith(f"use --marker-unit {hint}")
    assert f"{ratio:.3g} times" in msg


def test_marker_scale_of_a_log_without_markers_is_not_checked():
    log = scaled_log(1000.0)
    log.markers[:] = np.nan
    assert checks.check_marker_scale(log, scale_tables(), "m") is None
