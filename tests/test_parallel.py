"""Row-parallel batches (softobs.parallel): the same bits on any number of threads."""

import threading

import numpy as np
import pytest

from softobs import parallel
from softobs.parallel import MIN_ROWS, split_rows, thread_count


def _parts(n_rows, threads):
    seen = []
    lock = threading.Lock()

    def run(a, b):
        with lock:
            seen.append((a, b))

    split_rows(n_rows, run, threads=threads)
    return sorted(seen)


#: (rows, threads) -> parts: one per thread while each has MIN_ROWS rows or more
PARTS = {(0, 1): 1, (0, 8): 1, (1, 3): 1, (MIN_ROWS - 1, 8): 1, (2 * MIN_ROWS, 1): 1,
         (2 * MIN_ROWS, 2): 2, (2 * MIN_ROWS, 3): 2, (2 * MIN_ROWS, 8): 2,
         (5 * MIN_ROWS + 3, 2): 2, (5 * MIN_ROWS + 3, 3): 3, (5 * MIN_ROWS + 3, 8): 5}


@pytest.mark.parametrize("n_rows, threads", sorted(PARTS))
def test_parts_cover_every_row_once(n_rows, threads):
    parts = _parts(n_rows, threads)
    rows = np.concatenate([np.arange(a, b) for a, b in parts]) if parts else np.array([])
    assert np.array_equal(rows, np.arange(n_rows))
    assert len(parts) == PARTS[n_rows, threads]
    if len(parts) > 1:
        assert min(b - a for a, b in parts) >= MIN_ROWS


def test_parts_run_in_threads():
    names = set()
    together = threading.Barrier(4, timeout=30)     # four parts at once: four threads

    def run(a, b):
        names.add(threading.current_thread().name)
        together.wait()

    split_rows(4 * MIN_ROWS, run, threads=4)
    assert len(names) == 4 and threading.current_thread().name in names


def test_a_part_s_exception_reaches_the_caller():
    def run(a, b):
        if a > 0:
            raise ValueError(f"rows {a}..{b}")

    with pytest.raises(ValueError, match="rows"):
        split_rows(2 * MIN_ROWS, run, threads=2)


@pytest.mark.parametrize("value, expected", [("1", 1), ("3", 3), (" 2 ", 2)])
def test_thread_count_from_the_environment(monkeypatch, value, expected):
    monkeypatch.setenv(parallel.ENV, value)
    assert thread_count() == expected


@pytest.mark.parametrize("value", ["0", "-2", "two", "1.5"])
def test_a_bad_thread_count_is_a_config_error_naming_the_variable(monkeypatch, value):
    from softobs.errors import ConfigError

    monkeypatch.setenv(parallel.ENV, value)
    with pytest.raises(ConfigError, match=rf"SOFTOBS_NUM_THREADS='{value}': not a whole "):
        thread_count()


BAD_THREADS = ("Error: SOFTOBS_NUM_THREADS='four': not a whole number of threads >= 1; set "
               "it to 1 (no threads) or more, or unset it to use every core this process "
               "may use")


def _commands(tmp_path):
    """Each command of the workflow, with what it would write (None: it writes nothing)."""
    from softobs.resources import shipped

    log, other = str(shipped("data", "case1.csv.gz")), str(shipped("data", "case2.csv.gz"))
    scenario = str(shipped("scenarios", "case1.yaml"))
    cal = str(shipped("data", "calibration/CAL.yaml"))
    out = tmp_path / "out"
    return [
        (["info"], None),
        (["precompute", "-o", str(out / "t.npz")], out / "t.npz"),
        (["simulate", scenario, "-o", str(out / "log.csv.gz")], out / "log.csv.gz"),
        (["estimate", log, "-o", str(out / "est")], out / "est"),
        (["estimate", log, other, "-o", str(out / "two"), "--jobs", "2"], out / "two"),
        (["report", str(tmp_path), "-o", str(out / "report")], out / "report"),
        (["calibrate", cal, "-o", str(out / "robot.yaml")], out / "robot.yaml"),
        (["tune", log, "-o", str(out / "observer.yaml")], out / "observer.yaml"),
        (["benchmark", "--quick", "-o", str(out / "bench")], out / "bench"),
    ]


def test_every_command_refuses_a_bad_thread_count_before_any_work(tmp_path, monkeypatch):
    """The variable is read once, before any command runs (not only where a batch splits).

    ``precompute``'s batches are too short to be split, so it used to run with the bad
    value; ``simulate`` stopped only at its first long batch.
    """
    from click.testing import CliRunner

    from softobs.cli import main

    monkeypatch.setenv(parallel.ENV, "four")
    commands = _commands(tmp_path)
    assert {c[0] for c, _ in commands} == set(main.commands)       # none left out
    for args, written in commands:
        r = CliRunner().invoke(main, args)
        assert r.exit_code == 1, (args, r.output)
        assert r.output.strip().splitlines() == [BAD_THREADS], args
        assert written is None or not written.exists(), args


