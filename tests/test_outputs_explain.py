"""Outputs that explain themselves and a report that leads with the findings.

One short contact log (2.5 s at 3.6 psi, above the operating range: a warning; a 1 N
push on disc 3 from 1.4 to 2.1 s, marker dropouts) is simulated and estimated through
the CLI once per module; the tests read its results folder, its report and the terminal
lines, and rerun ``estimate`` with other options.
"""

from __future__ import annotations

import gzip
import json
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from softobs.cli import WORKFLOW, main
from softobs.io.columns import UNDOCUMENTED
from softobs.report import page as report
from softobs.report import plots
from softobs.units import PSI

ROOT = Path(__file__).resolve().parents[1]
ROBOT = str(ROOT / "configs" / "robot.yaml")
OBSERVER = str(ROOT / "configs" / "observer.yaml")

SCENARIO = """\
scenario:
  name: explain_contact
  truth: nonlinear
  duration: 2.5
  rate: 100.0
  seed: 11
  pressure: {type: constant, value: 3.6}
  contacts:
    - {disc: 3, rim_deg: 150, force: [0.0, 1.0, 0.0], start: 1.4, end: 2.1, ramp: 0.05}
  noise: {markers: 5.0e-5}
  dropouts: {rate: 1.0, mean_length: 0.05}
"""


def _cli(*args, ok=True):
    r = CliRunner().invoke(main, [str(a) for a in args])
    if ok:
        assert r.exit_code == 0, (r.output, r.exception)
    return r


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """(log, tables, results folder, estimate output) of the contact log."""
    d = tmp_path_factory.mktemp("explain")
    tables = d / "tables.npz"
    _cli("precompute", "--robot", ROBOT, "--observer", OBSERVER, "-o", tables, "--quiet")
    scen = d / "scen.yaml"
    scen.write_text(SCENARIO)
    log = d / "log.csv"
    _cli("simulate", scen, "--robot", ROBOT, "-o", log, "--quiet")
    res = d / "res"
    r = _cli("estimate", log, "--tables", tables, "-o", res)
    return log, tables, res, r.output


@pytest.fixture(scope="module")
def page(run, tmp_path_factory):
    """The report of the run (folder, HTML text)."""
    _, _, res, _ = run
    out = tmp_path_factory.mktemp("rep") / "report"
    index = report.build_report(res, out, index_href=None)
    return out, Path(index).read_text(encoding="utf-8")


# --------------------------------------------------------------------------- columns.json
def test_columns_json_documents_every_column_and_summary_key(run):
    _, _, res, _ = run
    cols = json.loads((res / "columns.json").read_text())
    for name in ("estimates.csv", "markers.csv", "contacts.csv"):
        header = pd.read_csv(res / name, nrows=0).columns.tolist()
        assert list(cols[name]) == header, name
        for c, d in cols[name].items():
            assert d["meaning"] != UNDOCUMENTED and d["meaning"], (name, c)
            assert d["unit"] is not None, (name, c)
    summary = json.loads((res / "summary.json").read_text())
    for k in summary:
        assert cols["summary.json"][k]["meaning"] != UNDOCUMENTED, k
    for k in summary["contact_detection"]:
        assert cols["summary.json"][f"contact_detection.{k}"]["meaning"] != UNDOCUMENTED
    assert cols["estimates.csv"]["q_alpha1"]["unit"] == "rad"
    assert cols["estimates.csv"]["tau_beta2"]["unit"] == "N m"
    assert cols["estimates.csv"]["pressure"]["unit"] == "psi"
    assert "tie" in cols["contacts.csv"]["confidence"]["meaning"]
    assert set(cols["coordinates"]) == {c[2:] for c in cols["estimates.csv"]
                                        if c.startswith("q_")}


def test_noise_floor_is_named_per_coordinate_and_old_lists_still_read(run):
    _, _, res, _ = run
    summary = json.loads((res / "summary.json").read_text())
    nf = summary["contact_detection"]["noise_floor"]
    coords = [c[2:] for c in pd.read_csv(res / "estimates.csv", nrows=0).columns
              if c.startswith("q_")]
    assert isinstance(nf, dict) and sorted(nf) == sorted(coords)
    assert all(v > 0 for v in nf.values())
    old = {"contact_detection": {"noise_floor": [nf[c] for c in coords]}}
    assert report.noise_floor_of(old, coords) == nf


