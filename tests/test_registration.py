"""Registration to the root disc by base markers, and the marker-residual check (issue 15).

The units on arrays check the transform against known truth (a random rotation and
shift, exact without noise). The acceptance rows run one short simulated contact log,
made here with a robot that has three base markers on a plate on disc 1, through the
pipeline and the command line: re-expressed in a tracker's frame (rotated 110 deg,
shifted 1.2 m), on a moving base (drifting 5 deg and 20 mm), with no base markers
declared, with two labels swapped, in the wrong unit, and as Motive and Vicon exports.
"""

import dataclasses
import json

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from scipy.spatial.transform import Rotation

from softobs.cli import main
from softobs.errors import DataError
from softobs.io import registration as rg
from softobs.units import PSI
from tests.conftest import CONFIGS

# ------------------------------------------------------------------ units on arrays
PLATE = np.array([[0.021, 0.034, -0.010], [-0.017, 0.027, -0.008], [0.004, -0.012, -0.013]])


def _pose(rng):
    return Rotation.random(random_state=rng).as_matrix(), rng.normal(0.0, 1.0, 3)


def test_rigid_fit_recovers_a_known_transform(rng):
    R, t = _pose(rng)
    y = PLATE @ R.T + t
    Rf, tf = rg.rigid_fit(PLATE, y[None])
    assert np.allclose(Rf[0], R, atol=1e-12) and np.allclose(tf[0], t, atol=1e-12)
    assert np.isclose(np.linalg.det(Rf[0]), 1.0)


def test_rigid_fit_never_returns_a_reflection(rng):
    R, t = _pose(rng)
    mirrored = (PLATE * [1, 1, -1]) @ R.T + t           # no rotation maps PLATE onto it
    Rf, _ = rg.rigid_fit(PLATE, mirrored[None])
    assert np.isclose(np.linalg.det(Rf[0]), 1.0)


def test_collinear():
    assert rg.collinear(PLATE[:2])
    assert rg.collinear(np.outer([0.0, 1.0, 2.5], [0.01, 0.02, 0.0]))
    assert not rg.collinear(PLATE)


def test_window_line_is_exact_for_a_linear_drift_up_to_the_ends():
    t = np.linspace(0.0, 2.0, 201)
    x = 0.3 + 0.7 * t
    x_gap = x.copy()
    x_gap[50:60] = np.nan
    out = rg.window_line(x_gap[:, None], t, 41)[:, 0]
    assert np.allclose(out, x, atol=1e-12)


def _series(rng, T=600, moving=False, noise=1e-4, rate=240.0):
    time = np.arange(T) / rate
    R0, t0 = _pose(rng)
    s = time / time[-1] if moving else np.zeros(T)
    R = Rotation.from_matrix(R0) * Rotation.from_rotvec(np.radians(5.0) * s[:, None]
                                                        * np.array([[0.0, 0.6, 0.8]]))
    t = t0 + 0.02 * s[:, None] * np.array([[1.0, 0.0, 0.0]])
    y = np.einsum("tij,kj->tki", R.as_matrix(), PLATE) + t[:, None]
    return time, y + noise * rng.standard_normal(y.shape), R.as_matrix(), t


def test_still_base_is_one_transform_even_where_markers_are_missing(rng):
    time, y, R, t = _series(rng)
    y[100:140, 1] = np.nan                              # two base markers left there
    reg = rg.register(PLATE, y, time)
    assert not reg.moving and reg.valid.all() and reg.skipped == 0
    assert np.allclose(reg.rotation, R[0], atol=2e-3)
    assert np.allclose(reg.translation, t[0], atol=5e-5)
    assert 0.3e-4 < reg.noise_m < 3e-4                # the 1e-4 m noise, measured
    # still: the same transform at every sample, so the gap has one too
    assert np.array_equal(reg.rotation[120], reg.rotation[0])


