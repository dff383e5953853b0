"""The Model's construction: from a config, its checks, its sizes and its read-only arrays.

A two-thread robot written here as YAML is built with ``Model.from_config`` and compared
with the arrays written out by hand (rim points, spring ends on the two discs a spring
joins, rest lengths, marker discs, the default pressure area pi r_N^2); then every
check of ``Model`` refuses what it should, and the small helpers are pinned down.
"""

import dataclasses

import numpy as np
import pytest

from softobs.config.parse import parse_robot_config
from softobs.errors import ComputationError
from softobs.model.dynamics import Model, Terms, coord_names, rim_point

ROBOT = """
robot:
  name: two-thread
  discs:
    - {radius: 0.02, mass: 0.0}
    - {radius: 0.018, mass: 0.02}
    - {radius: 0.015, mass: 0.03}
  threads:
    length: [0.06, 0.08]
  gravity: [0.0, -9.81, 0.0]
  rest: [0.0, 0.2, 0.05, 0.2, 0.0,
         0.0, 0.25, 0.05, 0.25, 0.0]
  springs:
    - {origin_deg: 60, insertion_deg: 100, stiffness: 900.0, damping: 1.5}
    - {origin_deg: 200, insertion_deg: 180, stiffness: 700.0, damping: 0.5, rest_length: 0.07}
  joint_stiffness: [1.0, 1.2, 1.4, 1.6, 1.8]
  joint_damping: 0.01
  mass_damping: 20.0
  pressure_area: null
  markers:
    - {name: a, disc: 2, rim_deg: 90}
    - {name: b, disc: 3, rim_deg: 270}
    - {name: c, disc: 3, position: [0.0, 0.015, 0.01]}
"""


@pytest.fixture(scope="module")
def small():
    return Model.from_config(parse_robot_config(ROBOT))


def test_from_config_builds_the_arrays(small):
    m = small
    assert (m.n_threads, m.n_discs, m.n, m.n_markers) == (2, 3, 10, 3)
    assert m.name == "two-thread" and m.marker_names == ("a", "b", "c")
    np.testing.assert_allclose(m.lengths, [0.06, 0.08])
    np.testing.assert_allclose(m.radius, [0.02, 0.018, 0.015])
    # springs repeat for every neighbouring pair: thread 0 then thread 1
    np.testing.assert_array_equal(m.spring_pair, [0, 0, 1, 1])
    r = m.radius
    np.testing.assert_allclose(m.spring_a, [rim_point(r[0], 60), rim_point(r[0], 200),
                                            rim_point(r[1], 60), rim_point(r[1], 200)])
    np.testing.assert_allclose(m.spring_b, [rim_point(r[1], 100), rim_point(r[1], 180),
                                            rim_point(r[2], 100), rim_point(r[2], 180)])
    np.testing.assert_allclose(m.spring_k, [900.0, 700.0, 900.0, 700.0])
    np.testing.assert_allclose(m.spring_c, [1.5, 0.5, 1.5, 0.5])
    # the rest length: given, or the length in the rest pose
    assert m.spring_rest[1] == 0.07 and m.spring_rest[3] == 0.07
    for s in (0, 2):
        xa, _ = m.points(m.rest, [m.spring_pair[s]], m.spring_a[s][None])
        xb, _ = m.points(m.rest, [m.spring_pair[s] + 1], m.spring_b[s][None])
        assert m.spring_rest[s] == pytest.approx(np.linalg.norm(xb - xa), rel=1e-12)
    np.testing.assert_array_equal(m.marker_disc, [1, 2, 2])        # 1-based in the config
    np.testing.assert_allclose(m.marker_local, [rim_point(r[1], 90), rim_point(r[2], 270),
                                                [0.0, 0.015, 0.01]], atol=1e-15)
    assert m.pressure_area == pytest.approx(np.pi * 0.015 ** 2, rel=1e-12)
    np.testing.assert_allclose(m.joint_stiffness, [1.0, 1.2, 1.4, 1.6, 1.8] * 2)
    np.testing.assert_allclose(m.joint_damping, 0.01)
    assert m.mass_damping == 20.0
    np.testing.assert_allclose(m.centroid, np.column_stack([np.zeros(3), r, np.zeros(3)]))
    given = Model.from_config(parse_robot_config(ROBOT.replace("pressure_area: null",
                                                               "pressure_area: 0.001")))
    assert given.pressure_area == 0.001


