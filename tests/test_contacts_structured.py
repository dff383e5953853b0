"""The offline contact estimator (softobs.contact.structured, segment, bound).

Short nonlinear simulations of the reference robot through the default observer
(zero-phase torque filter) and the structured estimator, one per kind of log: a
steady contact with dropouts, a free pressure ramp, two overlapping contacts on
different discs, two short collisions, free motion at 3x the noise. Then synthetic
records: a torque that is no point force, the pieces (zero-lag smoothing and
segmentation, model selection), the zero-phase filter and the Cramer-Rao bound against
a Monte-Carlo draw. The truth is the simulation's (or the construction's), never the
estimator's own output.
"""

import dataclasses

import numpy as np
import pytest

from softobs.contact.analysis import analyse
from softobs.contact.bound import contact_equilibrium, static_bound
from softobs.contact.segment import active_intervals, select
from softobs.contact.structured import (
    NOT_POINT,
    POINT,
    Settings,
    estimate_contacts,
    local_poly,
    offline_torque,
)
from softobs.model.dynamics import rim_point
from softobs.observe.observer import low_pass, run_observer, zero_phase_filter

RATE = 240.0
PSI = 6894.757


def simulate(model, tables, cfg, rng, duration, pressure, contacts, noise=5e-5,
             dropout_rate=0.0):
    """(time, truth, est): contacts = [(disc 1-based, rim, force, start, end, ramp)]."""
    from softobs.sim.profiles import Envelope, PointForce
    from softobs.sim.simulate import Effects, measure, sample_times, simulate_nonlinear

    t = sample_times(duration, RATE, 0.0, rng)
    forces, bps = [], []
    for disc, rim, f, a, b, ramp in contacts:
        env = Envelope(a, b, ramp)
        forces.append(PointForce(disc - 1, tuple(rim_point(model.radius[disc - 1], rim)),
                                 tuple(f), env))
        bps += list(env.breakpoints)
    truth = simulate_nonlinear(model, t, pressure, forces, breakpoints=tuple(sorted(bps)))
    y, p = measure(model, truth, Effects(marker_noise=noise, dropout_rate=dropout_rate,
                                         dropout_mean=0.1), rng)
    est = run_observer(model, tables, cfg, t, p, y)
    return t, truth, est


def const(psi):
    from softobs.sim.profiles import Table

    return Table((0.0,), (psi * PSI,))


def angle_deg(a, b):
    c = np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b))
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def tau_error(tau_hat, tau_true, mask):
    e = tau_hat[mask] - tau_true[mask]
    return float(np.sqrt(np.mean(e ** 2)) / np.sqrt(np.mean(tau_true[mask] ** 2)))


def points(se):
    return [c for c in se.contacts if c.kind == POINT]


# ----------------------------------------------------------------------- one per kind
def test_steady_contact_with_dropouts(model, tables, observer_cfg, rng):
    f = np.array([0.25, 0.6, -0.2])
    t, truth, est = simulate(model, tables, observer_cfg, rng, 2.6, const(2.5),
                             [(4, 200.0, f, 0.6, 2.0, 0.05)], dropout_rate=0.1)
    ca = analyse(model, est, observer_cfg)
    (c,) = points(ca.structured)
    assert c.disc == 4 and abs(c.rim_deg - 200.0) < 5.0
    assert np.linalg.norm(c.force - f) / np.linalg.norm(f) < 0.05
    # within 30 ms, or within twice the reported sd (a dropout over the onset)
    assert 0 < c.start_std < 0.1 and 0 < c.end_std < 0.1
    assert abs(c.start - 0.6) < max(0.03, 2 * c.start_std)
    assert abs(c.end - 2.05) < max(0.03, 2 * c.end_std)
    assert np.all(c.force_std > 0) and np.all(c.f_std > 0)
    steady = (t >= 1.0) & (t <= 2.0)
    err = tau_error(ca.structured.tau, truth.tau, steady)
    assert err < 0.06
    assert err < 0.5 * tau_error(est.tau, truth.tau, steady)     # better than the observer
    assert np.all(ca.structured.tau[t < 0.5] == 0.0)


