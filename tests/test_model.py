"""The disc-thread model against independent truth (issue 2).

Central finite differences for every derivative, hand-computed poses, the energy
balance of a simulated trajectory, and the reference robot's statics (MODEL.md 7).
The symbolic (sympy) derivation lives in test_symbolic.py.
"""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from softobs.model.dynamics import Model, rim_point
from softobs.model.statics import continuation
from softobs.units import PSI
from tests.numerics import fd, rel_err


def random_state(model, rng, spread=0.3):
    q = model.rest + spread * rng.standard_normal(model.n)
    qd = rng.standard_normal(model.n)
    return q, qd


def chain_model(n_threads=1, **kw):
    """A bare chain (no springs, markers at the disc centroids) for pose tests."""
    N = n_threads + 1
    args = dict(lengths=[0.1] * n_threads, radius=[0.02] * N, mass=[0.0] + [0.01] * n_threads,
                inertia=np.full((N, 3), 1e-6), gravity=[0, 0, 0],
                spring_pair=np.zeros(0, dtype=int), spring_a=np.zeros((0, 3)),
                spring_b=np.zeros((0, 3)), spring_k=[], spring_c=[], spring_rest=[],
                joint_stiffness=np.zeros(5 * n_threads), joint_damping=np.zeros(5 * n_threads),
                rest=np.zeros(5 * n_threads), mass_damping=0.0, pressure_area=1e-3,
                marker_disc=[N - 1], marker_local=[[0.0, 0.0, 0.0]], marker_names=["tip"])
    args.update(kw)
    return Model(**args)


# ----------------------------------------------------------------- forward kinematics
def test_straight_chain_stacks_thread_lengths():
    m = chain_model(3, lengths=[0.07, 0.09, 0.07])
    R, o = m.frames(np.zeros(15))
    np.testing.assert_allclose(o[:, 2], [0, 0.07, 0.16, 0.23], atol=1e-15)
    np.testing.assert_allclose(o[:, :2], 0, atol=1e-15)
    for Ri in R:
        np.testing.assert_allclose(Ri, np.eye(3), atol=1e-15)


def test_beta_tilts_the_thread_about_x():
    m = chain_model(1)
    q = np.zeros(5)
    q[1] = 0.3                     # Rx(beta): z -> (0, -sin b, cos b)
    _, o = m.frames(q)
    np.testing.assert_allclose(o[1], [0, -0.1 * np.sin(0.3), 0.1 * np.cos(0.3)], atol=1e-15)


def test_alpha_turns_the_tilt_axis():
    m = chain_model(1)
    q = np.zeros(5)
    q[0], q[1] = np.pi / 2, 0.3    # axis n = y: the tilt now goes towards +x
    _, o = m.frames(q)
    np.testing.assert_allclose(o[1], [0.1 * np.sin(0.3), 0, 0.1 * np.cos(0.3)], atol=1e-15)


def test_end_rotations_do_not_move_the_next_origin():
    m = chain_model(1)
    q = np.array([0.2, 0.3, 0.7, -0.4, 0.5])
    _, o1 = m.frames(q)
    q2 = q.copy()
    q2[2:] = 0
    _, o2 = m.frames(q2)
    np.testing.assert_allclose(o1[1], o2[1], atol=1e-15)


def test_end_rotation_order_gamma_psi_phi():
    m = chain_model(1)
    g, s, f = 0.7, -0.4, 0.5
    R, _ = m.frames(np.array([0.0, 0.0, g, s, f]))

    def rz(a):
        return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])

    def rx(a):
        return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])

    def ry(a):
        return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])

    np.testing.assert_allclose(R[1], rz(g) @ rx(s) @ ry(f), atol=1e-15)


def test_rim_point_convention():
    np.testing.assert_allclose(rim_point(0.016, 0), [0, 0, 0], atol=1e-18)
    np.testing.assert_allclose(rim_point(0.016, 180), [0, 0.032, 0], atol=1e-17)
    np.testing.assert_allclose(rim_point(0.016, 90), [0.016, 0.016, 0], atol=1e-17)


# ----------------------------------------------------------------- derivatives
def test_marker_jacobian_matches_finite_differences(model, rng):
    for _ in range(3):
        q, _ = random_state(model, rng)
        _, C1 = model.marker_jacobian(q)
        assert rel_err(C1, fd(model.markers, q)) < 1e-6


def test_point_jacobian_for_every_disc(model, rng):
    q, _ = random_state(model, rng)
    discs = np.arange(model.n_discs)
    local = rng.standard_normal((model.n_discs, 3)) * 0.02
    _, J = model.points(q, discs, local)
    Jfd = fd(lambda x: model.points(x, discs, local)[0], q)
    assert rel_err(J, Jfd) < 1e-6
    # a point on disc k does not depend on the coordinates distal to it
    for k in discs:
        assert np.all(J[k][:, 5 * k:] == 0)


