"""Hostile input meets one clean ``Error:`` line and leaves everything as it was (issue 13).

In the style of test_cli_errors.py, for estimate, simulate, precompute and report: every
case builds its hostile input in a fresh folder (which is also the current folder), runs
the real command line and checks the exit status (1, or 2 for usage), exactly one
``Error:`` line (the last), no traceback, the message's fragments, and that nothing in
the folder was added, removed or changed.
"""

from __future__ import annotations

import dataclasses
import os
import shutil

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from softobs.cli import main
from tests.cli_checks import outcome_message
from tests.conftest import CONFIGS

SCENARIO = """
scenario:
  name: {name}
  truth: lpv
  duration: 0.5
  rate: 100.0
  pressure: {{type: constant, value: 3.0}}
  noise: {{markers: 1.0e-5}}
"""


@pytest.fixture(scope="module")
def good(tmp_path_factory, model, robot_cfg, observer_cfg):
    from softobs.model.tables import compute_tables

    d = tmp_path_factory.mktemp("hostile")
    tables = compute_tables(model, observer_cfg.operating_points_pa, robot_yaml=robot_cfg.text,
                            observer_yaml=observer_cfg.text)
    tables.save(d / "t.npz")
    (d / "tiny.yaml").write_text(SCENARIO.format(name="tiny"))
    for args in (["simulate", str(d / "tiny.yaml"), "--tables", str(d / "t.npz"), "-o",
                  str(d / "log.csv")],
                 ["estimate", str(d / "log.csv"), "--tables", str(d / "t.npz"), "-o",
                  str(d / "res")]):
        r = CliRunner().invoke(main, [*args, "--quiet"])
        assert r.exit_code == 0, r.output
    return d, tables


def _frame(g):
    return pd.read_csv(g / "log.csv")


def _log(d, df, name="bad.csv"):
    df.to_csv(d / name, index=False)
    return str(d / name)


def _est(log, g, *extra, out="out"):
    return ["estimate", log, "--tables", str(g / "t.npz"), "-o", out, *extra]


def _cell(col, value, row=5):
    def setup(d, g, t):
        df = _frame(g).astype({col: object})
        df.loc[row, col] = value
        return _est(_log(d, df), g)
    return setup


def _tables(**changes):
    def setup(d, g, t):
        kw = {k: (v(t) if callable(v) else v) for k, v in changes.items()}
        np.savez(d / "bad.npz", **{**{f.name: getattr(t, f.name) for f in
                                      dataclasses.fields(t)}, **kw})
        return ["estimate", str(g / "log.csv"), "--tables", str(d / "bad.npz"), "-o", "out"]
    return setup


def _blank_lines(d):
    (d / "blank.csv").write_bytes(b"time,pressure\n" + b"\n" * 6_000_000)
    return str(d / "blank.csv")


def _copy_log(d, g):
    shutil.copyfile(g / "log.csv", d / "log.csv")
    return "log.csv"


def _log_folder(d, g, t):
    (d / "data").mkdir()
    shutil.copyfile(g / "log.csv", d / "data" / "log.csv")
    return _est(str(d / "data" / "log.csv"), g, "--force", out=str(d / "data"))


def _user_folder(d, g, t):
    (d / "mine").mkdir()
    (d / "mine" / "thesis.tex").write_text("precious")
    return _est(_copy_log(d, g), g, "--force", out="mine")


def _user_folder_args():
    return ["--tables", "nope.npz", "-o", "mine", "--force"]


def _results_plus_user_file(d, g, t):
    shutil.copytree(g / "res", d / "res")
    (d / "res" / "notes.txt").write_text("mine")
    return _est(_copy_log(d, g), g, "--force", out="res")


def _report_over_user_folder(d, g, t):
    (d / "rep").mkdir()
    (d / "rep" / "keep.txt").write_text("x")
    return ["report", str(g / "res"), "-o", "rep", "--force"]


