"""The installed package: a wheel built from this tree, in a fresh virtualenv, run elsewhere.

The commands must find the shipped robot, observer configs, scenarios and logs as
package data (``softobs.resources``), not through the source checkout. The test builds
the wheel from a copy of the tree (so the checkout gets no build artefacts), installs it
with its dependencies from the package index into a new virtualenv, and runs
``softobs info`` and ``softobs benchmark --quick`` in an empty folder.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
import venv
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ["softobs/resources/configs/robot.yaml", "softobs/resources/configs/observer.yaml",
           "softobs/resources/configs/observer-paper.yaml",
           "softobs/resources/configs/scenarios/contact.yaml"]
LOGS = ["case1", "case2", "case3", "contact", "ramp_free", "experiment"]


def _run(cmd, cwd, env=None, timeout=1500):
    """Run a command, failing the test with its output when it fails."""
    res = subprocess.run([str(c) for c in cmd], cwd=cwd, env=env, capture_output=True,
                         text=True, timeout=timeout)
    assert res.returncode == 0, f"{cmd} exited {res.returncode}:\n{res.stdout}\n{res.stderr}"
    return res


def _clean_env():
    """The environment without this virtualenv's activation (a user's fresh shell)."""
    env = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH")}
    return env


@pytest.mark.slow
def test_wheel_installs_and_runs_outside_the_checkout(tmp_path):
    tic = time.perf_counter()
    src = tmp_path / "src"
    shutil.copytree(ROOT, src, symlinks=True, ignore=shutil.ignore_patterns(
        ".venv", "build", "*.egg-info", ".git", "__pycache__", ".pytest_cache",
        ".ruff_cache", ".hypothesis", "*.nbi", "*.nbc"))
    dist = tmp_path / "dist"
    _run([sys.executable, "-m", "build", "--wheel", "--outdir", dist, src], cwd=tmp_path)
    wheels = list(dist.glob("softobs-*.whl"))
    assert len(wheels) == 1
    with zipfile.ZipFile(wheels[0]) as zf:
        names = set(zf.namelist())
    for name in SHIPPED + [f"softobs/resources/data/{s}.csv.gz" for s in LOGS]:
        assert name in names, f"{name} is not in the wheel"
    assert not any(n.startswith("tests/") for n in names)
    built = time.perf_counter()

    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=True)
    bin_dir = env_dir / ("Scripts" if os.name == "nt" else "bin")
    env = _clean_env()
    _run([bin_dir / "python", "-m", "pip", "install", "-q", wheels[0]], cwd=tmp_path, env=env)
    installed = time.perf_counter()

    work = tmp_path / "elsewhere"                 # no configs/ or data/ here
    work.mkdir()
    info = _run([bin_dir / "softobs", "info"], cwd=work, env=env)
    assert "reference-4disc" in info.stdout
    assert "coordinates 15" in info.stdout
    out = work / "bench"
    bench = _run([bin_dir / "softobs", "benchmark", "--quick", "-o", out], cwd=work, env=env)
    results = (out / "RESULTS.md").read_text()
    assert "| contact |" in results and "| case1 |" in results
    assert (out / "methods.csv").stat().st_size > 0
    assert not (work / "configs").exists() and not (work / "data").exists()
    done = time.perf_counter()
    print(f"\nwheel: build {built - tic:.1f} s, venv + install {installed - built:.1f} s, "
          f"info + benchmark --quick {done - installed:.1f} s; {bench.stdout[-200:]}")