def test_free_pressure_ramp_reports_no_torque(model, tables, observer_cfg, rng):
    from softobs.sim.profiles import Table

    ramp = Table((0.0, 0.5, 2.0), (1.5 * PSI, 1.5 * PSI, 3.5 * PSI), "smooth")
    t, truth, est = simulate(model, tables, observer_cfg, rng, 2.2, ramp, [])
    se = analyse(model, est, observer_cfg).structured
    assert se.contacts == ()
    assert np.all(se.tau == 0.0)
    assert np.sqrt(np.mean(est.tau[t > 0.5] ** 2)) > 0        # the observer's is not zero


def test_two_overlapping_contacts_on_different_discs(model, tables, observer_cfg, rng):
    from softobs.sim.profiles import Table

    f4, f2 = np.array([0.2, 0.65, -0.15]), np.array([-0.4, 0.5, 0.3])
    ramp = Table((0.0, 0.3, 3.0), (2.0 * PSI, 2.0 * PSI, 3.0 * PSI), "smooth")
    t, truth, est = simulate(model, tables, observer_cfg, rng, 3.2, ramp,
                             [(4, 200.0, f4, 0.5, 2.0, 0.05), (2, 90.0, f2, 1.2, 2.8, 0.05)])
    se = analyse(model, est, observer_cfg).structured
    by_disc = {c.disc: c for c in points(se)}
    assert set(by_disc) == {2, 4}
    for disc, f, a, b in ((4, f4, 0.5, 2.05), (2, f2, 1.2, 2.85)):
        c = by_disc[disc]
        assert np.linalg.norm(c.force - f) / np.linalg.norm(f) < 0.2
        assert angle_deg(c.force, f) < 20.0
        assert abs(c.start - a) < 0.05 and abs(c.end - b) < 0.05
    steady = ((t >= 0.9) & (t <= 2.0)) | ((t >= 1.6) & (t <= 2.8))
    assert tau_error(se.tau, truth.tau, steady) < 0.10


def test_two_short_collisions(model, tables, observer_cfg, rng):
    f3, f4 = np.array([0.5, 0.8, 0.2]), np.array([-0.3, 0.6, -0.4])
    t, truth, est = simulate(model, tables, observer_cfg, rng, 2.0, const(3.0),
                             [(3, 120.0, f3, 0.6, 0.85, 0.01),
                              (4, 300.0, f4, 1.3, 1.55, 0.01)])
    se = analyse(model, est, observer_cfg).structured
    found = sorted(points(se), key=lambda c: c.start)
    assert [c.disc for c in found] == [3, 4]
    for c, f, a, b in zip(found, (f3, f4), (0.6, 1.3), (0.86, 1.56), strict=True):
        assert abs(c.start - a) < 0.02 and abs(c.end - b) < 0.02
        assert abs(c.magnitude / np.linalg.norm(f) - 1.0) < 0.15
    plateau = ((t >= 0.61) & (t <= 0.85)) | ((t >= 1.31) & (t <= 1.55))
    assert tau_error(se.tau, truth.tau, plateau) < 0.25


def test_free_motion_at_three_times_the_noise_has_no_contact(model, tables, observer_cfg,
                                                              rng):
    from softobs.sim.profiles import Table

    swing = Table((0.0, 0.5, 1.5, 2.5), (2.0 * PSI, 2.0 * PSI, 3.0 * PSI, 2.0 * PSI),
                  "smooth")
    _, _, est = simulate(model, tables, observer_cfg, rng, 2.5, swing, [], noise=1.5e-4)
    se = analyse(model, est, observer_cfg).structured
    assert se.contacts == ()


