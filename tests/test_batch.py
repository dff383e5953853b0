"""Many logs: --jobs N processes and --dask, same bytes as one after the other (issue 17).

A failing log does not stop the others: every good log's results are written, the bad
one is listed, and the exit status is 1.
"""

import os

import pytest
from click.testing import CliRunner

from softobs.cli import main
from tests.cli_checks import SHORT_SCENARIO, tables_and_logs

COMPARED = ("estimates.csv", "markers.csv", "contacts.csv")


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """Three short logs of other seeds, a broken one, and tables."""
    d = tables_and_logs(tmp_path_factory.mktemp("logs"),
                        {f"log{seed}": SHORT_SCENARIO.format(seed=seed) for seed in (3, 4, 5)})
    paths = [d / f"log{seed}.csv" for seed in (3, 4, 5)]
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



WARM_CHECK = """
import sys
import numba.core.dispatcher as d

loaded = []
orig = d.Dispatcher._compile_for_args


def counted(self, *a, **k):
    loaded.append(self.py_func.__name__)
    return orig(self, *a, **k)


d.Dispatcher._compile_for_args = counted
from softobs.app.batch import Shared, run_one
from softobs.app.warm import warm
from softobs.model.tables import OperatingTables
from softobs.config.parse import parse_observer_config, parse_robot_config
from softobs.model.dynamics import Model

tables = OperatingTables.load(sys.argv[1])
rcfg = parse_robot_config(tables.robot_yaml, "robot")
shared = Shared(rcfg=rcfg, ocfg=parse_observer_config(tables.observer_yaml, "observer"),
                model=Model.from_config(rcfg), tables=tables)
assert warm(shared)
before = len(loaded)
res = run_one(shared, sys.argv[2], sys.argv[3])
assert res.ok, res.error
print("warmed:", sorted(set(loaded[:before])))
print("loaded after:", loaded[before:])
"""


@pytest.mark.parametrize("compressed", [False, True])
def test_warm_loads_every_kernel_a_log_calls(logs, tmp_path, compressed):
    """After warm(), a real log loads no numba kernel: forked workers start with them all.

    The warm-up serves numba's kernels, where the compiled libraries are not there
    (``SOFTOBS_KERNELS=jit`` here; with them, nothing is loaded at all:
    tests/test_compiled.py). The warm-up's log is an uncompressed CSV; a gzip log's blocks
    must be of the same type (read-only uint8) for its kernels to be the warm-up's.
    """
    import gzip
    import subprocess
    import sys

    d, paths = logs
    log = paths[0]
    if compressed:
        log = tmp_path / "log.csv.gz"
        log.write_bytes(gzip.compress(paths[0].read_bytes(), mtime=0))
    r = subprocess.run([sys.executable, "-c", WARM_CHECK, str(d / "t.npz"), str(log),
                        str(tmp_path / "out")], capture_output=True, text=True,
                       env=dict(os.environ, SOFTOBS_KERNELS="jit"))
    assert r.returncode == 0, r.stderr
    lines = dict(line.split(": ", 1) for line in r.stdout.strip().splitlines())
    assert "_lm_loop" in lines["warmed"] and "static_batch" in lines["warmed"]
    assert lines["loaded after"] == "[]"


@pytest.mark.parametrize("given", [None, "OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS",
                                   "MKL_NUM_THREADS"])
def test_a_worker_limits_blas_to_one_thread_unless_told(monkeypatch, given):
    """A worker keeps the BLAS threads the environment sets; without any, it takes one.

    The ``softobs`` command sets the BLAS variables it was not given to 1, so its forked
    workers always keep the command's threads; a dask worker started without them would
    otherwise run BLAS on every core.
    """
    import threadpoolctl

    from softobs import BLAS_THREADS
    from softobs.app import batch
    from softobs.parallel import ENV

    calls = []
    monkeypatch.setattr(threadpoolctl, "threadpool_limits",
                        lambda **kw: calls.append(kw))
    for name in BLAS_THREADS:
        monkeypatch.delenv(name, raising=False)
    if given:
        monkeypatch.setenv(given, "3")
    monkeypatch.setenv(ENV, "1")           # so that the teardown restores it
    monkeypatch.delenv(ENV)
    batch._one_thread()
    assert calls == ([] if given else [{"limits": 1}])
    assert os.environ[ENV] == "1"            # the row batches: one thread, not set before


@pytest.mark.parametrize("preset, expected", [(" ", "1"), ("", "1"), ("3", "3")])
def test_a_worker_runs_its_row_batches_on_one_thread_unless_told(monkeypatch, preset,
                                                                 expected):
    """A blank SOFTOBS_NUM_THREADS counts as unset (as for the command): one thread."""
    import threadpoolctl

    from softobs.app import batch
    from softobs.parallel import ENV, thread_count

    monkeypatch.setattr(threadpoolctl, "threadpool_limits", lambda **kw: None)
    monkeypatch.setenv(ENV, preset)
    batch._one_thread()
    assert os.environ[ENV] == expected and thread_count() == int(expected)
