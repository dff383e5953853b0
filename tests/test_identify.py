"""Contact isolation and identification (softobs.contact.identify).

Synthetic torque records tau = J_p(q)^T f at a 3-psi operating point first: noise-free
ones must be explained exactly (disc, point and force to < 1 %), the nested structure of
the chain (no torque distal to the contact disc) must isolate the disc, and with white
noise the confidence and the uncertainty must behave as the noise says. Then one
nonlinear simulation through the default observer, detection and identification.
"""

import numpy as np
import pytest

from softobs.contact.detect import Interval, detect
from softobs.contact.identify import (
    Candidates,
    NoiseModel,
    centred_mean,
    correlation_time,
    grow_interval,
    identify,
    identify_interval,
    model_correlation,
    noise_model,
    point_candidates,
    rim_candidates,
    steady_core,
)
from softobs.model.dynamics import rim_point

RATE = 240.0


@pytest.fixture(scope="module")
def q3(tables):
    """The 3-psi operating point (the third of 1.5, 2.5, 3.0, 3.5 psi)."""
    return tables.q[2].copy()


def record(model, q, disc0, local, force, T=240, envelope=None):
    """time (T,), q (T, n), tau (T, n) of a constant contact and the whole-record interval."""
    time = np.arange(T) / RATE
    tau1 = model.contact_torque(q, disc0, local, force)
    env = np.ones(T) if envelope is None else envelope(time)
    tau = env[:, None] * tau1[None, :]
    iv = Interval(float(time[0]), float(time[-1]), float(np.abs(tau).max()), 0, 0, T - 1)
    return time, np.tile(q, (T, 1)), tau, iv


def angle_deg(a, b):
    c = np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b))
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


SIGMA = np.full(15, 1e-3)       # N m per coordinate, white


# ----------------------------------------------------------------------- structure
@pytest.mark.parametrize("disc", [2, 3, 4])
def test_a_force_gives_torque_only_proximal_to_its_disc(model, q3, disc):
    local = rim_point(model.radius[disc - 1], 123.0)
    tau = model.contact_torque(q3, disc - 1, local, [0.3, -0.5, 0.8])
    k = 5 * (disc - 1)
    assert np.all(tau[k:] == 0.0)
    assert np.abs(tau[k - 5:k]).max() > 1e-3           # the last proximal thread feels it


def test_only_the_line_of_action_matters(model, q3):
    # rigid chain of revolute joints: sliding the point along f leaves tau unchanged, so
    # the contact point is identifiable only through the candidate (rim) constraint
    R, _ = model.frames(q3)
    f = np.array([0.4, -0.7, 0.5])
    p = rim_point(model.radius[2], 200.0)
    shifted = p + 0.02 * (R[2].T @ f)                   # f in the disc-3 frame
    np.testing.assert_allclose(model.contact_torque(q3, 2, shifted, f),
                               model.contact_torque(q3, 2, p, f), rtol=0, atol=1e-14)


# ----------------------------------------------------------------------- noise-free: exact
@pytest.mark.parametrize("disc, theta, force", [
    (2, 137.3, (0.6, -0.9, 0.7)),
    (3, 251.8, (-1.2, 0.4, 0.9)),
    (4, 42.6, (0.2, 1.1, -0.8)),
    (4, 180.0, (0.0, 1.0, 0.0)),
])
def test_noise_free_contact_is_recovered_exactly(model, q3, disc, theta, force):
    local = rim_point(model.radius[disc - 1], theta)
    time, Q, tau, iv = record(model, q3, disc - 1, local, force)
    ce = identify_interval(model, time, Q, tau, iv, SIGMA)
    f = np.asarray(force)
    assert ce.disc == disc
    assert np.linalg.norm(ce.force - f) < 0.01 * np.linalg.norm(f)
    assert abs(ce.magnitude - np.linalg.norm(f)) < 0.01 * np.linalg.norm(f)
    assert abs((ce.rim_deg - theta + 180) % 360 - 180) < 0.2
    x_true, _ = model.points(q3, [disc - 1], local[None])
    assert np.linalg.norm(ce.point_world - x_true[0]) < 1e-4
    assert ce.chi2 < 1e-2 and ce.confidence > 0.99
    # per-sample forces: the same force at every sample
    np.testing.assert_allclose(ce.per_sample_force, np.tile(ce.force, (len(time), 1)),
                               rtol=0, atol=1e-6)
    row = ce.row()
    assert set(row) >= {"disc", "point", "fx", "fy", "fz", "force", "confidence"}
    assert row["disc"] == disc and row["force"] == pytest.approx(ce.magnitude)


