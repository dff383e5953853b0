"""Ground-truth simulators against closed forms and physics (issue 4).

LPV truth: the paper's cases 1-3 (configs/scenarios/case*.yaml) have closed forms,
since the plant integrates piecewise-constant accelerations. Nonlinear truth: energy
balance without damping, a static equilibrium that stays put, the linear response
K dq = tau to a tiny force, and tau = J^T f. Then the measurement effects, the
determinism of a seed and the scenario validation messages.
"""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from softobs.atomic import csv_bytes
from softobs.errors import ConfigError
from softobs.model.dynamics import Model, rim_point
from softobs.sim.profiles import Envelope, PointForce
from softobs.sim.scenario import load_scenario, parse_scenario, run_scenario
from softobs.sim.simulate import Effects, Truth, measure, sample_times, simulate_nonlinear
from softobs.units import PSI

SCENARIOS = Path(__file__).resolve().parents[1] / "configs" / "scenarios"
SWITCH_TIMES = np.array([0.0, 1.0, 2.0, 3.0])    # cases 1 and 2: 1.5, 2.5, 3.0, 3.5 psi


def cols(df, key, model):
    return df[[f"true_{key}_{c}" for c in model.coord_names]].to_numpy()


def bias_accel(tables):
    """M_j^-1 Theta_j, (K, n): what the LPV plant does at rest (0 up to the solve tol)."""
    return np.einsum("kij,kj->ki", np.linalg.inv(tables.M), tables.Theta)


def lpv_case(n, tables, model):
    df = run_scenario(load_scenario(SCENARIOS / f"case{n}.yaml"), model, tables)
    return (df, df["time"].to_numpy(), cols(df, "q", model), cols(df, "qd", model),
            cols(df, "p", model), cols(df, "tau", model))


# ----------------------------------------------------------------- LPV: the paper's cases
def test_operating_points_are_near_exact_equilibria(tables):
    # the LPV closed forms below carry this tiny bias term; it must stay negligible
    assert np.abs(bias_accel(tables)).max() < 1e-6


def test_case1_sits_at_the_operating_point_of_the_active_subsystem(model, tables):
    df, t, q, qd, p, tau = lpv_case(1, tables, model)
    assert len(t) == 961 and t[-1] == 4.0
    sub = df["true_subsystem"].to_numpy() - 1
    expected = np.searchsorted(SWITCH_TIMES, t, side="right") - 1
    np.testing.assert_array_equal(sub, expected)
    np.testing.assert_allclose(df["pressure"].to_numpy(),
                               np.array([1.5, 2.5, 3.0, 3.5])[expected], rtol=1e-12)
    # q = q_j (up to the equilibrium residual: q_j + 1/2 M_j^-1 Theta_j (t - t_j)^2)
    np.testing.assert_allclose(q, tables.q[sub], rtol=0, atol=1e-7)
    s = (t - SWITCH_TIMES[sub])[:, None]
    a0 = bias_accel(tables)[sub]
    np.testing.assert_allclose(q, tables.q[sub] + 0.5 * a0 * s**2, rtol=0, atol=1e-12)
    np.testing.assert_allclose(qd, a0 * s, rtol=0, atol=1e-12)
    assert np.all(tau == 0.0)
    # the plant's output y = y_j + C1_j (q - q_j): the markers sit at y_j
    m = df[[f"{mk}_{a}" for mk in model.marker_names for a in "xyz"]].to_numpy()
    np.testing.assert_allclose(m, tables.y[sub], rtol=0, atol=1e-8)


def test_case2_velocity_grows_linearly_and_p_is_M_qd(model, tables):
    df, t, q, qd, p, tau = lpv_case(2, tables, model)
    sub = df["true_subsystem"].to_numpy() - 1
    np.testing.assert_array_equal(sub, np.searchsorted(SWITCH_TIMES, t, side="right") - 1)
    s = (t - SWITCH_TIMES[sub])[:, None]
    a = 0.02 + bias_accel(tables)[sub]
    np.testing.assert_allclose(qd, a * s, rtol=0, atol=1e-12)
    np.testing.assert_allclose(qd, np.broadcast_to(0.02 * s, qd.shape), rtol=0, atol=1e-7)
    np.testing.assert_allclose(q, tables.q[sub] + 0.5 * a * s**2, rtol=0, atol=1e-12)
    np.testing.assert_allclose(p, np.einsum("tij,tj->ti", tables.M[sub], qd), rtol=1e-12,
                               atol=1e-20)
    # just before each switch qd = 0.02 (nearly 1 s in); right at it, back to 0
    for k in (239, 479, 719):
        np.testing.assert_allclose(qd[k], 0.02 * 239 / 240, rtol=1e-6)
        np.testing.assert_allclose(qd[k + 1], 0.0, atol=1e-12)