@pytest.mark.parametrize("value", [None, "", "  "])
def test_an_unset_or_blank_thread_count_sets_none(monkeypatch, value):
    if value is None:
        monkeypatch.delenv(parallel.ENV, raising=False)
    else:
        monkeypatch.setenv(parallel.ENV, value)
    assert parallel.threads_set() is None


def _usage_cases(tmp_path):
    """Refused combinations of options: (arguments, the message's line, the output)."""
    a, b = tmp_path / "a" / "log.csv", tmp_path / "b" / "log.csv"
    for p in (a, b, tmp_path / "c" / "a" / "log.csv"):
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text("time,pressure\n")
    out = tmp_path / "out"
    return [
        (["precompute", "-o", " "], "Error: Invalid value for '-o/--output': an empty name "
         "is not a path; give a file or folder name", None),
        (["estimate", str(a), "--compress", "--parquet", "-o", str(out)],
         "Error: --compress and --parquet exclude each other", out),
        (["estimate", str(a), str(b), "--pressure", str(a), "-o", str(out)],
         "Error: --pressure goes with a single log", out),
        (["estimate", str(a), str(b), str(tmp_path / "c" / "a" / "log.csv"), "-o", str(out)],
         "Error: several logs would write to the same results folder (a_log); give them "
         "distinct names", out),
    ]


@pytest.mark.parametrize("threads", [None, "four"])
def test_usage_errors_come_before_the_thread_count(tmp_path, monkeypatch, threads):
    """click's checks, the command class's (an empty -o) and a command's own refused
    combinations of options (estimate's) are usage errors: exit status 2, the one line,
    before a bad SOFTOBS_NUM_THREADS is looked at and before any work."""
    from click.testing import CliRunner

    from softobs.cli import main

    if threads is None:
        monkeypatch.delenv(parallel.ENV, raising=False)
    else:
        monkeypatch.setenv(parallel.ENV, threads)
    for args, line, written in _usage_cases(tmp_path):
        r = CliRunner().invoke(main, args)
        assert r.exit_code == 2, (args, r.output)
        lines = r.output.strip().splitlines()
        # click's form: the usage, where to find help, then the one Error: line
        assert lines[0].startswith(f"Usage: main {args[0]} [OPTIONS]"), (args, r.output)
        assert lines[1] == f"Try 'main {args[0]} --help' for help.", (args, r.output)
        assert lines[-1] == line and sum(ln.startswith("Error:") for ln in lines) == 1, args
        assert "Traceback" not in r.output
        assert written is None or not written.exists(), args


@pytest.mark.parametrize("unset", [True, False])
def test_thread_count_default_is_the_usable_cores(monkeypatch, unset):
    import os

    if unset:
        monkeypatch.delenv(parallel.ENV, raising=False)
    else:
        monkeypatch.setenv(parallel.ENV, " ")            # blank: as if unset
    # three cores this process may use, of eight
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 2, 5}, raising=False)
    monkeypatch.setattr(parallel.cgroups, "cpu_limit", lambda: None)   # whatever the machine
    monkeypatch.setattr(os, "cpu_count", lambda: 8)
    assert thread_count() == 3


def _trajectory(model, T, seed):
    rng = np.random.default_rng(seed)
    n = model.n
    Q = model.rest + 0.2 * rng.standard_normal((T, n))
    V = rng.standard_normal((T, n))
    A = 10.0 * rng.standard_normal((T, n))
    P = rng.uniform(0.0, 3e4, T)
    Q[rng.integers(0, T, 7)] = np.nan               # missing samples stay NaN rows
    return Q, V, A, P


@pytest.mark.parametrize("threads", ["2", "3"])
def test_model_batches_have_the_bits_of_one_thread(model, monkeypatch, threads):
    T = 3 * MIN_ROWS + 11
    Q, V, A, P = _trajectory(model, T, seed=7)
    monkeypatch.setenv(parallel.ENV, "1")
    one = (*model.inverse_dynamics(Q, V, A, P), model.static_batch(Q, P),
           model.markers_batch(Q))
    monkeypatch.setenv(parallel.ENV, threads)
    many = (*model.inverse_dynamics(Q, V, A, P), model.static_batch(Q, P),
            model.markers_batch(Q))
    for a, b in zip(one, many, strict=True):
        assert a.tobytes() == b.tobytes()