def test_centre_and_given_candidates(model, q3):
    f = (0.5, 0.3, -0.9)
    time, Q, tau, iv = record(model, q3, 2, model.centroid[2], f)
    ce = identify_interval(model, time, Q, tau, iv, SIGMA)
    assert ce.disc == 3 and ce.rim_deg is None and ce.label == "centre"
    np.testing.assert_allclose(ce.force, f, rtol=0, atol=1e-6)
    pts = point_candidates(model, [{"disc": 2, "rim_deg": 90.0, "name": "a"},
                                   {"disc": 3, "position": [0.0, 0.016, 0.0], "name": "b"},
                                   {"disc": 3, "rim_deg": 100.0, "name": "c"},
                                   {"disc": 4, "rim_deg": 270.0}])
    assert not pts.grid and rim_candidates(model).grid
    ce = identify_interval(model, time, Q, tau, iv, SIGMA, candidates=pts)
    assert ce.label == "b" and ce.disc == 3 and ce.row()["point"] == "b"
    assert ce.alt_label == "c" and ce.point_confidence > 0.9       # the answer is a point
    with pytest.raises(ValueError, match="movable disc"):
        point_candidates(model, [{"disc": 1, "rim_deg": 0.0}])
    with pytest.raises(ValueError, match="movable disc"):
        rim_candidates(model, discs=[5])
    with pytest.raises(ValueError, match="one entry"):
        Candidates(np.array([1]), np.zeros((2, 3)), np.array([0.0]), ("x",))


# ----------------------------------------------------------------------- isolation
@pytest.mark.parametrize("disc", [2, 3, 4])
def test_nested_discs_are_told_apart(model, q3, disc, rng):
    # the distal coordinates of a proximal contact read zero (up to noise), which no
    # rim force on a distal disc reproduces, and a distal contact drives coordinates
    # no proximal disc reaches: every other disc is far worse in chi^2
    local = rim_point(model.radius[disc - 1], 300.0)
    time, Q, tau, iv = record(model, q3, disc - 1, local, (0.3, 0.5, -0.4))
    tau = tau + SIGMA * rng.standard_normal(tau.shape)
    ce = identify_interval(model, time, Q, tau, iv, SIGMA)
    assert ce.disc == disc
    others = [c for d, c in ce.disc_chi2.items() if d != disc]
    assert min(others) > 20 * max(ce.chi2, ce.dof)
    assert ce.confidence > 0.75 and ce.disc_probability[disc] > 0.999
    assert ce.chi2 < 3 * ce.dof                      # consistent with the noise


def test_force_along_a_thread_at_its_attachment_is_ambiguous(model, q3):
    # documented limit: at O_4 (disc 4, rim 0) a force along thread 3 has a line of action
    # through O_3 and O_4, i.e. through every axis of thread 3: the same torques as on
    # disc 3 at its rim 0 (O_3). The confidence says so.
    _, o = model.frames(q3)
    u = (o[3] - o[2]) / np.linalg.norm(o[3] - o[2])
    t3 = model.contact_torque(q3, 2, rim_point(model.radius[2], 0.0), u)
    t4 = model.contact_torque(q3, 3, rim_point(model.radius[3], 0.0), u)
    np.testing.assert_allclose(t3, t4, rtol=0, atol=1e-12)
    time, Q, tau, iv = record(model, q3, 3, rim_point(model.radius[3], 0.0), u)
    ce = identify_interval(model, time, Q, tau, iv, SIGMA)
    assert ce.confidence < 0.05


