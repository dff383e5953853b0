"""Bad input meets one clear ``Error:`` line, exit status 1 (2 for usage), no output.

Table-driven (issue 7): every case builds its broken input in a fresh folder, runs
the real command line, and checks the exit status, the message and that the output
path did not appear (or, when it existed, did not change).
"""

import gzip
import shutil

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from softobs.cli import main
from tests.cli_checks import outcome_message, tables_and_logs
from tests.conftest import CONFIGS

SCENARIO = """
scenario:
  name: tiny
  truth: lpv
  duration: 0.5
  rate: 100.0
  pressure: {type: constant, value: 3.0}
  noise: {markers: 1.0e-5}
"""


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    return tables_and_logs(tmp_path_factory.mktemp("good"), {"log": SCENARIO},
                           with_tables=True)


def robot_text(old=None, new=None):
    text = (CONFIGS / "robot.yaml").read_text()
    if old is not None:
        assert old in text, old
        text = text.replace(old, new, 1)
    return text


def observer_text(old=None, new=None):
    text = (CONFIGS / "observer.yaml").read_text()
    if old is not None:
        assert old in text, old
        text = text.replace(old, new, 1)
    return text


def log_frame(good):
    return pd.read_csv(good / "log.csv")


def write_log(d, df, name="bad.csv"):
    df.to_csv(d / name, index=False)
    return [str(d / name)]


# Each case: (id, setup(d, good) -> extra args, expected exit status, message fragments)
def _robot(old, new):
    def setup(d, good):
        (d / "robot.yaml").write_text(robot_text(old, new))
        return ["info", "--robot", str(d / "robot.yaml")]
    return setup


def _observer(old, new):
    def setup(d, good):
        (d / "obs.yaml").write_text(observer_text(old, new))
        return ["precompute", "--observer", str(d / "obs.yaml"), "-o", str(d / "out.npz")]
    return setup


def _estimate(mutate, extra=()):
    def setup(d, good):
        df = log_frame(good)
        args = mutate(d, df)
        return ["estimate", *args, "--tables", str(good / "t.npz"), "-o", str(d / "out"),
                *extra]
    return setup


def _drop(col):
    return _estimate(lambda d, df: write_log(d, df.drop(columns=[col])))


def _cell(row, col, value):
    def mutate(d, df):
        df = df.astype({col: object})
        df.loc[row, col] = value
        return write_log(d, df)
    return _estimate(mutate)


def _text(content, name="bad.csv", binary=False):
    def mutate(d, df):
        p = d / name
        p.write_bytes(content) if binary else p.write_text(content)
        return [str(p)]
    return _estimate(mutate)


def _scale_markers(factor, extra=()):
    def mutate(d, df):
        cols = [c for c in df.columns if c[:1] == "m" and c[-2:] in ("_x", "_y", "_z")]
        df[cols] = df[cols] * factor
        return write_log(d, df)
    return _estimate(mutate, extra)


def _time(fn):
    def mutate(d, df):
        df["time"] = fn(df["time"].to_numpy())
        return write_log(d, df)
    return _estimate(mutate)


def _scenario(text):
    def setup(d, good):
        (d / "scen.yaml").write_text(text)
        return ["simulate", str(d / "scen.yaml"), "--tables", str(good / "t.npz"), "-o",
                str(d / "out.csv")]
    return setup


def _pressure_file(fn, extra=()):
    def setup(d, good):
        df = log_frame(good)
        df.drop(columns=["pressure"]).to_csv(d / "markers.csv", index=False)
        fn(df[["time", "pressure"]].copy()).to_csv(d / "p.csv", index=False)
        return ["estimate", str(d / "markers.csv"), "--pressure", str(d / "p.csv"), "--tables",
                str(good / "t.npz"), "-o", str(d / "out"), *extra]
    return setup


def _tables(make):
    def setup(d, good):
        path = make(d, good)
        return ["estimate", str(good / "log.csv"), "--tables", str(path), "-o", str(d / "out")]
    return setup