def test_case3_contact_torque_is_M3_a_and_q_quadratic_then_linear(model, tables):
    df, t, q, qd, p, tau = lpv_case(3, tables, model)
    assert np.all(df["true_subsystem"].to_numpy() == 3)
    on = (t >= 2.0) & (t < 4.0)
    assert np.all(tau[~on] == 0.0)
    assert np.all(tau[on] == tau[on][0])                       # a step, constant
    A = np.linalg.solve(tables.M[2], tau[on][0])              # tau = M_3 a
    assert np.all(A <= 0.0) and np.all(A >= -0.015)
    assert np.abs(A).max() > 0.005                             # drawn, not all ~0
    a0 = bias_accel(tables)[2]
    r2, r4 = np.maximum(t - 2.0, 0.0)[:, None], np.maximum(t - 4.0, 0.0)[:, None]
    tt = t[:, None]
    q_cf = tables.q[2] + 0.5 * a0 * tt**2 + 0.5 * A * (r2**2 - r4**2)
    qd_cf = a0 * tt + A * (r2 - r4)
    np.testing.assert_allclose(q, q_cf, rtol=0, atol=1e-11)
    np.testing.assert_allclose(qd, qd_cf, rtol=0, atol=1e-12)
    np.testing.assert_allclose(p, qd @ tables.M[2].T, rtol=1e-12, atol=1e-20)
    # after the contact: linear, q = q(4) + 2 A (t - 4)
    after = t >= 4.0
    k4 = np.nonzero(t == 4.0)[0][0]
    np.testing.assert_allclose(q[after], q[k4] + 2.0 * A * (t[after, None] - 4.0), atol=1e-7)
    np.testing.assert_allclose(np.abs(q - tables.q[2]).max(), 6 * np.abs(A).max(), rtol=1e-3)


# ----------------------------------------------------------------- nonlinear truth
def undamped(model):
    kw = {f.name: getattr(model, f.name) for f in dataclasses.fields(model)}
    kw.update(spring_c=np.zeros_like(model.spring_c), joint_damping=np.zeros(model.n),
              mass_damping=0.0)
    return Model(**kw)


def energy(model, tr):
    T = np.array([model.kinetic(q, qd) for q, qd in zip(tr.q, tr.qd, strict=True)])
    V = np.array([model.potential(q) for q in tr.q])
    return T, V


def zero_pressure(t):
    return np.zeros_like(np.asarray(t, dtype=float))


def test_energy_is_conserved_without_damping(model):
    m0 = undamped(model)
    t = np.linspace(0.0, 0.2, 49)
    tr = simulate_nonlinear(m0, t, zero_pressure, q0=model.rest)   # falls under gravity
    T, V = energy(m0, tr)
    assert T.max() > 1e-3                                          # it really moves
    assert np.abs(tr.q[-1] - tr.q[0]).max() > 0.01
    E = T + V
    assert np.abs(E - E[0]).max() < 1e-6 * T.max()
    np.testing.assert_allclose(tr.p, np.einsum("tij,tj->ti",
                                               [m0.mass_matrix(q) for q in tr.q], tr.qd),
                               rtol=1e-9, atol=1e-15)


def test_damping_dissipates_energy(model):
    t = np.linspace(0.0, 0.2, 49)
    tr = simulate_nonlinear(model, t, zero_pressure, q0=model.rest)
    T, V = energy(model, tr)
    E = T + V
    assert np.all(np.diff(E) <= 1e-9 * T.max())
    assert E[-1] < E[0] - 0.1 * T.max()


STATIC = """
scenario:
  truth: nonlinear
  duration: 0.5
  rate: 240.0
  pressure: {type: constant, value: 3.0}
"""


def test_static_scenario_stays_at_its_equilibrium(model, tables):
    df = run_scenario(parse_scenario(STATIC, "static.yaml"), model)
    q, qd = cols(df, "q", model), cols(df, "qd", model)
    assert len(df) == 121
    np.testing.assert_allclose(q[0], tables.q[2], rtol=0, atol=1e-9)   # the 3 psi point
    assert np.abs(q - q[0]).max() < 1e-8
    assert np.abs(qd).max() < 1e-6
    assert np.all(cols(df, "tau", model) == 0.0)
    np.testing.assert_allclose(df["true_pressure"].to_numpy(), 3.0, rtol=1e-12)


