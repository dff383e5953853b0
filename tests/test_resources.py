"""Every input's cost is bounded before the work starts (issue 13, softobs.limits).

Each case builds a hostile input in a fresh folder and runs the real command line in a
separate process limited to 8 GiB of address space (``resource.setrlimit``); it must
stop with exit status 1 and one ``Error:`` line naming the limit (the environment
variable that raises it) within seconds, without a traceback and without writing.
"""

from __future__ import annotations

import dataclasses
import gzip
import io
import os
import subprocess
import sys
import time
import zipfile

import numpy as np
import pytest
from click.testing import CliRunner

from softobs.cli import main
from tests.conftest import CONFIGS

resource = pytest.importorskip("resource")

RUN = r"""
import resource, sys
resource.setrlimit(resource.RLIMIT_AS, (8 << 30, 8 << 30))
from softobs.cli import main
main(sys.argv[1:])
"""

SCENARIO = """
scenario:
  name: tiny
  truth: lpv
  duration: {duration}
  rate: {rate}
  pressure: {{type: constant, value: 3.0}}
  noise: {{markers: 1.0e-5}}
"""

#: "billion laughs": 9 levels of 9 aliases, 9**9 nodes when expanded
BOMB = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"{chr(98 + i)}: &{chr(98 + i)} [" + ", ".join([f"*{chr(97 + i)}"] * 9) + "]\n"
    for i in range(9))


@pytest.fixture(scope="module")
def good(tmp_path_factory, model, robot_cfg, observer_cfg):
    from softobs.model.tables import compute_tables

    d = tmp_path_factory.mktemp("resources")
    tables = compute_tables(model, observer_cfg.operating_points_pa, robot_yaml=robot_cfg.text,
                            observer_yaml=observer_cfg.text)
    tables.save(d / "t.npz")
    (d / "tiny.yaml").write_text(SCENARIO.format(duration=0.5, rate=100.0))
    r = CliRunner().invoke(main, ["simulate", str(d / "tiny.yaml"), "--tables", str(d / "t.npz"),
                                  "-o", str(d / "log.csv"), "--quiet"])
    assert r.exit_code == 0, r.output
    return d, tables


def _estimate(d, good_dir, log=None, *extra):
    return ["estimate", str(log or good_dir / "log.csv"), "--tables", str(good_dir / "t.npz"),
            "-o", str(d / "out"), *extra]


def _gzip_bomb(d, g):
    """A small gzip of blank lines that expands past the (lowered) input limit."""
    block = b"\n" * (1 << 24)
    with gzip.open(d / "bomb.csv.gz", "wb", compresslevel=1) as fh:
        for _ in range(5):                   # 80 MiB of newlines
            fh.write(block)
    return _estimate(d, g, d / "bomb.csv.gz"), {"SOFTOBS_MAX_INPUT_MB": "64"}


def _observer(old, new):
    def setup(d, g):
        text = (CONFIGS / "observer.yaml").read_text()
        assert old in text
        (d / "obs.yaml").write_text(text.replace(old, new, 1))
        return ["precompute", "--observer", str(d / "obs.yaml"), "-o", str(d / "o.npz")], {}
    return setup


def _substeps(d, g):
    text = (CONFIGS / "observer.yaml").read_text()
    assert "substeps: 1" in text
    (d / "obs.yaml").write_text(text.replace("substeps: 1", "substeps: 1000000000", 1))
    return _estimate(d, g, None, "--observer", str(d / "obs.yaml")), {}


def _scenario(duration, rate):
    def setup(d, g):
        (d / "s.yaml").write_text(SCENARIO.format(duration=duration, rate=rate))
        return ["simulate", str(d / "s.yaml"), "--tables", str(g / "t.npz"), "-o",
                str(d / "x.csv")], {}
    return setup


def _npz_member(name, header_shape=None, size=300 << 20):
    """The shipped tables plus (or with a replaced) member of `size` bytes of zeros."""
    def setup(d, g):
        with zipfile.ZipFile(g / "t.npz") as src, \
                zipfile.ZipFile(d / "t.npz", "w", zipfile.ZIP_DEFLATED) as dst:
            for info in src.infolist():
                if info.filename != name:
                    dst.writestr(info, src.read(info))
            with dst.open(name, "w", force_zip64=True) as fh:
                if header_shape is not None:
                    head = io.BytesIO()
                    np.lib.format.write_array_header_1_0(
                        head, {"descr": "<f8", "fortran_order": False, "shape": header_shape})
                    fh.write(head.getvalue())
                zeros = bytes(1 << 20)
                for _ in range(size >> 20):
                    fh.write(zeros)
        return ["estimate", str(g / "log.csv"), "--tables", str(d / "t.npz"), "-o",
                str(d / "out")], {}
    return setup