def _results_edit(name, text):
    def setup(d, g, t):
        shutil.copytree(g / "res", d / "res")
        (d / "res" / name).write_text(text)
        return ["report", "res", "-o", str(d / "res" / "rep")]
    return setup


def _nested_manifest(d, g, t):
    shutil.copytree(g / "res", d / "res")
    (d / "res" / "manifest.json").write_text("[" * 200_000 + "]" * 200_000)
    return ["report", "res", "-o", str(d / "res" / "rep")]


def _marker_in_mm(d, g, t):
    df = _frame(g)
    for ax in "xyz":
        df[f"m4_{ax}"] *= 1000.0
    return _est(_log(d, df), g)


def _time_steps(d, g, t):
    df = _frame(g)
    df["time"] = np.arange(len(df)) * 1e-300
    return _est(_log(d, df), g)


def _observer(old, new, cmd="precompute"):
    def setup(d, g, t):
        text = (CONFIGS / "observer.yaml").read_text()
        assert old in text
        (d / "obs.yaml").write_text(text.replace(old, new, 1))
        if cmd == "precompute":
            return ["precompute", "--observer", "obs.yaml", "-o", "o.npz"]
        return _est(_copy_log(d, g), g, "--observer", "obs.yaml")
    return setup


def _scenario(name=None, **fields):
    def setup(d, g, t):
        text = SCENARIO.format(name=name or "s")
        for k, v in fields.items():
            text = text.replace(f"  {k}: ", f"  {k}: {v} #", 1)
        (d / "s.yaml").write_text(text)
        return ["simulate", "s.yaml", "--tables", str(g / "t.npz"), "-o", "s.csv"]
    return setup