def _tables_npz_without_keys(d, good):
    z = dict(np.load(good / "t.npz", allow_pickle=False))
    z.pop("K")
    np.savez(d / "t2.npz", **z)
    return d / "t2.npz"


CASES = [
    # --- robot config
    ("robot missing", lambda d, g: ["info", "--robot", str(d / "nope.yaml")], 1,
     ["nope.yaml"]),
    ("robot yaml syntax", _robot("  name: reference-4disc", "  name: [unclosed"), 1,
     ["robot.yaml", "line", "column", "YAML syntax error"]),
    ("robot misspelt key", _robot("  disc_shape:", "  disc_shap:"), 1,
     ["robot.disc_shap", "did you mean 'disc_shape'"]),
    ("robot negative radius", _robot("radius: 0.016, mass: 0.022", "radius: -0.016, mass: 0.022"),
     1, ["robot.discs[1].radius", "positive"]),
    ("robot negative mass", _robot("mass: 0.026", "mass: -0.026"), 1,
     ["robot.discs[2].mass"]),
    ("robot marker on missing disc", _robot("disc: 4, rim_deg: 180", "disc: 7, rim_deg: 180"), 1,
     ["robot.markers[6].disc"]),
    ("robot duplicate marker", _robot("name: m7", "name: m1"), 1, ["m1", "duplicate"]),
    ("robot wrong type", _robot("mass_damping: 30.0", "mass_damping: lots"), 1,
     ["robot.mass_damping", "number"]),
    # --- observer config
    ("observer not increasing", _observer("[1.5, 2.5, 3.0, 3.5]", "[1.5, 3.0, 2.5, 3.5]"), 1,
     ["observer.operating_points", "increasing"]),
    ("observer unknown key", _observer("  pressure_unit: psi", "  pressure_units: psi"), 1,
     ["observer.pressure_units", "did you mean 'pressure_unit'"]),
    ("observer bad gain", _observer("    k5: 1.1", "    k5: -1.1"), 1, ["observer.gains.k5"]),
    ("observer bad choice", _observer("model: nonlinear ", "model: magic "), 1,
     ["observer.model", "frozen"]),
    ("observer ill-posed pair", lambda d, g: [
        "estimate", str(g / "log.csv"), "--tables", str(g / "t.npz"), "-o", str(d / "out"),
        "--observer", str(_write(d / "obs.yaml", observer_text(
            "form: scaled", "form: literal")))], 1,
     ["observer.form", "parameterization: torque"]),
    # --- logs
    ("log missing", lambda d, g: ["estimate", str(d / "nope.csv"), "--tables",
                                  str(g / "t.npz"), "-o", str(d / "out")], 1, ["nope.csv"]),
    ("log empty", _text(""), 1, ["bad.csv", "empty"]),
    ("log binary", _text(b"\x00\x01\x02\xff" * 50, binary=True), 1, ["bad.csv"]),
    ("log not gzip", _text("time,pressure\n", name="bad.csv.gz"), 1, ["bad.csv.gz"]),
    ("log no time column", _drop("time"), 1, ["bad.csv", "time"]),
    ("log no pressure column", _drop("pressure"), 1, ["bad.csv", "pressure"]),
    ("log marker column missing", _drop("m3_y"), 1, ["bad.csv", "m3_y"]),
    ("log non-numeric cell", _cell(5, "m2_x", "abc"), 1, ["bad.csv", "line 7", "m2_x", "abc"]),
    ("log NaN pressure", _cell(3, "pressure", ""), 1, ["bad.csv", "line 5", "pressure"]),
    ("log negative pressure", _cell(3, "pressure", -2.0), 1, ["bad.csv", "line 5", "negative"]),
    ("log time not increasing", _time(lambda t: np.concatenate([t[:10], t[9:-1]])), 1,
     ["bad.csv", "time"]),
    ("log time decreasing", _time(lambda t: t[::-1].copy()), 1, ["bad.csv", "time"]),
    ("log one sample", _estimate(lambda d, df: write_log(d, df.iloc[:1])), 1, ["bad.csv"]),
    ("log in mm without the flag", _scale_markers(1000.0), 1,
     ["bad.csv", "--marker-unit mm"]),
    ("log unit flag wrong way", _scale_markers(1.0, ("--marker-unit", "mm")), 1,
     ["bad.csv", "--marker-unit"]),
    # --- separate pressure file
    ("pressure file short", _pressure_file(lambda p: p.iloc[5:-5]), 1,
     ["p.csv", "--hold-pressure"]),
    ("pressure file missing column", _pressure_file(lambda p: p.rename(
        columns={"pressure": "psi"})), 1, ["p.csv", "pressure"]),
    ("pressure file missing", lambda d, g: [
        "estimate", str(g / "log.csv"), "--pressure", str(d / "nope.csv"), "--tables",
        str(g / "t.npz"), "-o", str(d / "out")], 1, ["nope.csv"]),
    # --- tables
    ("tables missing", _tables(lambda d, g: d / "nope.npz"), 1,
     ["nope.npz", "softobs precompute"]),
    ("tables not npz", _tables(lambda d, g: _write(d / "t.npz", "not a zip")), 1,
     ["t.npz", "not a softobs tables file"]),
    ("tables lacking keys", _tables(_tables_npz_without_keys), 1, ["t2.npz", "K"]),
    ("tables of other operating points", lambda d, g: [
        "estimate", str(g / "log.csv"), "--tables", str(g / "t.npz"), "-o", str(d / "out"),
        "--observer", str(_write(d / "obs.yaml", observer_text(
            "[1.5, 2.5, 3.0, 3.5]", "[1.5, 2.5, 3.5]")))], 1,
     ["t.npz", "operating points"]),
    # --- scenarios
    ("scenario unknown key", _scenario(SCENARIO.replace("rate:", "rat:")), 1,
     ["scenario.rat", "did you mean 'rate'"]),
    ("scenario bad truth", _scenario(SCENARIO.replace("truth: lpv", "truth: real")), 1,
     ["scenario.truth"]),
    ("scenario force under lpv", _scenario(SCENARIO + "  contacts:\n    - {disc: 3, rim_deg: 0,"
                                           " force: [0, 1, 0], start: 0.1, end: 0.2}\n"), 1,
     ["scenario.contacts", "nonlinear"]),
    ("precompute does not converge", lambda d, g: [
        "precompute", "-o", str(d / "out.npz"), "--observer", str(_write(
            d / "obs.yaml", observer_text("max_iterations: 50", "max_iterations: 2").replace(
                "pressure_step: 0.05", "pressure_step: 4.0")))], 1,
     ["obs.yaml", "did not converge", "pressure_step"]),
    ("override makes an ill-posed pair", lambda d, g: [
        "estimate", str(g / "log.csv"), "--tables", str(g / "t.npz"), "-o", str(d / "out"),
        "--model", "linearized", "--observer", str(_write(d / "obs.yaml", observer_text(
            "parameterization: acceleration", "parameterization: torque")))], 1,
     ["obs.yaml", "observer.model", "--model linearized from the command line"]),
    # --- outputs
    ("output is a folder", lambda d, g: (d / "o.npz").mkdir() or [
        "precompute", "-o", str(d / "o.npz"), "--quiet"], 1, ["o.npz", "is a folder"]),
    # --- usage (click): exit status 2
    ("unknown option", lambda d, g: ["estimate", str(g / "log.csv"), "--frobnicate"], 2,
     ["--frobnicate"]),
    ("bad pressure unit", lambda d, g: ["estimate", str(g / "log.csv"), "--pressure-unit",
                                        "bar", "-o", str(d / "out")], 2, ["bar"]),
    ("no log given", lambda d, g: ["estimate", "-o", str(d / "out")], 2, ["LOGS"]),
]