def test_contact_point_in_world_coordinates_matches_the_rim_angle(run, model):
    from softobs.model.dynamics import rim_point

    _, _, res, _ = run
    ct = pd.read_csv(res / "contacts.csv")
    assert len(ct) >= 1
    est = pd.read_csv(res / "estimates.csv")
    for _, r in ct.iterrows():
        k = int(r["disc"]) - 1
        assert r["point"].startswith("rim ")
        assert float(r["point"].split()[1]) == pytest.approx(r["rim_deg"], abs=0.051)
        # the point on the disc at the estimated pose inside the interval: within a few mm
        sel = (est["time"] >= r["start"]) & (est["time"] <= r["end"])
        q = est.loc[sel, [c for c in est.columns if c.startswith("q_")]].to_numpy().mean(0)
        x, _ = model.points(q, [k], rim_point(model.radius[k], r["rim_deg"])[None, :])
        got = r[["point_x", "point_y", "point_z"]].to_numpy(dtype=float)
        assert np.linalg.norm(x[0] - got) < 5e-3
        assert np.linalg.norm(got) > 0.05       # not a disc-frame point near the origin


def test_pressure_written_in_the_unit_read(run, tmp_path):
    log, tables, res, _ = run
    df = pd.read_csv(log)
    df["pressure"] = df["pressure"] * PSI / 1e3          # the same log, in kPa
    kpa = tmp_path / "kpa.csv"
    df.to_csv(kpa, index=False)
    out = tmp_path / "res_kpa"
    _cli("estimate", kpa, "--tables", tables, "-o", out, "--pressure-unit", "kPa", "--quiet")
    a = pd.read_csv(res / "estimates.csv")["pressure"].to_numpy()
    b = pd.read_csv(out / "estimates.csv")["pressure"].to_numpy()
    np.testing.assert_allclose(b, a * PSI / 1e3, rtol=1e-6)
    assert json.loads((out / "summary.json").read_text())["pressure_unit"] == "kPa"
    cols = json.loads((out / "columns.json").read_text())
    assert cols["estimates.csv"]["pressure"]["unit"] == "kPa"
    assert "kPa" in cols["estimates.csv"]["pressure"]["meaning"]


# --------------------------------------------------------------------------- compressed
def test_compress_gives_the_same_tables_gzipped_deterministically(run, tmp_path):
    log, tables, res, _ = run
    out = tmp_path / "gz"
    _cli("estimate", log, "--tables", tables, "-o", out, "--compress", "--quiet")
    for stem in ("estimates", "markers", "contacts"):
        raw = (out / f"{stem}.csv.gz").read_bytes()
        assert raw[4:8] == b"\0\0\0\0"                  # gzip mtime 0
        assert gzip.decompress(raw) == (res / f"{stem}.csv").read_bytes()
        assert not (out / f"{stem}.csv").exists()
    assert json.loads((out / "summary.json").read_text())["table_format"] == "csv.gz"
    loaded = report.load_results(out)                # what the report reads
    plain = report.load_results(res)
    pd.testing.assert_frame_equal(loaded.estimates, plain.estimates)
    pd.testing.assert_frame_equal(loaded.contacts, plain.contacts)


def test_parquet_output_and_report(run, tmp_path):
    pytest.importorskip("pyarrow", reason="pyarrow not installed (softobs[parquet])")
    log, tables, res, _ = run
    out = tmp_path / "pq"
    _cli("estimate", log, "--tables", tables, "-o", out, "--parquet", "--quiet")
    a = pd.read_csv(res / "estimates.csv")
    b = pd.read_parquet(out / "estimates.parquet")
    assert list(a.columns) == list(b.columns)
    np.testing.assert_allclose(b.to_numpy(float), a.to_numpy(float), rtol=1e-8, atol=1e-12)
    loaded = report.load_results(out)
    assert len(loaded.estimates) == len(a)
    assert _cli("estimate", log, "--tables", tables, "-o", tmp_path / "x", "--parquet",
                "--compress", ok=False).exit_code == 2