def test_angular_velocity_jacobian_is_joint_axes(model, rng):
    q, qd = random_state(model, rng)
    axes, _ = model.joint_axes(q)
    h = 1e-7
    R0, _ = model.frames(q - h * qd)
    R1, _ = model.frames(q + h * qd)
    for k in range(1, model.n_discs):
        Rdot = (R1[k] - R0[k]) / (2 * h)
        W = Rdot @ model.frames(q)[0][k].T        # skew(omega)
        omega = np.array([W[2, 1], W[0, 2], W[1, 0]])
        np.testing.assert_allclose(omega, axes[:5 * k].T @ qd[:5 * k], rtol=1e-6, atol=1e-9)


def test_mass_matrix_symmetric_positive_definite(model, rng):
    for _ in range(5):
        q, _ = random_state(model, rng)
        M = model.mass_matrix(q)
        np.testing.assert_array_equal(M, M.T)
        assert np.linalg.eigvalsh(M)[0] > 0


def test_mass_matrix_reproduces_kinetic_energy(model, rng):
    """1/2 qd^T M qd = sum 1/2 m |v_c|^2 + 1/2 w^T I w with v from finite differences."""
    q, qd = random_state(model, rng)
    h = 1e-7
    c0, c1 = model.centroids(q - h * qd), model.centroids(q + h * qd)
    R0, R1 = model.frames(q - h * qd)[0], model.frames(q + h * qd)[0]
    R = model.frames(q)[0]
    T = 0.0
    for k in range(1, model.n_discs):
        v = (c1[k] - c0[k]) / (2 * h)
        W = (R1[k] - R0[k]) / (2 * h) @ R[k].T
        w_body = R[k].T @ np.array([W[2, 1], W[0, 2], W[1, 0]])
        T += 0.5 * model.mass[k] * v @ v + 0.5 * w_body @ (model.inertia[k] * w_body)
    assert model.kinetic(q, qd) == pytest.approx(T, rel=1e-7)


def test_dTdq_matches_finite_differences_of_kinetic_energy(model, rng):
    q, qd = random_state(model, rng)
    t = model.terms(q, qd)
    assert rel_err(t.dTdq, fd(lambda x: model.kinetic(x, qd), q)) < 1e-6


def test_bias_equals_Mdot_qd_minus_dTdq(model, rng):
    q, qd = random_state(model, rng)
    t = model.terms(q, qd)
    Mdot = fd(model.mass_matrix, q) @ qd            # (n, n): sum_i dM/dq_i qd_i
    assert rel_err(t.h, Mdot @ qd - t.dTdq) < 1e-6


def test_potential_gradient_matches_finite_differences(model, rng):
    for _ in range(3):
        q, _ = random_state(model, rng)
        assert rel_err(model.grad_potential(q), fd(model.potential, q)) < 1e-6


def test_rest_pose_is_free_of_spring_stress(model):
    kw = {f: getattr(model, f) for f in model.__dataclass_fields__}
    kw["gravity"] = np.zeros(3)
    m0 = Model(**kw)
    np.testing.assert_allclose(m0.grad_potential(m0.rest), 0, atol=1e-13)


def test_pressure_vector_is_virtual_work_of_tip_force(model, rng):
    """b_j = A z_N . dc_N/dq_j: the tip force's virtual work per unit pressure."""
    q, _ = random_state(model, rng)
    N = model.n_discs
    cN = fd(lambda x: model.centroids(x)[N - 1], q)  # (3, n)
    expected = model.pressure_area * model.tip_normal(q) @ cN
    assert rel_err(model.pressure_vector(q), expected) < 1e-6


def test_static_jacobians_match_finite_differences(model, rng):
    q, _ = random_state(model, rng)
    Hc, Bc = model.static_jacobians(q)
    assert rel_err(Hc, fd(model.grad_potential, q)) < 1e-6
    assert rel_err(Bc, fd(model.pressure_vector, q)) < 1e-6
    P = 2.0 * PSI
    assert rel_err(model.stiffness(q, P), -fd(lambda x: model.residual(x, P), q)) < 1e-6


def test_static_batch_is_the_per_sample_statics_bit_for_bit(model, rng):
    """static_batch = dV/dq - P b of static(), and the inverse dynamics at rest."""
    Q = model.rest + 0.3 * rng.standard_normal((7, model.n))
    P = rng.uniform(0.0, 3.0 * PSI, 7)
    S = model.static_batch(Q, P)
    expected = np.array([model.static(q)[0] - p * model.static(q)[1]
                         for q, p in zip(Q, P, strict=True)])
    assert S.shape == (7, model.n)
    np.testing.assert_array_equal(S, expected)
    zero = np.zeros_like(Q)
    np.testing.assert_array_equal(S, model.inverse_dynamics(Q, zero, zero, P)[0])


def test_damping_is_dissipative_and_linear_in_qd(model, rng):
    q, qd = random_state(model, rng)
    D1 = model.terms(q, qd).D
    D2 = model.terms(q, 2 * qd).D
    np.testing.assert_allclose(D2, 2 * D1, rtol=1e-12, atol=1e-15)
    assert qd @ D1 > 0