@pytest.fixture(scope="module")
def tiny_force(model, tables):
    """1 mN (+y) on disc 3 opposite the fabric at 3 psi, smoothly on; settled at 1 s."""
    P = tables.pressures[2]
    local = rim_point(model.radius[2], 180.0)
    f = np.array([0.0, 1e-3, 0.0])
    pf = PointForce(2, tuple(local), tuple(f), Envelope(0.0, 10.0, 0.05))
    t = np.linspace(0.0, 1.0, 241)
    tr = simulate_nonlinear(model, t, lambda s: np.full_like(np.asarray(s, float), P), [pf],
                            q0=tables.q[2], breakpoints=pf.envelope.breakpoints)
    return tr, pf, local, f


def test_tiny_force_displacement_is_K_inverse_tau(model, tables, tiny_force):
    tr, _, local, f = tiny_force
    tau = model.contact_torque(tables.q[2], 2, local, f)
    dq_lin = np.linalg.solve(tables.K[2], tau)
    dq = tr.q[-1] - tables.q[2]
    assert np.linalg.norm(dq - dq_lin) < 0.02 * np.linalg.norm(dq_lin)
    assert np.abs(tr.q[-1] - tr.q[-25]).max() < 1e-3 * np.abs(dq_lin).max()   # settled


def test_true_tau_is_J_transpose_f_on_the_true_trajectory(model, tiny_force):
    tr, pf, local, _ = tiny_force
    h = 1e-6
    for k in range(0, tr.time.size, 20):
        q = tr.q[k]
        J = np.empty((3, model.n))                     # FD of the point's position
        for i in range(model.n):
            e = np.zeros(model.n)
            e[i] = h
            xp, _ = model.points(q + e, [2], np.reshape(local, (1, 3)))
            xm, _ = model.points(q - e, [2], np.reshape(local, (1, 3)))
            J[:, i] = (xp[0] - xm[0]) / (2 * h)
        expected = J.T @ pf(tr.time[k])
        np.testing.assert_allclose(tr.tau[k], expected, rtol=0,
                                   atol=1e-7 * max(np.abs(expected).max(), 1e-300))
        assert np.all(tr.tau[k][10:] == 0.0)          # distal to disc 3: thread 3
    assert np.abs(tr.tau[-1]).max() > 1e-5


# ----------------------------------------------------------------- determinism
NOISY = """
scenario:
  truth: nonlinear
  duration: 0.3
  rate: 240.0
  seed: {seed}
  pressure: {{type: ramp, start: 2.9, end: 3.1, t0: 0.0, t1: 0.3}}
  noise: {{markers: 1.0e-4, marker_bias: 1.0e-4, pressure: 0.01, jitter: 1.0e-4}}
  dropouts: {{rate: 5.0, mean_length: 0.03}}
"""


def test_same_seed_gives_identical_csv_bytes(model):
    scen = parse_scenario(NOISY.format(seed=7), "noisy.yaml")
    a = csv_bytes(run_scenario(scen, model), gz=True)
    b = csv_bytes(run_scenario(scen, model), gz=True)
    assert a == b
    c = csv_bytes(run_scenario(parse_scenario(NOISY.format(seed=8), "noisy.yaml"), model),
                  gz=True)
    assert c != a


def test_same_seed_lpv_identical(model, tables):
    scen = load_scenario(SCENARIOS / "case3.yaml")
    assert csv_bytes(run_scenario(scen, model, tables), gz=True) == \
        csv_bytes(run_scenario(scen, model, tables), gz=True)


# ----------------------------------------------------------------- measurement effects
def still_truth(tables, duration=20.0, rate=240.0, j=2, rng=None):
    t = sample_times(duration, rate, 0.0, rng)
    T, n = t.size, tables.n
    q = np.tile(tables.q[j], (T, 1))
    z = np.zeros((T, n))
    return Truth(t, np.full(T, tables.pressures[j]), q, z, z, z)


