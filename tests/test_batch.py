"""Many logs: --jobs N processes and --dask, same bytes as one after the other (issue 17).

A failing log does not stop the others: every good log's results are written, the bad
one is listed, and the exit status is 1.
"""

import pytest
from click.testing import CliRunner

from softobs.cli import main

SCENARIO = """\
scenario:
  name: short
  truth: nonlinear
  duration: 0.3
  rate: 100.0
  seed: {seed}
  pressure: {{type: ramp, start: 2.8, end: 3.2, t0: 0.0, t1: 0.3}}
  noise: {{markers: 1.0e-4}}
"""

COMPARED = ("estimates.csv", "markers.csv", "contacts.csv")


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """Three short logs of other seeds, a broken one, and tables."""
    d = tmp_path_factory.mktemp("logs")
    r = CliRunner().invoke(main, ["precompute", "-o", str(d / "t.npz"), "--quiet"])
    assert r.exit_code == 0, r.output
    paths = []
    for seed in (3, 4, 5):
        (d / f"s{seed}.yaml").write_text(SCENARIO.format(seed=seed))
        r = CliRunner().invoke(main, ["simulate", str(d / f"s{seed}.yaml"), "-o",
                                      str(d / f"log{seed}.csv"), "--quiet"])
        assert r.exit_code == 0, r.output
        paths.append(d / f"log{seed}.csv")
    (d / "broken.csv").write_text("time,pressure\n0,1\n")
    return d, paths


def _estimate(d, paths, out, *extra):
    return CliRunner().invoke(main, ["estimate", *map(str, paths), "--tables", str(d / "t.npz"),
                                     "-o", str(out), "--quiet", *extra])


def _same(a, b, names):
    for name in names:
        for f in COMPARED:
            assert (a / name / f).read_bytes() == (b / name / f).read_bytes(), (name, f)


def test_jobs_give_the_bytes_of_one_process_and_list_a_failure(logs, tmp_path):
    d, paths = logs
    with_bad = [paths[0], d / "broken.csv", paths[1], paths[2]]
    r1 = _estimate(d, with_bad, tmp_path / "one", "--jobs", "1")
    r2 = _estimate(d, with_bad, tmp_path / "two", "--jobs", "2")
    for r in (r1, r2):
        assert r.exit_code == 1, r.output
        assert "failed: " in r.stderr and "broken.csv" in r.stderr
        assert r.stderr.strip().splitlines()[-1].startswith("Error: 1 of 4 logs failed")
        assert "Traceback" not in r.output
    names = ["log3", "log4", "log5"]
    for out in ("one", "two"):
        assert sorted(p.name for p in (tmp_path / out).iterdir()) == names
    _same(tmp_path / "one", tmp_path / "two", names)


def test_dask_cluster_gives_the_same_bytes(logs, tmp_path):
    distributed = pytest.importorskip("distributed")
    d, paths = logs
    r1 = _estimate(d, paths, tmp_path / "one")
    assert r1.exit_code == 0, r1.output
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        bad = d / "broken.csv"
        r2 = _estimate(d, [*paths, bad], tmp_path / "dask", "--dask", cluster.scheduler_address)
    assert r2.exit_code == 1, r2.output
    assert "broken.csv" in r2.stderr.strip().splitlines()[-1]
    names = ["log3", "log4", "log5"]
    assert sorted(p.name for p in (tmp_path / "dask").iterdir()) == names
    _same(tmp_path / "one", tmp_path / "dask", names)

