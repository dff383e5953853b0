"""The switching rule v(P) with its hysteresis band (eq. 4; issue 19).

The rule in words: the active subsystem is the one whose operating pressure is nearest to
the measured pressure (boundaries at the midpoints; a pressure exactly on a boundary
belongs to the upper subsystem); with a hysteresis half-width h, subsystem j is left
upwards only once P > mid_j + h and downwards only once P < mid_{j-1} - h. The tests
build their own uneven pressure grids and compute the expected index independently.
"""

import numpy as np
import pytest

from softobs.model import switching

# uneven, like a real set of operating points (Pa); midpoints 1500, 3000, 4750
PRESSURES = np.array([1000.0, 2000.0, 4000.0, 5500.0])
MID = np.array([1500.0, 3000.0, 4750.0])


def nearest_by_distance(pressures, P):
    """Independent truth: argmin_j |P - P_j| (ties impossible for the random P used)."""
    return np.argmin(np.abs(np.asarray(P)[:, None] - np.asarray(pressures)[None, :]), axis=1)


def test_boundaries_are_the_midpoints():
    np.testing.assert_array_equal(switching.boundaries(PRESSURES), MID)
    np.testing.assert_array_equal(switching.boundaries([0.0, 10.0]), [5.0])


def test_nearest_is_the_closest_operating_point(rng):
    P = rng.uniform(0.0, 7000.0, 2000)
    np.testing.assert_array_equal(switching.nearest(PRESSURES, P),
                                  nearest_by_distance(PRESSURES, P))


@pytest.mark.parametrize("j", [0, 1, 2])
def test_nearest_at_and_around_each_midpoint(j):
    m = MID[j]
    eps = 1e-9 * m
    got = switching.nearest(PRESSURES, [m - eps, m, m + eps])
    np.testing.assert_array_equal(got, [j, j + 1, j + 1])   # on the boundary: the upper one


def test_nearest_outside_the_range_is_the_end_point():
    np.testing.assert_array_equal(switching.nearest(PRESSURES, [-1e6, 0.0, 1e7]), [0, 0, 3])


@pytest.mark.parametrize("h", [100.0, 250.0])
@pytest.mark.parametrize("j", [0, 1, 2])
def test_hysteresis_upwards_at_and_around_the_band_edge(j, h):
    """From j, the rule moves up only once P is more than h above the midpoint."""
    edge = MID[j] + h
    eps = 1e-6
    assert switching.step(MID, j, MID[j], h) == j              # on the boundary: stay
    assert switching.step(MID, j, MID[j] + 0.5 * h, h) == j    # inside the band: stay
    assert switching.step(MID, j, edge - eps, h) == j
    assert switching.step(MID, j, edge, h) == j                # exactly h past: stay
    assert switching.step(MID, j, edge + eps, h) == j + 1
    # the band is centred on the boundary: h below it does not move up either
    assert switching.step(MID, j, MID[j] - h, h) == j


@pytest.mark.parametrize("h", [100.0, 250.0])
@pytest.mark.parametrize("j", [1, 2, 3])
def test_hysteresis_downwards_at_and_around_the_band_edge(j, h):
    """From j, the rule moves down only once P is more than h below the lower midpoint."""
    edge = MID[j - 1] - h
    eps = 1e-6
    assert switching.step(MID, j, MID[j - 1], h) == j          # on the boundary: stay
    assert switching.step(MID, j, MID[j - 1] - 0.5 * h, h) == j
    assert switching.step(MID, j, MID[j - 1] + 0.5 * h, h) == j
    assert switching.step(MID, j, edge + eps, h) == j
    assert switching.step(MID, j, edge, h) == j                # exactly h past: stay
    assert switching.step(MID, j, edge - eps, h) == j - 1


def test_step_without_hysteresis_switches_right_past_the_midpoint():
    eps = 1e-6
    assert switching.step(MID, 0, MID[0] + eps, 0.0) == 1
    assert switching.step(MID, 1, MID[0] - eps, 0.0) == 0
    assert switching.step(MID, 1, MID[0] + eps, 0.0) == 1


def test_step_crosses_several_boundaries_in_one_update():
    """A pressure jump moves the index as far as needed, in both directions."""
    assert switching.step(MID, 0, 6000.0, 50.0) == 3
    assert switching.step(MID, 3, 0.0, 50.0) == 0
    assert switching.step(MID, 0, MID[1] + 60.0, 50.0) == 2    # two boundaries, not three
    assert switching.step(MID, 3, MID[1] - 60.0, 50.0) == 1
    # the end points are never left: no index outside 0..K-1
    assert switching.step(MID, 3, 1e9, 50.0) == 3
    assert switching.step(MID, 0, -1e9, 50.0) == 0


