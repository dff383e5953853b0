"""The compiled nonlinear measurement (issue 17) against independent truth.

The allocation-free chain and marker kernels equal the allocating ones bit for bit; the
damped Gauss-Newton measurement recovers the pose of noise-free markers and, with noise,
the minimiser that scipy's least_squares finds, on a perturbed robot (not the shipped one).
"""

import dataclasses

import numpy as np
import pytest
from scipy.optimize import least_squares

from softobs.model import kernels
from softobs.model.dynamics import Model
from softobs.observe.measurement import _lm_loop, _normal_equations


@pytest.fixture(scope="module")
def robot(model):
    """The reference robot with other thread lengths and marker positions."""
    rng = np.random.default_rng(17)
    lengths = model.lengths * (1.0 + 0.2 * rng.uniform(-1, 1, model.lengths.shape))
    local = model.marker_local + 0.004 * rng.uniform(-1, 1, model.marker_local.shape)
    fields = {f.name: getattr(model, f.name) for f in dataclasses.fields(Model)}
    fields.update(lengths=lengths, marker_local=local)
    return Model(**fields)


def _arrays(robot):
    N, n = robot.lengths.shape[0] + 1, robot.n
    return (np.empty((N, 3, 3)), np.empty((N, 3)), np.empty((n, 3)), np.empty((n, 3)))


def test_chain_and_points_into_equal_the_allocating_kernels_bit_for_bit(robot, rng):
    R, o, axes, origins = _arrays(robot)
    m = 3 * robot.marker_disc.shape[0]
    x, J = np.empty(m), np.empty((m, robot.n))
    for _ in range(20):
        q = robot.rest + 0.5 * rng.standard_normal(robot.n)
        kernels.chain_into(q, robot.lengths, R, o, axes, origins)
        for a, b in zip(kernels.chain(q, robot.lengths), (R, o, axes, origins), strict=True):
            assert np.array_equal(a, b)
        x0, J0 = kernels.points(q, robot.lengths, robot.marker_disc, robot.marker_local)
        kernels.points_into(R, o, axes, origins, robot.marker_disc, robot.marker_local, x, J,
                            True)
        assert np.array_equal(x0.reshape(-1), x) and np.array_equal(J0.reshape(m, -1), J)


def _trajectory(robot, rng, T=60):
    t = np.linspace(0.0, 0.25, T)[:, None]
    amp = 0.05 * rng.standard_normal(robot.n)
    return robot.rest + amp * np.sin(2 * np.pi * 2.0 * t)


def _run(robot, Y, q_start):
    T = Y.shape[0]
    return _lm_loop(np.ascontiguousarray(Y.reshape(T, -1)), np.ones(T, bool), q_start,
                    robot.lengths, robot.marker_disc, robot.marker_local, 20, 1e-10)


def test_noise_free_markers_give_back_the_pose(robot, rng):
    Q = _trajectory(robot, rng)
    Y = robot.markers_batch(Q)
    got, iters = _run(robot, Y, robot.rest.copy())
    np.testing.assert_allclose(got, Q, atol=1e-8)
    assert iters.max() < 20                  # every sample stopped on a small step


def test_noisy_markers_give_the_least_squares_minimiser_with_missing_rows(robot, rng):
    Q = _trajectory(robot, rng, T=25)
    Y = robot.markers_batch(Q) + 1e-4 * rng.standard_normal((Q.shape[0],
                                                              robot.marker_disc.shape[0], 3))
    Y[5:9, 0] = np.nan                       # a marker missing for four samples
    got, _ = _run(robot, Y, robot.rest.copy())
    for k in range(Q.shape[0]):
        y = Y[k].reshape(-1)
        ok = ~np.isnan(y)

        def res(q, y=y, ok=ok):
            return (robot.markers_batch(q[None])[0].reshape(-1) - y)[ok]

        ref = least_squares(res, Q[k], xtol=1e-15, ftol=1e-15, gtol=1e-15, method="lm")
        cost = np.sum(res(got[k]) ** 2)
        assert cost <= np.sum(ref.fun ** 2) * (1 + 1e-9) + 1e-24, k
        if ok.all():                         # a flat valley without the marker
            np.testing.assert_allclose(got[k], ref.x, atol=1e-6)


