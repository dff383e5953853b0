"""The switched sliding-mode observer (issue 5, MODEL.md 6)."""

import dataclasses

import numpy as np
import pytest
from click.testing import CliRunner

from softobs.cli import main
from softobs.errors import ComputationError, ConfigError
from softobs.observe.observer import low_pass, run_observer
from softobs.sim.profiles import Envelope, PointForce, Table
from softobs.sim.scenario import parse_scenario, run_scenario
from softobs.sim.simulate import Effects, measure, sample_times, simulate_lpv, simulate_nonlinear
from softobs.units import PSI


def settings(cfg, **kw):
    gains = {k: kw.pop(k) for k in ("L", "k1", "k2") if k in kw}
    if gains:
        kw["gains"] = tuple(dataclasses.replace(g, **gains) for g in cfg.gains)
    return dataclasses.replace(cfg, **kw)


@pytest.fixture(scope="module")
def lpv_log(tables):
    """Noise-free LPV trajectory with a constant acceleration in subsystem 3."""
    t = sample_times(1.5, 240.0, 0.0, None)
    truth = simulate_lpv(tables, t, Table((0.0,), (3.0 * PSI,)), subsystem=2,
                         acceleration=np.full(tables.n, 0.02))
    return truth


@pytest.fixture(scope="module")
def contact_log(model):
    """A short noise-free nonlinear contact log: 1 N on disc 3 from 0.3 s to 1.3 s."""
    t = sample_times(1.8, 240.0, 0.0, None)
    f = PointForce(2, (0.0, 0.032, 0.0), (0.0, 1.0, 0.0), Envelope(0.3, 1.3, 0.05))
    truth = simulate_nonlinear(model, t, Table((0.0,), (3.0 * PSI,)), [f],
                               breakpoints=f.envelope.breakpoints)
    Y, P = measure(model, truth, Effects(), np.random.default_rng(0))
    return truth, Y, P


def markers_of(truth, model):
    return truth.markers if truth.markers is not None else model.markers_batch(truth.q)


