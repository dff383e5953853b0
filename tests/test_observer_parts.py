"""Small parts of the observer: settings checks, initial state, gains, timings, messages.

Short noise-free records at an operating point, so each test runs in well under a second
after the kernels are compiled.
"""

import dataclasses
import warnings

import numpy as np
import pytest

from softobs.errors import ConfigError
from softobs.observe.observer import (
    _diverged,
    check_settings,
    gains_array,
    initial_state,
    low_pass,
    run_observer,
    scheme_name,
)


def still_record(model, tables, j=1, T=24, offset=0.0):
    t = np.arange(T) / 240.0
    q = tables.q[j] + offset
    Y = np.tile(model.markers(q).reshape(1, -1, 3), (T, 1, 1))
    return t, np.full(T, tables.pressures[j]), Y, q


@pytest.mark.parametrize("kw", [
    dict(form="literal", parameterization="torque", model="frozen", method="explicit"),
    dict(form="scaled", parameterization="torque", model="frozen", method="explicit"),
    dict(form="scaled", parameterization="acceleration", model="linearized",
         method="implicit"),
    dict(form="scaled", parameterization="acceleration", model="frozen", method="explicit"),
])
def test_well_posed_combinations_are_accepted(observer_cfg, kw):
    check_settings(dataclasses.replace(observer_cfg, **kw))


def test_scheme_names(observer_cfg):
    imp = scheme_name(dataclasses.replace(observer_cfg, method="implicit", substeps=2))
    exp = scheme_name(dataclasses.replace(observer_cfg, method="explicit", substeps=3))
    assert imp.startswith("implicit Euler") and "2 substep(s)" in imp
    assert exp.startswith("explicit Euler") and "3 substep(s)" in exp


def test_gains_array_one_row_per_point(observer_cfg):
    g = gains_array(observer_cfg, len(observer_cfg.gains))
    assert g.shape == (len(observer_cfg.gains), 7)
    g0 = observer_cfg.gains[0]
    np.testing.assert_array_equal(g[0], [g0.k1, g0.k2, g0.k3, g0.k4, g0.k5, g0.k6, g0.L])
    with pytest.raises(ConfigError, match=r"expected 3 gain sets .* got 4"):
        gains_array(observer_cfg, 3)


def test_initial_state_from_the_first_measurement(model, tables, observer_cfg):
    cfg = dataclasses.replace(observer_cfg, initial_q="measurement", initial_qd=(0.1,) * 15)
    q_first = tables.q[2] + 0.01
    q0, qd0 = initial_state(cfg, model, tables, 1, q_first)
    np.testing.assert_array_equal(q0, q_first)
    np.testing.assert_array_equal(qd0, np.full(15, 0.1))
    q0, _ = initial_state(cfg, model, tables, 1, None)             # nothing measured yet
    np.testing.assert_array_equal(q0, tables.q[1])
    q0, _ = initial_state(dataclasses.replace(cfg, initial_q="operating_point"), model,
                          tables, 3, q_first)
    np.testing.assert_array_equal(q0, tables.q[3])
    q0, _ = initial_state(dataclasses.replace(cfg, initial_q="rest"), model, tables, 3,
                          q_first)
    np.testing.assert_array_equal(q0, model.rest)
    # run_observer passes the first measured sample, not the first sample
    t, P, Y, q = still_record(model, tables, offset=0.003)
    Y = Y.copy()
    Y[:2] = np.nan
    est = run_observer(model, tables, dataclasses.replace(cfg, measurement="linear",
                                                          initial_qd=0.0), t, P, Y)
    np.testing.assert_allclose(est.q[0], est.q_meas[2], rtol=0, atol=1e-15)
    assert not est.measured[:2].any() and est.measured[2:].all()


def test_timings_are_durations(model, tables, observer_cfg):
    t, P, Y, _ = still_record(model, tables)
    est = run_observer(model, tables, observer_cfg, t, P, Y)
    assert set(est.timings) == {"measurement_s", "observer_loop_s", "torques_s"}
    for v in est.timings.values():
        assert 0.0 <= v < 120.0


def test_low_pass_without_a_time_constant_is_a_copy():
    x = np.arange(6.0).reshape(3, 2)
    t = np.array([0.0, 0.1, 0.3])
    for tau_f in (0.0, -1.0):
        with warnings.catch_warnings():
            warnings.simplefilter("error")              # no division by a zero tau_f
            y = low_pass(t, x, tau_f)
        np.testing.assert_array_equal(y, x)
        assert y is not x
    y = low_pass(t, x, 0.1)
    a1 = 1 - np.exp(-1.0)
    np.testing.assert_allclose(y[1], x[0] + a1 * (x[1] - x[0]), rtol=1e-12)


def test_divergence_messages_name_the_cause(observer_cfg):
    lit = dataclasses.replace(observer_cfg, form="literal")
    exp = dataclasses.replace(observer_cfg, form="scaled", method="explicit")
    imp = dataclasses.replace(observer_cfg, form="scaled", method="implicit")
    assert "use form: scaled" in str(_diverged(lit, 1.5, 9))
    msg = str(_diverged(exp, 1.5, 9))
    assert "more substeps" in msg and "at t = 1.5 s (sample 10)" in msg
    assert "check the gains" in str(_diverged(imp, 2.0, 0))


def test_the_first_samples_set_the_start(model, tables, observer_cfg):
    """Initial q^ from the first sample's subsystem (or its first measurement), and in the
    torque form p^ = M_j0 qdot^ at the start; p^ is M_j qdot^ throughout."""
    T = 12
    t = np.arange(T) / 240.0
    P = np.full(T, tables.pressures[2])
    P[0] = tables.pressures[1]                                     # sample 0 in subsystem 1
    Q = tables.q[2] + 1e-4 * np.arange(T)[:, None]                 # every sample different
    Y = model.markers_batch(Q)
    qd0 = np.linspace(0.01, 0.02, 15)
    base = dataclasses.replace(observer_cfg, measurement="linear", initial_qd=tuple(qd0))
    est = run_observer(model, tables, dataclasses.replace(base, initial_q="operating_point"),
                       t, P, Y)
    assert est.subsystem[0] == 1 and est.subsystem[1] == 2
    np.testing.assert_array_equal(est.q[0], tables.q[1])
    est = run_observer(model, tables, dataclasses.replace(base, initial_q="measurement"),
                       t, P, Y)
    np.testing.assert_array_equal(est.q[0], est.q_meas[0])
    torque = dataclasses.replace(base, form="scaled", parameterization="torque",
                                 model="frozen", method="explicit", initial_q="operating_point")
    est = run_observer(model, tables, torque, t, P, Y)
    np.testing.assert_allclose(est.p[0], tables.M[1] @ qd0, rtol=1e-12)
    for k in range(T):
        np.testing.assert_allclose(est.p[k], tables.M[est.subsystem[k]] @ est.qd[k],
                                   rtol=1e-9, atol=1e-15)
