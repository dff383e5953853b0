"""The measurement q_m from the markers, through its public functions (issue 19).

- linear: q_m = q_j + C1_j^+ (y - y_j) in the active subsystem, checked against a least
  squares solve written here (``numpy.linalg.lstsq``), rows of missing markers dropped;
- nonlinear: Levenberg-Marquardt on the forward kinematics, checked against the true q
  on noise-free markers from a far start (it needs several iterations: one is not
  enough), and against scipy's own least-squares solver on noisy markers.

The robot is a perturbed copy of the reference robot (other thread lengths and marker
places), so the numbers are not tuned to the shipped one.
"""

import dataclasses

import numpy as np
import pytest
from scipy.optimize import least_squares

from softobs.model.tables import compute_tables
from softobs.observe.measurement import measure_linear, measure_nonlinear
from softobs.units import PSI


@pytest.fixture(scope="module")
def robot(model):
    """The reference robot with longer/shorter threads and markers moved along the rim."""
    local = np.array(model.marker_local, dtype=float)
    local[:, 2] += 0.002                                     # markers 2 mm off the disc
    return dataclasses.replace(model, lengths=model.lengths * np.array([1.1, 0.95, 1.05]),
                               marker_local=local, name="perturbed")


@pytest.fixture(scope="module")
def robot_tables(robot):
    return compute_tables(robot, np.array([1.5, 2.5, 3.5]) * PSI)


def lstsq_measurement(tables, y, j, rows):
    """Independent truth: q_j + argmin |C1_j[rows] dq - (y - y_j)[rows]|."""
    C = tables.C1[j][rows]
    dq, *_ = np.linalg.lstsq(C, (y - tables.y[j])[rows], rcond=None)
    return tables.q[j] + dq


def far_pose(tables, j, rng, scale=0.2):
    d = rng.normal(size=tables.n)
    return tables.q[j] + scale * d / np.abs(d).max()


# ----------------------------------------------------------------- linear
def test_linear_measurement_is_q_j_plus_pinv_times_the_marker_offset(robot, robot_tables, rng):
    tb = robot_tables
    T, nm = 40, robot.n_markers
    sub = rng.integers(0, tb.n_points, T)
    Y = np.empty((T, nm, 3))
    for k in range(T):   # markers anywhere near the operating point: an arbitrary y
        Y[k] = (tb.y[sub[k]] + rng.normal(scale=2e-3, size=3 * nm)).reshape(nm, 3)
    meas = measure_linear(tb, Y, sub)
    assert meas.q.shape == (T, tb.n) and meas.measured.all()
    rows = np.ones(3 * nm, dtype=bool)
    for k in range(T):
        expected = lstsq_measurement(tb, Y[k].reshape(-1), sub[k], rows)
        np.testing.assert_allclose(meas.q[k], expected, rtol=0, atol=1e-10)
        np.testing.assert_allclose(meas.cond[k], np.linalg.cond(tb.C1[sub[k]]), rtol=1e-9)


def test_linear_measurement_at_the_operating_markers_is_q_j(robot_tables):
    tb = robot_tables
    sub = np.arange(tb.n_points)
    Y = tb.y.reshape(tb.n_points, -1, 3)
    np.testing.assert_allclose(measure_linear(tb, Y, sub).q, tb.q, rtol=0, atol=1e-13)


def determined(tables, j, rows):
    """Independent truth of determinability: enough rows and cond(C1_j[rows]) < 1e6."""
    C = tables.C1[j][rows]
    return C.shape[0] >= C.shape[1] and np.linalg.cond(C) < 1e6