def test_a_torque_that_is_no_point_force_is_flagged(model, tables, rng):
    """A generalized torque orthogonal (in the whitened metric) to every point force's
    torques fails the chi^2 test: the observer's torque is reported there."""
    from types import SimpleNamespace

    T, n = 480, model.n
    q = np.tile(tables.q[2], (T, 1))
    time = np.arange(T) / RATE
    sigma = 1e-3
    tau = sigma * rng.standard_normal((T, n))
    g = rng.standard_normal(n)
    g *= 60 * sigma / np.linalg.norm(g)                 # far above the noise
    on = (time >= 0.8) & (time < 1.4)
    tau[on] += g
    est = SimpleNamespace(time=time, q=q, pressure=np.full(T, 3 * PSI), measured=np.ones(T, bool),
                          tau=tau.copy(), tau_raw=tau, q_meas=q)
    se = estimate_contacts(model, est, Settings(skip=0.0), torque=tau)
    kinds = [c.kind for c in se.contacts]
    assert NOT_POINT in kinds and POINT not in kinds
    (c,) = se.contacts
    assert abs(c.start - 0.8) < 0.1 and abs(c.end - 1.4) < 0.1
    inside = (time >= c.start) & (time <= c.end)
    np.testing.assert_array_equal(se.tau[inside], tau[inside])
    assert c.row(model.coord_names)["kind"] == "not a point contact"


def test_noise_free_offline_torque_is_the_true_torque(model, tables, observer_cfg, rng):
    from softobs.sim.profiles import Envelope, PointForce
    from softobs.sim.simulate import Effects, measure, sample_times, simulate_nonlinear

    t = sample_times(1.2, RATE, 0.0, rng)
    f = np.array([0.0, 0.8, 0.3])
    pf = PointForce(2, tuple(rim_point(model.radius[2], 60.0)), tuple(f),
                    Envelope(0.4, 0.9, 0.05))
    truth = simulate_nonlinear(model, t, const(3.0), [pf], breakpoints=pf.envelope.breakpoints)
    y, p = measure(model, truth, Effects(), rng)
    est = run_observer(model, tables, observer_cfg, t, p, y)
    tau, ok = offline_torque(model, est)
    assert ok.all()
    steady = (t > 0.5) & (t < 0.9)
    rel = np.sqrt(np.mean((tau[steady] - truth.tau[steady]) ** 2)
                  / np.mean(truth.tau[steady] ** 2))
    assert rel < 0.01


# ----------------------------------------------------------------------- pieces
def test_local_poly_is_exact_on_cubics_and_has_no_lag():
    t = np.arange(200) / RATE
    x = np.column_stack([1 + 2 * t - 3 * t ** 2 + 0.5 * t ** 3, np.sin(0 * t)])
    v, d1, d2 = local_poly(t, x, 6, 3)
    sl = slice(6, -6)
    np.testing.assert_allclose(v[sl, 0], x[sl, 0], atol=1e-10)
    np.testing.assert_allclose(d1[sl, 0], (2 - 6 * t + 1.5 * t ** 2)[sl], atol=1e-8)
    np.testing.assert_allclose(d2[sl, 0], (-6 + 3 * t)[sl], atol=1e-6)


def test_activity_boundaries_are_symmetric(rng):
    """A step in a white record: the active run starts as far before the step as it
    ends after the return (zero lag), within a few samples."""
    T, n = 960, 15
    w = rng.standard_normal((T, n))
    w[400:600] += 1.5
    runs, score = active_intervals(w, np.ones(T, bool), 1 / RATE, 0.0)
    assert len(runs) == 1
    a, b = runs[0]
    assert abs((400 - a) - (b - 599)) <= 6 and abs(a - 400) < 15
    assert np.percentile(score[:300], 99) < 2.0


def test_model_selection():
    n = 15
    # noise-level residuals: none / one / two by the nested likelihood ratio
    assert select({0: 12.0, 1: 10.0, 2: 8.0}, n, 12.0) == (0, True)
    assert select({0: 5000.0, 1: 11.0, 2: 9.0}, n, 5000.0) == (1, True)
    assert select({0: 5000.0, 1: 400.0, 2: 6.0}, n, 5000.0) == (2, True)
    assert select({0: 5000.0, 1: 3000.0, 2: 2500.0}, n, 5000.0)[1] is False
    # a small share of a large signal passes with the model-error allowance only
    assert select({0: 1e6, 1: 500.0, 2: 490.0}, n, 1e6, rel_tol=1e-3) == (1, True)
    assert select({0: 1e6, 1: 500.0, 2: 490.0}, n, 1e6, rel_tol=0.0)[1] is False


