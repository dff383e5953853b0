"""``estimate --tables T.npz`` takes the robot and observer stored in the tables (issue 17)."""

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from softobs.cli import main
from softobs.units import PSI

ROOT = Path(__file__).resolve().parents[1]
OBSERVER = ROOT / "configs" / "observer.yaml"

SCENARIO = """\
scenario:
  name: tiny
  truth: nonlinear
  duration: 0.3
  rate: 100.0
  seed: 5
  pressure: {type: constant, value: 3.0}
  noise: {markers: 1.0e-5}
"""


def _invoke(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.fixture(scope="module")
def other(tmp_path_factory):
    """Tables made with an observer of other operating points and another L, and a log."""
    d = tmp_path_factory.mktemp("other")
    text = OBSERVER.read_text()
    assert "[1.5, 2.5, 3.0, 3.5]" in text and "L: 100.0" in text
    text = text.replace("[1.5, 2.5, 3.0, 3.5]", "[1.75, 2.75, 3.25]").replace(
        "L: 100.0", "L: 137.0")
    (d / "obs.yaml").write_text(text)
    r = _invoke("precompute", "--observer", d / "obs.yaml", "-o", d / "t.npz", "--quiet")
    assert r.exit_code == 0, r.output
    (d / "tiny.yaml").write_text(SCENARIO)
    r = _invoke("simulate", d / "tiny.yaml", "-o", d / "log.csv", "--quiet")
    assert r.exit_code == 0, r.output
    return d


def test_observer_and_robot_come_from_the_tables(other, tmp_path):
    r = _invoke("estimate", other / "log.csv", "--tables", other / "t.npz", "-o",
                tmp_path / "out")
    assert r.exit_code == 0, r.output
    assert "robot: the tables, observer: the tables" in r.stderr
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert "observer: the tables" in summary["tables"]
    s = summary["settings"]
    assert np.allclose(np.array(s["operating_points_pa"]) / PSI,
                       [1.75, 2.75, 3.25], rtol=1e-12)
    assert [g["L"] for g in s["gains"]] == [137.0] * 3
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert manifest["configs"]["observer_yaml"] == (other / "obs.yaml").read_text()


def test_an_explicit_observer_is_used_and_checked(other, tmp_path):
    # the shipped observer has four operating points: refused, naming the file
    r = _invoke("estimate", other / "log.csv", "--tables", other / "t.npz", "-o",
                tmp_path / "out", "--observer", OBSERVER)
    assert r.exit_code == 1
    assert "operating points" in r.stderr and "observer.yaml" in r.stderr
    assert not (tmp_path / "out").exists()
    # the same settings given explicitly: used, and said so
    r = _invoke("estimate", other / "log.csv", "--tables", other / "t.npz", "-o",
                tmp_path / "out2", "--observer", other / "obs.yaml")
    assert r.exit_code == 0, r.output
    assert f"observer: {other / 'obs.yaml'}" in r.stderr
    assert "robot: the tables" in r.stderr
