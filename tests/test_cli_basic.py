"""The command line: info, precompute, simulate and their error paths (FORMATS.md).

Errors are one ``Error: ...`` line naming the file and exit status 1; click's usage
errors exit with 2; a failed command writes nothing.
"""

import gzip
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from softobs import __version__
from softobs.cli import main
from softobs.model.tables import OperatingTables

ROOT = Path(__file__).resolve().parents[1]
ROBOT = str(ROOT / "configs" / "robot.yaml")
OBSERVER = str(ROOT / "configs" / "observer.yaml")

SHORT = """\
scenario:
  name: short
  truth: nonlinear
  duration: 0.2
  rate: 240.0
  seed: 11
  pressure: {type: ramp, start: 2.9, end: 3.1, t0: 0.0, t1: 0.2}
  noise: {markers: 1.0e-4}
"""


@pytest.fixture
def run():
    runner = CliRunner()

    def invoke(*args):
        return runner.invoke(main, [str(a) for a in args], catch_exceptions=False)

    return invoke


def one_error_line(res, *names):
    """Exit 1, a single ``Error: ...`` line on stderr that names ``names``, no traceback."""
    assert res.exit_code == 1, (res.exit_code, res.stdout, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith("Error: "), lines[0]
    assert "Traceback" not in res.output
    for name in names:
        assert str(name) in lines[0], (name, lines[0])
    return lines[0]


# ----------------------------------------------------------------- version, help, info
def test_version(run):
    res = run("--version")
    assert res.exit_code == 0
    assert res.stdout.strip() == f"softobs, version {__version__}"


def test_help_lists_the_commands(run):
    res = run("--help")
    assert res.exit_code == 0
    for cmd in ("info", "precompute", "simulate", "estimate", "report"):
        assert re.search(rf"^\s+{cmd}\s", res.stdout, re.M), cmd
    assert run("-h").stdout == res.stdout


def test_info(run):
    res = run("info", "--robot", ROBOT)
    assert res.exit_code == 0, res.stderr
    out = res.stdout
    assert "discs 4, threads 3, coordinates 15" in out
    m = re.search(r"cond\(M\) = ([0-9.e+]+).*cond\(C1\) = ([0-9.e+]+), rank\(C1\) = (\d+) of "
                  r"(\d+)", out)
    assert m, out
    cond_M, cond_C1 = float(m.group(1)), float(m.group(2))
    assert 1e3 < cond_M < 1e8
    assert 10 < cond_C1 < 1e4
    assert (m.group(3), m.group(4)) == ("15", "15")
    assert "m7 (disc 4)" in out
    assert len(re.findall(r"^\s+disc \d: ", out, re.M)) == 4


# ----------------------------------------------------------------- precompute
def precompute(run, out):
    return run("precompute", "--robot", ROBOT, "--observer", OBSERVER, "-o", out, "--quiet")


def test_precompute_prints_four_rows_and_writes_a_loadable_file(run, tmp_path):
    out = tmp_path / "tmp" / "t.npz"                 # the folder is created
    res = precompute(run, out)
    assert res.exit_code == 0, res.stderr
    rows = [ln for ln in res.stdout.splitlines() if re.match(r"^\s+\d+\s+\d", ln)]
    assert len(rows) == 4, res.stdout
    psi = [float(r.split()[1]) for r in rows]
    assert psi == [1.5, 2.5, 3.0, 3.5]
    assert [int(r.split()[0]) for r in rows] == [1, 2, 3, 4]
    assert all(float(r.split()[2]) < 1e-9 for r in rows)      # residual
    assert res.stdout.splitlines()[0].split()[:3] == ["point", "psi", "residual"]
    with np.load(out, allow_pickle=False) as z:
        assert z["q"].shape == (4, 15)
    t = OperatingTables.load(out)
    assert t.robot_yaml == Path(ROBOT).read_text()
    assert t.observer_yaml == Path(OBSERVER).read_text()


def test_precompute_twice_gives_identical_bytes(run, tmp_path):
    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    assert precompute(run, a).exit_code == 0
    assert precompute(run, b).exit_code == 0
    assert a.read_bytes() == b.read_bytes()


# ----------------------------------------------------------------- simulate
@pytest.mark.parametrize("suffix", [".csv", ".csv.gz"])
def test_simulate_writes_a_log(run, tmp_path, suffix):
    scen = tmp_path / "short.yaml"
    scen.write_text(SHORT)
    out = tmp_path / f"log{suffix}"
    res = run("simulate", scen, "--robot", ROBOT, "-o", out, "--quiet")
    assert res.exit_code == 0, res.stderr
    data = out.read_bytes()
    if suffix == ".csv.gz":
        assert data[:2] == b"\x1f\x8b"
        data = gzip.decompress(data)
    df = pd.read_csv(out)
    assert len(df) == 49
    assert list(df.columns[:5]) == ["time", "pressure", "m1_x", "m1_y", "m1_z"]
    for c in ("m7_z", "true_q_alpha1", "true_qd_phi3", "true_p_beta2", "true_tau_psi1"):
        assert c in df.columns, c
    np.testing.assert_allclose(df["time"], np.arange(49) / 240.0, rtol=0, atol=1e-9)
    np.testing.assert_allclose(df["true_pressure"], np.linspace(2.9, 3.1, 49), rtol=1e-8)
    assert data.startswith(b"time,pressure,m1_x,")


def test_simulate_csv_and_gz_hold_the_same_text(run, tmp_path):
    scen = tmp_path / "short.yaml"
    scen.write_text(SHORT)
    a, b = tmp_path / "a.csv", tmp_path / "b.csv.gz"
    assert run("simulate", scen, "--robot", ROBOT, "-o", a, "--quiet").exit_code == 0
    assert run("simulate", scen, "--robot", ROBOT, "-o", b, "--quiet").exit_code == 0
    assert gzip.decompress(b.read_bytes()) == a.read_bytes()


def test_simulate_lpv_case(run, tmp_path):
    out = tmp_path / "case1.csv"
    res = run("simulate", ROOT / "configs" / "scenarios" / "case1.yaml", "--robot", ROBOT,
              "--observer", OBSERVER, "-o", out, "--quiet")
    assert res.exit_code == 0, res.stderr
    df = pd.read_csv(out)
    assert len(df) == 961
    assert df["true_subsystem"].tolist() == [1] * 240 + [2] * 240 + [3] * 240 + [4] * 241


# ----------------------------------------------------------------- error paths
def test_missing_robot_file(run, tmp_path):
    robot = tmp_path / "no_such_robot.yaml"
    out = tmp_path / "t.npz"
    res = run("precompute", "--robot", robot, "--observer", OBSERVER, "-o", out)
    one_error_line(res, robot)
    assert not out.exists()
    one_error_line(run("info", "--robot", robot), robot)


def test_robot_with_an_unknown_key(run, tmp_path):
    robot = tmp_path / "robot.yaml"
    robot.write_text(Path(ROBOT).read_text().replace("disc_shape:", "disc_shap:"))
    out = tmp_path / "t.npz"
    res = run("precompute", "--robot", robot, "--observer", OBSERVER, "-o", out)
    line = one_error_line(res, robot, "robot.disc_shap")
    assert "did you mean 'disc_shape'?" in line
    assert not out.exists()


def test_observer_with_non_increasing_operating_points(run, tmp_path):
    obs = tmp_path / "observer.yaml"
    text = Path(OBSERVER).read_text()
    assert "operating_points: [1.5, 2.5, 3.0, 3.5]" in text
    obs.write_text(text.replace("operating_points: [1.5, 2.5, 3.0, 3.5]",
                                "operating_points: [1.5, 3.0, 2.5, 3.5]"))
    out = tmp_path / "sub" / "t.npz"
    res = run("precompute", "--robot", ROBOT, "--observer", obs, "-o", out)
    line = one_error_line(res, obs, "observer.operating_points[2]")
    assert "strictly increasing" in line
    assert not out.exists() and not out.parent.exists()


def test_scenario_with_a_bad_key(run, tmp_path):
    scen = tmp_path / "bad.yaml"
    scen.write_text(SHORT.replace("duration:", "durration:"))
    for out in (tmp_path / "log.csv", tmp_path / "log.csv.gz"):
        res = run("simulate", scen, "--robot", ROBOT, "-o", out)
        line = one_error_line(res, scen, "scenario.durration")
        assert "did you mean 'duration'?" in line
        assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.yaml"]


def test_missing_scenario_file(run, tmp_path):
    scen = tmp_path / "nope.yaml"
    out = tmp_path / "log.csv"
    one_error_line(run("simulate", scen, "--robot", ROBOT, "-o", out), scen)
    assert not out.exists()


def test_unknown_option_is_a_usage_error(run, tmp_path):
    out = tmp_path / "t.npz"
    res = run("precompute", "--robot", ROBOT, "--bogus", "-o", out)
    assert res.exit_code == 2
    assert "No such option" in res.stderr and "--bogus" in res.stderr
    assert not out.exists()
    assert run("no-such-command").exit_code == 2


@pytest.mark.parametrize("args, status, first", [
    (["--version"], 0, "softobs, version"),
    (["estimate", "no-such-log.csv", "-o", "out", "--quiet"], 1,
     "Error: no-such-log.csv: file not found"),
    (["estimate", "--no-such-option"], 2, "Usage: "),
])
def test_console_script_ends_with_the_command_status(tmp_path, args, status, first):
    """run() (the console script) exits with the command's status and all its output."""
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-c", "from softobs.cli import run; run()", *args],
                       capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == status, r.stderr
    text = r.stdout if status == 0 else r.stderr
    assert first in text
    if status == 1:
        assert text.strip().splitlines()[-1].startswith(first)
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("argv0, preset, expected", [
    ("softobs", None, "1"), ("softobs", "2", "2"), ("python", None, "unset")])
def test_the_command_runs_blas_on_one_thread_unless_told(argv0, preset, expected):
    """softobs's 15 x 15 matrices: one BLAS thread for the command, not for an import."""
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items()
           if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    if preset is not None:
        env["OPENBLAS_NUM_THREADS"] = preset
    code = (f"import sys; sys.argv[0] = {argv0!r}; import os, softobs; "
            "print(os.environ.get('OPENBLAS_NUM_THREADS', 'unset'))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert r.stdout.strip() == expected, r.stderr