def _tables_text(robot_yaml, with_robot):
    def setup(d, g):
        _, tables = GOOD_TABLES
        dataclasses.replace(tables, robot_yaml=robot_yaml).save(d / "t.npz")
        extra = ["--robot", str(CONFIGS / "robot.yaml")] if with_robot else []
        return ["estimate", str(g / "log.csv"), "--tables", str(d / "t.npz"), "-o",
                str(d / "out"), *extra], {}
    return setup


def _nested_manifest(d, g):
    r = CliRunner().invoke(main, _estimate(d, g, None, "--quiet"))
    assert r.exit_code == 0, r.output
    (d / "out" / "manifest.json").write_text("[" * 200_000 + "]" * 200_000)
    return ["report", str(d / "out"), "-o", str(d / "rep")], {}


GOOD_TABLES = [None, None]

CASES = [
    ("gzip bomb", _gzip_bomb, ["bomb.csv.gz", "SOFTOBS_MAX_INPUT_MB"]),
    ("pressure from /dev/zero", lambda d, g: (_estimate(d, g, None, "--pressure", "/dev/zero"),
                                              {}), ["/dev/zero", "device"]),
    ("log from /dev/zero", lambda d, g: (_estimate(d, g, "/dev/zero"), {}),
     ["/dev/zero", "device"]),
    ("observer config from /dev/zero", lambda d, g: (
        _estimate(d, g, None, "--observer", "/dev/zero"), {}), ["/dev/zero", "device"]),
    ("tiny pressure_step", _observer("pressure_step: 0.05", "pressure_step: 1.0e-12"),
     ["pressure_step", "SOFTOBS_MAX_GRID"]),
    ("huge scenario duration", _scenario(1.0e9, 240.0), ["scenario.duration",
                                                         "SOFTOBS_MAX_SAMPLES"]),
    ("huge scenario rate", _scenario(10.0, 1.0e12), ["scenario.rate", "SOFTOBS_MAX_SAMPLES"]),
    ("huge substeps", _substeps, ["substeps", "SOFTOBS_MAX_STEPS"]),
    ("npz member too large", _npz_member("M.npy"), ["t.npz", "'M'", "SOFTOBS_MAX_TABLE_MB"]),
    ("npz header claims a huge array", _npz_member("q.npy", (10 ** 6, 10 ** 5), 1 << 20),
     ["t.npz", "'q'", "SOFTOBS_MAX_TABLE_MB"]),
    ("alias bomb in the tables' robot_yaml", _tables_text(BOMB, False),
     ["robot_yaml", "SOFTOBS_MAX_YAML_NODES"]),
    ("alias bomb in the tables' robot_yaml, --robot given", _tables_text(BOMB, True),
     ["robot_yaml", "SOFTOBS_MAX_YAML_NODES"]),
    ("huge text in the tables", _tables_text("#" * (17 << 20), False),
     ["robot_yaml", "SOFTOBS_MAX_CONFIG_MB"]),
    ("manifest nested 200000 deep", _nested_manifest, ["manifest.json",
                                                       "SOFTOBS_MAX_JSON_DEPTH"]),
]


@pytest.mark.parametrize("name, setup, fragments", CASES, ids=[c[0] for c in CASES])
def test_bounded(tmp_path, good, name, setup, fragments):
    g, _ = good
    GOOD_TABLES[:] = good
    args, env = setup(tmp_path, g)
    before = sorted(p.name for p in tmp_path.iterdir())
    if name.startswith("manifest"):
        before = sorted(p.name for p in tmp_path.iterdir())
    tic = time.perf_counter()
    r = subprocess.run([sys.executable, "-c", RUN, *args], capture_output=True, text=True,
                       env=dict(os.environ, **env), timeout=120)
    elapsed = time.perf_counter() - tic
    out = r.stdout + r.stderr
    assert r.returncode == 1, out
    assert "Traceback" not in out
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("Error: ")]
    assert len(errors) == 1 and lines[-1] == errors[0], out
    for frag in fragments:
        assert frag in errors[0], (frag, errors[0])
    assert elapsed < 60, elapsed
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_unknown_npz_member_is_never_read(tmp_path, good):
    """A large extra member is ignored: only the known keys are read."""
    g, _ = good
    args, _ = _npz_member("extra.npy")(tmp_path, g)
    r = subprocess.run([sys.executable, "-c", RUN, *args, "--quiet"], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "out" / "estimates.csv").is_file()


def test_limits_are_raised_by_their_variables(tmp_path, good, monkeypatch):
    from softobs import limits
    from softobs.errors import LimitError

    monkeypatch.setenv("SOFTOBS_MAX_SAMPLES", "10")
    with pytest.raises(LimitError, match="SOFTOBS_MAX_SAMPLES"):
        limits.check("samples", 11, "x")
    limits.check("samples", 10, "x")
    monkeypatch.setenv("SOFTOBS_MAX_SAMPLES", "lots")
    with pytest.raises(LimitError, match="positive number"):
        limits.value("samples")
    for lim in limits.LIMITS.values():      # every limit is documented
        assert lim.env in (CONFIGS.parent / "docs" / "limits.md").read_text()