def _write(path, text):
    path.write_text(text)
    return path


@pytest.mark.parametrize("name, setup, status, fragments", CASES, ids=[c[0] for c in CASES])
def test_bad_input(tmp_path, good, name, setup, status, fragments):
    args = setup(tmp_path, good)
    before = sorted(p.name for p in tmp_path.iterdir())
    r = CliRunner().invoke(main, args)
    message = outcome_message(r, status)
    for frag in fragments:
        assert frag in message, (frag, message)
    # nothing was written: no new file or folder (in particular no out/ or out.npz)
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_existing_results_are_left_intact_on_error(tmp_path, good):
    out = tmp_path / "out"
    r = CliRunner().invoke(main, ["estimate", str(good / "log.csv"), "--tables",
                                  str(good / "t.npz"), "-o", str(out), "--quiet"])
    assert r.exit_code == 0, r.output
    snapshot = {p.name: p.read_bytes() for p in out.iterdir()}
    bad = tmp_path / "bad.csv"
    bad.write_text("time,pressure\n0,1\n")
    r = CliRunner().invoke(main, ["estimate", str(bad), "--tables", str(good / "t.npz"), "-o",
                                  str(out), "--force"])
    assert r.exit_code == 1
    assert {p.name: p.read_bytes() for p in out.iterdir()} == snapshot


