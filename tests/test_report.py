"""Tests of softobs.report.page and softobs.report.plots: the report folder of ``softobs report``.

Small results folders are made through the CLI (``precompute`` once per session, then
``simulate`` and ``estimate`` of two 1.5 s scenarios written here): a nonlinear one at
3 psi with a contact from 0.5 to 1.0 s and marker dropouts, and an LPV one stepping
through three subsystems. Reports are made with truth (the logs are still there) and
without (the log deleted).
"""

from __future__ import annotations

import os
import re
import shutil
import struct
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from softobs.cli import main
from softobs.errors import DataError
from softobs.report import page as report
from softobs.report import plots

ROOT = Path(__file__).resolve().parents[1]
ROBOT = str(ROOT / "configs" / "robot.yaml")
OBSERVER = str(ROOT / "configs" / "observer.yaml")

NONLINEAR = """\
scenario:
  name: short_contact
  truth: nonlinear
  duration: 1.5
  rate: 120.0
  seed: 3
  pressure: {type: constant, value: 3.0}
  contacts:
    - {disc: 3, rim_deg: 180, force: [0.0, 1.0, 0.0], start: 0.5, end: 1.0, ramp: 0.05}
  noise: {markers: 5.0e-5}
  dropouts: {rate: 1.0, mean_length: 0.05}
"""

LPV = """\
scenario:
  name: short_lpv
  truth: lpv
  duration: 1.5
  rate: 120.0
  seed: 1
  pressure: {type: steps, times: [0.0, 0.5, 1.0], values: [1.5, 2.5, 3.0]}
  lpv: {on_switch: reset, acceleration: 0.0}
"""


@pytest.fixture(autouse=True)
def _few_gif_frames(monkeypatch):
    """Keep the animation short in tests (the frame count does not change the code path)."""
    monkeypatch.setattr(report, "GIF_FRAMES", 6)


def _cli(*args, ok=True):
    r = CliRunner().invoke(main, [str(a) for a in args])
    if ok:
        assert r.exit_code == 0, (r.output, r.exception)
    return r


def png_size(path) -> tuple[int, int]:
    """(width, height) from a PNG's IHDR chunk."""
    with open(path, "rb") as fh:
        head = fh.read(24)
    assert head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR", path
    return struct.unpack(">II", head[16:24])


def expected_px(name, n=4) -> tuple[int, int]:
    w, h = plots.figure_size(name, n)
    return round(w * plots.DPI), round(h * plots.DPI)


def _refs(html_text) -> list[str]:
    return re.findall(r"""(?:src|href)\s*=\s*['"]([^'"#]+)['"]""", html_text)


@pytest.fixture(scope="session")
def tables_npz(tmp_path_factory):
    d = tmp_path_factory.mktemp("tables")
    out, fig = d / "tables.npz", d / "poses.png"
    _cli("precompute", "--robot", ROBOT, "--observer", OBSERVER, "-o", out, "--plot", fig,
         "--quiet")
    return out, fig


@pytest.fixture(scope="session")
def runs(tmp_path_factory, tables_npz):
    """Results folders of the two short scenarios: name -> (log, results dir)."""
    tables, _ = tables_npz
    d = tmp_path_factory.mktemp("runs")
    out = {}
    for name, text in (("nonlinear", NONLINEAR), ("lpv", LPV)):
        scen = d / f"{name}.yaml"
        scen.write_text(text)
        log = d / f"{name}.csv.gz"
        _cli("simulate", scen, "--robot", ROBOT, "--observer", OBSERVER, "--tables", tables,
             "-o", log, "--quiet")
        res = d / f"{name}_res"
        _cli("estimate", log, "--tables", tables, "-o", res, "--quiet")
        out[name] = (log, res)
    return out


def _check_report(folder: Path, *, truth: bool, gif: bool, results: Path | None = None,
                  n_states=4, n_markers=3,
                  n_residuals=7):
    names = sorted(os.listdir(folder))
    ct = pd.read_csv((results or folder.parent) / "contacts.csv")
    forces = bool(len(ct)) and "disc" in ct.columns and ct["disc"].notna().any()
    assert names == sorted(report.report_files(truth=truth, gif=gif, forces=forces))
    # no staging or temporary files left beside it
    assert not [n for n in os.listdir(folder.parent) if n.startswith(f".{folder.name}.")]
    html_text = (folder / "index.html").read_text(encoding="utf-8")
    refs = _refs(html_text)
    assert refs, "index.html references no file"
    for ref in refs:
        if ref.startswith("../"):      # the way back (results folder, columns.json, index)
            continue
        assert "/" not in ref and (folder / ref).is_file() and (folder / ref).stat().st_size
    for fig in report._FIGURES:
        assert f"{fig}.png" in refs
    sizes = {"fig3_angles": expected_px("states", n_states),
             "fig4_momenta": expected_px("states", n_states),
             "fig5_torques": expected_px("states", n_states),
             "fig6_markers": expected_px("markers", n_markers),
             "timeline": expected_px("timeline"),
             "residuals": expected_px("residuals", n_residuals),
             "pose3d": expected_px("pose3d")}
    if truth:
        sizes["errors"] = expected_px("errors", 4)
    for name, px in sizes.items():
        assert png_size(folder / f"{name}.png") == px, name
        assert (folder / f"{name}.png").stat().st_size > 5000
        assert (folder / f"{name}.pdf").read_bytes()[:5] == b"%PDF-"
    if gif:
        assert (folder / "animation.gif").read_bytes()[:6] in (b"GIF89a", b"GIF87a")
    return html_text