def test_model_batches_match_the_per_sample_terms(model, monkeypatch):
    """The split rows are the per-sample model's: tau = M a + h + dV/dq - P b + D."""
    monkeypatch.setenv(parallel.ENV, "2")
    T = 2 * MIN_ROWS
    Q, V, A, P = _trajectory(model, T, seed=3)
    tau, p = model.inverse_dynamics(Q, V, A, P)
    Y = model.markers_batch(Q)
    for k in (0, MIN_ROWS - 1, MIN_ROWS, T - 1):      # both sides of the split
        if np.isnan(Q[k]).any():
            assert np.isnan(Y[k]).all()
            continue
        t = model.terms(Q[k], V[k])
        expect = t.M @ A[k] + t.h + t.dVdq - P[k] * t.b + t.D
        np.testing.assert_allclose(tau[k], expect, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(p[k], t.M @ V[k], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(Y[k].ravel(), model.markers(Q[k]), rtol=0, atol=1e-15)


@pytest.mark.parametrize("threads", [1, 2, 5])
def test_map_in_threads_keeps_the_order(threads):
    out = parallel.map_in_threads(lambda x: x * x, range(23), threads=threads)
    assert out == [x * x for x in range(23)]
    assert parallel.map_in_threads(lambda x: x, [], threads=threads) == []


def test_csv_blocks_formatted_in_threads_are_the_bytes_of_one(monkeypatch):
    from softobs.atomic import FORMAT_ROWS, Table, csv_bytes

    rng = np.random.default_rng(5)
    T = 3 * FORMAT_ROWS + 17
    t = Table({"time": np.arange(T) / 240.0, "x": rng.standard_normal(T) * 1e-3,
               "n": rng.integers(-5, 5, T), "y": np.where(rng.random(T) < 0.1, np.nan,
                                                         rng.standard_normal(T))})
    monkeypatch.setenv(parallel.ENV, "1")
    one = csv_bytes(t)
    monkeypatch.setenv(parallel.ENV, "3")
    assert csv_bytes(t) == one
    assert one.count(b"\n") == T + 1


@pytest.mark.parametrize("T, threads, blocks", [
    (12_001, 2, [6001, 6000]), (12_001, 1, [6001, 6000]), (16_384, 2, [8192, 8192]),
    (16_385, 2, [4097, 4097, 4097, 4094]), (1_500, 2, [1024, 476]), (500, 4, [500]),
    (3, 2, [3])])
def test_csv_blocks_are_as_even_as_the_threads_allow(monkeypatch, T, threads, blocks):
    """At most FORMAT_ROWS rows a block, a whole number of blocks a thread, nearly equal."""
    from softobs import atomic

    seen = []
    real = atomic._compiled

    def spy(cols, specs, float_format):
        seen.append(len(cols[0]))
        return real(cols, specs, float_format)

    monkeypatch.setattr(atomic, "_compiled", spy)
    monkeypatch.setenv(parallel.ENV, str(threads))
    data = atomic.csv_bytes(atomic.Table({"x": np.arange(T) / 7.0}))
    assert sorted(seen, reverse=True) == blocks          # the threads finish in any order
    assert data.count(b"\n") == T + 1


def test_model_torques_without_momentum_have_the_torque_bits(model, tables, monkeypatch):
    """p^ left out: tau over blocks (the p scratch reused) is the stored run's, in threads."""
    from softobs.observe.observer import model_torques

    monkeypatch.setenv(parallel.ENV, "2")
    T = 2 * MIN_ROWS + 5
    Q, V, A, P = _trajectory(model, T, seed=11)
    Q = np.nan_to_num(Q, nan=0.1)
    sub = np.zeros(T, dtype=int)
    tau, p = model_torques(model, tables, "nonlinear", sub, Q, V, A, P)
    for block in (7, MIN_ROWS + 1, 10**6):
        got, none = model_torques(model, tables, "nonlinear", sub, Q, V, A, P, block=block,
                                  momentum=False)
        assert none is None and got.tobytes() == tau.tobytes()
    assert model.momentum(Q, V).tobytes() == p.tobytes()


@pytest.mark.parametrize("quota, expected", [(None, 8), (2, 2), (16, 8)])
def test_usable_cores_are_the_affinity_within_the_quota(monkeypatch, quota, expected):
    import os

    monkeypatch.setattr(parallel.cgroups, "cpu_limit", lambda: quota)
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(8)), raising=False)
    monkeypatch.delenv(parallel.ENV, raising=False)
    assert parallel.usable_cores() == expected
    assert thread_count() == expected


def test_jobs_0_runs_one_process_per_usable_core(monkeypatch):
    """--jobs 0 asks usable_cores(), not the machine's count: 1 runs here, in order."""
    import os

    from softobs.app import batch

    monkeypatch.setattr(parallel, "usable_cores", lambda: 1)
    monkeypatch.setattr(os, "cpu_count", lambda: 64)
    ran = []
    monkeypatch.setattr(batch, "run_one",
                        lambda shared, path, out, progress=None, catch=True:
                        ran.append(path) or batch.LogResult(path, out))
    monkeypatch.setattr(batch, "_context", lambda: pytest.fail("no process pool for 1 core"))
    got = batch.run_many(object(), ["a", "b"], ["oa", "ob"], jobs=0)
    assert ran == ["a", "b"] and [r.path for r in got] == ["a", "b"]


def test_a_short_batch_or_one_item_reads_no_thread_count(monkeypatch):
    """The count (the environment, the control groups' files) only where it can matter."""
    monkeypatch.setattr(parallel, "thread_count", lambda: pytest.fail("counted"))
    rows = []
    split_rows(2 * MIN_ROWS - 1, lambda a, b: rows.append((a, b)))
    assert rows == [(0, 2 * MIN_ROWS - 1)]
    assert parallel.map_in_threads(lambda x: 2 * x, [21]) == [42]
    assert parallel.map_in_threads(lambda x: x, []) == []
