"""The read phase's checks computed a block of samples at a time: the whole array's results."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from softobs.errors import DataError
from softobs.io import checks, logs, outliers
from softobs.io.logs import log_from_arrays


def _track(rng, T, nm=3):
    t = np.linspace(0, 2, T)
    y = np.stack([np.column_stack([0.1 * np.sin(t + k), 0.1 * np.cos(t), t * 0.01])
                  for k in range(nm)], axis=1)
    return y + 1e-5 * rng.standard_normal((T, nm, 3))


def _whole_distances(xs, h):
    pad = np.pad(xs, ((h, h), (0, 0)), mode="edge")
    return np.linalg.norm(xs - outliers.running_median(pad, 2 * h + 1), axis=1)


@pytest.mark.parametrize("block", [1, 2, 3, 7, 64, 1000])
def test_distances_in_blocks_are_the_whole_arrays(block):
    rng = np.random.default_rng(block)
    xs = rng.integers(-3, 4, size=(301, 3)).astype(float) * 1e-3      # many ties
    xs[::17] += rng.standard_normal((18, 3))
    want = _whole_distances(xs, 2)
    got = outliers._distances(xs, 2, block)
    assert np.array_equal(got.view(np.uint64), want.view(np.uint64))


def test_outliers_found_in_blocks_are_the_whole_arrays(monkeypatch):
    rng = np.random.default_rng(3)
    y = _track(rng, 481)
    y[200, 1] += 0.3
    y[[5, 6, 300], 2] += 0.5
    y[100:140, 0] = np.nan                      # a gap: that marker's samples compacted
    monkeypatch.setattr(outliers, "BLOCK", 1 << 20)
    whole = outliers.find_outliers(y)
    monkeypatch.setattr(outliers, "BLOCK", 13)
    got = outliers.find_outliers(y)
    assert np.array_equal(got, whole) and got[200, 1] and got[[5, 6, 300], 2].all()
    assert got.sum() == 4


@pytest.mark.parametrize("T", [2, 9, 10, 11, 40])
def test_marker_range_median_is_numpys(monkeypatch, T):
    """Markers 1000x too far: the message's median is np.median of the distances."""
    rng = np.random.default_rng(T)
    y = rng.random((T, 3, 3)) * 100 + 10
    y[rng.random((T, 3)) < 0.3] = np.nan
    y[0, 0] = 50.0                                            # one valid marker at least
    d = np.sqrt(np.sum(y * y, axis=2)).ravel()
    median = float(np.median(d[~np.isnan(d)]))
    monkeypatch.setattr(logs, "_RANGE_BLOCK", 3)
    with pytest.raises(DataError) as exc:
        logs.check_marker_range("log.csv", y, "m")
    assert f"origin is {median:.4g} m, " in str(exc.value)   # in m: the value once
    y = y * 1e-3                                             # in range: no error
    logs.check_marker_range("log.csv", y, "m")
    logs.check_marker_range("log.csv", np.full((T, 2, 3), np.nan), "m")   # none: no check


def test_the_first_implausible_marker_is_named(monkeypatch):
    rng = np.random.default_rng(4)
    y = _track(rng, 50)
    log = log_from_arrays(np.arange(50) * 0.01, np.ones(50), y, ["a", "b", "c"])
    checks.check_plausible(log)
    y[31, 2, 1] = 2e9
    y[40, 0, 0] = 3e9
    bad = dataclasses.replace(log, markers=y)
    monkeypatch.setattr(checks, "_BLOCK", 7)
    before = y.copy()
    with pytest.raises(DataError, match=r"marker c at t = 0\.31 s \(sample 32\): 2e\+09 m"):
        checks.check_plausible(bad)
    assert np.array_equal(y, before, equal_nan=True)          # the log is left as it was
