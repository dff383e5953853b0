"""The pieces of contact identification, each against a computation written here (issue 19).

Fast synthetic checks of what tests/test_identify.py exercises only as a whole: the
noise model (its floor, shape, shrinkage, correlation time and fall-backs), the
free-motion mask, the candidate sets, the batched least squares, the smoothing, the steady
core, the rim profile, and ``identify`` on an estimate built by hand (no observer run).
"""

from types import SimpleNamespace

import numpy as np
import pytest

from softobs.contact.detect import Interval, noise_floor
from softobs.contact.identify import (
    Candidates,
    NoiseModel,
    _as_noise,
    _rim_profile,
    _whitener,
    centred_mean,
    correlation_time,
    fit_forces,
    free_mask,
    grow_interval,
    identify,
    identify_interval,
    model_correlation,
    noise_model,
    point_candidates,
    rim_candidates,
    steady_core,
    torque_signal,
)
from softobs.model.dynamics import rim_point
from softobs.units import PSI

RATE = 240.0


@pytest.fixture(scope="module")
def q3(tables):
    return tables.q[2].copy()


def estimate(model, q, tau_raw, tau=None, pressure=3.0 * PSI):
    T = tau_raw.shape[0]
    return SimpleNamespace(time=np.arange(T) / RATE, q=np.tile(q, (T, 1)), tau_raw=tau_raw,
                           tau=tau_raw if tau is None else tau,
                           pressure=np.full(T, pressure))


# ----------------------------------------------------------------- the noise model
def test_free_mask_excludes_the_start_and_the_widened_intervals():
    t = np.arange(0.0, 5.0, 0.01)
    ivs = [Interval(1.0, 1.5, 0.0, 0, 100, 150), Interval(3.0, 3.2, 0.0, 0, 300, 320)]
    got = free_mask(t, ivs, before=0.1, after=0.5, skip=0.3)
    expected = ((t >= 0.3) & ~((t >= 0.9) & (t <= 2.0)) & ~((t >= 2.9) & (t <= 3.7)))
    np.testing.assert_array_equal(got, expected)
    np.testing.assert_array_equal(free_mask(t, []), t >= 0.3)     # the defaults


def test_noise_model_floor_is_the_robust_spread_of_free_motion(model, q3, rng):
    T, n = 1200, model.n
    tau = rng.normal(size=(T, n)) * np.linspace(1e-3, 3e-3, n)
    tau[600:700] += 0.5                                            # a contact
    est = estimate(model, q3, tau)
    iv = Interval(600 / RATE, 699 / RATE, 0.5, 0, 600, 699)
    nm = noise_model(model, est, [iv], shape="diagonal", corr_time=0.0)
    free = free_mask(est.time, [iv])
    x = tau[free]
    mad = 1.4826 * np.median(np.abs(x - np.median(x, axis=0)), axis=0)
    np.testing.assert_allclose(nm.floor, mad, rtol=1e-12)
    np.testing.assert_allclose(nm.cov, np.diag(mad ** 2), rtol=1e-12)
    assert nm.correlation_time == 0.0
    # an explicit floor wins
    nm = noise_model(model, est, [iv], shape="diagonal", floor=np.full(n, 2e-3),
                     corr_time=0.1)
    np.testing.assert_allclose(nm.floor, 2e-3) and nm.correlation_time == 0.1
    with pytest.raises(ValueError, match="floor must have shape"):
        noise_model(model, est, [iv], floor=np.ones(3))


def test_noise_model_falls_back_to_the_detection_floor_when_little_is_free(model, q3, rng):
    T = 240                                                        # 1 s
    tau = rng.normal(size=(T, model.n)) * 1e-3
    est = estimate(model, q3, tau)
    iv = Interval(0.35, 0.4, 0.0, 0, 84, 96)                       # free: 0.9 s to 1 s
    nm = noise_model(model, est, [iv], shape="diagonal")
    assert 0 < free_mask(est.time, [iv]).sum() < 50
    np.testing.assert_allclose(nm.floor, noise_floor(est.time, tau), rtol=1e-12)
    # no correlation time from < 50 samples: the documented defaults
    assert nm.correlation_time == 0.05
    assert noise_model(model, est, [iv], shape="diagonal",
                       signal="filtered").correlation_time == 0.5


