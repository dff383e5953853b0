"""Contact detection: threshold, release (hysteresis), minimum duration, skip (issue 19).

The rule in words: a contact starts at the first sample whose score is above the
threshold, and ends at the last sample before the score falls below ``release`` x the
threshold; it is reported only if it lasts at least ``min_duration`` (last sample time
minus first sample time). The torque records are built here, sample by sample, on a
binary-exact time grid so that durations compare exactly.
"""

import numpy as np
import pytest

from softobs.contact.detect import detect, noise_floor

DT = 1.0 / 256.0


def record(T=1024, n=3):
    return np.arange(T) * DT, np.zeros((T, n))


def pulse(tau, first, last, value=2.0, coord=1):
    """Score ``value`` on samples first..last (inclusive) of coordinate ``coord``."""
    tau[first:last + 1, coord] = value
    return tau


# ----------------------------------------------------------------- min_duration
@pytest.mark.parametrize("samples, reported", [(15, False), (16, True), (17, True)])
def test_min_duration_at_and_around_its_value(samples, reported):
    """An interval of last - first = samples x DT against min_duration = 16 DT."""
    t, tau = record()
    pulse(tau, 100, 100 + samples)
    out, _ = detect(t, tau, threshold=1.0, min_duration=16 * DT)
    assert len(out) == int(reported)
    if reported:
        assert out[0].end - out[0].start == samples * DT


def test_default_min_duration_drops_a_blip_and_keeps_a_contact():
    """The default 0.05 s: a 0.04-s blip is not a contact, a 0.06-s one is."""
    t, tau = record()
    pulse(tau, 100, 100 + round(0.04 / DT))             # 10 samples: 0.039 s
    pulse(tau, 400, 400 + round(0.06 / DT))             # 15 samples: 0.059 s
    out, _ = detect(t, tau, threshold=1.0)
    assert [iv.first for iv in out] == [400]


def test_short_and_long_intervals_in_one_record():
    t, tau = record(2048)
    spans = [(50, 60), (200, 300), (500, 505), (900, 1000), (1500, 1501)]
    for a, b in spans:
        pulse(tau, a, b)
    out, _ = detect(t, tau, threshold=1.0, min_duration=0.1)
    assert [(iv.first, iv.last) for iv in out] == [(200, 300), (900, 1000)]
    everything, _ = detect(t, tau, threshold=1.0, min_duration=0.0)
    assert [(iv.first, iv.last) for iv in everything] == spans


# ----------------------------------------------------------------- threshold and release
def test_threshold_is_strict_and_the_interval_spans_the_samples_above_it():
    t, tau = record()
    tau[100:200, 0] = 1.0                               # at the threshold: not a contact
    out, _ = detect(t, tau, threshold=1.0, min_duration=0.0)
    assert out == []
    tau[150:180, 0] = 1.0 + 1e-12
    (iv,), _ = detect(t, tau, threshold=1.0, min_duration=0.0, release=0.5)
    # stays on at 1.0 (above the release level 0.5), ends where the score drops to 0
    assert (iv.first, iv.last) == (150, 199)
    assert (iv.start, iv.end) == (t[150], t[199])


@pytest.mark.parametrize("dip, n_intervals", [
    (0.6, 1),       # above release x threshold: the contact holds
    (0.5, 1),       # exactly at it: holds (it must fall below)
    (0.49, 2),      # below: two contacts
    (0.0, 2),
])
def test_release_hysteresis(dip, n_intervals):
    t, tau = record()
    pulse(tau, 100, 400)
    tau[250:260, 1] = dip                               # a dip inside the contact
    out, level = detect(t, tau, threshold=1.0, release=0.5, min_duration=0.0)
    assert len(out) == n_intervals
    assert level["threshold"] == 1.0 and level["release"] == 0.5
    if n_intervals == 1:
        assert (out[0].first, out[0].last) == (100, 400)
    else:
        assert [(iv.first, iv.last) for iv in out] == [(100, 249), (260, 400)]