def test_coordinate_names_and_rim_points():
    assert coord_names(2) == ("alpha1", "beta1", "gamma1", "psi1", "phi1",
                              "alpha2", "beta2", "gamma2", "psi2", "phi2")
    np.testing.assert_allclose(rim_point(2.0, 90.0), [2.0, 2.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(rim_point(2.0, 180.0, 0.5), [0.0, 4.0, 0.5], atol=1e-15)
    np.testing.assert_allclose(rim_point(1.0, 30.0), [0.5, 1 - np.cos(np.pi / 6), 0.0])


def test_arrays_are_read_only_copies(small):
    lengths = np.array([0.06, 0.08])
    kw = {f.name: getattr(small, f.name) for f in dataclasses.fields(Model)}
    kw["lengths"] = lengths
    m = Model(**kw)
    lengths[0] = 1.0                                               # the caller's array
    assert m.lengths[0] == 0.06
    for name in ("lengths", "radius", "rest", "spring_a", "marker_local", "centroid"):
        arr = getattr(m, name)
        assert not arr.flags.writeable, name
        with pytest.raises(ValueError):
            arr[0] = 0.0


@pytest.mark.parametrize("field, value, match", [
    ("lengths", np.zeros(0), "at least one thread"),
    ("radius", np.ones(2), r"radius: expected shape \(3,\)"),
    ("rest", np.full(10, np.nan), "rest: must be finite"),
    ("gravity", np.array([0.0, np.inf, 0.0]), "gravity: must be finite"),
    ("marker_names", ("a", "b"), "expected 3 names"),
    ("spring_pair", np.array([0, 0, 1, 2]), r"spring_pair: thread indices must be in 0..1"),
    ("spring_pair", np.array([0, -1, 1, 1]), "spring_pair"),
    ("marker_disc", np.array([1, 3, 2]), r"marker_disc: disc indices must be in 0..2"),
    ("marker_disc", np.array([1, -1, 2]), "marker_disc"),
])
def test_model_refuses_bad_arrays(small, field, value, match):
    kw = {f.name: getattr(small, f.name) for f in dataclasses.fields(Model)}
    kw[field] = value
    with pytest.raises(ValueError, match=match):
        Model(**kw)


def test_model_accepts_the_edge_indices(small):
    kw = {f.name: getattr(small, f.name) for f in dataclasses.fields(Model)}
    kw["spring_pair"] = np.array([0, 0, 1, 1])
    kw["marker_disc"] = np.array([0, 2, 2])                        # the root and the tip
    assert Model(**kw).marker_disc.tolist() == [0, 2, 2]


def test_coordinates_of_the_wrong_shape_are_refused(small):
    with pytest.raises(ValueError, match=r"q must have shape \(10,\)"):
        small.markers(np.zeros(9))
    with pytest.raises(ValueError, match=r"qd must have shape \(10,\)"):
        small.kinetic(small.rest, np.zeros(11))
    with pytest.raises(ValueError, match="same length"):
        small.points(small.rest, [1, 2], np.zeros((3, 3)))
    x, J = small.points(small.rest, [2], np.zeros(3))               # one point, flat local
    assert x.shape == (1, 3) and J.shape == (1, 3, 10)


def test_energy_forces_and_their_signs(small, rng):
    m = small
    q = m.rest + 0.1 * rng.normal(size=m.n)
    qd = rng.normal(size=m.n)
    M = m.mass_matrix(q)
    assert m.kinetic(q, qd) == pytest.approx(0.5 * qd @ M @ qd, rel=1e-12)
    t = m.terms(q, qd)
    np.testing.assert_allclose(t.dLdq, t.dTdq - t.dVdq, rtol=0, atol=1e-15)
    np.testing.assert_allclose(m.dLdq(q, qd), t.dTdq - t.dVdq, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(m.grad_potential(q), t.dVdq, rtol=1e-12)
    np.testing.assert_allclose(m.pressure_vector(q), t.b, rtol=1e-12)
    P = 2e4
    tau = rng.normal(size=m.n) * 1e-3
    f = m.generalized_force(q, qd, P)
    np.testing.assert_allclose(f, t.dTdq - t.dVdq + P * t.b - t.D, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(m.generalized_force(q, qd, P, tau), f + tau, rtol=1e-12,
                               atol=1e-14)
    np.testing.assert_allclose(m.generalized_force(q, qd, P, terms=t), f, rtol=1e-12,
                               atol=1e-14)
    qdd = m.forward_dynamics(q, qd, P, tau)
    np.testing.assert_allclose(M @ qdd, -t.dVdq + P * t.b - t.D - t.h + tau, rtol=1e-9,
                               atol=1e-12)
    np.testing.assert_allclose(m.forward_dynamics(q, qd, P),
                               np.linalg.solve(M, -t.dVdq + P * t.b - t.D - t.h), rtol=1e-9,
                               atol=1e-12)
    np.testing.assert_allclose(m.residual(q, P), -t.dVdq + P * t.b, rtol=1e-12, atol=1e-15)
    # the batch inverse dynamics agrees with the one-state terms
    tau_b, p_b = m.inverse_dynamics(q[None], qd[None], qdd[None], np.array([P]))
    np.testing.assert_allclose(tau_b[0], tau, rtol=1e-6, atol=1e-10)
    np.testing.assert_allclose(p_b[0], M @ qd, rtol=1e-10, atol=1e-14)


def test_stiffness_is_minus_the_residual_jacobian_by_finite_differences(small, rng):
    m = small
    q = m.rest + 0.1 * rng.normal(size=m.n)
    P = 1.5e4
    h = 1e-6
    fd = np.column_stack([(m.residual(q + h * e, P) - m.residual(q - h * e, P)) / (2 * h)
                          for e in np.eye(m.n)])
    np.testing.assert_allclose(m.stiffness(q, P), -fd, rtol=1e-5, atol=1e-7)
    H, B = m.static_jacobians(q)
    np.testing.assert_allclose(m.stiffness(q, P), H - P * B, rtol=1e-12, atol=1e-14)


def test_tip_normal_and_angle(small):
    m = small
    R, _ = m.frames(m.rest)
    np.testing.assert_allclose(m.tip_normal(m.rest), R[-1][:, 2])
    expected = np.degrees(np.arccos(R[-1][2, 2]))
    assert m.tip_angle_deg(m.rest) == pytest.approx(expected, rel=1e-12)
    assert m.tip_angle_deg(np.zeros(m.n)) == pytest.approx(0.0, abs=1e-6)
    angles = []
    for b in np.linspace(0.2, 1.6, 15):                            # bent up to backwards
        q = np.zeros(m.n)
        q[1::5] = b
        q[3::5] = b
        R, _ = m.frames(q)
        angles.append(m.tip_angle_deg(q))
        assert angles[-1] == pytest.approx(np.degrees(np.arccos(R[-1][2, 2])), abs=1e-9)
    assert max(angles) > 150.0


def test_integer_coordinates_are_read_as_floats(small):
    q = np.zeros(small.n, dtype=np.int64)
    np.testing.assert_array_equal(small.markers(q), small.markers(np.zeros(small.n)))


def test_marker_stacking_and_batch(small, rng):
    m = small
    q = m.rest + 0.05 * rng.normal(size=m.n)
    y, C1 = m.marker_jacobian(q)
    assert y.shape == (9,) and C1.shape == (9, 10)
    np.testing.assert_allclose(m.markers(q), y)
    x, _ = m.points(q, m.marker_disc, m.marker_local)
    np.testing.assert_allclose(y, x.reshape(-1))
    np.testing.assert_allclose(m.markers_batch(np.stack([q, q]))[1], x)
    np.testing.assert_allclose(m.centroids(q)[0], [0.0, m.radius[0], 0.0], atol=1e-15)


def test_contact_torque_is_J_transpose_f(small, rng):
    m = small
    q = m.rest + 0.05 * rng.normal(size=m.n)
    local = rim_point(m.radius[2], 45.0)
    f = np.array([0.2, -0.4, 0.3])
    _, J = m.points(q, [2], local[None])
    np.testing.assert_allclose(m.contact_torque(q, 2, local, f), J[0].T @ f, rtol=1e-12)


def test_a_singular_mass_matrix_is_named(small):
    M = np.diag([1.0, -2.0, 3.0])
    with pytest.raises(ComputationError, match=r"smallest eigenvalue -2\)") as exc:
        small.check_mass_matrix(M, "here")
    assert str(exc.value).startswith("here: the mass matrix is not positive definite")
    small.check_mass_matrix(np.eye(3), "fine")
    # the symmetric part is what is reported
    A = np.array([[1.0, 3.0], [-1.0, -0.5]])
    with pytest.raises(ComputationError, match=r"smallest eigenvalue -1\)"):
        small.check_mass_matrix(A, "x")


def test_terms_named_tuple_dLdq():
    t = Terms(np.eye(1), np.array([2.0]), np.zeros(1), np.array([0.5]), np.zeros(1),
              np.zeros(1))
    assert t.dLdq.tolist() == [1.5]