def test_contact_torque_is_zero_distal_to_the_disc(model, rng):
    q, _ = random_state(model, rng)
    tau = model.contact_torque(q, 2, rim_point(0.016, 180), [0.0, 1.0, 0.0])
    assert np.all(tau[10:] == 0) and np.abs(tau[:10]).max() > 1e-4
    # virtual work: tau . dq = f . dx for a small displacement
    dq = 1e-7 * rng.standard_normal(model.n)
    x0, _ = model.points(q, [2], rim_point(0.016, 180)[None])
    x1, _ = model.points(q + dq, [2], rim_point(0.016, 180)[None])
    assert tau @ dq == pytest.approx(np.array([0, 1.0, 0]) @ (x1 - x0)[0], rel=1e-5)


def test_forward_dynamics_agrees_with_momentum_form(model, rng):
    """M qdd + h = f  <=>  d/dt (M qd) = dL/dq + P b + tau - D."""
    q, qd = random_state(model, rng)
    P = 1.0 * PSI
    tau = 0.01 * rng.standard_normal(model.n)
    qdd = model.forward_dynamics(q, qd, P, tau)
    h = 1e-7
    p1 = model.mass_matrix(q + h * qd) @ (qd + h * qdd)
    p0 = model.mass_matrix(q - h * qd) @ (qd - h * qdd)
    pdot = (p1 - p0) / (2 * h)
    expected = model.generalized_force(q, qd, P, tau)
    assert rel_err(pdot, expected) < 1e-5


# ----------------------------------------------------------------- energy balance
def _simulate(model, x0, t_end, P=0.0):
    n = model.n

    def rhs(_, x):
        q, p = x[:n], x[n:]
        M = model.mass_matrix(q)
        qd = np.linalg.solve(M, p)               # eq. (3): qdot = M^-1 p
        return np.concatenate([qd, model.generalized_force(q, qd, P)])

    ts = np.linspace(0, t_end, 41)
    sol = solve_ivp(rhs, (0, t_end), x0, method="DOP853", rtol=1e-11, atol=1e-13, t_eval=ts)
    assert sol.success
    return sol


def _energy(model, x):
    n = model.n
    q, p = x[:n], x[n:]
    qd = np.linalg.solve(model.mass_matrix(q), p)
    return model.kinetic(q, qd) + model.potential(q)


def _without_damping(model):
    kw = {f: getattr(model, f) for f in model.__dataclass_fields__}
    kw.update(spring_c=np.zeros_like(model.spring_c), mass_damping=0.0,
              joint_damping=np.zeros(model.n))
    return Model(**kw)


def test_energy_is_conserved_without_damping(model, rng):
    m = _without_damping(model)
    q0 = m.rest + 0.05 * rng.standard_normal(m.n)
    qd0 = 0.5 * rng.standard_normal(m.n)
    x0 = np.concatenate([q0, m.mass_matrix(q0) @ qd0])
    sol = _simulate(m, x0, 0.03)
    E = np.array([_energy(m, x) for x in sol.y.T])
    swing = np.ptp([m.potential(x[:m.n]) for x in sol.y.T])
    assert swing > 1e-4                      # the motion is not trivial
    assert np.ptp(E) < 1e-7 * swing


def test_energy_never_rises_with_damping(model, rng):
    q0 = model.rest + 0.05 * rng.standard_normal(model.n)
    qd0 = 0.5 * rng.standard_normal(model.n)
    x0 = np.concatenate([q0, model.mass_matrix(q0) @ qd0])
    sol = _simulate(model, x0, 0.03)
    E = np.array([_energy(model, x) for x in sol.y.T])
    assert E[-1] < E[0]
    assert np.all(np.diff(E) < 1e-9 * abs(E[0]))


# ----------------------------------------------------------------- reference statics
def test_reference_robot_statics(model):
    """MODEL.md 7: tip-normal angles 58, 80, 96, 106, 118 deg at 0 ... 3.5 psi."""
    psi = np.array([0.0, 1.5, 2.5, 3.0, 3.5])
    eqs = continuation(model, psi * PSI)
    angles = [model.tip_angle_deg(e.q) for e in eqs]
    np.testing.assert_allclose(angles, [58, 80, 96, 106, 118], atol=2.0)
    for e in eqs:
        assert e.residual < 1e-9
        _, C1 = model.marker_jacobian(e.q)
        assert np.linalg.matrix_rank(C1) == 15
        assert 10 < np.linalg.cond(C1) < 1e4
        tip = model.frames(e.q)[1][-1]
        assert np.all(np.diff([model.tip_angle_deg(x.q) for x in eqs]) > 0)
    # the twist makes the path 3-D: the tip leaves the y-z plane by centimetres
    assert 0.01 < abs(tip[0]) < 0.1
    # M positive definite, eigenvalues 'from about 1e-8 to 5e-3 kg m^2' at every point
    for e in eqs:
        w = np.linalg.eigvalsh(model.mass_matrix(e.q))
        assert 1e-9 < w[0] < 1e-6 and 1e-3 < w[-1] < 1e-2