# (id, setup(d, good_dir, tables) -> args, exit status, message fragments)
CASES = [
    # --- user data never deleted
    ("estimate -o '' --force", lambda d, g, t: _est(_copy_log(d, g), g, "--force", out=""), 2,
     ["-o"]),
    ("estimate -o . --force (the current folder)",
     lambda d, g, t: _est(_copy_log(d, g), g, "--force", out="."), 1, ["current folder"]),
    ("estimate -o the log's folder --force", _log_folder, 1,
     ["data", "not written by softobs"]),
    ("estimate -o a folder of the user's --force", _user_folder, 1,
     ["mine", "not written by softobs"]),
    ("the user's folder is refused before any work",
     lambda d, g, t: [*_user_folder(d, g, t)[:1], "nope.csv", *_user_folder_args()], 1,
     ["mine", "not written by softobs"]),
    ("estimate -o results with a user file --force", _results_plus_user_file, 1,
     ["res", "not written by softobs"]),
    ("report -o a folder of the user's --force", _report_over_user_folder, 1,
     ["rep", "not written by softobs"]),
    ("simulate -o ''", lambda d, g, t: ["simulate", str(g / "tiny.yaml"), "--tables",
                                        str(g / "t.npz"), "-o", ""], 2, ["-o"]),
    ("precompute -o ''", lambda d, g, t: ["precompute", "-o", ""], 2, ["-o"]),
    ("precompute --plot ''", lambda d, g, t: ["precompute", "-o", "t.npz", "--plot", ""], 2,
     ["--plot"]),
    # --- tracebacks before: malformed tables, absurd cells, deep JSON
    ("tables pressures of strings", _tables(pressures=lambda t: np.array(["a", "b", "c", "d"])),
     1, ["bad.npz", "pressures"]),
    ("tables robot_yaml as an array", _tables(robot_yaml=np.zeros(3)), 1,
     ["bad.npz", "robot_yaml"]),
    ("tables robot_yaml as a float", _tables(robot_yaml=np.float64(1.5)), 1,
     ["bad.npz", "robot_yaml"]),
    ("tables robot_yaml as bytes", _tables(robot_yaml=np.bytes_(b"robot: {}")), 1,
     ["bad.npz", "robot_yaml"]),
    ("pressure cell 1e300", _cell("pressure", 1e300), 1, ["bad.csv", "line 7", "pressure"]),
    ("time stamps 1e-300 apart", _time_steps, 1, ["bad.csv", "line 3", "time"]),
    ("report of a manifest nested 200000 deep", _nested_manifest, 1,
     ["manifest.json", "SOFTOBS_MAX_JSON_DEPTH"]),
    ("tables of other markers", _tables(marker_names=lambda t: np.array(
        [f"x{i}" for i in range(len(t.marker_names))])), 1, ["bad.npz", "markers"]),
    ("log of 6 million blank lines", lambda d, g, t: _est(_blank_lines(d), g), 1,
     ["blank.csv", "lines", "SOFTOBS_MAX_SAMPLES"]),
    ("tables q of 1e300", _tables(q=lambda t: t.q * 0 + 1e300), 1, ["bad.npz", "'q'"]),
    ("report of a manifest with inputs: 5", _results_edit("manifest.json",
                                                          '{"inputs": 5, "configs": 7}'), 1,
     ["manifest.json", "inputs"]),
    ("report of junk contacts", _results_edit("contacts.csv", "start,end\nabc,1e308\n"), 1,
     ["contacts.csv", "non-numeric"]),
    ("scenario pressure 1e300", _scenario(**{"pressure": "{type: constant, value: 1.0e300}"}),
     1, ["s.yaml", "scenario.pressure"]),
    # --- silent nonsense before
    ("one marker in mm among metres", _marker_in_mm, 1, ["bad.csv", "marker m4", "mm"]),
    ("tables with NaN in M", _tables(M=lambda t: np.where(np.eye(t.n) > 0, np.nan, t.M)), 1,
     ["bad.npz", "'M'", "NaN"]),
    ("tables with a zero C1", _tables(C1=lambda t: np.zeros_like(t.C1)), 1,
     ["bad.npz", "C1", "the tables are damaged, not the markers"]),
    # --- misleading messages before
    ("marker cell 1e308", _cell("m2_y", 1e308), 1, ["bad.csv", "line 7", "m2_y"]),
    ("unwritable tables file", lambda d, g, t: ["precompute", "-o", "/proc/softobs-t.npz"], 1,
     ["/proc/softobs-t.npz"]),
    # --- left behind before
    ("precompute -o ok.npz --plot /proc/x.png",
     lambda d, g, t: ["precompute", "-o", "ok.npz", "--plot", "/proc/softobs-x.png"], 1,
     ["/proc/softobs-x.png", "--plot"]),
    # --- unbounded before (the rest: test_resources.py)
    ("pressure file /dev/zero", lambda d, g, t: _est(_copy_log(d, g), g, "--pressure",
                                                     "/dev/zero"), 1, ["/dev/zero"]),
    ("substeps 1e9", _observer("substeps: 1", "substeps: 1000000000", "estimate"), 1,
     ["substeps", "SOFTOBS_MAX_STEPS"]),
    ("scenario duration 1e9 s", _scenario(duration="1.0e9"), 1,
     ["s.yaml", "SOFTOBS_MAX_SAMPLES"]),
    ("tiny pressure_step", _observer("pressure_step: 0.05", "pressure_step: 1.0e-12"), 1,
     ["obs.yaml", "SOFTOBS_MAX_GRID"]),
]


def _snapshot(d):
    out = {}
    for root, dirs, files in os.walk(d):
        for n in dirs + files:
            p = os.path.join(root, n)
            out[os.path.relpath(p, d)] = None if os.path.isdir(p) else open(p, "rb").read()
    return out


@pytest.mark.parametrize("name, setup, status, fragments", CASES, ids=[c[0] for c in CASES])
def test_hostile(tmp_path, good, monkeypatch, name, setup, status, fragments):
    g, t = good
    monkeypatch.chdir(tmp_path)
    args = setup(tmp_path, g, t)
    before = _snapshot(tmp_path)
    res_before = _snapshot(g)
    r = CliRunner().invoke(main, args)
    assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)
    message = outcome_message(r, status)
    if status == 1:
        assert ".tmp" not in message        # the user's names, never a temp file's
    for frag in fragments:
        assert frag in message, (frag, message)
    assert _snapshot(tmp_path) == before     # nothing added, removed or changed
    assert _snapshot(g) == res_before


