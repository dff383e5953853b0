"""Operating-point tables against independent checks (issue 3, MODEL.md 5, FORMATS.md).

Every matrix of the tables is compared with central finite differences of the model
function it linearizes; the file format with what FORMATS.md promises; the error cases
with the message a user sees.
"""

import dataclasses
import re
import zipfile

import numpy as np
import pytest

from softobs.errors import ComputationError, DataError
from softobs.model.dynamics import Model
from softobs.model.tables import OperatingTables, check_point, compute_tables
from softobs.units import PSI
from tests.numerics import fd, rel_err

PAPER_PSI = (1.5, 2.5, 3.0, 3.5)




def model_kwargs(model):
    return {f.name: getattr(model, f.name) for f in dataclasses.fields(model)}


def with_markers(model, idx):
    """A copy of the model that keeps only the markers ``idx`` (0-based)."""
    kw = model_kwargs(model)
    kw.update(marker_disc=model.marker_disc[idx], marker_local=model.marker_local[idx],
              marker_names=tuple(model.marker_names[i] for i in idx))
    return Model(**kw)


# ----------------------------------------------------------------- the numbers
def test_pressures_are_the_paper_points_in_pa(tables):
    np.testing.assert_allclose(tables.pressures, np.array(PAPER_PSI) * PSI, rtol=1e-15)


def test_every_point_is_an_equilibrium(model, tables):
    for j in range(tables.n_points):
        r = model.residual(tables.q[j], tables.pressures[j])
        assert np.abs(r).max() < 1e-9, f"point {j + 1}: |r| = {np.abs(r).max():.3g}"
        assert tables.residual[j] < 1e-9
        # the frozen model terms of eq. (5) vanish at an equilibrium
        assert np.abs(tables.dLdq[j] + tables.Q[j]).max() < 1e-9


def test_stiffness_is_minus_the_residual_jacobian(model, tables):
    for j in range(tables.n_points):
        P = tables.pressures[j]
        K_fd = -fd(lambda q, P=P: model.residual(q, P), tables.q[j], 1e-6)
        assert rel_err(tables.K[j], K_fd) < 1e-6, f"point {j + 1}"


def test_stiffness_is_not_symmetric_under_the_follower_force(tables):
    # MODEL.md 5: K_j = d2V/dq2 - P db/dq is not symmetric; d2V/dq2 alone would be
    K = tables.K[-1]
    assert np.abs(K - K.T).max() > 1e-6 * np.abs(K).max()


def test_pressure_vector_is_dQ_dP(model, tables):
    for j in range(tables.n_points):
        q, P = tables.q[j], tables.pressures[j]
        h = 1.0  # Pa; Q is linear in P, so only round-off remains
        b_fd = (model.residual(q, P + h) - model.residual(q, P - h)) / (2 * h)
        assert rel_err(tables.b[j], b_fd) < 1e-6, f"point {j + 1}"
        np.testing.assert_allclose(tables.Q[j], P * tables.b[j], rtol=1e-14, atol=0)
        np.testing.assert_allclose(tables.b[j], model.pressure_vector(q), rtol=1e-14, atol=0)


def test_dLdq_is_minus_the_potential_gradient(model, tables):
    for j in range(tables.n_points):
        g = fd(model.potential, tables.q[j], 1e-6)
        assert rel_err(tables.dLdq[j], -g) < 1e-6, f"point {j + 1}"


def test_marker_jacobian_matches_finite_differences(model, tables):
    for j in range(tables.n_points):
        C1_fd = fd(model.markers, tables.q[j], 1e-6)
        assert tables.C1[j].shape == (3 * model.n_markers, model.n)
        assert rel_err(tables.C1[j], C1_fd) < 1e-7, f"point {j + 1}"
        np.testing.assert_allclose(tables.y[j], model.markers(tables.q[j]), rtol=0, atol=1e-15)
        assert np.linalg.matrix_rank(tables.C1[j]) == model.n


def test_marker_rows_are_ordered_m1_x_m1_y_m1_z(model, tables):
    q = tables.q[0]
    x, _ = model.points(q, model.marker_disc, model.marker_local)
    np.testing.assert_allclose(tables.y[0][0:3], x[0], atol=1e-15)   # m1
    np.testing.assert_allclose(tables.y[0][3:6], x[1], atol=1e-15)   # m2
    np.testing.assert_allclose(tables.y[0][-3:], x[-1], atol=1e-15)  # m7