def test_interrupt_leaves_previous_results(tmp_path, good, monkeypatch):
    """Ctrl-C while writing: the previous results stay, no staging folder is left."""
    out = tmp_path / "out"
    args = ["estimate", str(good / "log.csv"), "--tables", str(good / "t.npz"), "-o", str(out),
            "--quiet"]
    assert CliRunner().invoke(main, args).exit_code == 0
    snapshot = {p.name: p.read_bytes() for p in out.iterdir()}
    import softobs.io.results as results

    real = results.contacts_frame

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    real_s = results.structured_frame
    monkeypatch.setattr(results, "contacts_frame", interrupted)
    monkeypatch.setattr(results, "structured_frame", interrupted)     # the default writer
    r = CliRunner().invoke(main, [*args, "--force"])
    assert r.exit_code != 0
    monkeypatch.setattr(results, "contacts_frame", real)
    monkeypatch.setattr(results, "structured_frame", real_s)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == snapshot
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_gzip_log_reads_like_plain(tmp_path, good):
    with open(good / "log.csv", "rb") as src, gzip.open(tmp_path / "log.csv.gz", "wb") as dst:
        shutil.copyfileobj(src, dst)
    for name in ("log.csv", "log.csv.gz"):
        src = good / name if name == "log.csv" else tmp_path / name
        r = CliRunner().invoke(main, ["estimate", str(src), "--tables", str(good / "t.npz"),
                                      "-o", str(tmp_path / name.replace(".", "_")), "--quiet"])
        assert r.exit_code == 0, r.output
    a = (tmp_path / "log_csv" / "estimates.csv").read_bytes()
    b = (tmp_path / "log_csv_gz" / "estimates.csv").read_bytes()
    assert a == b


def test_results_folders_get_distinct_names(tmp_path, good):
    """A dot-leading name keeps its stem; two logs named alike get their folder's name."""
    from softobs.cli import log_stem

    assert log_stem(".contact.csv.gz") == "contact"
    assert log_stem("run.v1.csv") == "run.v1" and log_stem("run.v2.csv") == "run.v2"
    for sub in ("a", "b"):
        (tmp_path / sub).mkdir()
        shutil.copyfile(good / "log.csv", tmp_path / sub / "run.csv")
    out = tmp_path / "out"
    r = CliRunner().invoke(main, ["estimate", str(tmp_path / "a" / "run.csv"),
                                  str(tmp_path / "b" / "run.csv"), "--tables",
                                  str(good / "t.npz"), "-o", str(out), "--quiet"])
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in out.iterdir()) == ["a_run", "b_run"]


@pytest.fixture
def no_tables(monkeypatch):
    """Make computing the tables fail the test: the refusal must come before them."""
    import softobs.model.tables as tables

    def not_wanted(*a, **k):
        raise AssertionError("the tables were computed before the refusal")

    monkeypatch.setattr(tables, "compute_tables", not_wanted)