def test_step_never_moves_the_wrong_way():
    """In the band of j nothing happens; below it only down, above it only up."""
    for j in range(4):
        lo = MID[j - 1] - 50.0 if j > 0 else -np.inf
        hi = MID[j] + 50.0 if j < 3 else np.inf
        for P in np.linspace(0.0, 6500.0, 261):
            k = switching.step(MID, j, P, 50.0)
            if lo <= P <= hi:
                assert k == j
            elif P > hi:
                assert k > j
            else:
                assert k < j


def ramp_up_down(n=4001):
    up = np.linspace(500.0, 6000.0, n)
    return np.concatenate([up, up[::-1]])


@pytest.mark.parametrize("h", [0.0, 120.0])
def test_sequence_up_and_down_a_ramp_switches_at_the_band_edges(h):
    P = ramp_up_down()
    n = P.size // 2
    sub = switching.sequence(PRESSURES, P, h)
    assert sub[0] == 0 and sub[n - 1] == 3 and sub[-1] == 0
    # monotone on each leg: one switch per boundary, no chattering
    assert np.all(np.diff(sub[:n]) >= 0) and np.all(np.diff(sub[n:]) <= 0)
    assert np.count_nonzero(np.diff(sub)) == 6
    for j in range(3):
        up = int(np.argmax(sub[:n] > j))                 # first sample above subsystem j
        assert P[up] > MID[j] + h >= P[up - 1]
        down = n + int(np.argmax(sub[n:] < j + 1))       # first sample below j + 1
        assert P[down] < MID[j] - h <= P[down - 1]


def test_sequence_without_hysteresis_is_the_nearest_rule(rng):
    P = rng.uniform(0.0, 7000.0, 500)
    np.testing.assert_array_equal(switching.sequence(PRESSURES, P, 0.0),
                                  nearest_by_distance(PRESSURES, P))
    # including a pressure exactly on a boundary right after one below it
    np.testing.assert_array_equal(switching.sequence(PRESSURES, [1400.0, MID[0], MID[1]]),
                                  [0, 1, 2])


def test_a_small_band_is_a_band():
    """Half a pascal of hysteresis already delays the switch (no threshold on h)."""
    sub = switching.sequence(PRESSURES, [MID[0] - 10.0, MID[0] + 0.25, MID[0] + 0.75], 0.5)
    np.testing.assert_array_equal(sub, [0, 0, 1])


def test_sequence_starts_at_the_nearest_subsystem():
    """The first sample is the nearest point, even inside another point's band."""
    for P0, j0 in ((MID[0] + 10.0, 1), (MID[0] - 10.0, 0), (5200.0, 3)):
        sub = switching.sequence(PRESSURES, [P0, P0], 100.0)
        np.testing.assert_array_equal(sub, [j0, j0])


def test_noisy_pressure_on_a_boundary_does_not_chatter(rng):
    """A pressure sitting on a midpoint with noise inside the band keeps one subsystem."""
    h = 150.0
    P = MID[1] + rng.uniform(-0.9 * h, 0.9 * h, 3000)
    plain = switching.sequence(PRESSURES, P, 0.0)
    hyst = switching.sequence(PRESSURES, P, h)
    assert np.count_nonzero(np.diff(plain)) > 100           # without the band: chatter
    assert np.count_nonzero(np.diff(hyst)) == 0
    assert hyst[0] == switching.nearest(PRESSURES, P[0])
    # the same noise around a slow ramp through the boundary: exactly one switch, late
    ramp = np.linspace(MID[1] - 1000.0, MID[1] + 1000.0, 3000)
    Pn = ramp + rng.uniform(-0.9 * h, 0.9 * h, ramp.size)
    sub = switching.sequence(PRESSURES, Pn, h)
    assert np.count_nonzero(np.diff(sub)) == 1
    k = int(np.argmax(sub == 2))
    assert Pn[k] > MID[1] + h and ramp[k] > MID[1]


def test_sequence_dtype_and_shape():
    sub = switching.sequence(PRESSURES, np.full(7, 2500.0), 10.0)
    assert sub.shape == (7,) and sub.dtype.kind == "i"
    np.testing.assert_array_equal(sub, 1)


def test_per_subsystem_is_the_row_wise_product(rng):
    K, n, T = 4, 5, 60
    mats = rng.normal(size=(K, n, n))
    sub = rng.integers(0, K, T)
    sub[:3] = 2                                  # one subsystem absent is fine too
    sub[sub == 1] = 3
    X = rng.normal(size=(T, n))
    expected = np.stack([mats[sub[t]] @ X[t] for t in range(T)])
    np.testing.assert_allclose(switching.per_subsystem(mats, sub, X), expected,
                               rtol=1e-13, atol=1e-13)