def test_noise_model_shape_is_the_shrunk_model_correlation(model, q3, rng):
    T = 600
    tau = rng.normal(size=(T, model.n)) * 1e-3
    est = estimate(model, q3, tau, pressure=3.0 * PSI)
    nm = noise_model(model, est, [], shrinkage=0.3, corr_time=0.0)
    s = nm.floor
    R = model_correlation(model, q3, 3.0 * PSI)
    np.testing.assert_allclose(nm.cov, (0.7 * R + 0.3 * np.eye(model.n)) * np.outer(s, s),
                               rtol=1e-10, atol=1e-18)
    np.testing.assert_allclose(np.diag(nm.cov), s ** 2, rtol=1e-12)
    for bad in (-0.1, 1.1):
        with pytest.raises(ValueError, match="shrinkage must be in"):
            noise_model(model, est, [], shrinkage=bad)
    full = noise_model(model, est, [], shrinkage=1.0, corr_time=0.0)
    np.testing.assert_allclose(full.cov, np.diag(s ** 2), rtol=1e-12)
    with pytest.raises(ValueError, match="shape must be"):
        noise_model(model, est, [], shape="round")


def test_model_correlation_is_the_stiffness_through_the_measurement(model, q3):
    K = model.stiffness(q3, 3.0 * PSI)
    _, C1 = model.marker_jacobian(q3)
    S = K @ np.linalg.inv(C1.T @ C1) @ K.T
    d = np.sqrt(np.diag(S))
    np.testing.assert_allclose(model_correlation(model, q3, 3.0 * PSI), S / np.outer(d, d),
                               rtol=1e-8, atol=1e-10)


def test_correlation_time_of_white_noise_is_about_one_sample(rng):
    T = 20000
    t = np.arange(T) / RATE
    x = rng.normal(size=(T, 4))
    tc = correlation_time(t, x, np.ones(T, bool))
    assert tc == pytest.approx(1 / RATE, rel=0.2)
    # too few samples, or only runs shorter than 10 samples: NaN
    assert np.isnan(correlation_time(t[:49], x[:49], np.ones(49, bool)))
    mask = np.zeros(T, bool)
    mask[::10] = True                                              # many runs of one
    assert np.isnan(correlation_time(t, x, mask))
    # runs of >= 10 samples are used; masked-out samples are not
    mask = np.zeros(T, bool)
    mask[:5000] = True
    y = x.copy()
    y[5000:] = np.cumsum(y[5000:], axis=0)                         # a random walk, masked out
    assert correlation_time(t, y, mask) == pytest.approx(1 / RATE, rel=0.3)


def test_noise_model_helpers():
    nm = NoiseModel(np.diag([4.0, 9.0]), 0.25)
    np.testing.assert_allclose(nm.floor, [2.0, 3.0])
    sc = nm.scaled(3.0)
    np.testing.assert_allclose(sc.cov, np.diag([36.0, 81.0]))
    assert sc.correlation_time == 0.25
    assert nm.n_eff(1.0, 240) == 4.0                               # W / tau_c
    assert nm.n_eff(10.0, 24) == 24.0                              # at most the samples
    assert nm.n_eff(0.1, 24) == 1.0                                # at least one
    np.testing.assert_allclose(nm.mean_cov(1.0, 240), nm.cov / 4.0)
    assert NoiseModel(np.eye(2), 0.0).n_eff(1.0, 7) == 7.0
    white = _as_noise(np.array([1.0, 2.0]), 2)
    np.testing.assert_allclose(white.cov, np.diag([1.0, 4.0])) and white.correlation_time == 0
    np.testing.assert_allclose(_as_noise(np.eye(2) * 3.0, 2).cov, np.eye(2) * 3.0)
    assert _as_noise(nm, 2) is nm
    with pytest.raises(ValueError, match="expected a NoiseModel"):
        _as_noise(np.ones(3), 2)


