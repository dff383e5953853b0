"""softobs calibrate: recovery of known parameters, priors, outliers and bad input."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from softobs.calibrate.config import DEFAULT_PRIOR, parse_calibration
from softobs.calibrate.fit import equilibrium, fit
from softobs.calibrate.holds import Hold, find_holds
from softobs.calibrate.lab import perturb_robot
from softobs.calibrate.parameters import ParameterSpace, robot_yaml
from softobs.calibrate.run import _outlier_warnings
from softobs.cli import main
from softobs.config.parse import SpringSpec, load_robot_config, parse_robot_config
from softobs.errors import ConfigError
from softobs.io.logs import log_from_arrays
from softobs.model.dynamics import rim_point
from softobs.resources import shipped
from softobs.units import PSI

STATIC = ("springs", "joint_stiffness", "rest", "markers")
SIGMA = 5e-6          # m, standard error of a hold mean


@pytest.fixture(scope="module")
def nominal():
    """The reference robot plus a spring from thread point to thread point: its length
    is the inextensible thread's whatever the pose, so no data can see its stiffness."""
    cfg = load_robot_config(shipped("configs", "robot.yaml"))
    dead = SpringSpec(origin_deg=0.0, insertion_deg=0.0, stiffness=500.0, damping=0.0)
    springs = tuple(pair + (dead,) for pair in cfg.springs)
    return dataclasses.replace(cfg, springs=springs)


def _holds(space, theta, rng, pressures_psi, loads=(), log=0, q0=None):
    out = []
    q = space.model.rest if q0 is None else q0
    for P in pressures_psi:
        q = equilibrium(space, theta, P * PSI, loads, q, steps=3)
        y = space.model.markers(q) if not np.any(theta) else _markers(space, theta, q)
        y = y + SIGMA * rng.standard_normal(y.shape)
        out.append(Hold(log, 0.0, 1.0, 400, P * PSI, y, np.full(y.shape, SIGMA), loads))
    return out


def _markers(space, theta, q):
    from softobs.model import kernels

    local = np.ascontiguousarray(space.static_arrays(theta)[4])
    x, _ = kernels.points(q, space.model.lengths, space.model.marker_disc, local)
    return x.reshape(-1)


@pytest.fixture(scope="module")
def synthetic(nominal):
    """Holds of a lab robot: a free sweep and three known loads (equilibria + noise)."""
    lab = perturb_robot(nominal, np.random.default_rng(3))
    truth = ParameterSpace(lab, STATIC, DEFAULT_PRIOR)
    zero = np.zeros(truth.size)
    rng = np.random.default_rng(0)
    r = nominal.discs[1].radius
    loads = [((1, rim_point(r, 180), np.array([0.0, 0.3, 0.0])),),
             ((2, rim_point(r, 90), np.array([0.25, 0.0, 0.0])),),
             ((3, rim_point(r, 180), np.array([0.0, -0.21, -0.21])),)]
    holds = _holds(truth, zero, rng, [0.0, 1.2, 2.4, 3.5])
    for i, ld in enumerate(loads):
        holds += _holds(truth, zero, rng, [0.6, 3.0], ld, log=i + 1)
    space = ParameterSpace(nominal, STATIC, DEFAULT_PRIOR)
    # the true offsets in the nominal space's units
    nom, val = space.nominal_values(), truth.values(zero)
    is_log = np.array([g in ("springs", "joint_stiffness") for g in space.group])
    with np.errstate(divide="ignore", invalid="ignore"):      # damping: not in STATIC
        true_theta = np.where(is_log, np.log(np.abs(val) / np.abs(nom)), val - nom)
    return space, holds, true_theta, truth, fit(space, holds)


def test_recovers_known_parameters_within_reported_sd(synthetic):
    space, holds, true_theta, _, res = synthetic
    z = (res.theta - true_theta)[res.fit_idx] / res.sd[res.fit_idx]
    assert np.all(np.abs(z) < 3.5), dict(zip(np.array(space.names)[res.fit_idx], z, strict=True))
    assert np.mean(np.abs(z) < 1.0) > 0.6          # about 68 % for a calibrated sd
    # the well-determined ones are determined: joint stiffness and rest pose of thread 1
    for name in ("kq beta1", "rest alpha1", "rest beta1"):
        i = space.names.index(name)
        assert res.sd[i] < 0.1 * space.sd[i]
        assert abs(res.theta[i] - true_theta[i]) < 3 * res.sd[i]
    assert np.all(res.weights == 1.0)
    assert np.median(res.marker_rms_after) < 3 * SIGMA < np.median(res.marker_rms_before)


def test_unidentifiable_parameter_stays_at_prior(synthetic):
    space, holds, _, _, res = synthetic
    for t in (1, 2, 3):
        i = space.names.index(f"k pair{t} 0deg")
        assert abs(res.theta[i]) < 1e-6                          # the nominal value
        assert res.sd[i] == pytest.approx(space.sd[i], rel=1e-3)   # the prior's spread