def test_mass_matrices_are_symmetric_positive_definite(model, tables):
    for j in range(tables.n_points):
        M = tables.M[j]
        np.testing.assert_allclose(M, M.T, rtol=0, atol=1e-14 * np.abs(M).max())
        w = np.linalg.eigvalsh(M)
        assert w[0] > 0, f"point {j + 1}: smallest eigenvalue {w[0]:.3g}"
        np.linalg.cholesky(M)
        np.testing.assert_allclose(M, model.mass_matrix(tables.q[j]), rtol=1e-14, atol=0)
        assert tables.cond_M[j] == pytest.approx(w[-1] / w[0], rel=1e-6)


def test_damping_matrix_is_the_exact_jacobian_of_the_damping_force(model, tables, rng):
    for j in range(tables.n_points):
        q, D = tables.q[j], tables.D[j]
        for _ in range(3):
            qd = rng.standard_normal(model.n)
            Dq = model.terms(q, qd).D
            np.testing.assert_allclose(D @ qd, Dq, rtol=1e-12, atol=1e-12 * np.abs(Dq).max())
        # linear in qdot: the central difference quotient is exact at any step size
        qd = rng.standard_normal(model.n)
        for h in (1e-3, 1.0):
            D_fd = fd(lambda v, q=q: model.terms(q, v).D, qd, h)
            assert rel_err(D, D_fd) < 1e-9, f"point {j + 1}, h = {h}"


def test_damping_matrix_is_symmetric_positive_definite(model, tables):
    # Rayleigh damping of the springs (J^T c J) plus mass-proportional c_M M
    for j in range(tables.n_points):
        D = tables.D[j]
        np.testing.assert_allclose(D, D.T, rtol=0, atol=1e-13 * np.abs(D).max())
        w = np.linalg.eigvalsh(D - model.mass_damping * tables.M[j])
        assert w[0] > -1e-12 * np.abs(D).max()          # springs alone: PSD
        assert np.linalg.eigvalsh(D)[0] > 0


def test_tip_angles_of_the_reference_robot(tables):
    # MODEL.md 7: about 80, 96, 106 and 118 degrees
    np.testing.assert_allclose(tables.tip_angle, [80, 96, 106, 118], atol=2.0)


# ----------------------------------------------------------------- the file
FORMAT_KEYS = {  # FORMATS.md: key -> (shape in K, n, m = 3 n_markers, dtype kind)
    "pressures": (("K",), "f"), "coords": (("n",), "U"), "marker_names": (("nm",), "U"),
    "q": (("K", "n"), "f"), "M": (("K", "n", "n"), "f"), "dLdq": (("K", "n"), "f"),
    "Q": (("K", "n"), "f"), "b": (("K", "n"), "f"), "K": (("K", "n", "n"), "f"),
    "C1": (("K", "m", "n"), "f"), "y": (("K", "m"), "f"),
    "robot_yaml": ((), "U"), "observer_yaml": ((), "U"), "softobs_version": ((), "U"),
}


def test_npz_has_the_keys_shapes_and_dtypes_of_formats(model, tables, tmp_path):
    path = tmp_path / "tables.npz"
    tables.save(path)
    sizes = {"K": 4, "n": 15, "nm": 7, "m": 21}
    with np.load(path, allow_pickle=False) as z:
        for key, (shape, kind) in FORMAT_KEYS.items():
            assert key in z.files, key
            arr = z[key]
            assert arr.shape == tuple(sizes[s] for s in shape), key
            assert arr.dtype.kind == kind, (key, arr.dtype)
            if kind == "f":
                assert arr.dtype == np.float64, key
                assert np.all(np.isfinite(arr)), key
        assert z["coords"].tolist() == list(model.coord_names)
        assert z["coords"].tolist()[:6] == ["alpha1", "beta1", "gamma1", "psi1", "phi1",
                                           "alpha2"]
        assert z["marker_names"].tolist() == [f"m{i}" for i in range(1, 8)]
        assert str(z["softobs_version"]) == tables.softobs_version
        # D (the damping Jacobian) is stored too
        assert z["D"].shape == (4, 15, 15)