def test_an_in_plane_force_has_two_rim_points(model, q3):
    # its line of action lies in the disc plane and crosses the rim twice: both points
    # explain the torques exactly, and point_confidence says so
    R, _ = model.frames(q3)
    r = model.radius[2]
    p = rim_point(r, 60.0)
    d = np.array([0.6, -0.8, 0.0])                          # in the disc-3 plane
    c = model.centroid[2]
    other = p - 2.0 * ((p - c) @ d) * d
    theta2 = np.degrees(np.arctan2(other[0] / r, 1.0 - other[1] / r)) % 360.0
    time, Q, tau, iv = record(model, q3, 2, p, R[2] @ d)
    ce = identify_interval(model, time, Q, tau, iv, SIGMA)
    assert ce.disc == 3
    np.testing.assert_allclose(ce.force, R[2] @ d, atol=1e-3)
    found = (ce.rim_deg, ce.alt_rim_deg)

    def near(a, b):
        return abs((a - b + 180.0) % 360.0 - 180.0) <= 0.5

    assert any(near(a, 60.0) for a in found) and any(near(a, theta2) for a in found)
    assert ce.point_confidence < 0.05
    # tilt the force out of the plane and the tie breaks
    time, Q, tau, iv = record(model, q3, 2, p, R[2] @ (d + [0.0, 0.0, 0.5]))
    ce = identify_interval(model, time, Q, tau, iv, SIGMA)
    assert abs(ce.rim_deg - 60.0) < 0.2 and ce.point_confidence > 0.9


def test_confidence_falls_as_the_noise_grows(model, q3, rng):
    local = rim_point(model.radius[2], 75.0)
    time, Q, tau, iv = record(model, q3, 2, local, (0.1, -0.15, 0.1))
    e = rng.standard_normal(tau.shape)
    conf = []
    for s in (0.5, 2.0, 8.0, 32.0):
        sigma = s * SIGMA
        ce = identify_interval(model, time, Q, tau + sigma * e, iv, sigma)
        conf.append(ce.confidence)
    assert all(a > b for a, b in zip(conf[:-1], conf[1:], strict=True)), conf
    assert conf[0] > 0.9 and conf[-1] < 0.5


# ----------------------------------------------------------------------- uncertainty
def test_uncertainty_scales_with_the_noise_floor(model, q3):
    local = rim_point(model.radius[3], 210.0)
    time, Q, tau, iv = record(model, q3, 3, local, (0.8, 0.2, -0.6))
    a = identify_interval(model, time, Q, tau, iv, SIGMA)
    b = identify_interval(model, time, Q, tau, iv, 3.0 * SIGMA)
    np.testing.assert_allclose(b.force_cov_point, 9.0 * a.force_cov_point, rtol=1e-9)
    np.testing.assert_allclose(b.force_std, 3.0 * a.force_std, rtol=0.05)
    assert b.magnitude_std == pytest.approx(3.0 * a.magnitude_std, rel=0.05)
    # a mean over correlated noise is worth fewer samples: N_eff = W / tau_c
    c = identify_interval(model, time, Q, tau, iv, NoiseModel(np.diag(SIGMA ** 2), 0.1))
    assert c.info["n_eff"] == pytest.approx(len(time) / RATE / 0.1)
    np.testing.assert_allclose(c.force_cov_point,
                               a.force_cov_point * len(time) / c.info["n_eff"], rtol=1e-9)


def test_reported_sigma_matches_the_scatter_over_noise_draws(model, q3, rng):
    local = rim_point(model.radius[2], 160.0)
    f = np.array([0.7, -0.4, 0.6])
    time, Q, tau, iv = record(model, q3, 2, local, f, T=120)
    sigma = 5.0 * SIGMA
    est = [identify_interval(model, time, Q, tau + sigma * rng.standard_normal(tau.shape),
                             iv, sigma) for _ in range(40)]
    F = np.array([e.force for e in est])
    scatter = F.std(axis=0)
    reported = np.median([e.force_std for e in est], axis=0)
    np.testing.assert_allclose(scatter, reported, rtol=0.35)
    assert all(e.disc == 3 for e in est)
    np.testing.assert_allclose(F.mean(axis=0), f, rtol=0, atol=3 * scatter.max())