def test_marker_and_pressure_noise_have_the_requested_std(model, tables, rng):
    tr = still_truth(tables, rng=rng)
    clean = model.markers_batch(tr.q)
    sigma, sigma_p = 1e-4, 0.01 * PSI
    y, P = measure(model, tr, Effects(marker_noise=sigma, pressure_noise=sigma_p), rng)
    e = y - clean
    assert not np.isnan(y).any()
    assert abs(e.std() / sigma - 1.0) < 0.1
    assert abs(e.mean()) < 0.1 * sigma
    assert abs((P - tr.pressure).std() / sigma_p - 1.0) < 0.1
    # independent per axis and marker: every channel has about sigma
    ch = e.reshape(e.shape[0], -1).std(axis=0)
    assert np.all(np.abs(ch / sigma - 1.0) < 0.1)


def test_marker_bias_is_constant_per_marker(model, tables, rng):
    tr = still_truth(tables, duration=1.0, rng=rng)
    clean = model.markers_batch(tr.q)
    y, _ = measure(model, tr, Effects(marker_bias=1e-3), rng)
    e = y - clean
    np.testing.assert_allclose(e, np.broadcast_to(e[0], e.shape), rtol=0, atol=1e-15)
    assert np.abs(e[0]).max() > 1e-4


def test_no_effects_reproduce_the_plant_output(model, tables, rng):
    tr = still_truth(tables, duration=1.0, rng=rng)
    y, P = measure(model, tr, Effects(), rng)
    np.testing.assert_array_equal(y, model.markers_batch(tr.q))
    np.testing.assert_array_equal(P, tr.pressure)


def nan_runs(mask):
    """Lengths of the runs of True in a 1-D boolean array."""
    d = np.diff(np.concatenate([[0], mask.astype(int), [0]]))
    return np.nonzero(d == -1)[0] - np.nonzero(d == 1)[0]


def test_dropouts_produce_nan_stretches(model, tables, rng):
    tr = still_truth(tables, duration=60.0, rng=rng)
    clean = model.markers_batch(tr.q)
    rate, mean = 0.5, 0.2
    y, P = measure(model, tr, Effects(dropout_rate=rate, dropout_mean=mean), rng)
    gaps = np.isnan(y)
    assert not np.isnan(P).any()
    # a marker is lost as a whole: x, y and z together
    assert np.array_equal(gaps.any(axis=2), gaps.all(axis=2))
    lost = gaps[:, :, 0]
    np.testing.assert_array_equal(y[~gaps], clean[~gaps])
    runs = np.concatenate([nan_runs(lost[:, m]) for m in range(model.n_markers)])
    assert runs.size >= model.n_markers * rate * 60 * 0.5          # about 30 per marker
    assert np.median(runs) > 0.05 * 240                             # stretches, not dots
    frac = lost.mean()
    expected = 1.0 - np.exp(-rate * mean)                           # Poisson coverage
    assert 0.5 * expected < frac < 1.5 * expected
    # markers drop out independently
    assert not np.all(lost == lost[:, :1])


def test_jitter_keeps_time_strictly_increasing(rng):
    rate = 240.0
    for jitter in (1e-4, 1e-3, 1.0):          # up to far beyond the sample interval
        t = sample_times(2.0, rate, jitter, rng)
        grid = np.arange(t.size) / rate
        assert t[0] == 0.0 and t.size == 481
        assert np.all(np.diff(t) > 0.0)
        assert np.abs(t - grid).max() <= 0.45 / rate + 1e-15
        assert np.abs(t - grid).max() > 0.0
    t = sample_times(20.0, rate, 1e-4, rng)
    assert abs((t - np.arange(t.size) / rate)[1:].std() / 1e-4 - 1.0) < 0.1


def test_jittered_scenario_log_has_increasing_time(model):
    df = run_scenario(parse_scenario(NOISY.format(seed=3), "noisy.yaml"), model)
    t = df["time"].to_numpy()
    assert np.all(np.diff(t) > 0.0)
    assert np.any(t != np.arange(t.size) / 240.0)
    assert df[[f"{m}_x" for m in model.marker_names]].isna().to_numpy().any()


# ----------------------------------------------------------------- scenario validation
BASE = """
scenario:
  truth: {truth}
  duration: 1.0
  pressure: {{type: constant, value: 3.0}}
{extra}
"""


def scen_text(truth="nonlinear", extra=""):
    return BASE.format(truth=truth, extra=extra)


