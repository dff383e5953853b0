"""Baselines (momentum observer, EKF, inversion, RTS), the gain rule and the benchmark."""

import dataclasses
import math

import numpy as np
import pandas as pd
import pytest

from softobs.app.benchmark import (
    Case,
    contact_windows,
    grid_points,
    run_benchmark,
    score,
    verdict,
)
from softobs.errors import ConfigError
from softobs.io.logs import log_from_arrays
from softobs.observe import tune as tune_mod
from softobs.observe.baselines import METHODS, method_options, run_method, with_gains
from softobs.observe.observer import Estimate, run_observer
from softobs.sim.profiles import Envelope, PointForce, Table
from softobs.sim.simulate import Effects, measure, sample_times, simulate_lpv, simulate_nonlinear
from softobs.units import PSI


@pytest.fixture(scope="module")
def contact_truth(model):
    """Nonlinear truth: 1 N on disc 3 from 0.4 s to 1.4 s at 3 psi, 1.8 s at 240 Hz."""
    t = sample_times(1.8, 240.0, 0.0, None)
    f = PointForce(2, (0.0, 0.032, 0.0), (0.0, 1.0, 0.0), Envelope(0.4, 1.4, 0.05))
    return simulate_nonlinear(model, t, Table((0.0,), (3.0 * PSI,)), [f],
                              breakpoints=f.envelope.breakpoints)


@pytest.fixture(scope="module")
def noisy(model, contact_truth):
    Y, P = measure(model, contact_truth, Effects(marker_noise=5e-5), np.random.default_rng(1))
    return Y, P


@pytest.fixture(scope="module")
def lpv_truth(tables):
    """LPV truth in subsystem 3 with a step contact torque from 0.3 s (noise-free)."""
    t = sample_times(1.5, 240.0, 0.0, None)
    tau = tables.M[2] @ np.full(tables.n, -0.01)

    def torque(tt):
        return tau * (tt >= 0.3)

    return simulate_lpv(tables, t, Table((0.0,), (3.0 * PSI,)), subsystem=2, torque_fn=torque,
                        events=(0.3,))


def lpv_cfg(cfg):
    return with_gains(dataclasses.replace(cfg, model="frozen", measurement="linear"),
                      L=2000.0, torque_filter=0.0)


def rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


# ----------------------------------------------------------------------------- interface
@pytest.mark.parametrize("method", METHODS)
def test_every_method_returns_an_estimate(method, model, tables, observer_cfg, contact_truth,
                                          noisy):
    Y, P = noisy
    e = run_method(method, model, tables, observer_cfg, contact_truth.time, P, Y)
    T, n = contact_truth.q.shape
    assert isinstance(e, Estimate)
    for name in ("q", "qd", "p", "tau", "tau_raw", "q_meas"):
        assert getattr(e, name).shape == (T, n), name
    assert e.markers.shape == Y.shape
    assert e.subsystem.shape == e.measured.shape == e.cond.shape == (T,)
    assert e.scheme.startswith(method) and "\n" not in e.scheme
    assert e.timings["total_s"] > 0
    assert np.all(np.isfinite(e.tau))
    # every method sees the contact: the steady torque within 25 % (RMS) at 0.05 mm noise
    steady = (contact_truth.time > 0.8) & (contact_truth.time < 1.4)
    err = rms((e.tau - contact_truth.tau)[steady]) / rms(contact_truth.tau[steady])
    assert err < 0.25, (method, err)


def test_smo_is_the_observer(model, tables, observer_cfg, contact_truth, noisy):
    Y, P = noisy
    a = run_method("smo", model, tables, observer_cfg, contact_truth.time, P, Y)
    b = run_observer(model, tables, observer_cfg, contact_truth.time, P, Y)
    np.testing.assert_array_equal(a.tau, b.tau)
    c = run_method("smo", model, tables, observer_cfg, contact_truth.time, P, Y,
                   options={"L": 50.0, "torque_filter": 0.1})
    d = run_observer(model, tables, with_gains(observer_cfg, L=50.0, torque_filter=0.1),
                     contact_truth.time, P, Y)
    np.testing.assert_array_equal(c.tau, d.tau)


def test_unknown_method_or_option_is_refused():
    with pytest.raises(ConfigError, match="unknown method"):
        method_options("ukf")
    with pytest.raises(ConfigError, match="unknown option 'gain'"):
        method_options("ekf", {"gain": 1.0})
    assert method_options("momentum", {"K_O": 7.0})["K_O"] == 7.0


