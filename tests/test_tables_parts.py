"""Pieces of the operating-point tables against independent computations (issue 19).

The determinability threshold of the marker Jacobian (condition number 1e6, at and
around it), the zip metadata that makes the file byte-reproducible, the natural
frequencies, the summary rows and the frozen Theta.
"""

import io
import zipfile

import numpy as np
import pytest

from softobs.errors import ComputationError
from softobs.model.tables import check_point, compute_tables, natural_frequencies
from softobs.units import PSI


def jacobian_with_cond(rng, rows, n, cond):
    """A (rows, n) matrix with singular values from 1 down to 1 / cond."""
    U, _ = np.linalg.qr(rng.normal(size=(rows, n)))
    V, _ = np.linalg.qr(rng.normal(size=(n, n)))
    s = np.geomspace(1.0, 1.0 / cond, n)
    return (U * s) @ V.T


@pytest.mark.parametrize("cond, accepted", [(9e5, True), (9.9e5, True), (1.02e6, False),
                                            (1.5e6, False), (4e5, True)])
def test_check_point_condition_threshold_is_1e6(model, tables, rng, cond, accepted):
    q, M = tables.q[1], tables.M[1]
    C1 = jacobian_with_cond(rng, 21, 15, cond)
    assert np.linalg.cond(C1) == pytest.approx(cond, rel=1e-6)
    if accepted:
        cM, cC, smin = check_point(model, q, M, C1, "here")
        assert cC == pytest.approx(cond, rel=1e-6) and smin == pytest.approx(1 / cond, rel=1e-6)
        assert cM == pytest.approx(np.linalg.cond(M), rel=1e-9)
    else:
        with pytest.raises(ComputationError, match="nearly singular") as exc:
            check_point(model, q, M, C1, "here")
        msg = str(exc.value)
        assert msg.startswith("here: the marker Jacobian C1 is nearly singular")
        assert f"condition number {cond:.3g}" in msg
        assert "at least 5 markers are needed" in msg


def test_check_point_rank_deficient_and_wide(model, tables, rng):
    q, M = tables.q[1], tables.M[1]
    C1 = jacobian_with_cond(rng, 21, 15, 10.0)
    C1[:, 3] = C1[:, 4]                                            # exactly rank 14
    with pytest.raises(ComputationError, match="is rank-deficient"):
        check_point(model, q, M, C1, "here")
    with pytest.raises(ComputationError, match=r"is rank-deficient .*\(at least 5 markers"):
        check_point(model, q, M, rng.normal(size=(12, 15)), "here")   # 12 rows < 15


def test_natural_frequencies_against_the_generalized_eigenproblem(tables):
    from scipy.linalg import eigvals

    for j in range(tables.n_points):
        lam = eigvals(tables.K[j], tables.M[j])                    # K v = lam M v
        expected = np.sort(np.sqrt(np.abs(lam)) / (2 * np.pi))
        got = natural_frequencies(tables.M[j], tables.K[j])
        np.testing.assert_allclose(got, expected, rtol=1e-7)
        assert tables.f_min[j] == pytest.approx(expected[0], rel=1e-7)
        assert tables.f_max[j] == pytest.approx(expected[-1], rel=1e-7)
    # a 1-dof oscillator: sqrt(k / m) / (2 pi)
    np.testing.assert_allclose(natural_frequencies(np.array([[2.0]]), np.array([[8.0]])),
                               [1.0 / np.pi])


def test_theta_is_the_frozen_model(tables):
    np.testing.assert_array_equal(tables.Theta, tables.dLdq + tables.Q)
    np.testing.assert_allclose(tables.Q, tables.pressures[:, None] * tables.b, rtol=1e-15)
    assert tables.n_points == 4 and tables.n == 15


def test_zip_entries_have_fixed_time_stamps_and_modes(tables):
    with zipfile.ZipFile(io.BytesIO(tables.to_bytes())) as zf:
        infos = zf.infolist()
        names = [i.filename for i in infos]
        assert names == sorted(names) and "q.npy" in names and "robot_yaml.npy" in names
        for info in infos:
            assert info.date_time == (1980, 1, 1, 0, 0, 0)
            assert info.external_attr == 0o644 << 16
            assert info.compress_type == zipfile.ZIP_DEFLATED


def test_summary_rows(tables):
    rows = tables.summary_rows()
    assert [r["point"] for r in rows] == [1, 2, 3, 4]
    for j, r in enumerate(rows):
        assert r["psi"] == pytest.approx(tables.pressures[j] / PSI, rel=1e-12)
        assert (r["tip_x"], r["tip_y"], r["tip_z"]) == tuple(tables.tip[j])
        assert r["residual"] == tables.residual[j] and r["tip_angle"] == tables.tip_angle[j]
        assert r["cond_M"] == tables.cond_M[j] and r["cond_C1"] == tables.cond_C1[j]
        assert r["smin_C1"] == tables.smin_C1[j]
        assert (r["f_min"], r["f_max"]) == (tables.f_min[j], tables.f_max[j])
    np.testing.assert_allclose([r["psi"] for r in rows], [1.5, 2.5, 3.0, 3.5], rtol=1e-12)


def test_tip_and_conditioning_columns(model, tables):
    for j in range(tables.n_points):
        q = tables.q[j]
        np.testing.assert_allclose(tables.tip[j], model.frames(q)[1][-1], rtol=1e-12)
        assert tables.tip_angle[j] == pytest.approx(model.tip_angle_deg(q), rel=1e-12)
        _, C1 = model.marker_jacobian(q)
        s = np.linalg.svd(C1, compute_uv=False)
        assert tables.cond_C1[j] == pytest.approx(s[0] / s[-1], rel=1e-9)
        assert tables.smin_C1[j] == pytest.approx(s[-1], rel=1e-9)
        assert tables.cond_M[j] == pytest.approx(np.linalg.cond(tables.M[j]), rel=1e-9)


def test_compute_tables_defaults_are_the_documented_ones(model, observer_cfg, tables):
    """A 0.05-psi continuation step, a 1e-10 N m tolerance and 50 Newton iterations."""
    explicit = compute_tables(model, observer_cfg.operating_points_pa, step=0.05 * PSI,
                              tol=1e-10, max_iter=50)
    assert explicit.to_bytes() == tables.to_bytes()


def test_the_marker_hint_names_the_rim_point_that_sees_the_lost_direction(model, tables):
    """Every 45 degrees on every movable disc, the point whose motion along the unobserved
    direction of C1 is largest."""
    from softobs.model.dynamics import rim_point

    q, M = tables.q[1], tables.M[1]
    for drop in (0, 2):                                            # marker 1 or marker 3
        rows = np.ones(tables.C1.shape[1], dtype=bool)
        rows[3 * drop:3 * drop + 3] = False
        C1 = tables.C1[1][rows]
        v = np.linalg.svd(C1)[2][-1]
        best = (0.0, 0, 0)
        for k in range(1, model.n_discs):
            for th in range(0, 360, 45):
                _, J = model.points(q, [k], rim_point(model.radius[k], th)[None])
                g = np.linalg.norm(J[0] @ v)
                if g > best[0]:
                    best = (g, k + 1, th)
        with pytest.raises(ComputationError) as exc:
            check_point(model, q, M, C1, "here")
        assert str(exc.value).endswith(f"a marker on disc {best[1]} at rim {best[2]} deg "
                                       f"would help")