def test_zero_phase_filter_has_no_lag_and_causal_is_unchanged(observer_cfg):
    t = np.arange(1200) / RATE
    x = np.exp(-0.5 * ((t - 2.5) / 0.1) ** 2)[:, None]
    zp = low_pass(t, x, 0.05, zero_phase=True)[:, 0]
    causal = low_pass(t, x, 0.05)[:, 0]
    assert abs(t[np.argmax(zp)] - 2.5) <= 1 / RATE
    assert t[np.argmax(causal)] - 2.5 > 0.02
    # the causal one is the first-order recursion itself
    a = 1 - np.exp(-(1 / RATE) / 0.05)
    y = np.empty_like(x[:, 0])
    y[0] = x[0, 0]
    for k in range(1, t.size):
        y[k] = y[k - 1] + a * (x[k, 0] - y[k - 1])
    np.testing.assert_allclose(causal, y, rtol=0, atol=1e-12)
    assert zero_phase_filter(observer_cfg)                                # the default
    none = dataclasses.replace(observer_cfg, contact_estimator="none")
    assert not zero_phase_filter(none)
    assert zero_phase_filter(dataclasses.replace(none, torque_filter_phase="zero"))
    assert not zero_phase_filter(dataclasses.replace(observer_cfg,
                                                     torque_filter_phase="causal"))


def test_contacts_none_is_the_earlier_analysis(model, tables, observer_cfg, rng):
    from softobs.contact.detect import detect
    from softobs.contact.identify import identify

    none = dataclasses.replace(observer_cfg, contact_estimator="none")
    f = np.array([0.0, 0.9, 0.2])
    t, _, est = simulate(model, tables, none, rng, 2.0, const(3.0),
                         [(3, 180.0, f, 0.6, 1.6, 0.05)])
    ca = analyse(model, est, none)
    assert ca.structured is None
    ivs, _ = detect(t, est.tau, threshold=none.contact_threshold, factor=none.contact_factor,
                    release=none.contact_release, min_duration=none.contact_min_duration,
                    skip=none.contact_skip)
    assert [(i.first, i.last) for i in ca.intervals] == [(i.first, i.last) for i in ivs]
    if ivs:
        np.testing.assert_array_equal(ca.identified[0].force, identify(model, est, ivs)[0].force)


def test_cramer_rao_bound_matches_a_monte_carlo_draw(model, tables, rng):
    P = 2.5 * PSI
    local = rim_point(model.radius[3], 200.0)
    f = np.array([0.2, 0.65, -0.15])
    q = contact_equilibrium(model, P, 3, local, f, model.rest)
    # the equilibrium really balances the force
    np.testing.assert_allclose(model.residual(q, P) + model.contact_torque(q, 3, local, f),
                               0.0, atol=1e-9)
    sigma = 5e-5
    b1 = static_bound(model, q, P, 3, local, f, sigma, 1)
    b100 = static_bound(model, q, P, 3, local, f, sigma, 100)
    assert b100.tau_rel_N == pytest.approx(b1.tau_rel_1 / 10)
    assert b1.point_rel_1 < b1.tau_rel_1 / 5                    # 3 unknowns instead of 15
    # Monte Carlo: linearized markers y = C1 dq + e, dq = K^-1 J^T df; the efficient
    # estimate of f from the whitened least squares of the markers
    K = model.stiffness(q, P)
    _, C1 = model.marker_jacobian(q)
    _, Jp = model.points(q, [3], local[None])
    H = C1 @ np.linalg.solve(K, Jp[0].T)                       # dy/df
    E = sigma * rng.standard_normal((4000, C1.shape[0]))
    df = np.linalg.lstsq(H, E.T, rcond=None)[0].T
    np.testing.assert_allclose(df.std(axis=0), b1.force_sd_1, rtol=0.08)
    dtau = (np.linalg.lstsq(C1, E.T, rcond=None)[0].T) @ K.T    # unstructured
    rel = np.sqrt(np.mean(np.sum(dtau ** 2, axis=1))) / np.linalg.norm(Jp[0].T @ f)
    assert rel == pytest.approx(b1.tau_rel_1, rel=0.08)