def test_noise_model_pieces(model, q3, rng):
    R = model_correlation(model, q3, 3 * 6894.757)
    np.testing.assert_allclose(np.diag(R), 1.0)
    np.testing.assert_allclose(R, R.T, atol=1e-12)
    # AR(1) noise: integrated autocorrelation time dt (1 + rho) / (1 - rho)
    rho, T = 0.8, 20000
    x = np.zeros((T, 3))
    e = rng.standard_normal((T, 3))
    for k in range(1, T):
        x[k] = rho * x[k - 1] + e[k]
    t = np.arange(T) / RATE
    tc = correlation_time(t, x, np.ones(T, bool))
    assert tc == pytest.approx((1 + rho) / (1 - rho) / RATE, rel=0.15)
    nm = NoiseModel(np.eye(3), 0.0)
    np.testing.assert_allclose(nm.mean_cov(1.0, 50), np.eye(3) / 50)
    assert NoiseModel(np.eye(3), 0.2).n_eff(1.0, 240) == pytest.approx(5.0)
    assert NoiseModel(np.eye(3), 0.2).n_eff(0.1, 24) == 1.0


# ----------------------------------------------------------------------- windows
def test_centred_mean_has_no_lag():
    t = np.arange(200) / RATE
    x = np.column_stack([t, t ** 2])
    y = centred_mean(t, x, 0.1)
    np.testing.assert_allclose(y[20:-20, 0], t[20:-20], atol=1e-12)


def test_steady_core_skips_rise_overshoot_and_tail():
    T = 400
    k = np.arange(T)
    level = np.where(k < 40, k / 40, 1.0) + np.where((k >= 40) & (k < 90), 0.8, 0.0)
    level = np.where(k >= 320, 0.0, level)
    core = steady_core(level[:, None] * np.array([[30.0, -10.0, 5.0]]), 0.5, tol=0.05)
    assert not core[:38].any() and not core[40:90].any()     # the rise and the overshoot
    assert core[90:320].all() and not core[320:].any()       # the plateau, not the tail


def test_a_late_interval_grows_back_over_the_contact(model, q3):
    # detection on the filtered torque can catch only the tail of a contact: the
    # zero-lag smoothed raw torque shows where it is
    from softobs.sim.profiles import Envelope
    env = Envelope(1.0, 2.2, 0.05)
    local = rim_point(model.radius[2], 40.0)
    time, Q, tau, _ = record(model, q3, 2, local, (0.3, 0.3, 0.3), T=720, envelope=env)
    late = Interval(2.15, 2.25, 0.0, 0, int(2.15 * RATE), int(2.25 * RATE))
    g = grow_interval(time, tau, late, SIGMA)
    assert 0.85 < g.start < 1.05 and 2.2 < g.end < 2.4      # +- the smoothing half-width
    ce = identify_interval(model, time, Q, tau, late, SIGMA)
    assert ce.disc == 3 and ce.start == 2.15                 # reports the detected times
    np.testing.assert_allclose(ce.force, (0.3, 0.3, 0.3), atol=3e-3)
    ce0 = identify_interval(model, time, Q, tau, late, SIGMA, grow=None)
    assert np.linalg.norm(ce0.force - 0.3) > np.linalg.norm(ce.force - 0.3)


# ----------------------------------------------------------------------- end to end
def test_simulated_contact_through_the_observer(model, tables, observer_cfg, rng):
    from softobs.observe.observer import run_observer
    from softobs.sim.profiles import Envelope, PointForce, Table
    from softobs.sim.simulate import Effects, measure, sample_times, simulate_nonlinear

    t = sample_times(2.6, RATE, 0.0, rng)
    P = Table((0.0,), (3 * 6894.757,))
    local = rim_point(model.radius[2], 140.0)
    force = np.array([-0.5, 0.6, 0.4])
    pf = PointForce(2, tuple(local), tuple(force), Envelope(0.8, 2.0, 0.05))
    truth = simulate_nonlinear(model, t, P, [pf], breakpoints=pf.envelope.breakpoints)
    y, p = measure(model, truth, Effects(marker_noise=5e-5), rng)
    est = run_observer(model, tables, observer_cfg, t, p, y)
    intervals, _ = detect(t, est.tau, factor=6.0)
    hit = [iv for iv in intervals if iv.end > 0.8 and iv.start < 2.05]
    assert len(hit) == 1
    (ce,) = identify(model, est, hit)
    assert ce.disc == 3
    assert abs(ce.magnitude / np.linalg.norm(force) - 1) < 0.1
    assert angle_deg(ce.force, force) < 10.0
    assert ce.confidence > 0.8
    assert ce.info["samples"] > 0.5 * RATE                   # a steady core of > 0.5 s
    nm = noise_model(model, est, hit)
    assert nm.floor.shape == (15,) and 0.005 < nm.correlation_time < 0.2
