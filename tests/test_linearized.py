"""The linearized model of Theta away from the operating point, against the nonlinear one.

Theta_lin = dLdq_j + Q_j - K_j (q - q_j) + b_j (P - P_j) - D_j qdot (observer step 4) is
the first-order expansion of the nonlinear Theta(q, qdot, P) = dL/dq + P b(q) - D(q, qdot)
around (q_j, 0, P_j). Checked here on a perturbed robot along a pressure ramp, at the
operating configuration (where Theta is affine in P: exact), along the equilibrium path
(where the nonlinear Theta is zero: the error must shrink quadratically with |P - P_j|),
and for joint offsets in q, qdot and P together (quadratic again). A wrong sign of any
term leaves a first-order error, which these tests see.
"""

import dataclasses

import numpy as np
import pytest

from softobs.model.statics import solve_equilibrium
from softobs.model.tables import compute_tables
from softobs.observe.observer import lpv_theta, model_torques
from softobs.units import PSI


@pytest.fixture(scope="module")
def robot(model):
    """Softer walls, stiffer joints and a larger pressure area than the reference robot."""
    return dataclasses.replace(model, spring_k=model.spring_k * 0.8,
                               joint_stiffness=model.joint_stiffness * 1.3,
                               pressure_area=model.pressure_area * 1.15, name="perturbed")


@pytest.fixture(scope="module")
def robot_tables(robot):
    return compute_tables(robot, np.array([1.5, 3.0]) * PSI)


def nonlinear_theta(robot, q, qd, P):
    """Theta(q, qdot, P) = dL/dq + P b - D from the full model, (n,)."""
    t = robot.terms(q, qd)
    return t.dLdq + P * t.b - t.D


def lin(tables, j, q, qd, P):
    sub = np.array([j])
    return lpv_theta(tables, "linearized", sub, np.atleast_2d(q), np.atleast_2d(qd),
                     np.array([P]))[0]