# ----------------------------------------------------------------------------- methods
def test_momentum_residual_is_a_first_order_filter_of_the_torque(model, tables, observer_cfg,
                                                                 lpv_truth):
    """Frozen LPV model, exact data: r -> tau with time constant 1/K_O."""
    cfg = lpv_cfg(observer_cfg)
    K_O = 20.0
    e = run_method("momentum", model, tables, cfg, lpv_truth.time, lpv_truth.pressure,
                   lpv_truth.markers, options={"K_O": K_O})
    t = lpv_truth.time
    late = t > 0.3 + 8.0 / K_O
    assert rms((e.tau - lpv_truth.tau)[late]) < 1e-3 * rms(lpv_truth.tau[late])
    # one time constant after the step: about 1 - 1/e of it (the differentiator adds lag)
    k = np.searchsorted(t, 0.3 + 1.0 / K_O)
    frac = (e.tau[k] @ lpv_truth.tau[k]) / (lpv_truth.tau[k] @ lpv_truth.tau[k])
    assert 0.4 < frac < 0.75


def test_ekf_and_rts_on_the_lpv_model(model, tables, observer_cfg, lpv_truth):
    cfg = lpv_cfg(observer_cfg)
    args = (model, tables, cfg, lpv_truth.time, lpv_truth.pressure, lpv_truth.markers)
    late = lpv_truth.time > 0.6
    ref = rms(lpv_truth.tau[late])
    for m in ("ekf", "rts"):
        e = run_method(m, *args, options={"q_tau": 1e-4})
        assert rms((e.tau - lpv_truth.tau)[late]) < 0.02 * ref, m
        np.testing.assert_allclose(e.q, lpv_truth.q, atol=1e-5)


def test_ekf_keeps_going_through_dropouts(model, tables, observer_cfg, contact_truth):
    """Fewer than five markers: the observer holds; the EKF updates with what is left."""
    Y, P = measure(model, contact_truth, Effects(marker_noise=5e-5), np.random.default_rng(2))
    Y = Y.copy()
    gap = (contact_truth.time > 0.9) & (contact_truth.time < 1.1)
    Y[gap, 2:5] = np.nan                                    # 4 markers left: 12 rows < 15
    e = run_method("ekf", model, tables, observer_cfg, contact_truth.time, P, Y)
    assert not e.measured[gap].any() and e.measured[~gap].all()
    assert np.all(np.isfinite(e.tau))
    steady = (contact_truth.time > 0.8) & (contact_truth.time < 1.4)
    err = rms((e.tau - contact_truth.tau)[steady]) / rms(contact_truth.tau[steady])
    assert err < 0.25


def test_smoother_beats_filter_and_inversion_sees_a_static_contact(model, tables,
                                                                  observer_cfg,
                                                                  contact_truth, noisy):
    Y, P = noisy
    args = (model, tables, observer_cfg, contact_truth.time, P, Y)
    sel = contact_truth.time > 0.3
    err = {m: rms((run_method(m, *args).tau - contact_truth.tau)[sel]) for m in ("ekf", "rts")}
    assert err["rts"] < 0.8 * err["ekf"]
    # noise-free inversion: exact up to the Savitzky-Golay bias
    Y0, P0 = measure(model, contact_truth, Effects(), np.random.default_rng(0))
    e = run_method("inversion", model, tables, observer_cfg, contact_truth.time, P0, Y0,
                   options={"window": 0.05})
    steady = (contact_truth.time > 0.6) & (contact_truth.time < 1.3)
    assert rms((e.tau - contact_truth.tau)[steady]) < 0.01 * rms(contact_truth.tau[steady])


def test_inversion_handles_irregular_samples(model, tables, observer_cfg, contact_truth,
                                             noisy):
    Y, P = noisy
    t = contact_truth.time.copy()
    t[1:-1] += 0.3 / 240.0 * np.sin(np.arange(1, t.size - 1))
    e = run_method("inversion", model, tables, observer_cfg, t, P, Y)
    assert np.all(np.isfinite(e.tau))


# ----------------------------------------------------------------------------- tune
def test_noise_floors_are_measured(rng):
    t = np.arange(2000) / 240.0
    smooth = 0.05 * np.sin(2 * np.pi * 0.7 * t)[:, None, None] * np.ones((1, 7, 3))
    Y = smooth + 1e-4 * rng.standard_normal(smooth.shape)
    Y[100:130, 3] = np.nan
    assert tune_mod.marker_noise_floor(Y) == pytest.approx(1e-4, rel=0.1)
    P = 2e4 + 3e3 * np.sin(t) + 50.0 * rng.standard_normal(t.size)
    assert tune_mod.pressure_noise_floor(P) == pytest.approx(50.0, rel=0.1)
    q = np.column_stack([np.sin(t), 0.01 * rng.standard_normal(t.size)])
    s = tune_mod.q_noise_floor(q, np.ones(t.size, bool))
    assert s[0] < 1e-4 and s[1] == pytest.approx(0.01, rel=0.1)