@pytest.mark.parametrize("missing, named", [
    (("log",), "log"), (("pressure",), "pressure"), (("map",), "map"),
    (("log", "pressure"), "log"), (("map", "log"), "map")])
def test_a_missing_file_of_one_log_is_told_before_the_tables(tmp_path, good, no_tables,
                                                             missing, named):
    """A typo in a path: the one Error line read_any would give, and no tables computed."""
    files = {"log": good / "log.csv", "pressure": tmp_path / "p.csv",
             "map": tmp_path / "map.yaml"}
    files["pressure"].write_text("time,pressure\n0,3\n10,3\n")
    files["map"].write_text("markers: {}\n")
    for k in missing:
        files[k] = tmp_path / f"no-{k}.csv"
    r = CliRunner().invoke(main, ["estimate", str(files["log"]), "--pressure",
                                  str(files["pressure"]), "--marker-map", str(files["map"]),
                                  "-o", str(tmp_path / "out")])
    assert r.exit_code == 1, r.output
    assert r.stderr == (f"Error: {files[named]}: file not found (looked for "
                        f"{files[named]}); check the path\n")
    assert not (tmp_path / "out").exists()


def test_check_file_says_what_read_bytes_says(tmp_path):
    """The same message for a missing file, a folder and a path through a file."""
    from softobs.errors import DataError
    from softobs.io.text import check_file, read_bytes

    (tmp_path / "dir.csv").mkdir()
    (tmp_path / "file").write_text("x")
    for name in ("nope.csv", "dir.csv", "file/below.csv"):
        path = str(tmp_path / name)
        with pytest.raises(DataError) as opened:
            read_bytes(path)
        with pytest.raises(DataError) as checked:
            check_file(path)
        assert str(checked.value) == str(opened.value)
    check_file(str(tmp_path / "file"))      # a readable file passes


def _results_with_report(good, out):
    """A results folder of the good log, with a report/ as softobs report leaves it."""
    r = CliRunner().invoke(main, ["estimate", str(good / "log.csv"), "--tables",
                                  str(good / "t.npz"), "-o", str(out), "--quiet"])
    assert r.exit_code == 0, r.output
    (out / "report").mkdir()
    (out / "report" / "index.html").write_text("<p>report made by softobs</p>")
    (out / "report" / "errors.csv").write_text("e\n")