# --------------------------------------------------------------------------- terminal
def test_terminal_lists_each_contact_and_the_skip(run):
    _, _, res, output = run
    summary = json.loads((res / "summary.json").read_text())
    ct = pd.read_csv(res / "contacts.csv")
    lines = [ln for ln in output.splitlines() if re.match(r"\s+contact \d+:", ln)]
    assert len(lines) == len(ct) >= 1
    for ln, (_, r) in zip(lines, ct.iterrows(), strict=True):
        assert f"disc {int(r['disc'])}" in ln and r["point"] in ln
        assert f"|f| {r['force']:.3g} N" in ln
        assert f"{r['start']:.2f}-{r['end']:.2f} s" in ln
    tau = summary["errors_vs_truth"]["tau"]["rmse_after_1s"]
    head = next(ln for ln in output.splitlines() if "tau RMSE" in ln)
    assert f"tau RMSE {tau:.2e} N m (both after the first 1 s)" in head


def test_warnings_are_shown_with_quiet_and_lead_the_report(run, page, tmp_path):
    log, tables, res, _ = run
    r = _cli("estimate", log, "--tables", tables, "-o", tmp_path / "q", "--quiet")
    warn = [ln for ln in r.output.splitlines() if ln.startswith("Warning:")]
    assert any("above the operating range" in w for w in warn)
    assert not [ln for ln in r.output.splitlines() if "contact 1:" in ln]   # progress hidden
    summary = json.loads((res / "summary.json").read_text())
    assert any("above the operating range" in w for w in summary["warnings"])
    _, html = page
    top = html.index("id='warnings'")
    assert top < html.index("id='findings'")
    assert "above the operating range" in html[top:html.index("id='findings'")]


# --------------------------------------------------------------------------- the page
def test_report_leads_with_the_findings(page):
    folder, html = page
    order = [html.index(f"id='{s}'") for s, _ in report._SECTIONS]
    assert order == sorted(order)
    for s, _ in report._SECTIONS:                       # the table of contents
        assert f"href='#{s}'" in html
    assert html.index("summary.png") < html.index("fig3_angles.png") < \
        html.index("residuals.png")
    assert "href='../'" in html                         # back to the results folder
    prov = html[html.index("id='provenance'"):]
    assert "<details><summary>settings</summary>" in prov
    assert "sha256" not in html[:html.index("id='provenance'")]
    assert "start-up skip" in html and "after 1 s" in html
    # no raw JSON dicts in the page outside the config texts
    body = re.sub(r"<pre>.*?</pre>|<style>.*?</style>", "", html, flags=re.S)
    assert not re.search(r"\{\s*&quot;|\{\"", body)
    # every table inside a scrolling container
    assert html.count("<table") == html.count("<div class='scroll'><table")
    # images exist
    for ref in re.findall(r"src='([^']+)'", html):
        assert (folder / ref).is_file()
    assert (folder / "coordinates.png").is_file() and (folder / "deflection.png").is_file()


def test_report_links_to_an_index_two_levels_up(tmp_path):
    out = tmp_path / "one" / "report"                   # not made yet
    assert report._index_href(str(out)) is None
    (tmp_path / "index.html").write_text("<html></html>")
    assert report._index_href(str(out)) == "../../index.html"


def test_error_table_rmse_after_skip_matches_the_summary(run, page):
    _, _, res, _ = run
    folder, _ = page
    tab = pd.read_csv(folder / "errors.csv")
    summary = json.loads((res / "summary.json").read_text())
    for key in ("q", "tau"):
        row = tab[(tab["quantity"] == key) & (tab["coord"] == "all")].iloc[0]
        want = summary["errors_vs_truth"][key]["rmse_after_1s"]
        assert row["rmse_after_skip"] == pytest.approx(want, rel=1e-4)
        whole = summary["errors_vs_truth"][key]["rmse"]
        assert row["rmse"] == pytest.approx(whole, rel=1e-4)


def test_robust_limits_ignore_the_start_up_transient():
    t = np.linspace(0.0, 10.0, 1001)
    y = 1e-3 * np.sin(t)
    y[t < 1.0] += 1.0 * np.exp(-5 * t[t < 1.0])         # a start-up spike to 1
    lo, hi = plots.robust_limits(t, [y], skip=1.0)
    assert -2e-3 < lo < -5e-4 and 5e-4 < hi < 2e-3
    y[600:650] += 0.01                                  # a later contact: still shown
    assert plots.robust_limits(t, [y], skip=1.0)[1] > 0.01