def test_linear_measurement_drops_the_rows_of_missing_markers(robot, robot_tables, rng):
    """On this robot markers 1-4 are all needed; any one of markers 5-7 may be missing."""
    tb = robot_tables
    T, nm = 60, robot.n_markers
    sub = rng.integers(0, tb.n_points, T)
    Y = np.stack([(tb.y[s] + rng.normal(scale=2e-3, size=3 * nm)).reshape(nm, 3)
                  for s in sub])
    missing = np.zeros((T, nm), dtype=bool)
    which = rng.integers(3, nm, T)                             # 3 = none, else marker 5-7
    missing[np.arange(T), which] = which > 3
    missing[::9, 1] = True                                     # marker 2: undetermined
    Y[missing] = np.nan
    Y[10, 4, 0] = np.nan                                       # one coordinate: whole marker
    missing[10, 4] = True
    missing[10, 5:] = False
    Y[10, 5:] = (tb.y[sub[10]].reshape(nm, 3))[5:]
    meas = measure_linear(tb, Y, sub)
    n_measured = 0
    for k in range(T):
        rows = np.repeat(~missing[k], 3)
        np.testing.assert_allclose(meas.cond[k], np.linalg.cond(tb.C1[sub[k]][rows]),
                                   rtol=1e-6)
        if not determined(tb, sub[k], rows):
            assert not meas.measured[k] and np.isnan(meas.q[k]).all()
            continue
        n_measured += 1
        y = np.where(np.isnan(Y[k].reshape(-1)), 0.0, Y[k].reshape(-1))
        expected = lstsq_measurement(tb, y, sub[k], rows)
        assert meas.measured[k]
        np.testing.assert_allclose(meas.q[k], expected, rtol=0, atol=1e-10)
    assert 0 < n_measured < T and missing[meas.measured].any()


def test_too_few_markers_leave_the_sample_unmeasured(robot, robot_tables):
    tb = robot_tables
    nm = robot.n_markers
    Y = np.tile(tb.y[1].reshape(1, nm, 3), (5, 1, 1))
    Y[1, 4:6] = np.nan                                         # 15 rows, but singular
    Y[2, 6] = np.nan                                           # enough
    Y[3] = np.nan
    Y[4, 4:] = np.nan                                          # 12 rows < 15 coordinates
    meas = measure_linear(tb, Y, np.ones(5, dtype=np.int64))
    np.testing.assert_array_equal(meas.measured, [True, False, True, False, False])
    assert np.isnan(meas.q[[1, 3, 4]]).all()
    assert meas.cond[1] > 1e6 and np.isinf(meas.cond[[3, 4]]).all()
    np.testing.assert_allclose(meas.q[[0, 2]], np.tile(tb.q[1], (2, 1)), atol=1e-12)
    rows = np.repeat(np.arange(nm) != 6, 3)
    np.testing.assert_allclose(meas.cond[2], np.linalg.cond(tb.C1[1][rows]), rtol=1e-9)


# ----------------------------------------------------------------- nonlinear (LM)
def test_lm_converges_from_a_far_start_to_the_true_q(robot, robot_tables, rng):
    tb = robot_tables
    for j in range(tb.n_points):
        q_true = far_pose(tb, j, rng)
        Y = robot.markers(q_true).reshape(1, -1, 3)
        meas = measure_nonlinear(robot, tb, Y, np.array([j]), q_start=tb.q[j])
        assert meas.measured[0]
        np.testing.assert_allclose(meas.q[0], q_true, rtol=0, atol=1e-10)
        # the default start is the operating point of the sample's subsystem
        default = measure_nonlinear(robot, tb, Y, np.array([j]))
        np.testing.assert_allclose(default.q[0], q_true, rtol=0, atol=1e-10)


def test_lm_needs_several_iterations_from_a_far_start(robot, robot_tables, rng):
    """One Gauss-Newton-like step is far from enough: the error falls over the iterations."""
    tb = robot_tables
    q_true = far_pose(tb, 1, rng)
    Y = robot.markers(q_true).reshape(1, -1, 3)
    err = []
    for k in (1, 2, 3, 4, 6, 10, 20):
        meas = measure_nonlinear(robot, tb, Y, np.array([1]), q_start=tb.q[1], max_iter=k)
        err.append(float(np.abs(meas.q[0] - q_true).max()))
    assert err[0] > 1e-3                     # one iteration: still far
    assert err[1] > 1e-6                     # two: closer, not there
    assert err[-1] < 1e-10                   # the default budget converges
    assert err[4] < 1e-10                    # quadratically: within 6 iterations
    assert all(b <= a * 1.0001 + 1e-14 for a, b in zip(err, err[1:], strict=False))
    # the smallest budget that converges is more than one iteration
    first_ok = next(i for i, e in enumerate(err) if e < 1e-9)
    assert first_ok >= 2


def test_lm_converges_on_every_sample_of_a_jumping_record(robot, robot_tables, rng):
    """Warm starts do not hide an iteration cap: every sample is far from the last one."""
    tb = robot_tables
    T = 12
    sub = np.full(T, 2)
    Q = np.stack([far_pose(tb, 2, rng, scale=0.15 + 0.05 * (k % 2)) for k in range(T)])
    Y = robot.markers_batch(Q)
    meas = measure_nonlinear(robot, tb, Y, sub, q_start=tb.q[2])
    assert meas.measured.all()
    np.testing.assert_allclose(meas.q, Q, rtol=0, atol=1e-10)