@pytest.mark.parametrize("j", [0, 1])
def test_pressure_term_along_a_ramp_at_the_operating_configuration(robot, robot_tables, j):
    """At q = q_j, qdot = 0 the nonlinear Theta is affine in P: the linearized one is exact."""
    tb = robot_tables
    Pj = tb.pressures[j]
    ramp = Pj + np.linspace(-0.8, 0.8, 9) * PSI
    T = ramp.size
    Theta = lpv_theta(tb, "linearized", np.full(T, j), np.tile(tb.q[j], (T, 1)),
                      np.zeros((T, tb.n)), ramp)
    scale = np.abs(tb.b[j]).max() * 0.8 * PSI
    for k, P in enumerate(ramp):
        truth = nonlinear_theta(robot, tb.q[j], np.zeros(tb.n), P)
        np.testing.assert_allclose(Theta[k], truth, rtol=0, atol=1e-9 * scale)
        # the sign: raising the pressure adds b_j (P - P_j), it does not remove it
        np.testing.assert_allclose(Theta[k] - tb.Theta[j], tb.b[j] * (P - Pj), rtol=0,
                                   atol=1e-12 * scale)
    up = Theta[-1] - Theta[T // 2]
    assert up @ tb.b[j] > 0


def test_frozen_model_ignores_the_offsets(robot_tables, rng):
    tb = robot_tables
    T = 5
    sub = np.array([0, 1, 1, 0, 1])
    Theta = lpv_theta(tb, "frozen", sub, rng.normal(size=(T, tb.n)),
                      rng.normal(size=(T, tb.n)), rng.uniform(0, 5 * PSI, T))
    np.testing.assert_array_equal(Theta, tb.Theta[sub])


@pytest.mark.parametrize("j", [0, 1])
def test_along_the_equilibrium_path_the_error_is_second_order_in_the_pressure(robot,
                                                                              robot_tables,
                                                                              j):
    """Quasi-static ramp: q = q_eq(P), qdot = 0, where the nonlinear Theta is zero."""
    tb = robot_tables
    Pj = tb.pressures[j]
    errs, first = [], []
    for s in (0.4, 0.2, 0.1, 0.05):
        for sign in (1.0, -1.0):
            P = Pj + sign * s * PSI
            q = solve_equilibrium(robot, P, tb.q[j], tol=1e-13).q
            truth = nonlinear_theta(robot, q, np.zeros(tb.n), P)
            assert np.abs(truth).max() < 1e-11
            errs.append(np.abs(lin(tb, j, q, np.zeros(tb.n), P) - truth).max())
            first.append(np.abs(tb.b[j] * (P - Pj)).max())  # size of the first-order term
    errs = np.array(errs).reshape(4, 2)
    first = np.array(first).reshape(4, 2)
    assert np.all(errs < 0.25 * first)                   # below first order ...
    assert np.all(errs[-1] < 0.03 * first[-1])           # ... and ever more so
    ratios = errs[:-1] / errs[1:]
    assert np.all((ratios > 3.0) & (ratios < 5.0)), ratios   # halving |P - P_j|: / 4


@pytest.mark.parametrize("j", [0, 1])
def test_joint_offsets_in_q_qdot_and_P_leave_a_second_order_error(robot, robot_tables, rng,
                                                                  j):
    tb = robot_tables
    v = rng.normal(size=tb.n)
    v /= np.abs(v).max()
    u = rng.normal(size=tb.n)
    u /= np.abs(u).max()
    errs, firsts = [], []
    for s in (0.02, 0.01, 0.005, 0.0025):
        q, qd, P = tb.q[j] + s * v, 5.0 * s * u, tb.pressures[j] + 20.0 * s * PSI
        truth = nonlinear_theta(robot, q, qd, P)
        errs.append(np.abs(lin(tb, j, q, qd, P) - truth).max())
        firsts.append(np.abs(truth - tb.Theta[j]).max())
    errs, firsts = np.array(errs), np.array(firsts)
    assert np.all(errs < 0.1 * firsts)
    ratios = errs[:-1] / errs[1:]
    assert np.all((ratios > 3.0) & (ratios < 5.0)), ratios


def test_each_term_on_its_own(robot, robot_tables, rng):
    """One offset at a time: the K, b and D terms with their signs (and per subsystem)."""
    tb = robot_tables
    n = tb.n
    dq = 1e-4 * rng.normal(size=n)
    qd = rng.normal(size=n)
    dP = 0.1 * PSI
    for j in (0, 1):
        z = np.zeros(n)
        np.testing.assert_allclose(lin(tb, j, tb.q[j] + dq, z, tb.pressures[j]) - tb.Theta[j],
                                   -tb.K[j] @ dq, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(lin(tb, j, tb.q[j], z, tb.pressures[j] + dP) - tb.Theta[j],
                                   tb.b[j] * dP, rtol=1e-12, atol=1e-15)
        # the damping force of the full model is linear in qdot: exact at q_j
        D = robot.terms(tb.q[j], qd).D
        np.testing.assert_allclose(lin(tb, j, tb.q[j], qd, tb.pressures[j]) - tb.Theta[j],
                                   -D, rtol=1e-10, atol=1e-12 * np.abs(D).max())
    # a record that switches subsystems uses each row's own operating point
    sub = np.array([0, 1, 0, 1])
    Q = tb.q[sub] + dq
    QD = np.tile(qd, (4, 1))
    P = tb.pressures[sub] + dP * np.array([1, -1, 2, 0.5])
    both = lpv_theta(tb, "linearized", sub, Q, QD, P)
    for k in range(4):
        np.testing.assert_allclose(both[k], lin(tb, sub[k], Q[k], QD[k], P[k]), rtol=1e-13,
                                   atol=1e-15)


def test_quasi_static_ramp_through_model_torques(robot, robot_tables):
    """On a slow pressure ramp there is no contact: tau^ of both models is ~0.

    The nonlinear model's tau is zero to round-off on the equilibrium path; the linearized
    one's only to second order in |P - P_j| (a sign error in b_j (P - P_j) would make it
    2 b_j (P - P_j)).
    """
    tb = robot_tables
    n = tb.n
    P = np.linspace(1.2, 3.3, 8) * PSI
    sub = np.where(P < 0.5 * (tb.pressures[0] + tb.pressures[1]), 0, 1)
    Q = np.empty((P.size, n))
    q = tb.q[0]
    for k, Pk in enumerate(P):
        q = solve_equilibrium(robot, Pk, q, tol=1e-13).q
        Q[k] = q
    Z = np.zeros_like(Q)
    tau_nl, p_nl = model_torques(robot, tb, "nonlinear", sub, Q, Z, Z, P)
    tau_lin, p_lin = model_torques(robot, tb, "linearized", sub, Q, Z, Z, P)
    first = np.abs(tb.b[sub] * (P - tb.pressures[sub])[:, None]).max(axis=1)
    assert np.abs(tau_nl).max() < 1e-10
    np.testing.assert_array_equal(p_lin, 0.0)
    err = np.abs(tau_lin - tau_nl).max(axis=1)
    off = first > 0.05 * first.max()
    assert np.all(err[off] < 0.25 * first[off])
    # acceleration enters as M_j a (linearized) and M(q) a (nonlinear): equal at q_j
    a = np.ones((1, n)) * 0.3
    for j in (0, 1):
        t_lin, _ = model_torques(robot, tb, "linearized", np.array([j]), tb.q[j][None],
                                 np.zeros((1, n)), a, tb.pressures[j:j + 1])
        t_nl, _ = model_torques(robot, tb, "nonlinear", np.array([j]), tb.q[j][None],
                                np.zeros((1, n)), a, tb.pressures[j:j + 1])
        np.testing.assert_allclose(t_lin, t_nl, rtol=1e-8, atol=1e-10)
        np.testing.assert_allclose(t_lin[0], tb.M[j] @ a[0] - tb.Theta[j], rtol=1e-12,
                                   atol=1e-15)