def test_coordinate_diagram_and_docs_image(tmp_path):
    plots.plot_coordinates([tmp_path / "c.png"])
    assert (tmp_path / "c.png").stat().st_size > 10_000
    assert (ROOT / "docs" / "img" / "coordinates.png").is_file()
    assert "img/coordinates.png" in (ROOT / "docs" / "model.md").read_text()


# --------------------------------------------------------------------------- CLI rules
def test_help_lists_commands_in_workflow_order_with_examples():
    r = _cli("--help")
    text = r.output[r.output.index("Commands:"):]
    names = [ln.split()[0] for ln in text.splitlines()[1:] if ln.startswith("  ")
             and not ln.startswith("   ")]
    known = [n for n in WORKFLOW if n in names]
    assert names[:len(known)] == known and names[0] == "info"
    assert "Equilibria and matrices at every operating pressure (the switched LPV " \
           "system)." in " ".join(text.split())
    for name in names:
        assert "Example" in _cli(name, "--help").output, name


def test_one_overwrite_rule(run, tmp_path):
    log, tables, res, _ = run
    t = tmp_path / "t.npz"
    t.write_bytes(b"keep")
    r = _cli("precompute", "--robot", ROBOT, "-o", t, "--quiet", ok=False)
    assert r.exit_code == 1 and "--force" in r.output and t.read_bytes() == b"keep"
    scen = tmp_path / "s.yaml"
    scen.write_text(SCENARIO)
    lg = tmp_path / "l.csv"
    lg.write_text("keep")
    r = _cli("simulate", scen, "-o", lg, "--quiet", ok=False)
    assert r.exit_code == 1 and "--force" in r.output and lg.read_text() == "keep"
    cfg = tmp_path / "o.yaml"
    cfg.write_text("keep")
    r = _cli("tune", log, "--tables", tables, "-o", cfg, "--quiet", ok=False)
    assert r.exit_code == 1 and "--force" in r.output and cfg.read_text() == "keep"
    b = tmp_path / "bench"
    b.mkdir()
    (b / "RESULTS.md").write_text("keep")
    r = _cli("benchmark", "--quick", "-o", b, ok=False)
    assert r.exit_code == 1 and "--force" in r.output
    (tmp_path / "rep").mkdir()
    (tmp_path / "rep" / "index.html").write_text("keep")
    r = _cli("report", res, "-o", tmp_path / "rep", "--quiet", ok=False)
    assert r.exit_code == 1 and "--force" in r.output
    assert (tmp_path / "rep" / "index.html").read_text() == "keep"


def test_estimate_force_says_the_report_inside_goes(run, tmp_path):
    log, tables, _, _ = run
    out = tmp_path / "r"
    _cli("estimate", log, "--tables", tables, "-o", out, "--quiet")
    (out / "report").mkdir()
    (out / "report" / "index.html").write_text("<p>old report made by softobs</p>")
    r = _cli("estimate", log, "--tables", tables, "-o", out, "--force", "--quiet")
    assert r.exit_code == 0, r.output
    assert "report" in r.output and "rerun 'softobs report" in r.output


def test_benchmark_replaces_its_folder_atomically_with_force(tmp_path):
    out = tmp_path / "bench"
    out.mkdir()
    (out / "old.txt").write_text("old")         # an earlier benchmark folder: softobs's
    (out / "manifest.json").write_text(json.dumps({"softobs_version": "0",
                                                   "files": ["old.txt", "manifest.json"]}))
    r = _cli("benchmark", "--quick", "--scenarios", "case3", "--methods", "inversion",
             "-o", out, "--force")
    assert r.output.strip().splitlines()[-1] == str(out / "RESULTS.md")
    assert ".tmp-" not in r.output                      # the staging folder is not shown
    assert sorted(p.name for p in out.iterdir()) == ["RESULTS.md", "manifest.json",
                                                     "methods.csv"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".bench")]
    assert "inversion" in (out / "RESULTS.md").read_text()