def test_free_hold_with_unexpected_contact_is_left_out(synthetic, nominal):
    space, holds, _, truth, _ = synthetic
    rng = np.random.default_rng(5)
    r = nominal.discs[1].radius
    hidden = ((2, rim_point(r, 180), np.array([0.0, 0.5, 0.0])),)
    bad = _holds(truth, np.zeros(truth.size), rng, [2.4], hidden)[0]
    bad = dataclasses.replace(bad, loads=(), t0=5.0, t1=6.5)       # "free", says the file
    all_holds = holds + [bad]
    res = fit(space, all_holds)
    assert res.weights[-1] == 0.0 and np.all(res.weights[:-1] == 1.0)
    cal = parse_calibration("calibration:\n  logs:\n" + "".join(
        f"    - log: l{i}.csv\n" for i in range(4)))
    warnings = _outlier_warnings(cal, all_holds, res)
    assert len(warnings) == 1 and "l0.csv" in warnings[0] and "5.0-6.5 s" in warnings[0]
    assert "unexpected contact" in warnings[0]


def test_robot_yaml_round_trip(nominal):
    lab = perturb_robot(nominal, np.random.default_rng(1))
    back = parse_robot_config(robot_yaml(lab, "header\nlines"))
    for a, b in zip(back.springs, lab.springs, strict=True):
        assert [s.stiffness for s in a] == pytest.approx([s.stiffness for s in b], rel=1e-9)
    assert back.rest == pytest.approx(lab.rest, rel=1e-9)
    assert back.mass_damping == pytest.approx(lab.mass_damping)
    for a, b in zip(back.markers, lab.markers, strict=True):
        assert a.position == pytest.approx(b.position, rel=1e-9, abs=1e-15)


def test_find_holds_on_a_step_log(nominal):
    space = ParameterSpace(nominal, STATIC, DEFAULT_PRIOR)
    m = space.model
    t = np.arange(0, 6.0, 1 / 240)
    P = np.where(t < 3.0, 1.0, 2.0) * PSI
    qa = equilibrium(space, np.zeros(space.size), 1.0 * PSI, (), m.rest)
    qb = equilibrium(space, np.zeros(space.size), 2.0 * PSI, (), qa)
    # an exponential settling after the step
    w = np.where(t < 3.0, 0.0, 1.0 - np.exp(-(t - 3.0) / 0.05))
    Y = np.array([m.markers((1 - wk) * qa + wk * qb) for wk in w])
    Y += 5e-5 * np.random.default_rng(2).standard_normal(Y.shape)
    log = log_from_arrays(t, P, Y.reshape(t.size, -1, 3), m.marker_names)
    holds = find_holds(log, m)
    assert len(holds) == 2
    assert holds[0].t1 < 3.0 < 3.3 < holds[1].t0
    assert np.abs(holds[1].y - m.markers(qb)).max() < 2e-5


# ------------------------------------------------------------------ bad input: CLI
def _free_log(path, nominal, names=None, duration=2.0):
    """A constant-pressure log of the nominal robot (one static hold)."""
    space = ParameterSpace(nominal, STATIC, DEFAULT_PRIOR)
    q = equilibrium(space, np.zeros(space.size), 1.5 * PSI, (), space.model.rest)
    y = space.model.markers(q)
    t = np.arange(0, duration, 1 / 240)
    rng = np.random.default_rng(0)
    cols = {"time": t, "pressure": np.full(t.size, 1.5)}
    for i, name in enumerate(names or nominal.marker_names):
        for a, axis in enumerate("xyz"):
            cols[f"{name}_{axis}"] = y[3 * i + a] + 5e-5 * rng.standard_normal(t.size)
    pd.DataFrame(cols).to_csv(path, index=False)


def _run(tmp_path, cal_text, robot_text=None, extra=()):
    (tmp_path / "CAL.yaml").write_text(cal_text)
    args = ["calibrate", str(tmp_path / "CAL.yaml"), "-o", str(tmp_path / "out" / "cal.yaml"),
            *extra]
    if robot_text:
        (tmp_path / "robot.yaml").write_text(robot_text)
        args += ["--robot", str(tmp_path / "robot.yaml")]
    res = CliRunner().invoke(main, args)
    return res


def _assert_one_error(res, tmp_path, *words):
    assert res.exit_code == 1, res.output
    errors = [ln for ln in res.output.splitlines() if ln.startswith("Error:")]
    assert len(errors) == 1, res.output
    for w in words:
        assert w in errors[0], errors[0]
    assert not (tmp_path / "out").exists()


def test_missing_log_is_one_error(tmp_path, nominal):
    res = _run(tmp_path, "calibration:\n  logs:\n    - log: nowhere.csv.gz\n",
               robot_yaml(nominal))
    _assert_one_error(res, tmp_path, "nowhere.csv.gz", "file not found", "check the path",
                      "logs[0]", "relative paths are taken from the calibration file's folder")