def test_whitener_inverts_the_covariance(rng):
    A = rng.normal(size=(5, 5))
    cov = A @ A.T + 0.1 * np.eye(5)
    W = _whitener(cov)
    np.testing.assert_allclose(W.T @ W, np.linalg.inv(cov), rtol=1e-8, atol=1e-10)
    # a singular covariance: the null mode is floored, not infinite
    W0 = _whitener(np.diag([1.0, 0.0]))
    assert np.all(np.isfinite(W0)) and np.abs(W0).max() == pytest.approx(1e6)


def test_torque_signal_choices():
    est = SimpleNamespace(tau_raw=np.ones((2, 1)), tau=np.zeros((2, 1)))
    assert torque_signal(est).sum() == 2.0 and torque_signal(est, "raw").sum() == 2.0
    assert torque_signal(est, "filtered").sum() == 0.0
    with pytest.raises(ValueError, match="signal must be one of"):
        torque_signal(est, "both")


# ----------------------------------------------------------------- candidates
def test_rim_candidates_every_step_on_every_movable_disc(model):
    c = rim_candidates(model, 30.0)
    per = 12 + 1                                                   # 0, 30, ..., 330 + centre
    assert len(c) == per * (model.n_discs - 1) and c.grid
    np.testing.assert_array_equal(np.unique(c.disc), np.arange(1, model.n_discs))
    d1 = c.disc == 1
    np.testing.assert_allclose(c.rim_deg[d1][:12], np.arange(0.0, 360.0, 30.0))
    assert np.isnan(c.rim_deg[d1][12]) and c.label[12] == "centre" and c.label[1] == "rim 30"
    np.testing.assert_allclose(c.local[3], rim_point(model.radius[1], 90.0))
    np.testing.assert_allclose(c.local[12], model.centroid[1])
    only = rim_candidates(model, 90.0, centre=False, discs=[3])
    assert len(only) == 4 and np.all(only.disc == 2) and not np.isnan(only.rim_deg).any()
    for bad in (0.0, -1.0):
        with pytest.raises(ValueError, match="step_deg must be > 0"):
            rim_candidates(model, bad)
    for disc in (1, model.n_discs + 1):
        with pytest.raises(ValueError, match="not a movable disc"):
            rim_candidates(model, discs=[disc])
    rim_candidates(model, 90.0, discs=[2, model.n_discs])          # both ends are fine


def test_point_candidates_and_subset(model):
    pts = point_candidates(model, [
        {"disc": 2, "rim_deg": 45.0, "height": 0.003},
        {"disc": model.n_discs, "position": [0.001, 0.002, 0.003], "name": "tip"},
    ])
    assert pts.label == ("point 1", "tip") and not pts.grid
    np.testing.assert_array_equal(pts.disc, [1, model.n_discs - 1])
    np.testing.assert_allclose(pts.local[0], rim_point(model.radius[1], 45.0, 0.003))
    np.testing.assert_allclose(pts.local[1], [0.001, 0.002, 0.003])
    assert pts.rim_deg[0] == 45.0 and np.isnan(pts.rim_deg[1])
    sub = pts.subset(np.array([False, True]))
    assert len(sub) == 1 and sub.label == ("tip",) and sub.disc.tolist() == [model.n_discs - 1]
    with pytest.raises(ValueError, match="not a movable"):
        point_candidates(model, [{"disc": model.n_discs + 1, "rim_deg": 0.0}])
    with pytest.raises(ValueError, match="at least one point"):
        Candidates(np.array([], dtype=int), np.zeros((0, 3)), np.array([]), ())