def test_the_release_level_ends_a_contact_before_the_score_reaches_zero():
    t, tau = record()
    tau[100:300, 2] = 3.0
    tau[300:400, 2] = 1.5                               # below 2 (threshold) but above 1.2
    tau[400:500, 2] = 1.1                               # below release 0.6 x 2 = 1.2
    (iv,), level = detect(t, tau, threshold=2.0, release=0.6, min_duration=0.0)
    assert (iv.first, iv.last) == (100, 399)
    assert level["release"] == pytest.approx(1.2)
    # release = 1: the contact ends as soon as the score is below the threshold
    (iv,), _ = detect(t, tau, threshold=2.0, release=1.0, min_duration=0.0)
    assert (iv.first, iv.last) == (100, 299)
    # a low release keeps the whole plateau
    (iv,), _ = detect(t, tau, threshold=2.0, release=0.5, min_duration=0.0)
    assert (iv.first, iv.last) == (100, 499)


def test_a_contact_still_on_at_the_end_is_closed_there():
    t, tau = record(600)
    pulse(tau, 500, 599)
    (iv,), _ = detect(t, tau, threshold=1.0, min_duration=0.0)
    assert (iv.first, iv.last) == (500, 599) and iv.end == t[-1]


def test_peak_and_coordinate_of_an_interval_use_the_absolute_torque():
    t, tau = record()
    tau[100:200, 0] = 1.5
    tau[120, 2] = -4.0                                  # a negative torque is a contact too
    tau[130, 1] = 3.0
    (iv,), _ = detect(t, tau, threshold=1.0, min_duration=0.0)
    assert (iv.first, iv.last) == (100, 199)
    assert iv.peak_tau == 4.0 and iv.coord == 2
    tau[:] = 0.0
    tau[300:340, 1] = -2.0
    (iv,), _ = detect(t, tau, threshold=1.0, min_duration=0.0)
    assert (iv.first, iv.last, iv.coord, iv.peak_tau) == (300, 339, 1, 2.0)


def test_the_peak_is_taken_inside_the_interval_only(rng):
    """A loud but (in noise floors) small torque right after the contact is not its peak."""
    T = 256 * 8
    t = np.arange(T) * DT
    tau = rng.normal(size=(T, 2)) * np.array([0.01, 0.1])
    tau[1000:1100, 0] = 0.5                             # 50 floors on coordinate 0
    tau[1100, 1] = 0.7                                  # 7 floors: below the release level
    tau[999, 1] = 0.7
    (iv,), _ = detect(t, tau, factor=15.0)
    assert (iv.first, iv.last) == (1000, 1099)
    assert iv.coord == 0 and iv.peak_tau == pytest.approx(0.5, abs=0.05)


# ----------------------------------------------------------------- skip
def test_skip_ignores_the_start_and_keeps_record_indices():
    t, tau = record()
    pulse(tau, 10, 100)                                 # the observer's start-up
    pulse(tau, 600, 700)
    out, level = detect(t, tau, threshold=1.0, skip=1.0)      # 1 s = 256 samples
    assert [(iv.first, iv.last) for iv in out] == [(600, 700)]
    assert out[0].start == t[600] and level["skip"] == 1.0
    both, _ = detect(t, tau, threshold=1.0, skip=0.0)
    assert [(iv.first, iv.last) for iv in both] == [(10, 100), (600, 700)]
    # a contact that started during the skip is seen from the first kept sample
    out, _ = detect(t, tau, threshold=1.0, skip=50 * DT, min_duration=0.0)
    assert [(iv.first, iv.last) for iv in out] == [(50, 100), (600, 700)]


def test_skip_beyond_the_record_detects_nothing():
    t, tau = record(100)
    pulse(tau, 10, 90)
    out, level = detect(t, tau, threshold=1.0, skip=10.0)
    assert out == [] and np.isnan(level["threshold"])


# ----------------------------------------------------------------- the noise floor
def floor_by_windows(t, tau, window=0.5):
    """Independent truth: the 25th percentile ('lower') of the per-window RMS."""
    idx = np.floor((t - t[0]) / window).astype(int)
    rms = []
    for w in np.unique(idx):
        rows = idx == w
        if rows.sum() >= 2:
            rms.append(np.sqrt(np.mean(tau[rows] ** 2, axis=0)))
    rms = np.sort(np.array(rms), axis=0)
    k = int(np.floor(0.25 * (rms.shape[0] - 1)))
    return rms[k]