def test_lm_is_the_least_squares_solution_on_noisy_markers(robot, robot_tables, rng):
    """Against scipy's trust-region least squares on the same residual y - x(q)."""
    tb = robot_tables
    q_true = far_pose(tb, 0, rng, scale=0.1)
    y = robot.markers(q_true) + rng.normal(scale=1e-4, size=3 * robot.n_markers)
    meas = measure_nonlinear(robot, tb, y.reshape(1, -1, 3), np.array([0]))

    def residual(q):
        return y - robot.markers(q)

    def jac(q):
        return -robot.marker_jacobian(q)[1]

    ref = least_squares(residual, tb.q[0], jac=jac, xtol=1e-15, ftol=1e-15, gtol=1e-15)
    np.testing.assert_allclose(meas.q[0], ref.x, rtol=0, atol=1e-8)
    assert np.abs(meas.q[0] - q_true).max() > 1e-6           # the noise moved it


def test_lm_drops_missing_markers_and_skips_undetermined_samples(robot, robot_tables, rng):
    tb = robot_tables
    T = 4
    Q = np.stack([far_pose(tb, 1, rng, scale=0.1) for _ in range(T)])
    Y = robot.markers_batch(Q).copy()
    Y[0, 4] = np.nan                                           # one marker missing: fine
    Y[1, :] = np.nan                                           # nothing: not measured
    Y[2, 6, 2] = np.nan                                        # one coordinate: fine
    meas = measure_nonlinear(robot, tb, Y, np.ones(T, dtype=np.int64), q_start=tb.q[1])
    np.testing.assert_array_equal(meas.measured, [True, False, True, True])
    # the start of sample 2 is sample 0's solution: sample 1 is skipped
    np.testing.assert_allclose(meas.q[[0, 2, 3]], Q[[0, 2, 3]], rtol=0, atol=1e-10)
    assert np.isnan(meas.q[1]).all() and np.isinf(meas.cond[1])
    lin = measure_linear(tb, Y, np.ones(T, dtype=np.int64))
    np.testing.assert_array_equal(lin.measured, meas.measured)
    np.testing.assert_allclose(lin.cond, meas.cond, rtol=1e-12)


def test_linear_and_nonlinear_agree_to_first_order(robot, robot_tables, rng):
    """For small offsets from q_j the two differ by O(|dq|^2)."""
    tb = robot_tables
    d = rng.normal(size=tb.n)
    d /= np.abs(d).max()
    diffs = []
    for s in (1e-3, 5e-4, 2.5e-4):
        Y = robot.markers(tb.q[1] + s * d).reshape(1, -1, 3)
        lin = measure_linear(tb, Y, np.array([1])).q[0]
        nl = measure_nonlinear(robot, tb, Y, np.array([1])).q[0]
        np.testing.assert_allclose(nl, tb.q[1] + s * d, rtol=0, atol=1e-11)
        diffs.append(np.abs(lin - nl).max())
    assert diffs[-1] > 0
    for a, b in zip(diffs, diffs[1:], strict=False):
        assert 3.0 < a / b < 5.0                               # quadratic


def test_lm_default_start_is_the_first_measured_samples_operating_point(robot, robot_tables,
                                                                         rng):
    """With no iteration allowed, the measurement is the start: q_j of the subsystem of
    the first measured sample (not of the first sample)."""
    tb = robot_tables
    Q = np.stack([far_pose(tb, 2, rng, scale=0.05) for _ in range(3)])
    Y = robot.markers_batch(Q).copy()
    Y[0] = np.nan
    sub = np.array([0, 2, 1])
    meas = measure_nonlinear(robot, tb, Y, sub, max_iter=0)
    np.testing.assert_array_equal(meas.measured, [False, True, True])
    np.testing.assert_array_equal(meas.q[1], tb.q[2])
    np.testing.assert_array_equal(meas.q[2], tb.q[2])             # warm start: the previous
    full = measure_nonlinear(robot, tb, Y, sub)
    np.testing.assert_allclose(full.q[1:], Q[1:], rtol=0, atol=1e-10)