def test_npz_stores_the_config_texts(model, observer_cfg, robot_cfg, tmp_path):
    t = compute_tables(model, observer_cfg.operating_points_pa, robot_yaml=robot_cfg.text,
                       observer_yaml=observer_cfg.text)
    path = tmp_path / "t.npz"
    t.save(path)
    with np.load(path, allow_pickle=False) as z:
        assert str(z["robot_yaml"]) == robot_cfg.text
        assert str(z["observer_yaml"]) == observer_cfg.text


def test_save_load_round_trip(tables, tmp_path):
    t = dataclasses.replace(tables, robot_yaml="robot:\n  name: x # \u00e9\n",
                            observer_yaml="observer: {}\n")
    path = tmp_path / "rt.npz"
    t.save(path)
    u = OperatingTables.load(path)
    for f in dataclasses.fields(OperatingTables):
        a, b = getattr(t, f.name), getattr(u, f.name)
        if isinstance(a, str):
            assert isinstance(b, str) and a == b, f.name
        else:
            assert np.asarray(a).dtype.kind == np.asarray(b).dtype.kind, f.name
            assert np.array_equal(a, b), f.name
    assert u.to_bytes() == t.to_bytes()


def test_two_saves_are_byte_identical(tables, tmp_path):
    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    tables.save(a)
    tables.save(b)
    assert a.read_bytes() == b.read_bytes()
    assert a.read_bytes() == tables.to_bytes()
    # fixed zip time stamps, no pickles
    with zipfile.ZipFile(a) as zf:
        assert all(i.date_time == (1980, 1, 1, 0, 0, 0) for i in zf.infolist())


def test_independent_runs_are_byte_identical(model, observer_cfg, robot_cfg):
    kw = dict(robot_yaml=robot_cfg.text, observer_yaml=observer_cfg.text)
    a = compute_tables(model, observer_cfg.operating_points_pa, **kw).to_bytes()
    b = compute_tables(model, observer_cfg.operating_points_pa, **kw).to_bytes()
    assert a == b


# ----------------------------------------------------------------- errors
def test_non_convergence_is_a_computation_error(model):
    with pytest.raises(ComputationError, match="did not converge") as exc:
        compute_tables(model, [3.5 * PSI], step=3.5 * PSI, max_iter=1)
    msg = str(exc.value)
    assert "psi" in msg and "1 iterations" in msg
    assert "pressure_step" in msg or "max_iterations" in msg


@pytest.mark.parametrize("psi", [(2.5, 1.5), (1.5, 1.5, 3.0), (-0.5, 1.5)])
def test_operating_points_must_increase_strictly(model, psi):
    with pytest.raises(ComputationError, match="strictly increasing") as exc:
        compute_tables(model, np.array(psi) * PSI)
    assert "psi" in str(exc.value)


@pytest.mark.parametrize("keep", [
    [4, 5],   # two markers on disc 4: rank 5 of 6 rows
    [0, 6],   # m1 on disc 2 and m7 on disc 4: 6 independent rows, but n = 15
], ids=["same-disc", "two-discs"])
def test_too_few_markers_is_a_rank_deficient_C1(model, keep):
    few = with_markers(model, keep)
    with pytest.raises(ComputationError, match="marker Jacobian C1 is rank-deficient") as exc:
        compute_tables(few, [1.5 * PSI])
    msg = str(exc.value)
    assert "operating point 1.5 psi" in msg
    assert re.search(r"a marker on disc [2-4] at rim \d+ deg would help", msg), msg


def test_check_point_refuses_a_wide_C1(model, tables):
    # the rows of m1 (disc 2) and m7 (disc 4): 6 x 15 of full row rank 6, so its six
    # singular values are all well away from 0, yet it cannot determine 15 coordinates
    C1 = tables.C1[0][[0, 1, 2, 18, 19, 20]]
    assert np.linalg.matrix_rank(C1) == 6
    with pytest.raises(ComputationError, match="rank-deficient"):
        check_point(model, tables.q[0], tables.M[0], C1, "point 1")