def test_load_on_missing_disc_is_one_error(tmp_path, nominal):
    _free_log(tmp_path / "a.csv", nominal)
    res = _run(tmp_path, "calibration:\n  logs:\n    - log: a.csv\n      loads:\n"
               "        - {disc: 7, rim_deg: 180, force: [0, -0.3, 0], start: 0, end: 2}\n",
               robot_yaml(nominal))
    _assert_one_error(res, tmp_path, "loads[0].disc", "discs 1..4", "7")


def test_log_of_another_robot_is_one_error(tmp_path, nominal):
    _free_log(tmp_path / "a.csv", nominal, names=[f"q{i}" for i in range(7)])
    res = _run(tmp_path, "calibration:\n  logs:\n    - log: a.csv\n", robot_yaml(nominal))
    _assert_one_error(res, tmp_path, "a.csv", "m1")


def test_too_little_data_is_one_error(tmp_path, nominal):
    _free_log(tmp_path / "a.csv", nominal)
    res = _run(tmp_path, "calibration:\n  logs:\n    - log: a.csv\n", robot_yaml(nominal))
    _assert_one_error(res, tmp_path, "too little data", "1 static hold")


def test_calibration_file_errors_name_the_place(tmp_path):
    with pytest.raises(ConfigError, match=r"calibration.parameters\[0\]"):
        parse_calibration("calibration:\n  logs: [{log: a.csv}]\n  parameters: [sprigs]\n",
                          "CAL.yaml")
    with pytest.raises(ConfigError, match=r"calibration.logs\[0\].loads\[0\]"):
        parse_calibration("calibration:\n  logs:\n    - log: a.csv\n      loads:\n"
                          "        - {disc: 3, force: [0, 1, 0], start: 0, end: 1}\n",
                          "CAL.yaml")
    cal = parse_calibration("calibration:\n  logs:\n    - log: sub/a.csv\n      loads:\n"
                            "        - {disc: 3, rim_deg: 90, force: [0, 1, 0], start: 0, "
                            "end: 1}\n  prior: {springs: 0.2}\n", str(tmp_path / "CAL.yaml"))
    assert cal.logs[0].path == str(tmp_path / "sub" / "a.csv")
    assert cal.logs[0].loads[0].disc == 3 and cal.prior["springs"] == 0.2
    assert cal.parameters == ("springs", "joint_stiffness", "rest", "damping", "markers")


def test_cli_writes_a_config_every_command_accepts(tmp_path, nominal):
    cfg = load_robot_config(shipped("configs", "robot.yaml"))
    space = ParameterSpace(cfg, STATIC, DEFAULT_PRIOR)
    m = space.model
    levels = [0.0, 1.2, 2.4, 3.5]
    t = np.arange(0, 2.0 * len(levels), 1 / 240)
    k = np.minimum((t // 2.0).astype(int), len(levels) - 1)
    qs, q = [], m.rest
    for P in levels:
        q = equilibrium(space, np.zeros(space.size), P * PSI, (), q)
        qs.append(q)
    Y = np.array([m.markers(qs[i]) for i in k])
    Y += 5e-5 * np.random.default_rng(1).standard_normal(Y.shape)
    cols = {"time": t, "pressure": np.array(levels)[k]}
    for i, name in enumerate(m.marker_names):
        for a, axis in enumerate("xyz"):
            cols[f"{name}_{axis}"] = Y[:, 3 * i + a]
    pd.DataFrame(cols).to_csv(tmp_path / "sweep.csv", index=False)
    res = _run(tmp_path, "calibration:\n  logs:\n    - log: sweep.csv\n"
               "  parameters: [joint_stiffness, rest, markers]\n",
               extra=("--report", str(tmp_path / "out" / "report")))
    assert res.exit_code == 0, res.output
    # the --report page and every figure it shows
    page = (tmp_path / "out" / "report" / "index.html").read_text()
    shown = re.findall(r"<img[^>]* src=['\"]([^'\"]+)['\"]", page)
    assert shown and all((tmp_path / "out" / "report" / src).is_file() for src in shown)
    out = parse_robot_config((tmp_path / "out" / "cal.yaml").read_text())
    assert np.abs(np.array(out.rest) - cfg.rest).max() < 0.01
    assert out.springs[0] == cfg.springs[0]            # not listed: nominal
    import json

    rep = json.loads((tmp_path / "out" / "calibration.json").read_text())
    for p in rep["parameters"]:                        # the truth is the nominal robot
        assert abs(p["estimate"] - p["nominal"]) < 4.0 * p["sd"] + 1e-12, p
    assert rep["fit"]["holds"] == len(levels)
    names = {p["name"] for p in rep["parameters"]}
    assert {"kq beta1", "rest psi3", "m7 z"} <= names
    assert all({"nominal", "estimate", "sd"} <= set(p) for p in rep["parameters"])