def test_a_noise_free_record_claims_no_point_force(model, tables):
    """Without noise no test can tell a point force from any other torque: the paper's
    simulated cases keep the observer's torque (flagged), even for a true point force."""
    from types import SimpleNamespace

    T = 480
    q = np.tile(tables.q[2], (T, 1))
    time = np.arange(T) / RATE
    tau = np.zeros((T, model.n))
    on = (time >= 0.8) & (time < 1.4)
    tau[on] = model.contact_torque(tables.q[2], 3, rim_point(model.radius[3], 30.0),
                                   [0.0, 0.7, 0.0])
    est = SimpleNamespace(time=time, q=q, pressure=np.full(T, 3 * PSI),
                          measured=np.ones(T, bool), tau=tau.copy(), tau_raw=tau, q_meas=q)
    se = estimate_contacts(model, est, Settings(skip=0.0, rel_tol=0.0), torque=tau)
    assert se.contacts and all(c.kind == NOT_POINT for c in se.contacts)
    np.testing.assert_array_equal(se.tau, tau)


def test_estimate_writes_structured_and_legacy_columns(tmp_path):
    import pandas as pd
    from click.testing import CliRunner

    from softobs.cli import main
    from softobs.io.results import CONTACT_COLUMNS, STRUCTURED_COLUMNS

    (tmp_path / "s.yaml").write_text(
        "scenario:\n  name: s\n  truth: nonlinear\n  duration: 1.6\n  rate: 240.0\n"
        "  seed: 3\n  pressure: {type: constant, value: 3.0}\n  contacts:\n"
        "    - {disc: 3, rim_deg: 180, force: [0.0, 0.9, 0.0], start: 0.6, end: 1.2, "
        "ramp: 0.03}\n  noise: {markers: 5.0e-5}\n")
    log = tmp_path / "s.csv"
    r = CliRunner().invoke(main, ["simulate", str(tmp_path / "s.yaml"), "-o", str(log),
                                  "--quiet"])
    assert r.exit_code == 0, r.output
    for opt, out in (([], "a"), (["--contacts", "none"], "b")):
        r = CliRunner().invoke(main, ["estimate", str(log), "-o", str(tmp_path / out),
                                      "--quiet", "--forces", *opt])
        assert r.exit_code == 0, r.output
    a = pd.read_csv(tmp_path / "a" / "estimates.csv")
    b = pd.read_csv(tmp_path / "b" / "estimates.csv")
    tau_cols = [c for c in b.columns if c.startswith("tau_")]
    assert [f"tau_observer_{c[4:]}" for c in tau_cols] == [
        c for c in a.columns if c.startswith("tau_observer_")]
    assert not any(c.startswith("tau_observer_") for c in b.columns)
    assert (a.loc[a.time < 0.5, tau_cols].to_numpy() == 0.0).all()     # no contact yet
    assert np.isnan(a.loc[a.time < 0.5, "contact_fy"]).all()
    inside = (a.time > 0.7) & (a.time < 1.1)
    assert abs(np.median(a.loc[inside, "contact_fy"]) - 0.9) < 0.05
    ca = pd.read_csv(tmp_path / "a" / "contacts.csv")
    cb = pd.read_csv(tmp_path / "b" / "contacts.csv")
    assert list(ca.columns) == STRUCTURED_COLUMNS and list(cb.columns) == CONTACT_COLUMNS
    assert list(ca.kind) == ["point"] and list(ca.disc) == [3]