def test_moving_base_is_tracked_and_samples_without_base_are_skipped(rng):
    time, y, R, t = _series(rng, moving=True)
    y[300:310, 0] = np.nan
    reg = rg.register(PLATE, y, time)
    assert reg.moving and reg.skipped == 10 and not reg.valid[300:310].any()
    ok = reg.valid
    ang = Rotation.from_matrix(np.swapaxes(reg.rotation[ok], 1, 2) @ R[ok]).magnitude()
    assert np.degrees(ang).max() < 0.3                 # of a 5 deg drift
    assert np.abs(reg.translation[ok] - t[ok]).max() < 2e-4   # of a 20 mm drift
    info = rg.summary(reg)
    assert abs(info["max_rotation_change_deg"] - 5.0) < 0.3
    assert abs(info["max_translation_change_m"] - 0.02) < 1e-3


def test_apply_and_to_tracker_invert_each_other(rng):
    time, y, R, t = _series(rng, moving=True)
    reg = rg.register(PLATE, y, time)
    x = rng.normal(0.0, 0.1, (len(time), 4, 3))
    assert np.allclose(rg.apply(reg, rg.to_tracker(reg, x)), x, atol=1e-12)


def test_swapped_base_labels_are_found(rng):
    time, y, _, _ = _series(rng)
    y = y[:, [1, 0, 2]]
    reg = rg.register(PLATE, y, time, base_names=("b1", "b2", "b3"))
    assert reg.residual_rms_m > 1e-3
    assert reg.swap[:2] == ("b1", "b2") and reg.swap[2] < 3e-4


def test_no_usable_sample_is_an_error(rng):
    time, y, _, _ = _series(rng, T=50)
    y[:, 2] = np.nan
    with pytest.raises(DataError, match="three of the base markers"):
        rg.register(PLATE, y, time, base_names=("b1", "b2", "b3"))


# ------------------------------------------------------------------ the acceptance rows
BASE_LINES = "".join(f"    - {{name: b{i + 1}, disc: 1, position: [{p[0]}, {p[1]}, {p[2]}]}}\n"
                     for i, p in enumerate(PLATE))
SCENARIO = """
scenario:
  name: contact_short
  truth: nonlinear
  duration: 2.6
  rate: 240.0
  seed: 11
  pressure: {type: constant, value: 3.0}
  contacts:
    - {disc: 3, rim_deg: 180, force: [0.0, 1.0, 0.0], start: 1.1, end: 2.1, ramp: 0.05}
  noise: {markers: 5.0e-5}
"""
ROBOT = ["m1", "m2", "m3", "m4", "m5", "m6", "m7"]
BASE = ["b1", "b2", "b3"]
AXIS = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
SHIFT = np.array([1.2, 0.3, -0.4])                   # |SHIFT| ~ 1.3 m, 1.2 along x