def test_names_from_data_stay_inside_the_output_folder(tmp_path, good, monkeypatch):
    g, _ = good
    monkeypatch.chdir(tmp_path)
    for name in ('"../../../escaped"', f'"{tmp_path}/abs/escaped"', '".."'):
        (tmp_path / "s.yaml").write_text(SCENARIO.format(name=name))
        r = CliRunner().invoke(main, ["simulate", "s.yaml", "--tables", str(g / "t.npz"),
                                      "--quiet"])
        assert r.exit_code == 0, r.output
    made = sorted(os.listdir(tmp_path / "build" / "logs"))
    assert len(made) == 3 and all("/" not in m and not m.startswith(".") for m in made)
    assert sorted(os.listdir(tmp_path)) == ["build", "s.yaml"]
    assert not (tmp_path / "abs").exists() and not (tmp_path.parent / "escaped.csv.gz").exists()
    # the overwrite rule looks at the sanitised path, the one that is written
    r = CliRunner().invoke(main, ["simulate", "s.yaml", "--tables", str(g / "t.npz"),
                                  "--quiet"])
    assert r.exit_code == 1 and "exists; pass --force" in r.output, r.output


def test_single_outlier_cell_is_rejected_and_counted(tmp_path, good):
    g, _ = good
    df = _frame(g)
    df.loc[20, "m3_x"] = 1e6
    log = _log(tmp_path, df)
    r = CliRunner().invoke(main, _est(log, g, out=str(tmp_path / "out")))
    assert r.exit_code == 0, r.output
    assert "1 marker sample(s) rejected as outliers" in r.output and "m3" in r.output
    import json

    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert any("outliers" in w for w in summary["warnings"])
    assert summary["contacts"] == 0                 # no fake contact from the spike
    clean = json.loads((g / "res" / "summary.json").read_text())
    assert summary["marker_residual_rms_m"] < 3 * clean["marker_residual_rms_m"]


def test_multi_log_failure_keeps_the_others_and_lists_it(tmp_path, good):
    g, _ = good
    shutil.copyfile(g / "log.csv", tmp_path / "a.csv")
    (tmp_path / "b.csv").write_text("time,pressure\n0,1\n")
    r = CliRunner().invoke(main, ["estimate", str(tmp_path / "a.csv"), str(tmp_path / "b.csv"),
                                  "--tables", str(g / "t.npz"), "-o", str(tmp_path / "out"),
                                  "--quiet"])
    assert r.exit_code == 1
    errors = [ln for ln in r.output.splitlines() if ln.startswith("Error: ")]
    assert len(errors) == 1 and "b.csv" in errors[0] and "1 of 2 logs failed" in errors[0]
    line = [ln for ln in r.output.splitlines() if ln.startswith("failed: ")]
    assert len(line) == 1 and line[0].startswith(f"failed: {tmp_path / 'b.csv'}: ")
    assert line[0].count(str(tmp_path / "b.csv")) == 1       # the log named once
    assert sorted(os.listdir(tmp_path / "out")) == ["a"]
    assert (tmp_path / "out" / "a" / "manifest.json").is_file()


def test_force_replaces_softobs_results(tmp_path, good):
    """The rule's other half: softobs's own results (and their report) are replaced."""
    g, _ = good
    shutil.copytree(g / "res", tmp_path / "res")
    r = CliRunner().invoke(main, ["report", str(tmp_path / "res")])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(main, _est(str(g / "log.csv"), g, "--force", "--quiet",
                                      out=str(tmp_path / "res")))
    assert r.exit_code == 0, r.output
    assert "report" not in os.listdir(tmp_path / "res")