def test_check_point_accepts_the_reference_points(model, tables):
    for j in range(tables.n_points):
        cM, cC, smin = check_point(model, tables.q[j], tables.M[j], tables.C1[j], "p")
        assert cC == pytest.approx(np.linalg.cond(tables.C1[j]), rel=1e-9)
        assert 50 < cC < 1000           # MODEL.md 7: a few hundred
        assert smin > 0


def test_mass_matrix_not_positive_definite_is_an_error(model):
    n = model.n
    M = np.diag(np.linspace(1e-3, 2e-3, n))
    model.check_mass_matrix(M, "fine")             # PD: no error
    M[3, 3] = -1e-6
    with pytest.raises(ComputationError, match="not positive definite") as exc:
        model.check_mass_matrix(M, "operating point 2.5 psi")
    msg = str(exc.value)
    assert msg.startswith("operating point 2.5 psi: ")
    assert "-1e-06" in msg
    assert "beta" in msg
    # a singular (rank-deficient) one is refused too
    M[3, 3] = 0.0
    with pytest.raises(ComputationError, match="not positive definite"):
        model.check_mass_matrix(M, "x")


def test_check_point_refuses_a_bad_mass_matrix(model, tables):
    M = tables.M[0].copy()
    w, V = np.linalg.eigh(M)
    M = M - 2 * w[0] * np.outer(V[:, 0], V[:, 0])     # flip the smallest eigenvalue
    with pytest.raises(ComputationError, match="not positive definite"):
        check_point(model, tables.q[0], M, tables.C1[0], "operating point 1.5 psi")


def test_load_missing_file(tmp_path):
    path = tmp_path / "nope.npz"
    with pytest.raises(DataError, match="not found") as exc:
        OperatingTables.load(path)
    assert str(path) in str(exc.value)
    assert "softobs precompute" in str(exc.value)


@pytest.mark.parametrize("content", [b"this is not an npz\n", b"", b"PK\x03\x04garbage"])
def test_load_non_npz_file(tmp_path, content):
    path = tmp_path / "bad.npz"
    path.write_bytes(content)
    with pytest.raises(DataError, match="not a softobs tables file") as exc:
        OperatingTables.load(path)
    assert str(path) in str(exc.value)


def test_load_npz_missing_keys(tables, tmp_path):
    path = tmp_path / "partial.npz"
    np.savez(path, pressures=tables.pressures, q=tables.q, M=tables.M)
    with pytest.raises(DataError, match="lacks") as exc:
        OperatingTables.load(path)
    msg = str(exc.value)
    assert str(path) in msg
    for key in ("C1", "K", "robot_yaml"):
        assert key in msg


def test_load_npz_with_a_wrong_shape(tables, tmp_path):
    path = tmp_path / "shape.npz"
    bad = dataclasses.replace(tables, M=tables.M[:, :-1, :])
    bad.save(path)
    with pytest.raises(DataError, match="'M' has shape"):
        OperatingTables.load(path)


def test_load_refuses_pickled_objects(tables, tmp_path):
    path = tmp_path / "pickle.npz"
    arrays = {f.name: np.asarray(getattr(tables, f.name))
              for f in dataclasses.fields(OperatingTables)}
    arrays["coords"] = np.array(list(tables.coords), dtype=object)
    np.savez(path, **arrays)
    with pytest.raises(DataError):
        OperatingTables.load(path)


@pytest.mark.parametrize("kind", ["log", "folder", "other npz"])
def test_a_file_that_is_not_tables_is_never_offered_as_precompute_output(tmp_path, kind):
    """The fix names another path: 'precompute -o' of the given one would overwrite it."""
    path = tmp_path / ("t" if kind == "folder" else "run.csv" if kind == "log" else "x.npz")
    if kind == "folder":
        path.mkdir()
    elif kind == "log":
        path.write_text("time,pressure\n0,1\n")
    else:
        np.savez(path, weights=np.zeros(3))
    with pytest.raises(DataError) as exc:
        OperatingTables.load(path)
    msg = str(exc.value)
    assert msg.startswith(f"{path}: "), msg
    assert "not a softobs tables file" in msg or "is a folder, not a tables file" in msg, msg
    assert f"-o {path}" not in msg and "another softobs version" not in msg, msg
    assert "softobs precompute -o build/tables.npz" in msg