# ----------------------------------------------------------------- least squares, windows
def test_fit_forces_is_batched_least_squares(rng):
    A = rng.normal(size=(6, 15, 3))
    b = rng.normal(size=15)
    f, chi2, G = fit_forces(A, b)
    for c in range(6):
        ref, res, *_ = np.linalg.lstsq(A[c], b, rcond=None)
        np.testing.assert_allclose(f[c], ref, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(chi2[c], np.sum((b - A[c] @ ref) ** 2), rtol=1e-10)
        np.testing.assert_allclose(G[c], np.linalg.inv(A[c].T @ A[c]), rtol=1e-9)
    # rank-deficient: the pseudo-inverse
    A2 = A[:1].copy()
    A2[0, :, 2] = A2[0, :, 0]
    f2, _, G2 = fit_forces(A2, b)
    np.testing.assert_allclose(G2[0], np.linalg.pinv(A2[0].T @ A2[0]), rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(f2[0], np.linalg.pinv(A2[0]) @ b, rtol=1e-8, atol=1e-12)
    # one right-hand side per candidate
    B = rng.normal(size=(6, 15))
    fb, _, _ = fit_forces(A, B)
    np.testing.assert_allclose(fb[4], np.linalg.lstsq(A[4], B[4], rcond=None)[0], rtol=1e-10)


def test_centred_mean_against_a_loop(rng):
    t = np.cumsum(rng.uniform(0.5, 1.5, 80)) / RATE                # irregular samples
    x = rng.normal(size=(80, 2))
    w = 0.05
    got = centred_mean(t, x, w)
    for k in range(80):
        rows = np.abs(t - t[k]) <= w / 2 + 1e-12
        np.testing.assert_allclose(got[k], x[rows].mean(axis=0), rtol=1e-12)
    np.testing.assert_array_equal(centred_mean(t, x, 0.0), x)
    np.testing.assert_array_equal(centred_mean(t[:1], x[:1], w), x[:1])


def test_steady_core_falls_back_to_every_on_sample():
    s = np.zeros((50, 2))
    s[10:40] = np.linspace(1.0, 30.0, 30)[:, None]                 # a ramp: no plateau
    core = steady_core(s, 0.01, tol=0.001)
    on = np.linalg.norm(s, axis=1) >= 0.5 * np.percentile(np.linalg.norm(s, axis=1), 90)
    assert on.sum() > 10
    np.testing.assert_array_equal(core, on)            # no 3 samples near the median level
    plateau = np.zeros((50, 2))
    plateau[10:40] = 5.0
    c = steady_core(plateau, 0.01)
    np.testing.assert_array_equal(np.flatnonzero(c), np.arange(10, 40))


def test_rim_profile_width_and_second_minimum():
    th = np.arange(0.0, 360.0, 1.0)
    d1 = (th - 100.0 + 180.0) % 360.0 - 180.0
    d2 = (th - 250.0 + 180.0) % 360.0 - 180.0
    chi2 = np.minimum(0.01 * d1 ** 2, 0.04 * d2 ** 2 + 3.0)
    width, (alt, alt_c2) = _rim_profile(th, chi2, 100.0, 0.0)
    assert width == 10.0                                           # chi2 <= 1 within +-10
    assert alt == 250.0 and alt_c2 == 3.0
    # shuffled input, a different separation: the alternative must be >= sep away
    order = np.random.default_rng(0).permutation(th.size)
    w2, (alt2, _) = _rim_profile(th[order], chi2[order], 100.0, 0.0, sep=200.0)
    assert w2 == 10.0 and np.isnan(alt2)
    assert _rim_profile(th[:2], chi2[:2], 0.0, 0.0) == (0.0, (pytest.approx(np.nan,
                                                                            nan_ok=True),
                                                              float("inf")))


# ----------------------------------------------------------------- identify on an estimate
def test_identify_an_estimate_built_by_hand(model, q3, rng):
    """A 1-s contact on disc 4 in a 4-s record with white noise, noise model from the log."""
    T = int(4 * RATE)
    t = np.arange(T) / RATE
    local = rim_point(model.radius[3], 222.0)
    f = np.array([0.3, -0.6, 0.5])
    on = (t >= 2.0) & (t < 3.0)
    sigma = 2e-3
    tau = on[:, None] * model.contact_torque(q3, 3, local, f)[None, :]
    tau = tau + sigma * rng.normal(size=tau.shape)
    est = estimate(model, q3, tau)
    first, last = int(np.argmax(on)), int(np.flatnonzero(on)[-1])
    iv = Interval(t[first + 5], t[last - 5], 1.0, 0, first + 5, last - 5)
    assert identify(model, est, []) == []
    (ce,) = identify(model, est, [iv])
    assert ce.disc == 4 and ce.confidence > 0.9
    assert np.linalg.norm(ce.force - f) < 0.05 * np.linalg.norm(f)
    assert abs((ce.rim_deg - 222.0 + 180.0) % 360.0 - 180.0) < 3.0
    assert (ce.start, ce.end) == (iv.start, iv.end)                # the detected interval
    w0, w1 = ce.info["window"]
    assert w0 < iv.start and w1 > iv.end                           # grown over the contact
    assert ce.info["samples"] > 0.5 * RATE and ce.dof == model.n - 3
    # with a given noise level and no growing: same answer, the detected window
    (ce2,) = identify(model, est, [iv], noise=np.full(model.n, sigma), grow=None)
    assert ce2.disc == 4 and ce2.info["window"] == (iv.start, iv.end)
    assert np.linalg.norm(ce2.force - f) < 0.05 * np.linalg.norm(f)
    with pytest.raises(ValueError, match="outside the record"):
        identify(model, est, [Interval(0.0, 1.0, 0.0, 0, 0, T)], noise=np.ones(model.n))


def test_the_defaults_are_the_documented_ones(model, q3, rng):
    """Calling with the documented defaults spelled out gives the very same answer."""
    T = int(3 * RATE)
    t = np.arange(T) / RATE
    local = rim_point(model.radius[2], 77.0)
    on = (t >= 1.0) & (t < 2.0)
    tau = on[:, None] * model.contact_torque(q3, 2, local, [0.4, 0.2, -0.5])[None, :]
    tau = tau + 2e-3 * rng.normal(size=tau.shape)
    first, last = int(np.argmax(on)), int(np.flatnonzero(on)[-1])
    iv = Interval(t[first + 20], t[last - 20], 1.0, 0, first + 20, last - 20)
    Q = np.tile(q3, (T, 1))
    sigma = np.full(model.n, 2e-3)
    a = identify_interval(model, t, Q, tau, iv, sigma)
    b = identify_interval(model, t, Q, tau, iv, sigma, smooth=0.25, grow=2.5, core_tol=0.05,
                          refine_deg=0.1)
    np.testing.assert_array_equal(a.force, b.force)
    assert a.rim_deg == b.rim_deg and a.info == b.info
    assert grow_interval(t, tau, iv, sigma) == grow_interval(t, tau, iv, sigma, smooth=0.25,
                                                             level=2.5)
    est = estimate(model, q3, tau)
    na = noise_model(model, est, [iv])
    nb = noise_model(model, est, [iv], signal="raw", shape="model", shrinkage=0.3,
                     before=0.1, after=0.5)
    np.testing.assert_array_equal(na.cov, nb.cov)
    assert na.correlation_time == nb.correlation_time
    (ia,) = identify(model, est, [iv])
    (ib,) = identify(model, est, [iv], signal="raw", smooth=0.25, grow=2.5)
    np.testing.assert_array_equal(ia.force, ib.force)
    ca, cb = rim_candidates(model), rim_candidates(model, 1.0, centre=True)
    assert len(ca) == len(cb) == 361 * (model.n_discs - 1)
    sv = np.column_stack([np.r_[np.linspace(0, 1, 20), np.ones(60) * 1.0,
                                np.linspace(1, 0, 20)]] * 2) + 0.01 * rng.normal(size=(100, 2))
    np.testing.assert_array_equal(steady_core(sv, 0.01), steady_core(sv, 0.01, tol=0.05))
    # a slowly decorrelating noise: where the autocorrelation sum stops matters
    x = np.zeros((4000, 2))
    e = rng.normal(size=(4000, 2))
    for k in range(1, 4000):
        x[k] = 0.997 * x[k - 1] + e[k]
    tt = np.arange(4000) / RATE
    full = np.ones(4000, bool)
    c_default = correlation_time(tt, x, full)
    assert c_default == correlation_time(tt, x, full, max_lag=2.0)
    assert c_default != correlation_time(tt, x, full, max_lag=1.0)


def test_identify_interval_outputs_are_consistent(model, q3, rng):
    """Each reported quantity against its definition, recomputed from the others."""
    T = int(2 * RATE)
    t = np.arange(T) / RATE
    local = rim_point(model.radius[2], 140.0)
    f_true = np.array([-0.3, 0.5, 0.4])
    tau = np.tile(model.contact_torque(q3, 2, local, f_true), (T, 1))
    sigma = 3e-3
    tau = tau + sigma * rng.normal(size=tau.shape)
    iv = Interval(t[0], t[-1], 1.0, 0, 0, T - 1)
    Q = np.tile(q3, (T, 1))
    ce = identify_interval(model, t, Q, tau, iv, np.full(model.n, sigma), grow=None)
    assert ce.disc == 3 and ce.dof == model.n - 3
    assert ce.magnitude == pytest.approx(np.linalg.norm(ce.force), rel=1e-12)
    np.testing.assert_allclose(ce.force_std, np.sqrt(np.diag(ce.force_cov)), rtol=1e-12)
    u = ce.force / ce.magnitude
    var_u = u @ ce.force_cov @ u
    assert ce.magnitude_std == pytest.approx(np.sqrt(var_u), rel=1e-9)
    assert ce.direction_std_deg == pytest.approx(
        np.degrees(np.sqrt(np.trace(ce.force_cov) - var_u) / ce.magnitude), rel=1e-9)
    assert ce.residual == pytest.approx(np.sqrt(ce.chi2), rel=1e-12)
    assert ce.disc_chi2[3] == pytest.approx(ce.chi2, rel=1e-12)
    others = {d: c for d, c in ce.disc_chi2.items() if d != 3}
    assert ce.runner_up_disc == min(others, key=others.get)
    assert ce.runner_up_chi2 == pytest.approx(others[ce.runner_up_disc], rel=1e-12)
    assert ce.ratio == pytest.approx(np.sqrt((ce.chi2 + 1) / (ce.runner_up_chi2 + 1)), rel=1e-9)
    assert ce.confidence == pytest.approx(1 - ce.ratio, abs=1e-12) and ce.confidence > 0.5
    assert ce.point_confidence == pytest.approx(
        1 - min(1.0, np.sqrt((ce.chi2 + 1) / (ce.alt_chi2 + 1))), abs=1e-12)
    assert sum(ce.disc_probability.values()) == pytest.approx(1.0, rel=1e-12)
    assert max(ce.disc_probability, key=ce.disc_probability.get) == 3
    assert set(ce.disc_probability) == set(ce.disc_chi2) == {2, 3, 4}
    x, _ = model.points(q3, [2], ce.point_local[None])
    np.testing.assert_allclose(ce.point_world, x[0], rtol=1e-12)
    np.testing.assert_allclose(ce.point_local, rim_point(model.radius[2], ce.rim_deg),
                               atol=1e-12)
    assert ce.label in (f"rim {ce.rim_deg:g}", f"rim {ce.rim_deg:.1f}")
    assert 0.0 <= ce.rim_halfwidth_deg < 30.0
    m = ce.info["samples"]
    assert m == ce.core.size and ce.info["core_s"] == pytest.approx(m / RATE, rel=1e-9)
    assert ce.info["n_eff"] == m                                   # white noise
    assert np.all((ce.core >= iv.first) & (ce.core <= iv.last))
    # the least-squares covariance at the point: (J diag(m / sigma^2) J^T)^-1, inflated
    _, J = model.points(q3, [2], ce.point_local[None])
    cov = np.linalg.inv(J[0] @ J[0].T * m / sigma ** 2) * max(1.0, ce.chi2 / ce.dof)
    np.testing.assert_allclose(ce.force_cov_point, cov, rtol=1e-6)
    np.testing.assert_allclose(ce.force, f_true, atol=5 * ce.force_std.max())
    assert ce.time.shape == (T,) and ce.per_sample_force.shape == (T, 3)
    np.testing.assert_allclose(np.median(ce.per_sample_force, axis=0), f_true,
                               atol=10 * ce.force_std.max())


def test_isolation_over_a_point_set_against_a_direct_computation(model, q3, rng):
    """chi^2 of every candidate, the disc posterior, the averaged covariance and the
    alternative point, recomputed here from the core samples the estimate reports."""
    pts = []
    for disc in (2, 3, 4):
        for th in (30.0, 150.0, 260.0):
            pts.append({"disc": disc, "rim_deg": th, "name": f"d{disc}-{th:g}"})
    cands = point_candidates(model, pts)
    T = int(1.5 * RATE)
    t = np.arange(T) / RATE
    f_true = np.array([0.05, -0.08, 0.06])
    true = cands.local[4]                                          # disc 3 at 150 deg
    sigma = 0.05                                                   # the discs nearly tie
    tau = np.tile(model.contact_torque(q3, 2, true, f_true), (T, 1))
    tau = tau + sigma * rng.normal(size=tau.shape)
    Q = np.tile(q3, (T, 1))
    iv = Interval(t[0], t[-1], 1.0, 0, 0, T - 1)
    ce = identify_interval(model, t, Q, tau, iv, np.full(model.n, sigma), cands, grow=None)
    m = ce.core.size
    tau_w = np.sqrt(m) / sigma * tau[ce.core].mean(axis=0)         # W = sqrt(m) / sigma I
    chi2, F, G = [], [], []
    for d, loc in zip(cands.disc, cands.local, strict=True):
        _, J = model.points(q3, [d], loc[None])
        A = np.sqrt(m) / sigma * J[0].T                            # (n, 3)
        f, *_ = np.linalg.lstsq(A, tau_w, rcond=None)
        chi2.append(float(np.sum((tau_w - A @ f) ** 2)))
        F.append(f)
        G.append(np.linalg.inv(A.T @ A))
    chi2, F, G = np.array(chi2), np.array(F), np.array(G)
    disc1 = cands.disc + 1
    for d in (2, 3, 4):
        assert ce.disc_chi2[d] == pytest.approx(chi2[disc1 == d].min(), rel=1e-6, abs=1e-9)
    ev = {d: np.mean(np.exp(-0.5 * (chi2[disc1 == d] - chi2.min()))) for d in (2, 3, 4)}
    tot = sum(ev.values())
    for d in (2, 3, 4):
        assert ce.disc_probability[d] == pytest.approx(ev[d] / tot, rel=1e-6, abs=1e-12)
    assert 1e-3 < max(p for d, p in ce.disc_probability.items() if d != ce.disc) < 0.5
    best = int(np.argmin(chi2))
    assert ce.label == cands.label[best] and ce.disc == disc1[best]
    np.testing.assert_allclose(ce.force, F[best], rtol=1e-6, atol=1e-9)
    sel = disc1 == ce.disc
    w = np.exp(-0.5 * (chi2[sel] - chi2[sel].min()))
    w /= w.sum()
    infl = max(1.0, chi2[best] / (model.n - 3))
    dF = F[sel] - F[best]
    cov = np.einsum("c,cij->ij", w, G[sel]) * infl + np.einsum("c,ci,cj->ij", w, dF, dF)
    np.testing.assert_allclose(ce.force_cov, cov, rtol=1e-5, atol=1e-14)
    np.testing.assert_allclose(ce.force_cov_point, G[best] * infl, rtol=1e-6, atol=1e-14)
    on3 = np.flatnonzero(sel)
    alt = on3[on3 != best][np.argmin(chi2[on3[on3 != best]])]
    assert ce.alt_label == cands.label[alt] and ce.alt_rim_deg == cands.rim_deg[alt]
    assert ce.alt_chi2 == pytest.approx(chi2[alt], rel=1e-6)
    assert np.isnan(ce.rim_halfwidth_deg) and ce.rim_deg == cands.rim_deg[best]


@pytest.mark.parametrize("first, last", [(-1, 10), (20, 10), (0, 400)])
def test_identify_interval_refuses_samples_outside_the_record(model, q3, first, last):
    T = 300
    t = np.arange(T) / RATE
    with pytest.raises(ValueError, match="outside the record of 300 samples"):
        identify_interval(model, t, np.tile(q3, (T, 1)), np.zeros((T, model.n)),
                          Interval(0.0, 1.0, 0.0, 0, first, last), np.ones(model.n))