def tracker_frame(df, moving=False):
    """The log with every marker in a tracker's frame: 110 deg, 1.2 m (+ 5 deg, 20 mm)."""
    t = df["time"].to_numpy()
    s = (t - t[0]) / (t[-1] - t[0]) if moving else np.zeros(len(t))
    rot = Rotation.from_rotvec(np.radians(110.0) * AXIS) * Rotation.from_rotvec(
        np.radians(5.0) * s[:, None] * np.array([[1.0, 0.0, 0.0]]))
    shift = SHIFT + 0.02 * s[:, None] * np.array([[0.0, 0.0, 1.0]])
    out = df.copy()
    for m in ROBOT + BASE:
        cols = [f"{m}_{a}" for a in "xyz"]
        out[cols] = np.einsum("tij,tj->ti", rot.as_matrix(), df[cols].to_numpy()) + shift
    return out


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """The robots, their tables and the simulated log (root frame, base markers)."""
    from softobs.config.parse import load_observer_config, parse_robot_config
    from softobs.model.dynamics import Model
    from softobs.model.tables import compute_tables
    from softobs.sim.scenario import parse_scenario, run_scenario

    d = tmp_path_factory.mktemp("reg")
    plain = (CONFIGS / "robot.yaml").read_text()
    anchor = "    - {name: m7, disc: 4, rim_deg: 180}\n"
    assert anchor in plain
    based = plain.replace(anchor, anchor + BASE_LINES)
    (d / "robot.yaml").write_text(plain)
    (d / "robot_base.yaml").write_text(based)
    ocfg = load_observer_config(str(CONFIGS / "observer.yaml"))
    out = {"dir": d, "ocfg": ocfg}
    for key, text in (("plain", plain), ("base", based)):
        rcfg = parse_robot_config(text, str(d / ("robot.yaml" if key == "plain"
                                                 else "robot_base.yaml")))
        model = Model.from_config(rcfg)
        tables = compute_tables(model, ocfg.operating_points_pa, robot_yaml=text,
                                observer_yaml=ocfg.text)
        out[key] = (rcfg, model, tables)
        tables.save(str(d / f"t_{key}.npz"))
    df = run_scenario(parse_scenario(SCENARIO), out["base"][1])
    out["df"] = df
    df.drop(columns=[f"{b}_{a}" for b in BASE for a in "xyz"]).to_csv(d / "root.csv",
                                                                       index=False)
    tracker_frame(df).to_csv(d / "tracker.csv", index=False)
    tracker_frame(df, moving=True).to_csv(d / "moving.csv", index=False)
    return out


def _run(world, name, key, **kw):
    from softobs.app.pipeline import run_log

    rcfg, model, tables = world[key]
    d = world["dir"]
    return run_log(str(d / name), d / f"out_{name}_{key}_{len(kw)}", rcfg=rcfg,
                   ocfg=world["ocfg"], model=model, tables=tables, force=True, **kw)


@pytest.fixture(scope="module")
def root_run(world):
    return _run(world, "root.csv", "plain")


def _numbers(run, df, coords):
    """q and tau RMSE against the simulation's truth, and the identified force (N)."""
    def rmse(est, key):
        true = df[[f"true_{key}_{c}" for c in coords]].to_numpy()
        return float(np.sqrt(np.mean((est - true) ** 2)))

    structured = run.contacts.structured            # the default contact estimator
    if structured is not None:
        forces = [c.magnitude for c in structured.contacts if c.kind == "point"]
        tau = structured.tau
    else:
        forces = [c.row()["force"] for c in run.contacts.identified]
        tau = run.est.tau
    assert len(forces) == 1, forces
    return rmse(run.est.q, "q"), rmse(tau, "tau"), forces[0]


def _assert_targets(run, root_run, world):
    coords = world["plain"][1].coord_names
    q, tau, force = _numbers(run, world["df"], coords)
    q0, tau0, force0 = _numbers(root_run, world["df"], coords)
    print(f"q RMSE {q:.4g} (root {q0:.4g}, {q / q0 - 1:+.1%}); tau RMSE {tau:.4g} (root "
          f"{tau0:.4g}, {tau - tau0:+.2e}); force {force:.4g} N (root {force0:.4g}, "
          f"{force / force0 - 1:+.2%})")
    assert abs(tau - tau0) <= 0.01
    assert q <= 1.10 * q0
    assert abs(force / force0 - 1) <= 0.05


def test_tracker_frame_log_gives_the_root_frame_results(world, root_run):
    run = _run(world, "tracker.csv", "base")
    _assert_targets(run, root_run, world)
    info = run.summary["registration"]
    assert not info["moving"] and info["base_markers"] == BASE
    assert abs(info["transform"]["angle_deg"] - 110.0) < 0.05
    assert np.allclose(info["transform"]["axis"], AXIS, atol=1e-3)
    assert np.allclose(info["transform"]["translation_m"], SHIFT, atol=2e-4)
    q = info["transform"]["quaternion_xyzw"]
    assert np.isclose(q[3], np.cos(np.radians(55.0)), atol=1e-3)
    assert not run.summary["marker_check"]["exceeded"]
    # markers.csv in the root frame: the measured markers are the simulated ones
    mk = pd.read_csv(world["dir"] / "out_tracker.csv_base_0" / "markers.csv")
    df = world["df"]
    for m in ("m5", "b2"):
        assert np.allclose(mk[[f"{m}_x", f"{m}_y", f"{m}_z"]].to_numpy(),
                           df[[f"{m}_x", f"{m}_y", f"{m}_z"]].to_numpy(), atol=5e-5)