@pytest.mark.parametrize("case", ["log in the old report", "pressure from the old results"])
def test_force_never_deletes_a_file_the_run_reads(tmp_path, good, case):
    """A log kept in the old results' report/, or their estimates.csv read as the pressure
    file: --force refuses before any work, and everything stays.
    """
    out = tmp_path / "out"
    _results_with_report(good, out)
    if case == "log in the old report":
        log = out / "report" / "mylog.csv"
        shutil.copyfile(good / "log.csv", log)
        args, held = [str(log)], out / "report"
        expected = (f"Error: {out}: exists and was not written by softobs (no softobs "
                    "manifest.json, or it holds other files); --force replaces only "
                    "softobs's own results: choose another -o or move the folder away")
    else:
        held = out / "estimates.csv"
        args = [str(good / "log.csv"), "--pressure", str(held)]
        expected = (f"Error: {out}: holds {held}, an input of this run; --force would delete "
                    "it with the old results: move it out of the folder or choose another -o")
    before = {str(p): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    r = CliRunner().invoke(main, ["estimate", *args, "--tables", str(good / "t.npz"), "-o",
                                  str(out), "--force"])
    assert outcome_message(r, 1) == expected
    assert {str(p): p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    assert held.exists()


def test_the_old_report_is_said_removed_only_once_it_is(tmp_path, good):
    """A failed --force run keeps the old results and their report, and says nothing of it."""
    out = tmp_path / "out"
    _results_with_report(good, out)
    bad = tmp_path / "bad.csv"
    bad.write_text("time,pressure\n0,1\n")
    args = ["--tables", str(good / "t.npz"), "-o", str(out), "--force", "--quiet"]
    r = CliRunner().invoke(main, ["estimate", str(bad), *args])
    assert r.exit_code == 1 and "Warning" not in r.stderr, r.stderr
    assert (out / "report" / "index.html").exists()
    r = CliRunner().invoke(main, ["estimate", str(good / "log.csv"), *args])
    assert r.exit_code == 0, r.output
    assert r.stderr.splitlines()[-1] == (f"Warning: {out}/report (made from the old results) "
                                         f"was removed with them; rerun 'softobs report {out}'")
    assert not (out / "report").exists()


@pytest.mark.parametrize("n_logs", [1, 2])
def test_a_parent_of_the_results_folder_that_is_a_file(tmp_path, good, no_tables, n_logs):
    """Refused before any work, naming the parent (several logs: their common folder's)."""
    (tmp_path / "f.csv").write_text("x")
    shutil.copyfile(good / "log.csv", tmp_path / "other.csv")
    logs = [str(good / "log.csv"), str(tmp_path / "other.csv")][:n_logs]
    out = tmp_path / "f.csv" / "x"
    r = CliRunner().invoke(main, ["estimate", *logs, "-o", str(out)])
    msg = outcome_message(r, 1)
    assert msg.startswith(f"Error: {out}"), msg
    assert msg.endswith(f": a parent of it ({tmp_path / 'f.csv'}) is a file, not a folder; "
                        "choose another -o"), msg
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.csv", "other.csv"]


def test_parquet_without_pyarrow_is_refused_before_any_work(tmp_path, good, no_tables):
    import importlib.util

    if importlib.util.find_spec("pyarrow") is not None:
        pytest.skip("pyarrow is installed")
    r = CliRunner().invoke(main, ["estimate", str(good / "log.csv"), "-o",
                                  str(tmp_path / "deep" / "er" / "out"), "--parquet"])
    assert outcome_message(r, 1) == "Error: --parquet needs pyarrow: pip install " \
                                    "'softobs[parquet]'"
    assert list(tmp_path.iterdir()) == []


def test_a_missing_marker_map_of_several_logs_is_told_once(tmp_path, good, no_tables):
    mm = tmp_path / "nomap.yaml"
    shutil.copyfile(good / "log.csv", tmp_path / "other.csv")
    r = CliRunner().invoke(main, ["estimate", str(good / "log.csv"), str(tmp_path / "other.csv"),
                                  "--marker-map", str(mm), "-o", str(tmp_path / "out")])
    assert r.exit_code == 1 and r.stderr == (f"Error: {mm}: file not found (looked for {mm}); "
                                             "check the path\n"), r.stderr


def test_jobs_and_dask_exclude_each_other(tmp_path, good):
    r = CliRunner().invoke(main, ["estimate", str(good / "log.csv"), "--jobs", "2", "--dask",
                                  "tcp://127.0.0.1:1", "-o", str(tmp_path / "out")])
    assert r.exit_code == 2, r.output
    assert r.stderr.splitlines()[-1] == ("Error: --jobs and --dask exclude each other (the "
                                         "scheduler's workers are the processes)")


def test_a_pipe_is_refused_not_waited_on(tmp_path, good, no_tables):
    """A named pipe as the log: one Error line, at once (reading it twice would hang)."""
    import os
    import threading

    fifo = tmp_path / "log.csv"
    os.mkfifo(fifo)

    def unblock():     # had the command opened the pipe, each open ends (at EOF), in time
        import time

        for _ in range(30):
            time.sleep(1)
            try:
                os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))
            except OSError:
                pass                  # no reader: nothing waits on the pipe

    threading.Thread(target=unblock, daemon=True).start()
    r = CliRunner().invoke(main, ["estimate", str(fifo), "-o", str(tmp_path / "out")])
    assert outcome_message(r, 1) == (f"Error: {fifo}: is a pipe, not a file (a log is read "
                                     "more than once); save the stream to a file and give "
                                     "that")