@pytest.mark.parametrize("extra, pattern", [
    ("  duraton: 2.0", r"scenario\.duraton: unknown key; did you mean 'duration'\?"),
    ("  noise: {marker: 1.0e-4}", r"scenario\.noise\.marker: unknown key; did you mean "
                                  r"'markers'\?"),
    ("  contacts:\n    - {disc: 3, rim_deg: 180, force: [0, 1, 0], start: 0.1, end: 0.5, "
     "ramps: 0.1}", r"scenario\.contacts\[0\]\.ramps: unknown key; did you mean 'ramp'\?"),
])
def test_unknown_key_suggests_the_right_one(extra, pattern):
    with pytest.raises(ConfigError, match=r"^scen\.yaml: " + pattern):
        parse_scenario(scen_text(extra=extra), "scen.yaml")


def test_bad_truth():
    with pytest.raises(ConfigError, match=r"^scen\.yaml: scenario\.truth: expected one of "
                                          r"lpv, nonlinear, got 'lpvv' \(did you mean 'lpv'"):
        parse_scenario(scen_text(truth="lpvv"), "scen.yaml")


def test_missing_truth():
    text = "scenario:\n  duration: 1.0\n  pressure: {type: constant, value: 3.0}\n"
    with pytest.raises(ConfigError, match=r"scenario\.truth"):
        parse_scenario(text, "scen.yaml")


@pytest.mark.parametrize("extra, pattern", [
    ("  contacts:\n    - {disc: 3, rim_deg: 180, force: [0, 1, 0], start: 2.0, end: 1.0}",
     r"scenario\.contacts\[0\]\.end: expected a time after start = 2\.0, got 1\.0"),
    ("  lpv: {contact: {start: 2.0, end: 1.0, accel_max: 0.01}}",
     r"scenario\.lpv\.contact: a contact needs start and end, with end after start"),
])
def test_end_before_start(extra, pattern):
    truth = "lpv" if "lpv:" in extra else "nonlinear"
    with pytest.raises(ConfigError, match=r"^scen\.yaml: " + pattern):
        parse_scenario(scen_text(truth, extra), "scen.yaml")


def test_ramp_end_before_start():
    text = ("scenario:\n  truth: nonlinear\n  duration: 1.0\n"
            "  pressure: {type: ramp, start: 0, end: 1, t0: 1.0, t1: 0.5}\n")
    with pytest.raises(ConfigError, match=r"scenario\.pressure\.t1: expected a time after "
                                          r"t0 = 1\.0, got 0\.5"):
        parse_scenario(text, "scen.yaml")


def test_disc_out_of_range(model):
    extra = "  contacts:\n    - {disc: 9, rim_deg: 180, force: [0, 1, 0], start: 0.2, end: 0.5}"
    scen = parse_scenario(scen_text(extra=extra), "scen.yaml")
    with pytest.raises(ConfigError, match=r"^scen\.yaml: scenario\.contacts\[0\]\.disc: the "
                                          r"robot has discs 1\.\.4, got 9"):
        run_scenario(scen, model)
    extra = extra.replace("disc: 9", "disc: 1")                     # the fixed root
    with pytest.raises(ConfigError, match=r"scenario\.contacts\[0\]\.disc: expected an "
                                          r"integer >= 2, got 1"):
        parse_scenario(scen_text(extra=extra), "scen.yaml")


def test_lpv_subsystem_out_of_range(model, tables):
    scen = parse_scenario(scen_text("lpv", "  lpv: {subsystem: 5}"), "scen.yaml")
    with pytest.raises(ConfigError, match=r"scenario\.lpv\.subsystem: the tables have "
                                          r"subsystems 1\.\.4, got 5"):
        run_scenario(scen, model, tables)


def test_lpv_settings_need_truth_lpv():
    with pytest.raises(ConfigError, match=r"^scen\.yaml: scenario\.lpv: lpv settings need "
                                          r"truth: lpv"):
        parse_scenario(scen_text(extra="  lpv: {subsystem: 2}"), "scen.yaml")


def test_point_forces_need_truth_nonlinear():
    extra = "  contacts:\n    - {disc: 3, rim_deg: 180, force: [0, 1, 0], start: 0.2, end: 0.5}"
    with pytest.raises(ConfigError, match=r"scenario\.contacts: point forces need truth: "
                                          r"nonlinear"):
        parse_scenario(scen_text("lpv", extra), "scen.yaml")


def test_shipped_scenarios_parse():
    for path in sorted(SCENARIOS.glob("*.yaml")):
        scen = load_scenario(path)
        assert scen.duration > 0 and scen.source == str(path)