def test_markers_frame_tracker_overlays_the_export(world):
    run = _run(world, "tracker.csv", "base", markers_frame="tracker")
    mk = pd.read_csv(world["dir"] / "out_tracker.csv_base_1" / "markers.csv")
    raw = pd.read_csv(world["dir"] / "tracker.csv")
    for m in ("m7", "b1"):
        cols = [f"{m}_{a}" for a in "xyz"]
        assert np.allclose(mk[cols].to_numpy(), raw[cols].to_numpy(), atol=1e-9)
        # the estimate's markers follow the measured ones within the residual
        est = mk[[c + "_est" for c in cols]].to_numpy()
        assert np.sqrt(np.mean(np.sum((est - raw[cols].to_numpy()) ** 2, axis=1))) < 2e-3
    assert run.summary["registration"]["transform"]["angle_deg"] > 100


def test_moving_base_gives_the_root_frame_results(world, root_run):
    run = _run(world, "moving.csv", "base")
    _assert_targets(run, root_run, world)
    info = run.summary["registration"]
    assert info["moving"]
    assert abs(info["max_rotation_change_deg"] - 5.0) < 0.3
    assert abs(info["max_translation_change_m"] - 0.02) < 1e-3


def test_a_noisy_log_with_dropouts_passes_the_check(world, rng):
    """0.15 mm noise and dropouts on the contact log: no error, nothing flagged."""
    df = tracker_frame(world["df"]).copy()
    for m in ROBOT + BASE:
        cols = [f"{m}_{a}" for a in "xyz"]
        df[cols] = df[cols].to_numpy() + 1.5e-4 * rng.standard_normal((len(df), 3))
        start = rng.integers(0, len(df) - 40)
        df.loc[start:start + int(rng.integers(5, 40)), cols] = np.nan
    df.to_csv(world["dir"] / "noisy.csv", index=False)
    run = _run(world, "noisy.csv", "base")
    check = run.summary["marker_check"]
    assert not check["exceeded"] and check["marker_residual_rms_m"] < check["limit_m"]
    assert 1.5e-4 < check["noise_floor_m"] < 4e-4        # sqrt(3) x 0.15 mm, measured
    assert not run.summary["registration"]["moving"]     # noise and gaps are no motion