def test_noise_floor_is_the_quiet_quarter_of_the_window_rms(rng):
    T = 128 * 28                                        # 28 windows of 0.5 s: the 25th
    t = np.arange(T) * DT                               # percentile is the 7th (0-based 6)
    loud = np.repeat(rng.uniform(0.5, 3.0, 28), 128)    # a different level per window
    tau = rng.normal(size=(T, 3)) * loud[:, None] * np.array([1.0, 0.1, 10.0])
    np.testing.assert_allclose(noise_floor(t, tau), floor_by_windows(t, tau), rtol=1e-12)
    rms = np.sort(np.sqrt(np.mean(tau.reshape(28, 128, 3) ** 2, axis=1)), axis=0)
    np.testing.assert_allclose(noise_floor(t, tau), rms[6], rtol=1e-12)
    # the windows start at the first sample, wherever the clock starts
    np.testing.assert_allclose(noise_floor(t + 100.1, tau), rms[6], rtol=1e-12)
    # a quiet log is floored at 1e-12
    np.testing.assert_array_equal(noise_floor(t, np.zeros((T, 2))), [1e-12, 1e-12])


def test_noise_floor_counts_windows_of_two_samples():
    t = np.array([0.0, 0.1, 1.0, 1.1, 2.0, 2.1, 3.0, 3.1])  # four windows of two samples
    tau = np.array([[1.0], [1.0], [2.0], [2.0], [3.0], [3.0], [4.0], [4.0]])
    np.testing.assert_allclose(noise_floor(t, tau), [1.0])         # the quietest of four


def test_noise_floor_with_single_sample_windows_is_the_overall_rms():
    t = np.arange(5) * 1.0                              # every window has one sample
    tau = np.array([[1.0], [-1.0], [2.0], [0.0], [1.0]])
    np.testing.assert_allclose(noise_floor(t, tau), [np.sqrt(7 / 5)])
    assert noise_floor(t, np.zeros((5, 2))).tolist() == [1e-12, 1e-12]


def test_default_threshold_is_factor_noise_floors(rng):
    T = 256 * 20
    t = np.arange(T) * DT
    sigma = np.array([0.01, 0.2, 1.0])
    tau = rng.normal(size=(T, 3)) * sigma
    tau[2000:2300, 0] += 0.4                            # 40 floors on coordinate 1
    tau[3000:3100, 2] += 8.0                            # 8 floors: below 15
    out, level = detect(t, tau, factor=15.0)
    # the score is in noise floors: the small torque of coordinate 1 is the contact
    assert len(out) == 1
    assert abs(out[0].first - 2000) <= 2 and abs(out[0].last - 2299) <= 2
    assert level["threshold"] == 15.0 and level["release"] == 7.5
    np.testing.assert_allclose(level["noise_floor"], noise_floor(t, tau), rtol=0)
    np.testing.assert_allclose(level["noise_floor"], sigma, rtol=0.1)
    out, _ = detect(t, tau, factor=5.0)
    assert [round(iv.first, -2) for iv in out] == [2000, 3000]
    # an explicit threshold compares N m, not noise floors
    out, level = detect(t, tau, threshold=5.0)
    assert [round(iv.first, -2) for iv in out] == [3000] and out[0].coord == 2
    assert level["score"] == "max |tau_i|"


def test_the_defaults_are_the_documented_ones(rng):
    """factor 15, release 0.5, min_duration 0.05 s, skip 0: spelled out, the same answer."""
    T = 256 * 12
    t = np.arange(T) * DT
    tau = rng.normal(size=(T, 2)) * np.array([0.01, 0.02])
    tau[300:600, 0] += 0.3                              # ~30 floors, from 1.2 s
    tau[420:430, 0] -= 0.3 - 0.1                        # a dip to ~10 floors: holds at 0.5
    tau[480:490, 0] -= 0.3 - 0.05                       # ~5 floors: splits at 0.5 (not 0.25)
    tau[1000:1008, 0] += 0.3                            # 7 samples, 0.027 s: too short
    tau[1500:1530, 0] += 0.12                           # ~12 floors: below 15, above 7.5
    tau[2000:2020, 0] += 0.3                            # 19 samples, 0.074 s
    a, la = detect(t, tau)
    b, lb = detect(t, tau, threshold=None, factor=15.0, release=0.5, min_duration=0.05,
                   skip=0.0)
    assert a == b and la == lb
    assert [iv.first // 10 * 10 for iv in a] == [300, 490, 2000]