# --------------------------------------------------------------------------- reports
def test_report_lpv_with_truth(runs):
    _, res = runs["lpv"]
    r = _cli("report", res)
    index = Path(r.output.strip().splitlines()[-1])
    assert index == res / "report" / "index.html"
    html_text = _check_report(res / "report", truth=True, gif=plots.pillow_available())
    assert "Errors against the truth" in html_text and "truth from" in html_text
    n_contacts = len(pd.read_csv(res / "contacts.csv"))
    assert html_text.count("<tr class='contact'>") == n_contacts   # a row per contact
    tab = pd.read_csv(res / "report" / "errors.csv")
    assert list(tab.columns) == report.ERROR_COLUMNS
    assert len(tab) == 4 * 16 and set(tab["quantity"]) == {"q", "qd", "p", "tau"}
    rows = tab[tab["coord"] == "all"].set_index("quantity")
    assert np.all(rows["rmse"] > 0) and np.all(rows["max_error"] >= rows["rmse"])
    # three subsystems: the truth is re-seated at 0.5 and 1.0 s; q recovers after each
    assert rows.loc["q", "disturbances"] >= 2 and rows.loc["q", "unsettled"] == 0
    assert 0 < rows.loc["q", "settle_time_s"] < 0.5
    # an existing report folder is not replaced without --force
    r = _cli("report", res, ok=False)
    lines = r.output.strip().splitlines()
    assert r.exit_code == 1 and len(lines) == 1
    assert lines[0].startswith("Error:") and "--force" in lines[0]


def test_report_without_truth_all_coords(runs, tables_npz, tmp_path, monkeypatch):
    log, _ = runs["nonlinear"]
    copy = tmp_path / "gone.csv.gz"
    shutil.copyfile(log, copy)
    res = tmp_path / "res"
    _cli("estimate", copy, "--tables", tables_npz[0], "-o", res, "--quiet")
    copy.unlink()
    mk = pd.read_csv(res / "markers.csv")
    assert mk.filter(regex=r"_x$").isna().any().any()      # the dropouts left gaps
    monkeypatch.setattr(plots, "pillow_available", lambda: False)
    out = tmp_path / "rep"
    _cli("report", res, "-o", out, "--all-coords")
    html_text = _check_report(out, truth=False, gif=False, results=res, n_states=15,
                              n_markers=7)
    assert "not found" in html_text and "Animation skipped" in html_text
    assert "errors.csv" not in html_text


def test_error_table_nonlinear(runs):
    _, res = runs["nonlinear"]
    r = report.load_results(res)
    truth = report.load_truth(r)
    assert truth and truth.subsystem is None and set(truth.blocks) == set(report.QUANTITIES)
    tab = report.error_table(r.time, {k: r.block(k) for k in report.QUANTITIES}, truth,
                             r.coords)
    tau = tab[(tab["quantity"] == "tau") & (tab["coord"] == "all")].iloc[0]
    assert np.isfinite(tau["overshoot"]) and np.isfinite(tau["overshoot_pct"])
    assert tau["disturbances"] >= 1        # the contact's onset or removal
    assert np.isnan(tab[tab["quantity"] == "q"]["overshoot"]).all()


# --------------------------------------------------------------------------- errors
def test_report_missing_folder(tmp_path):
    r = _cli("report", tmp_path / "nope", ok=False)
    assert r.exit_code == 1
    lines = r.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error:") and "nope" in lines[0]