def test_an_estimate_that_does_not_follow_sound_markers_is_told(world, root_run):
    """Sound markers, an estimate 0.3 rad off in its second half: no error, a warning."""
    from softobs.io.results import marker_errors
    from softobs.observe.residual import check_residual, lag_warning

    _, model, tables = world["plain"]
    log, est = root_run.log, root_run.est
    assert lag_warning(log.path, check_residual(log, est, model, tables)) is None
    T = est.q.shape[0]
    q = est.q.copy()
    q[T // 2:, 0] += 0.3
    info = check_residual(log, dataclasses.replace(est, q=q, markers=None), model, tables)
    assert not info["exceeded"]
    assert info["fit_residual_rms_m"] < info["limit_m"] < info["marker_residual_rms_m"]
    # beyond the limit: the offset half, and the few samples where the sound estimate
    # itself is (the contact's onset)
    settled = int(np.searchsorted(est.time, est.time[0] + 1.0))
    robot = np.asarray(model.marker_disc) != 0
    own = np.sqrt(np.nanmean(marker_errors(est, log, model)[:, robot] ** 2, axis=1))
    beyond = (T - T // 2) + np.count_nonzero(own[settled:T // 2] > info["limit_m"])
    assert (info["samples_beyond_limit"], info["samples_with_markers"]) == (beyond,
                                                                            T - settled)
    line = lag_warning(log.path, info)
    assert line.startswith(f"{log.path}: the marker residual after the first second is "), line
    assert (f"at {beyond} of {T - settled} samples ({100 * beyond / (T - settled):.1f} %)"
            in line), line
    assert "the observer did not follow them there" in line, line


def test_samples_beyond_the_limit_are_counted_among_those_with_markers():
    """Per-sample RMS over the markers seen; a sample without markers is not counted."""
    from softobs.observe import residual

    nan = np.nan
    err = np.array([[nan, nan], [3e-3, nan], [1e-3, 1e-3], [3e-3, 0.0], [2.5e-3, 1.5e-3]])
    # RMS: -, 3, 1, 2.12, 2.06 mm against 2 mm
    assert residual._count_beyond(err, 2e-3) == (3, 4)
    # across blocks: the same counts
    many = np.tile(err, (residual.BLOCK_SAMPLES // 5 + 3, 1))
    reps = many.shape[0] // 5
    assert residual._count_beyond(many, 2e-3) == (3 * reps, 4 * reps)
    assert residual._count_beyond(np.full((3, 2), nan), 2e-3) == (0, 0)


def test_an_observer_that_does_not_converge_is_warned_of(world):
    """Through the command line: a start 0.5 rad off and L = 0.01 never catch up."""
    text = (CONFIGS / "observer.yaml").read_text()
    for old, new in (("    L: 100.0", "    L: 0.01"), ("    q: operating_point", "    q: 0.5")):
        assert old in text
        text = text.replace(old, new)
    (world["dir"] / "slow.yaml").write_text(text)
    r, out = _cli(world, "root.csv", "robot.yaml", "--observer",
                  str(world["dir"] / "slow.yaml"), out="slow")
    assert r.exit_code == 0, r.output
    summary = json.loads((out / "summary.json").read_text())
    check = summary["marker_check"]
    assert not check["exceeded"], check
    assert check["samples_beyond_limit"] > 0.9 * check["samples_with_markers"] > 0, check
    lagging = [w for w in summary["warnings"] if "did not follow them there" in w]
    assert len(lagging) == 1 and lagging[0].startswith(f"{world['dir'] / 'root.csv'}: ")
    assert f"Warning: {lagging[0]}" in r.output


def _cli(world, log, robot, *extra, out="cli_out"):
    d = world["dir"]
    key = "base" if robot == "robot_base.yaml" else "plain"
    args = ["estimate", str(d / log), "--tables", str(d / f"t_{key}.npz"), "--robot",
            str(d / robot), "-o", str(d / out), "--force", "--quiet", *extra]
    r = CliRunner().invoke(main, args)
    return r, d / out


def _one_error(r, out):
    assert r.exit_code == 1, r.output
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("Error: "), r.output
    assert not out.exists()
    return lines[0]


def test_no_base_markers_declared_is_an_error_naming_the_frame(world):
    r, out = _cli(world, "tracker.csv", "robot.yaml", out="nobase")
    line = _one_error(r, out)
    assert "not in the root-disc frame" in line and "base markers" in line, line


@pytest.mark.parametrize("a, b, noise", [
    ("m3", "m6", 0.0),
    # on one disc, 180 deg apart: a robot folded by pi fits them; at 0.15 mm of noise
    ("m1", "m2", 1.5e-4),
])
def test_swapped_labels_are_an_error_naming_both(world, a, b, noise):
    df = pd.read_csv(world["dir"] / "tracker.csv")
    cols = [f"{m}_{x}" for m in ROBOT + BASE for x in "xyz"]
    df[cols] += noise * np.random.default_rng(5).standard_normal((len(df), len(cols)))
    for x in "xyz":
        df[f"{a}_{x}"], df[f"{b}_{x}"] = df[f"{b}_{x}"].copy(), df[f"{a}_{x}"].copy()
    df.to_csv(world["dir"] / "swapped.csv", index=False)
    r, out = _cli(world, "swapped.csv", "robot_base.yaml", out=f"swapped_{a}{b}")
    line = _one_error(r, out)
    assert f"{a} and {b} look swapped" in line, line
    # --force-residual writes anyway, flagged
    r, out = _cli(world, "swapped.csv", "robot_base.yaml", "--force-residual",
                  out=f"swapped_{a}{b}")
    assert r.exit_code == 0, r.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["marker_check"]["exceeded"] and summary["marker_check"]["forced"]
    assert "samples_beyond_limit" not in summary["marker_check"]   # the data's, not a lag
    assert any("--force-residual" in w for w in summary["warnings"])


@pytest.mark.parametrize("factor, flag, expect", [
    (1.0, "mm", "--marker-unit m"),        # metres declared as mm
    (1000.0, "m", "--marker-unit mm"),     # mm declared as metres
])
def test_wrong_marker_unit_is_an_error_naming_the_unit(world, factor, flag, expect):
    df = pd.read_csv(world["dir"] / "tracker.csv")
    cols = [f"{m}_{a}" for m in ROBOT + BASE for a in "xyz"]
    df[cols] = df[cols] * factor
    df.to_csv(world["dir"] / f"unit{factor:g}.csv", index=False)
    r, out = _cli(world, f"unit{factor:g}.csv", "robot_base.yaml", "--marker-unit", flag,
                  out=f"unit{factor:g}")
    line = _one_error(r, out)
    assert expect + " " in line + " " and "unit" in line, line


def test_swapped_base_markers_are_an_error_naming_them(world):
    df = pd.read_csv(world["dir"] / "tracker.csv")
    for a in "xyz":
        df[f"b1_{a}"], df[f"b3_{a}"] = df[f"b3_{a}"].copy(), df[f"b1_{a}"].copy()
    df.to_csv(world["dir"] / "bswap.csv", index=False)
    r, out = _cli(world, "bswap.csv", "robot_base.yaml", out="bswap")
    line = _one_error(r, out)
    assert "b1 and b3 look swapped" in line, line


# ------------------------------------------------------------------ exports
def _motive(df, path):
    """A Motive 1.23 CSV in mm, capture-volume frame, one labelled marker per column set."""
    labels = ROBOT + BASE
    head = ["Format Version,1.23,Take Name,reg,Capture Frame Rate,240.000000,Export Frame "
            "Rate,240.000000,Length Units,Millimeters,Coordinate Space,Global", "",
            ",Type," + ",".join(["Marker"] * 3 * len(labels)),
            ",Name," + ",".join(f"Robot:{m}" for m in labels for _ in range(3)),
            ",ID," + ",".join(f"1:{i}" for i in range(len(labels)) for _ in range(3)),
            ",," + ",".join(["Position"] * 3 * len(labels)),
            "Frame,Time (Seconds)," + ",".join(["X", "Y", "Z"] * len(labels))]
    xyz = df[[f"{m}_{a}" for m in labels for a in "xyz"]].to_numpy() * 1e3
    rows = [f"{k},{t:.6f}," + ",".join(f"{v:.6f}" for v in xyz[k])
            for k, t in enumerate(df["time"].to_numpy())]
    path.write_text("\n".join(head + rows) + "\n")


def _vicon(df, path):
    """A Vicon Nexus CSV (Trajectories, 240 Hz, mm), capture-volume frame."""
    labels = ROBOT + BASE
    head = ["Trajectories", "240", ",," + ",".join(f"Robot:{m},," for m in labels),
            "Frame,Sub Frame," + ",".join(["X,Y,Z"] * len(labels)),
            ",," + ",".join(["mm"] * 3 * len(labels))]
    xyz = df[[f"{m}_{a}" for m in labels for a in "xyz"]].to_numpy() * 1e3
    rows = [f"{k + 1},0," + ",".join(f"{v:.5f}" for v in xyz[k]) for k in range(len(df))]
    path.write_text("\n".join(head + rows) + "\n\n")


@pytest.mark.parametrize("fmt", ["motive", "vicon"])
def test_exports_in_a_capture_volume_frame(world, root_run, fmt):
    from softobs.app.pipeline import ReadOptions

    d = world["dir"]
    df = tracker_frame(world["df"])
    t = df["time"].to_numpy()
    assert np.allclose(t, np.arange(len(t)) / 240.0)   # the exports' own times
    pd.DataFrame({"time": t, "pressure": world["df"]["pressure"]}).to_csv(d / "p.csv",
                                                                          index=False)
    (_motive if fmt == "motive" else _vicon)(df, d / f"take_{fmt}.csv")
    run = _run(world, f"take_{fmt}.csv", "base",
               read=ReadOptions(fmt=fmt, pressure_path=str(d / "p.csv")))
    _assert_targets(run, root_run, world)
    assert abs(run.summary["registration"]["transform"]["angle_deg"] - 110.0) < 0.05
    # the same registration as the softobs tracker-frame log's, and the same markers (the
    # export's 6-decimal times leave the estimates a little apart)
    ref = _run(world, "tracker.csv", "base")
    a, b = run.summary["registration"]["transform"], ref.summary["registration"]["transform"]
    assert np.allclose(a["quaternion_xyzw"], b["quaternion_xyzw"], atol=1e-8)
    assert np.allclose(a["translation_m"], b["translation_m"], atol=1e-8)
    assert np.allclose(run.log.markers, ref.log.markers, atol=1e-8)


def test_base_markers_do_not_enter_the_estimate_of_q(world):
    """Blanked for the estimate, base markers leave q exactly as without them."""
    from softobs.app.pipeline import without_base
    from softobs.io.logs import log_from_arrays
    from softobs.observe.observer import run_observer

    df = world["df"]
    t, p = df["time"].to_numpy(), df["pressure"].to_numpy() * PSI
    Y = np.stack([df[[f"{m}_{a}" for a in "xyz"]].to_numpy() for m in ROBOT + BASE], axis=1)
    _, model_b, tables_b = world["base"]
    _, model_p, tables_p = world["plain"]
    log_b = without_base(log_from_arrays(t, p, Y, ROBOT + BASE), model_b.marker_disc)
    assert np.isnan(log_b.markers[:, 7:]).all() and not np.isnan(log_b.markers[:, :7]).any()
    est_b = run_observer(model_b, tables_b, world["ocfg"], t, p, log_b.markers)
    est_p = run_observer(model_p, tables_p, world["ocfg"], t, p, Y[:, :7])
    assert np.allclose(est_b.q, est_p.q, rtol=0, atol=1e-9)
    assert np.allclose(est_b.tau, est_p.tau, rtol=0, atol=1e-8)


def test_the_result_line_gives_the_transform(world):
    d = world["dir"]
    r = CliRunner().invoke(main, ["estimate", str(d / "moving.csv"), "--tables",
                                  str(d / "t_base.npz"), "-o", str(d / "line"), "--force"])
    assert r.exit_code == 0, r.output
    line = [ln for ln in r.output.splitlines() if "registered by 3 base markers" in ln]
    assert len(line) == 1 and "(moving base): rotation 110" in line[0], r.output
    assert "moving by up to 4.9" in line[0] or "moving by up to 5.0" in line[0], line[0]


def test_the_shipped_example_has_three_usable_base_markers():
    from softobs.config.parse import load_robot_config
    from softobs.model.dynamics import Model

    model = Model.from_config(load_robot_config(str(CONFIGS / "robot-base-markers.yaml")))
    base = rg.base_indices(model.marker_disc)
    assert [model.marker_names[i] for i in base] == BASE
    assert not rg.collinear(model.marker_local[base])
    assert np.allclose(model.markers(model.rest).reshape(-1, 3)[base], model.marker_local[base])