def test_tune_reports_its_choice(model, tables, observer_cfg, contact_truth, noisy):
    Y, P = noisy
    log = log_from_arrays(contact_truth.time, P, Y, model.marker_names)
    cfg, rep = tune_mod.tune(model, tables, observer_cfg, log)
    assert rep["sigma_markers_m"] == pytest.approx(5e-5, rel=0.15)
    assert all(g.L == rep["L"] for g in cfg.gains) and cfg.torque_filter == rep[
        "torque_filter_s"]
    h = rep["sample_time_s"]
    assert rep["torque_filter_s"] == pytest.approx(
        rep["sigma_tau_nm"] * math.sqrt(h / tune_mod.RULE["q_tau"]))
    assert rep["L"] == pytest.approx(tune_mod.RULE["safety"] * rep["jerk_bound"])
    assert rep["jerk_bound"] == max(rep["jerk_bound_data"], rep["jerk_bound_pressure"],
                                    rep["jerk_bound_contact"])
    assert "sigma_tau" in rep["why"] and 0.02 < rep["torque_filter_s"] < 0.2
    # more noise: a longer filter
    Y4, P4 = measure(model, contact_truth, Effects(marker_noise=2e-4), np.random.default_rng(3))
    _, rep4 = tune_mod.tune(model, tables, observer_cfg,
                            log_from_arrays(contact_truth.time, P4, Y4, model.marker_names))
    assert rep4["torque_filter_s"] == pytest.approx(4 * rep["torque_filter_s"], rel=0.2)
    with pytest.raises(ValueError, match="unknown rule parameter"):
        tune_mod.tune(model, tables, observer_cfg, log, gain=2.0)


# ----------------------------------------------------------------------------- benchmark
def _case(t, tau, q=None):
    n = tau.shape[1]
    q = np.zeros_like(tau) if q is None else q
    log = log_from_arrays(t, np.full(t.size, 2e4), np.zeros((t.size, 7, 3)),
                          [f"m{i}" for i in range(1, 8)])
    return Case("toy", "shipped", "nonlinear", math.nan, log, q, np.zeros((t.size, n)), tau)


def test_score_definitions():
    t = np.arange(0, 4, 0.01)
    tau = np.zeros((t.size, 2))
    tau[(t >= 1.0) & (t < 3.0)] = [0.03, -0.04]
    assert contact_windows(t, tau) == [(100, 300)]
    lag = 0.1
    est_tau = np.zeros_like(tau)
    est_tau[(t >= 1.0 + lag) & (t < 3.0 + lag)] = [0.036, -0.048]    # 20 % overshoot
    est_tau[t < 0.7] = 0.001
    Est = dataclasses.make_dataclass("E", ["q", "qd", "tau"])
    s = score(Est(np.zeros_like(tau), np.zeros_like(tau), est_tau), _case(t, tau))
    assert s["convergence"] == pytest.approx(lag)
    assert s["overshoot"] == pytest.approx(0.2)
    # free motion: from 0.5 s (SKIP), 0.25 s away from the contact: 0.50-0.75 s (26
    # samples) and 3.24-3.99 s (76); the estimate is 0.001 on 20 of them (t < 0.7 s)
    assert s["false_tau"] == pytest.approx(0.001 * math.sqrt(20 / 102))
    assert len(grid_points({"a": (1, 2), "b": (3, 4, 5)})) == 6


def test_verdict_says_plainly_when_the_goal_is_missed():
    rows = []
    for name in ("contact", "ramp_free", "experiment"):
        for m, e in (("smo", 5.0), ("momentum", 4.0), ("ekf", 3.0), ("inversion", 2.5),
                     ("rts", 2.0)):
            rows.append({"scenario": name, "method": m, "rmse_tau": e * 1e-3})
    lines, table = verdict(pd.DataFrame(rows))
    assert lines[0].startswith("**Goal not met.**") and len(table) == 3
    assert any("ekf has 3 mN m" in x for x in lines)
    good = pd.DataFrame([{"scenario": "contact", "method": m, "rmse_tau": e}
                         for m, e in (("smo", 1.0), ("ekf", 2.0), ("rts", 0.9))])
    lines, _ = verdict(good)
    assert lines == ["**Goal met** on every shipped nonlinear scenario."]


def test_run_benchmark_quick_writes_the_report(tmp_path):
    df = run_benchmark(["case3"], tmp_path, methods=["smo", "inversion"], quick=True)
    assert set(df.method) == {"smo", "inversion", "smo_default", "smo_rule", "smo_contacts"}
    text = (tmp_path / "RESULTS.md").read_text()
    assert "| case3 |" in text and "softobs tune" in text
    assert "| limit | 4 |" in text                     # the Cramer-Rao rows
    assert (tmp_path / "methods.csv").exists()
    with pytest.raises(ValueError, match="unknown scenario"):
        run_benchmark(["nope"], tmp_path, quick=True)