def test_report_missing_and_bad_files(runs, tmp_path):
    _, res = runs["nonlinear"]
    broken = tmp_path / "broken"
    shutil.copytree(res, broken, ignore=shutil.ignore_patterns("report"))
    (broken / "estimates.csv").unlink()
    r = _cli("report", broken, ok=False)
    lines = r.output.strip().splitlines()
    assert r.exit_code == 1 and len(lines) == 1 and lines[0].startswith("Error:")
    assert "estimates.csv" in lines[0] and "softobs estimate" in lines[0]
    shutil.copyfile(res / "estimates.csv", broken / "estimates.csv")
    (broken / "summary.json").write_text("{not json")
    with pytest.raises(DataError, match=r"summary\.json: cannot be read as JSON"):
        report.build_report(broken, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_report_refuses_existing_and_self(runs, tmp_path):
    _, res = runs["nonlinear"]
    out = tmp_path / "full"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    r = _cli("report", res, "-o", out, ok=False)
    assert r.exit_code == 1 and r.output.startswith("Error:") and "--force" in r.output
    assert os.listdir(out) == ["keep.txt"]
    with pytest.raises(DataError, match="replace the results folder"):
        report.build_report(res, res, force=True)
    assert (res / "estimates.csv").is_file()
    link = tmp_path / "link"          # the same folder by another path: refused too
    link.symlink_to(res.parent)
    with pytest.raises(DataError, match="replace the results folder"):
        report.build_report(link / res.name, res, force=True)
    assert (res / "estimates.csv").is_file()


def test_truth_of_a_changed_log_is_not_used(runs, tmp_path):
    log, res = runs["nonlinear"]
    copy = tmp_path / "res"
    shutil.copytree(res, copy, ignore=shutil.ignore_patterns("report"))
    r = report.load_results(copy)
    assert report.load_truth(r)            # the log is there and unchanged
    data = Path(log).read_bytes()
    try:
        Path(log).write_bytes(data + b"\n")
        t = report.load_truth(r)
        assert not t and "changed" in t.note
    finally:
        Path(log).write_bytes(data)


def test_state_plot_with_contacts_and_subsystems(tmp_path):
    t = np.linspace(0.0, 2.0, 201)
    sub = np.where(t < 1.0, 1, 2)
    true = np.column_stack([np.where((t > 0.5) & (t < 1.5), -0.5, 0.0)] * 2)
    paths = [tmp_path / "f.png", tmp_path / "f.pdf"]
    plots.plot_torques(t, true + 0.01, true, ["beta1", "psi1"], paths, subsystem=sub,
                       n_sub=4, op_psi=[1.5, 2.5, 3.0, 3.5], contacts=[(0.55, 1.45)])
    assert png_size(paths[0]) == expected_px("states", 2)
    assert paths[1].read_bytes()[:5] == b"%PDF-"
    assert sorted(os.listdir(tmp_path)) == ["f.pdf", "f.png"]


# --------------------------------------------------------------------------- Fig. 2
def test_precompute_plot(tables_npz):
    _, fig = tables_npz
    assert png_size(fig) == expected_px("poses")
    assert not [n for n in os.listdir(fig.parent) if n.endswith(".tmp")]


# --------------------------------------------------------------------------- metrics
def test_convergence_time():
    t = np.linspace(0.0, 5.0, 501)
    e = 0.5 * np.exp(-t / 0.2)
    tc, status = report.convergence_time(t, e)
    assert status == "converged"
    # 10 % of the initial value at t = 0.2 ln 10 (floor: e at 4.5 s is far below)
    assert tc == pytest.approx(0.2 * np.log(10.0), abs=0.011)
    assert report.convergence_time(t, np.full_like(t, 1e-3))[1] == "no transient"
    grow = np.concatenate([e[:400], np.full(101, 0.4)])  # ends at 0.4: e(0) < 2 x 0.4
    assert report.convergence_time(t, grow)[1] == "no transient"
    late = e.copy()
    late[-1] = 0.3       # outside the band at the last sample
    late[-51:-1] = 0.0
    tc, status = report.convergence_time(t, late, floor=0.0)
    assert status == "not converged" and np.isnan(tc)


def test_settle_time_and_overshoot():
    t = np.linspace(0.0, 3.0, 301)
    e = np.zeros_like(t)
    for t0 in (1.0, 2.0):
        on = t >= t0
        e[on] += 0.1 * np.exp(-(t[on] - t0) / 0.05) * (t[on] < t0 + 1.0)
    ts, n, bad = report.settle_time(t, e, [0.0, 1.0, 2.0], floor=1e-6)
    assert n == 2 and bad == 0
    assert ts == pytest.approx(0.05 * np.log(10.0), abs=0.011)
    true = np.where((t > 1.0) & (t < 2.0), -0.5, 0.0)
    est = true.copy()
    est[150] = -0.55
    est[250] = 0.05
    ab, pct = report.overshoot(est, true)
    assert ab == pytest.approx(0.05) and pct == pytest.approx(10.0)
    assert np.isnan(report.overshoot(np.ones(3), np.zeros(3))[1])