# ----------------------------------------------------------------- structure
def test_acceleration_and_torque_parameterizations_agree_for_frozen_model(model, tables,
                                                                          observer_cfg,
                                                                          lpv_log):
    """MODEL.md 6.2: with a frozen Theta both forms are the same observer."""
    base = settings(observer_cfg, model="frozen", measurement="linear", method="explicit",
                    substeps=3, L=2000.0, torque_filter=0.0, initial_qd=0.05)
    Y = markers_of(lpv_log, model)
    a = run_observer(model, tables, base, lpv_log.time, lpv_log.pressure, Y)
    b = run_observer(model, tables, dataclasses.replace(base, parameterization="torque"),
                     lpv_log.time, lpv_log.pressure, Y)
    np.testing.assert_allclose(b.q, a.q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(b.qd, a.qd, rtol=0, atol=1e-9)
    scale = np.abs(a.tau).max()
    assert scale > 0
    np.testing.assert_allclose(b.tau, a.tau, rtol=0, atol=1e-9 * scale)


def test_implicit_scheme_converges_exactly_without_chattering(model, tables, observer_cfg,
                                                              lpv_log):
    cfg = settings(observer_cfg, model="frozen", measurement="linear", L=2000.0,
                   torque_filter=0.0)
    Y = markers_of(lpv_log, model)
    est = run_observer(model, tables, cfg, lpv_log.time, lpv_log.pressure, Y)
    late = lpv_log.time > 0.3
    assert np.abs(est.q - lpv_log.q)[late].max() < 1e-9
    # the implicit Euler lag of a constant acceleration is a h / 2 = 4e-5 rad/s
    assert np.abs(est.qd - lpv_log.qd)[late].max() < 1e-4
    explicit = run_observer(model, tables, dataclasses.replace(cfg, method="explicit",
                                                               substeps=4),
                            lpv_log.time, lpv_log.pressure, Y)
    # explicit Euler chatters: its error is orders of magnitude larger
    assert np.abs(explicit.q - lpv_log.q)[late].max() > 100 * np.abs(est.q - lpv_log.q)[late].max()
    assert "implicit" in est.scheme and "explicit" in explicit.scheme


def test_literal_form_diverges_with_a_clear_cause(model, tables, observer_cfg, lpv_log):
    cfg = settings(observer_cfg, form="literal", parameterization="torque", model="frozen",
                   measurement="linear", method="explicit", substeps=4, L=2000.0,
                   initial_q=0.5)
    with pytest.raises(ComputationError, match=r"diverged at t = .*literal.*form: scaled"):
        run_observer(model, tables, cfg, lpv_log.time, lpv_log.pressure,
                     markers_of(lpv_log, model))


@pytest.mark.parametrize("kw, match", [
    (dict(form="literal", parameterization="acceleration"), "parameterization: torque"),
    (dict(parameterization="torque", model="linearized", method="explicit"), "stiff loop"),
    (dict(parameterization="torque", model="frozen", method="implicit"), "method: explicit"),
])
def test_ill_posed_combinations_are_refused(model, tables, observer_cfg, lpv_log, kw, match):
    with pytest.raises(ConfigError, match=match):
        run_observer(model, tables, settings(observer_cfg, **kw), lpv_log.time,
                     lpv_log.pressure, markers_of(lpv_log, model))


def test_frozen_model_is_blind_to_a_sustained_contact(model, tables, observer_cfg,
                                                      contact_log):
    """MODEL.md 6: frozen tau^ -> 0 in steady contact; linearized and nonlinear see it."""
    truth, Y, P = contact_log
    steady = (truth.time > 0.8) & (truth.time < 1.3)
    rms = np.sqrt(np.mean(truth.tau[steady] ** 2))
    err = {}
    for name in ("frozen", "linearized", "nonlinear"):
        cfg = settings(observer_cfg, model=name, torque_filter=0.0, L=200.0)
        est = run_observer(model, tables, cfg, truth.time, P, Y)
        err[name] = np.sqrt(np.mean((est.tau - truth.tau)[steady] ** 2)) / rms
    assert err["frozen"] > 0.9            # sees (almost) nothing
    assert err["nonlinear"] < 0.05        # noise-free: the full model is right
    assert err["linearized"] < 0.3        # first-order model error only
    assert err["nonlinear"] < err["linearized"] < err["frozen"]


def test_nonlinear_and_linear_measurement_agree_at_the_operating_point(model, tables,
                                                                       observer_cfg):
    q = tables.q[1]
    Y = np.tile(model.markers(q).reshape(1, -1, 3), (5, 1, 1))
    t = np.arange(5) / 240.0
    P = np.full(5, tables.pressures[1])
    for meas in ("linear", "nonlinear"):
        est = run_observer(model, tables, settings(observer_cfg, measurement=meas), t, P, Y)
        np.testing.assert_allclose(est.q_meas, np.tile(q, (5, 1)), atol=1e-9)


def test_switching_keeps_velocity_continuous_and_hysteresis_delays_it(model, tables,
                                                                      observer_cfg):
    t = np.arange(481) / 240.0
    P = np.interp(t, [0, 2], [1.5 * PSI, 3.5 * PSI])
    Y = np.tile(model.markers(tables.q[0]).reshape(1, -1, 3), (t.size, 1, 1))
    plain = run_observer(model, tables, observer_cfg, t, P, Y)
    hyst = run_observer(model, tables, dataclasses.replace(observer_cfg,
                                                           hysteresis_pa=0.2 * PSI), t, P, Y)
    first = np.argmax(plain.subsystem == 1)
    assert np.argmax(hyst.subsystem == 1) > first
    assert plain.subsystem[-1] == hyst.subsystem[-1] == 3
    # qdot^ and q^ do not jump at the switch
    assert np.abs(plain.qd[first] - plain.qd[first - 1]).max() < 1e-3
    assert np.abs(plain.q[first] - plain.q[first - 1]).max() < 1e-3


def test_initial_estimate_options(model, tables, observer_cfg, lpv_log):
    Y = markers_of(lpv_log, model)
    for q0, expected in (("operating_point", tables.q[2]), ("rest", model.rest),
                         (0.5, np.full(model.n, 0.5))):
        est = run_observer(model, tables, settings(observer_cfg, initial_q=q0, initial_qd=5.0),
                           lpv_log.time, lpv_log.pressure, Y)
        np.testing.assert_array_equal(est.q[0], expected)
        np.testing.assert_array_equal(est.qd[0], np.full(model.n, 5.0))


def test_missing_markers_drop_rows_or_mark_samples_unmeasured(model, tables, observer_cfg,
                                                              lpv_log):
    Y = markers_of(lpv_log, model).copy()
    Y[100:140, 6] = np.nan          # one marker out: still determined (18 rows >= 15)
    Y[200:230, 1:4] = np.nan        # three out: 12 rows < 15, not determined
    cfg = settings(observer_cfg, model="frozen", measurement="linear", L=2000.0)
    est = run_observer(model, tables, cfg, lpv_log.time, lpv_log.pressure, Y)
    assert est.measured[100:140].all()
    assert not est.measured[200:230].any() and est.measured[230:].all()
    assert np.isnan(est.q_meas[200:230]).all()
    np.testing.assert_allclose(est.q_meas[100:140], lpv_log.q[100:140], atol=1e-9)
    # no correction in the gap: the pose is held, and the markers bring it back
    np.testing.assert_array_equal(est.q[200:230], np.tile(est.q[199], (30, 1)))
    assert np.abs(est.q - lpv_log.q)[300:].max() < 1e-6


def test_low_pass_is_exact_for_irregular_steps():
    t = np.array([0.0, 0.1, 0.15, 0.4, 1.0])
    x = np.ones((5, 1))
    x[0] = 0.0
    y = low_pass(t, x, 0.2)
    np.testing.assert_allclose(y[:, 0], [0.0, *(1 - np.exp(-t[1:] / 0.2))], rtol=1e-12)


# ----------------------------------------------------------------- command line
SHORT = """
scenario:
  name: short
  truth: nonlinear
  duration: 2.8
  rate: 240.0
  seed: 7
  pressure: {type: constant, value: 3.0}
  contacts:
    - {disc: 3, rim_deg: 180, force: [0.0, 1.0, 0.0], start: 1.2, end: 1.8, ramp: 0.05}
  noise: {markers: 5.0e-5}
  dropouts: {rate: 0.5, mean_length: 0.05}
"""


@pytest.fixture(scope="module")
def cli_files(tmp_path_factory, model):
    d = tmp_path_factory.mktemp("cli")
    scen = parse_scenario(SHORT, str(d / "short.yaml"))
    df = run_scenario(scen, model)
    df.to_csv(d / "short.csv", index=False)
    df.drop(columns=["pressure"]).to_csv(d / "markers.csv", index=False)
    df[["time", "pressure"]].iloc[::2].to_csv(d / "pressure.csv", index=False)
    r = CliRunner().invoke(main, ["precompute", "-o", str(d / "t.npz"), "--quiet"])
    assert r.exit_code == 0, r.output
    return d


def run(args):
    return CliRunner().invoke(main, args, catch_exceptions=False)


def test_estimate_writes_the_results_folder_deterministically(cli_files):
    d = cli_files
    outs = []
    for k in range(2):
        out = d / f"res{k}"
        r = run(["estimate", str(d / "short.csv"), "--tables", str(d / "t.npz"), "-o",
                 str(out), "--quiet"])
        assert r.exit_code == 0, r.output
        outs.append(out)
    names = sorted(p.name for p in outs[0].iterdir())
    assert names == ["columns.json", "contacts.csv", "estimates.csv", "manifest.json",
                     "markers.csv", "summary.json"]
    for name in ("estimates.csv", "markers.csv", "contacts.csv", "columns.json"):
        assert (outs[0] / name).read_bytes() == (outs[1] / name).read_bytes()
    import json

    s = [json.loads((o / "summary.json").read_text()) for o in outs]
    for x in s:
        x.pop("timings")
    assert s[0] == s[1]
    assert s[0]["contacts"] >= 1 and "tau" in s[0]["errors_vs_truth"]
    assert sum(s[0]["missing_marker_samples"].values()) > 0


def test_estimate_refuses_to_overwrite_without_force(cli_files):
    d = cli_files
    out = d / "res_force"
    assert run(["estimate", str(d / "short.csv"), "--tables", str(d / "t.npz"), "-o", str(out),
                "--quiet"]).exit_code == 0
    before = (out / "estimates.csv").read_bytes()
    r = CliRunner().invoke(main, ["estimate", str(d / "short.csv"), "--tables",
                                  str(d / "t.npz"), "-o", str(out), "--quiet"])
    assert r.exit_code == 1 and r.output.startswith("Error: ") and "--force" in r.output
    assert (out / "estimates.csv").read_bytes() == before


def test_separate_pressure_file_is_interpolated_never_extrapolated(cli_files):
    d = cli_files
    r = run(["estimate", str(d / "markers.csv"), "--pressure", str(d / "pressure.csv"),
             "--tables", str(d / "t.npz"), "-o", str(d / "res_p"), "--quiet"])
    # the pressure file (every other sample) ends before the last marker sample
    import pandas as pd

    last_p = pd.read_csv(d / "pressure.csv")["time"].iloc[-1]
    last_m = pd.read_csv(d / "markers.csv")["time"].iloc[-1]
    if last_p < last_m:
        assert r.exit_code == 1 and "hold-pressure" in r.output
        r = run(["estimate", str(d / "markers.csv"), "--pressure", str(d / "pressure.csv"),
                 "--hold-pressure", "--tables", str(d / "t.npz"), "-o", str(d / "res_p"),
                 "--quiet"])
    assert r.exit_code == 0, r.output
    est = pd.read_csv(d / "res_p" / "estimates.csv")
    np.testing.assert_allclose(est["pressure"], 3.0, atol=1e-6)


def test_estimate_rejects_tables_of_another_robot(cli_files, tmp_path):
    d = cli_files
    from tests.conftest import CONFIGS

    robot = (CONFIGS / "robot.yaml").read_text().replace("mass_damping: 30.0",
                                                        "mass_damping: 20.0")
    assert "mass_damping: 20.0" in robot
    other = tmp_path / "robot2.yaml"
    other.write_text(robot)
    r = CliRunner().invoke(main, ["estimate", str(d / "short.csv"), "--tables", str(d / "t.npz"),
                                  "--robot", str(other), "-o", str(tmp_path / "o"), "--quiet"])
    assert r.exit_code == 1
    assert r.output.count("\n") == 1 and "robot.mass_damping" in r.output
    assert not (tmp_path / "o").exists()


def test_contacts_are_identified_and_forces_written_when_asked(cli_files):
    """contacts.csv names the disc and the force; --forces adds it per sample."""
    import pandas as pd

    d = cli_files
    out = d / "res_forces"
    r = run(["estimate", str(d / "short.csv"), "--tables", str(d / "t.npz"), "-o", str(out),
             "--forces", "--quiet"])
    assert r.exit_code == 0, r.output
    ct = pd.read_csv(out / "contacts.csv")
    assert len(ct) == 1
    row = ct.iloc[0]
    assert row["disc"] == 3 and row["point"].startswith("rim")
    assert row["force"] == pytest.approx(1.0, rel=0.2)
    assert row["fy"] == pytest.approx(1.0, rel=0.2) and row["confidence"] > 0.5
    est = pd.read_csv(out / "estimates.csv")
    f = est[["contact_fx", "contact_fy", "contact_fz"]]
    inside = (est["time"] > 1.5) & (est["time"] < 1.8)
    assert f[inside].notna().all().all() and f[est["time"] < 1.0].isna().all().all()
    assert np.median(f["contact_fy"][inside]) == pytest.approx(1.0, rel=0.2)