def _normal_equations_by_rows(J, rows, width, r):
    """J^T J and J^T r as the measurement first formed them: Python floats, row after
    row, the upper triangle only, then mirrored."""
    n = J.shape[1]
    A = [[0.0] * n for _ in range(n)]
    g = [0.0] * n
    for i, row in enumerate(rows):
        w = int(width[row])
        for a in range(w):
            g[a] += float(J[row, a]) * float(r[i])
            for b in range(a, w):
                A[a][b] += float(J[row, a]) * float(J[row, b])
    for a in range(n):
        for b in range(a):
            A[a][b] = A[b][a]
    return np.array(A), np.array(g)


@pytest.mark.parametrize("missing", [(), (0,), (2, 5)])
def test_normal_equations_are_the_row_by_row_sums_bit_for_bit(robot, rng, missing):
    """Both triangles summed (issue 17): the same bits as the upper triangle mirrored."""
    R, o, axes, origins = _arrays(robot)
    m, n = 3 * robot.marker_disc.shape[0], robot.n
    x, J = np.empty(m), np.empty((m, n))
    q = robot.rest + 0.3 * rng.standard_normal(n)
    kernels.chain_into(q, robot.lengths, R, o, axes, origins)
    kernels.points_into(R, o, axes, origins, robot.marker_disc, robot.marker_local, x, J,
                        True)
    width = np.minimum(5 * np.repeat(robot.marker_disc, 3), n).astype(np.int64)
    rows = np.array([i for i in range(m) if i // 3 not in missing], dtype=np.int64)
    r = np.zeros(m)
    r[:len(rows)] = 1e-3 * rng.standard_normal(len(rows))
    A, g = np.full((n, n), np.nan), np.full(n, np.nan)
    _normal_equations(J, rows, len(rows), width, r, A, g)
    A_ref, g_ref = _normal_equations_by_rows(J, rows, width, r)
    assert A.tobytes() == A_ref.tobytes()
    assert g.tobytes() == g_ref.tobytes()               # A_ref is mirrored: symmetric


def test_batched_inverse_dynamics_equals_the_per_state_terms_bit_for_bit(robot, rng):
    """The allocation-free batch (issue 17) is the one-state kernels' arithmetic exactly."""
    T = 40
    Q = robot.rest + 0.4 * rng.standard_normal((T, robot.n))
    V, A = rng.standard_normal((T, robot.n)), 10.0 * rng.standard_normal((T, robot.n))
    V[0] = 0.0
    P = 2.0e4 * rng.random(T)
    tau, p = robot.inverse_dynamics(Q, V, A, P)
    for k in range(T):
        t = robot.terms(Q[k], V[k])
        acc = np.array([sum(t.M[i, j] * A[k, j] for j in range(robot.n))
                        for i in range(robot.n)])
        mom = np.array([sum(t.M[i, j] * V[k, j] for j in range(robot.n))
                        for i in range(robot.n)])
        assert np.array_equal(tau[k], acc + t.h + t.dVdq - P[k] * t.b + t.D)
        assert np.array_equal(p[k], mom)
    Q[3, 2] = np.nan
    X = robot.markers_batch(Q)
    assert np.isnan(X[3]).all()
    for k in (0, 7, T - 1):
        assert np.array_equal(X[k].reshape(-1), robot.markers(Q[k]).reshape(-1))


def _check_groups(missing, sub):
    """The groups are np.unique(axis=0)'s rows of (sub, missing...), in order, and inverse."""
    from softobs.observe.measurement import _groups

    uniq, inverse = _groups(missing, sub)
    key = np.concatenate([sub[:, None], missing.astype(np.int64)], axis=1)
    expect, expect_inv = np.unique(key, axis=0, return_inverse=True)
    assert uniq.shape == expect.shape and uniq.dtype == expect.dtype
    assert np.array_equal(uniq, expect)
    assert np.array_equal(inverse, expect_inv.ravel())


@pytest.mark.parametrize("seed", range(6))
def test_groups_are_those_of_a_row_unique(seed):
    """The integer-coded groups."""
    rng = np.random.default_rng(seed)
    T, nm = int(rng.integers(1, 400)), int(rng.integers(1, 12))
    _check_groups(rng.random((T, nm)) < rng.uniform(0.0, 0.6),
                  rng.integers(0, int(rng.integers(1, 6)), T))


@pytest.mark.parametrize("T, nm, lo, hi", [(0, 7, 0, 3), (5, 0, 0, 3), (80, 40, 0, 2**20 - 1)])
def test_groups_edge_cases_are_those_of_a_row_unique(T, nm, lo, hi):
    """No samples, no markers, the most markers and subsystems the integer code holds."""
    rng = np.random.default_rng(T + nm)
    _check_groups(rng.random((T, nm)) < 0.3, rng.integers(lo, hi, T))
