"""M, dL/dq and b against a symbolic Lagrangian of a 2-disc robot (sympy).

The symbolic side shares nothing with softobs but MODEL.md: the transform of eq. (1)
as a product of 4x4 matrices, the kinetic energy from the centroid velocity and the
body angular velocity vee(R^T Rdot), springs as 1/2 k (d - d0)^2, and the pressure
force's virtual work.
"""

import numpy as np
import pytest

sp = pytest.importorskip("sympy")

from softobs.model.dynamics import Model, rim_point  # noqa: E402

R_DISC, L_THREAD, MASS = 0.016, 0.07, 0.022
INERTIA = (MASS * R_DISC**2 / 2, MASS * R_DISC**2 / 2, MASS * R_DISC**2)
GRAV = (0.0, -9.81, 0.0)
SPRING_DEG = (90.0, 200.0, 315.0)
K_SPRING, D0, KQ, AREA = 1000.0, 0.0702, 1.5, np.pi * R_DISC**2
QREST = (0.0, 0.15, 0.04, 0.15, 0.0)


def numeric_model():
    a = np.array([rim_point(R_DISC, th) for th in SPRING_DEG])
    return Model(lengths=[L_THREAD], radius=[R_DISC, R_DISC], mass=[0.0, MASS],
                 inertia=[[1, 1, 1], INERTIA], gravity=GRAV,
                 spring_pair=np.zeros(3, dtype=int), spring_a=a, spring_b=a,
                 spring_k=[K_SPRING] * 3, spring_c=[0.0] * 3, spring_rest=[D0] * 3,
                 joint_stiffness=[KQ] * 5, joint_damping=[0.0] * 5, rest=QREST,
                 mass_damping=0.0, pressure_area=AREA, marker_disc=[1],
                 marker_local=[[0, 0, 0]], marker_names=["m"])


@pytest.fixture(scope="module")
def symbolic():
    q = sp.symbols("q0:5")
    qd = sp.symbols("qd0:5")

    def hom(R=None, p=(0, 0, 0)):
        T = sp.eye(4)
        if R is not None:
            T[:3, :3] = R
        T[:3, 3] = sp.Matrix(p)
        return T

    def rz(a):
        return hom(sp.Matrix([[sp.cos(a), -sp.sin(a), 0], [sp.sin(a), sp.cos(a), 0], [0, 0, 1]]))

    def rx(a):
        return hom(sp.Matrix([[1, 0, 0], [0, sp.cos(a), -sp.sin(a)], [0, sp.sin(a), sp.cos(a)]]))

    def ry(a):
        return hom(sp.Matrix([[sp.cos(a), 0, sp.sin(a)], [0, 1, 0], [-sp.sin(a), 0, sp.cos(a)]]))

    T = rz(q[0]) * rx(q[1]) * hom(p=(0, 0, L_THREAD)) * rz(q[2]) * rx(q[3]) * ry(q[4])
    R = T[:3, :3]

    def world(p):
        return (T * sp.Matrix([p[0], p[1], p[2], 1]))[:3, 0]

    c = world((0, R_DISC, 0))
    Jv = c.jacobian(q)
    # body angular velocity: R^T dR/dq_i = skew(column i of J_w,body)
    cols = []
    for qi in q:
        W = R.T * R.diff(qi)
        cols.append(sp.Matrix([W[2, 1], W[0, 2], W[1, 0]]))
    Jw = sp.Matrix.hstack(*cols)
    Ib = sp.diag(*INERTIA)
    M = MASS * Jv.T * Jv + Jw.T * Ib * Jw
    qdv = sp.Matrix(qd)
    Tkin = (qdv.T * M * qdv)[0, 0] / 2
    V = -MASS * (sp.Matrix(GRAV).T * c)[0, 0]
    for th in SPRING_DEG:
        pa = sp.Matrix(rim_point(R_DISC, th))
        d = world(rim_point(R_DISC, th)) - pa
        V += K_SPRING / 2 * (sp.sqrt((d.T * d)[0, 0]) - D0) ** 2
    V += sum(KQ / 2 * (q[i] - QREST[i]) ** 2 for i in range(5))
    dLdq = sp.Matrix([Tkin.diff(qi) - V.diff(qi) for qi in q])
    b = AREA * (Jv.T * R[:, 2])
    return dict(M=sp.lambdify([q], M, "numpy"), dLdq=sp.lambdify([q, qd], dLdq, "numpy"),
                b=sp.lambdify([q], b, "numpy"), V=sp.lambdify([q], V, "numpy"))


def test_mass_matrix_and_lagrangian_gradient_match_sympy(symbolic, rng):
    m = numeric_model()
    for _ in range(5):
        q = np.array(QREST) + 0.4 * rng.standard_normal(5)
        qd = rng.standard_normal(5)
        t = m.terms(q, qd)
        np.testing.assert_allclose(t.M, np.array(symbolic["M"](q), dtype=float),
                                   rtol=1e-10, atol=1e-16)
        np.testing.assert_allclose(t.dLdq, np.array(symbolic["dLdq"](q, qd), float).ravel(),
                                   rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(t.b, np.array(symbolic["b"](q), float).ravel(),
                                   rtol=1e-10, atol=1e-16)
        assert m.potential(q) == pytest.approx(float(symbolic["V"](q)), rel=1e-11)
