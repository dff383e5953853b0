"""Ctrl-C, SIGTERM and SIGHUP during a real ``softobs estimate`` (issue 13).

Each run is a separate process interrupted by a real signal: at seeded random moments,
and at three chosen moments (inside the compiled measurement kernel, while a results
file is being written, at the final rename). Every time: no crash (no negative exit
status, no traceback), the exit status is 128 + the signal (or 0 if the run finished
first), the previous results are intact or replaced by complete new ones, and no
staging, ``.old-`` or temporary file is left. 20 interrupts in all.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from softobs.atomic import ResultsFolder, clean_stale
from softobs.cli import main
from tests.conftest import CONFIGS

SCENARIO = """
scenario:
  name: sig
  truth: lpv
  duration: 4.0
  rate: 240.0
  pressure: {type: smooth, times: [0.0, 2.0, 4.0], values: [1.8, 3.3, 2.0]}
  noise: {markers: 1.0e-4}
"""

SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
FILES = ["columns.json", "contacts.csv", "estimates.csv", "manifest.json", "markers.csv",
         "summary.json"]

# A real softobs process, optionally slowed at one point so a signal can be aimed there;
# it prints the stage's name on stderr when it gets there.
SHIM = r"""
import os, sys, time
sys.argv[0] = "softobs"
import softobs  # from here on softobs handles the signals
stage = os.environ.get("SIGTEST_STAGE", "")

def mark():
    sys.stderr.write("STAGE " + stage + "\n"); sys.stderr.flush()

if stage == "start":
    mark()

if stage == "computing":
    import softobs.observe.observer as obs
    real = obs.measure
    def slowed(*a, **k):
        mark()
        return real(*a, **k)
    obs.measure = slowed
elif stage == "computing-slow":        # each log waits 2 s before its measurement
    import softobs.observe.observer as obs
    real = obs.measure
    def slowed(*a, **k):
        mark(); time.sleep(2.0)
        return real(*a, **k)
    obs.measure = slowed
elif stage == "worker-start":          # each worker waits 1 s once it is set up
    import softobs.app.batch as batch
    real_init = batch._init_forked
    def slowed_init(shared):
        real_init(shared)
        mark(); time.sleep(1.0)
    batch._init_forked = slowed_init
elif stage == "writing":
    import softobs.atomic as atomic
    real = atomic.write_csv_frames
    def slowed(path, frames, **k):
        mark(); time.sleep(1.0)
        return real(path, frames, **k)
    atomic.write_csv_frames = slowed
elif stage == "renaming":
    import softobs.atomic as atomic
    real = atomic.os.rename
    class _Os:
        def __getattr__(self, name):
            return getattr(os, name)
        def rename(self, src, dst):
            if ".tmp-" in os.path.basename(src):
                mark(); time.sleep(1.0)
            return real(src, dst)
    atomic.os = _Os()
from softobs.cli import main
main(sys.argv[1:])
"""


@pytest.fixture(scope="module")
def setup(tmp_path_factory, model, robot_cfg, observer_cfg):
    from softobs.model.tables import compute_tables

    d = tmp_path_factory.mktemp("signals")
    compute_tables(model, observer_cfg.operating_points_pa, robot_yaml=robot_cfg.text,
                   observer_yaml=observer_cfg.text).save(d / "t.npz")
    (d / "sig.yaml").write_text(SCENARIO)
    r = CliRunner().invoke(main, ["simulate", str(d / "sig.yaml"), "--tables", str(d / "t.npz"),
                                  "-o", str(d / "log.csv"), "--quiet"])
    assert r.exit_code == 0, r.output
    args = ["estimate", str(d / "log.csv"), "--tables", str(d / "t.npz"), "--robot",
            str(CONFIGS / "robot.yaml"), "--observer", str(CONFIGS / "observer.yaml"),
            "-o", str(d / "out"), "--quiet", "--force"]
    tic = time.perf_counter()
    rc, err = _run(args, None, None, "")      # the previous results, and a reference time
    assert rc == 0, err
    return d, args, time.perf_counter() - tic, (d / "out" / "estimates.csv").read_bytes()


def _stage_line(p) -> str:
    """Read ``p``'s stderr up to the next line that is not a warning, and return it all.

    A log's warnings may come before its stage; anything else ends the read, and the
    caller's check of the stage line sees it.
    """
    seen = line = ""
    while not seen or line.startswith("Warning: "):
        line = p.stderr.readline()
        seen += line
        if not line:
            break
    return seen


def _run(args, sig, delay, stage="start"):
    """Run softobs in a process; send `sig` after `delay` s (after the stage is reached)."""
    env = dict(os.environ, SIGTEST_STAGE=stage)
    p = subprocess.Popen([sys.executable, "-c", SHIM, *args], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, env=env, text=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    head = ""
    if stage:
        head = _stage_line(p)                   # wait until the stage is reached
        assert head.endswith(f"STAGE {stage}\n"), head
    if sig is not None:
        time.sleep(delay)
        p.send_signal(sig)
    out, err = p.communicate(timeout=120)
    return p.returncode, head + out + err


def _check(setup, rc, err, sig):
    d, _, _, reference = setup
    assert "Traceback" not in err and "Fatal Python error" not in err, err
    # 0: finished first; -sig: the signal came while the interpreter was shutting down
    # after a complete run (Python then restores the default action)
    assert rc in (0, 128 + int(sig), -int(sig)), (rc, err)
    if rc > 0:
        assert err.strip().splitlines()[-1] == "Aborted!", err
    # the previous results or complete new ones (the same bytes: same inputs)
    assert sorted(os.listdir(d / "out")) == FILES
    assert (d / "out" / "estimates.csv").read_bytes() == reference
    left = [n for n in os.listdir(d) if n.startswith(".") or n.endswith(".tmp")]
    left += [n for n in os.listdir(d / "out") if n.startswith(".")]
    assert not left, left


def test_interrupts_at_random_moments(setup):
    _, args, t_ref, _ = setup
    rng = np.random.default_rng(13)
    delays = rng.uniform(0.0, 0.9 * t_ref, size=12)
    for k, delay in enumerate(delays):
        sig = SIGNALS[k % 3]
        rc, err = _run(args, sig, float(delay))
        _check(setup, rc, err, sig)


@pytest.mark.parametrize("stage, sig, delay", [
    ("computing", signal.SIGINT, 0.05), ("computing", signal.SIGINT, 0.3),
    ("computing", signal.SIGTERM, 0.1), ("computing", signal.SIGHUP, 0.2),
    ("writing", signal.SIGINT, 0.2), ("writing", signal.SIGTERM, 0.2),
    ("renaming", signal.SIGINT, 0.2), ("renaming", signal.SIGHUP, 0.2),
])
def test_interrupt_at_a_chosen_moment(setup, stage, sig, delay):
    _, args, _, _ = setup
    rc, err = _run(args, sig, delay, stage)
    _check(setup, rc, err, sig)
    if stage == "renaming":
        # held back until the swap is complete, then delivered: new results, status 128+sig
        assert rc == 128 + int(sig)
    else:
        assert rc == 128 + int(sig)


def _dead_pid():
    """A process id that is surely not running (a finished child's)."""
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def _results(path, text="old"):
    path.mkdir()
    (path / "a.txt").write_text(text)
    (path / "manifest.json").write_text('{"softobs_version": "0", "files": ["a.txt", '
                                        '"manifest.json"]}')


def test_stale_staging_of_dead_runs_is_cleaned(tmp_path):
    out = tmp_path / "res"
    _results(out)
    pid = _dead_pid()
    (tmp_path / f".res.tmp-{pid}").mkdir()
    (tmp_path / f".res.tmp-{pid}" / "half.csv").write_text("x")
    (tmp_path / f".res.old-{pid}").mkdir()
    (tmp_path / f".res.tmp-{os.getppid()}").mkdir()     # a live process's: left alone
    with ResultsFolder(out, force=True) as rf:
        rf.write_text("a.txt", "new")
    assert len(rf.notes) == 2
    assert sorted(os.listdir(tmp_path)) == [f".res.tmp-{os.getppid()}", "res"]
    assert (out / "a.txt").read_text() == "new"


def test_results_left_only_in_old_are_restored(tmp_path):
    """A run killed between the two renames of its swap: the next run puts them back."""
    out = tmp_path / "res"
    old = tmp_path / f".res.old-{_dead_pid()}"
    _results(old, "previous")
    notes = clean_stale(out)
    assert notes and "restored" in notes[0]
    assert (out / "a.txt").read_text() == "previous" and not old.exists()


def test_signal_in_a_critical_step_is_held_back():
    from softobs import interrupts

    with interrupts.handled():
        with pytest.raises(interrupts.Terminate):
            with interrupts.deferred():
                os.kill(os.getpid(), signal.SIGTERM)
                for _ in range(1000):       # the handler would run here: held back
                    pass
                done = True
        assert done


def test_a_signal_retried_from_compiled_code_is_held_back_too(monkeypatch):
    """A Ctrl-C that came inside numba is retried by SIGALRM; a critical step holds it.

    The signal arrives in a frame of a module named like numba's, so its delivery is put
    off (SIGALRM in RETRY_S s). That retry falls inside ``deferred()``: it must wait for
    the end of the block, as the stop signals do, or it cuts a results folder's swap in
    half (the previous folder left as ``.<name>.old-<pid>``).
    """
    from softobs import interrupts

    # the retry comes 0.5 s after the signal: long after the block has begun, however
    # slow the machine
    monkeypatch.setattr(interrupts, "RETRY_S", 0.5)
    fake_numba = {"__name__": "numba.fake", "os": os, "signal": signal}
    exec("def inside():\n"
         "    os.kill(os.getpid(), signal.SIGINT)\n"
         "    for _ in range(1000):\n"
         "        pass\n", fake_numba)
    steps = []
    alarm_before = signal.getsignal(signal.SIGALRM)
    try:
        with interrupts.handled():
            fake_numba["inside"]()                  # held back: nothing raised here
            steps.append("left numba")
            try:
                with interrupts.deferred():
                    time.sleep(2 * interrupts.RETRY_S)   # the retry fires in here
                    steps.append("block done")
            except interrupts.Interrupt:
                steps.append("delivered")
    except KeyboardInterrupt:
        steps.append("delivered again")             # one signal, one exception
    assert steps == ["left numba", "block done", "delivered"]
    assert signal.getsignal(signal.SIGALRM) == alarm_before


class _Stopped(Exception):
    pass


def test_an_ignored_signal_in_a_critical_step_does_not_hide_another():
    """A worker ignores SIGINT (its parent decides); a Ctrl-C to the group inside the
    block must not take the place of the parent's stop (SIGUSR1) that follows it."""
    from softobs import interrupts

    def stop(_signum, _frame):
        raise _Stopped

    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGUSR1)}
    steps = []
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGUSR1, stop)
        with pytest.raises(_Stopped):
            with interrupts.deferred():
                os.kill(os.getpid(), signal.SIGINT)      # ignored, as before the block
                os.kill(os.getpid(), signal.SIGUSR1)     # held back, then delivered
                for _ in range(1000):
                    pass
                steps.append("block done")
        assert steps == ["block done"]
        assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN
    finally:
        for s, h in before.items():
            signal.signal(s, h)


def test_handlers_are_restored_after_a_command():
    before = [signal.getsignal(s) for s in SIGNALS]
    r = CliRunner().invoke(main, ["info"])
    assert r.exit_code == 0
    assert [signal.getsignal(s) for s in SIGNALS] == before


def test_interrupt_in_python_code_aborts_with_130(tmp_path, monkeypatch):
    import softobs.cli as cli

    def interrupted(*a, **k):
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(1.0)
        raise AssertionError("not interrupted")

    monkeypatch.setattr(cli, "_load_robot", interrupted)
    r = CliRunner().invoke(main, ["info"])
    assert r.exit_code == 130 and r.output.strip().endswith("Aborted!"), r.output
    assert not list(Path(tmp_path).iterdir())


def _four_logs(d, tmp_path):
    """Four copies of the setup's log, and the `estimate --jobs 2` arguments for them."""
    logs = []
    for i in range(4):
        logs.append(tmp_path / f"log{i}.csv")
        logs[-1].write_bytes((d / "log.csv").read_bytes())
    out = tmp_path / "many"
    return out, ["estimate", *map(str, logs), "--tables", str(d / "t.npz"), "-o", str(out),
                 "--quiet", "--jobs", "2"]


@pytest.mark.parametrize("stage, sig, group", [
    ("computing-slow", signal.SIGINT, True), ("computing-slow", signal.SIGTERM, False),
    ("worker-start", signal.SIGINT, True), ("worker-start", signal.SIGHUP, False)])
def test_interrupt_of_logs_run_in_processes(setup, tmp_path, stage, sig, group):
    """--jobs 2: a Ctrl-C (to the group) or a kill (of the command alone) stops every log.

    The running logs clean up, the waiting ones never start: no results folder, no
    staging folder, no traceback, exit status 128 + the signal, no process left.
    """
    d, args, _, _ = setup
    out, jargs = _four_logs(d, tmp_path)
    env = dict(os.environ, SIGTEST_STAGE=stage)

    def session():
        os.setsid()
        signal.signal(signal.SIGINT, signal.SIG_DFL)

    p = subprocess.Popen([sys.executable, "-c", SHIM, *jargs], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, env=env, text=True, preexec_fn=session)
    # the stage is reached by each worker (and first by the warm-up in the command
    # itself, where the compiled kernels are not there: softobs.app.warm)
    for _ in range(1 if stage == "worker-start" else 2 + _warms_up()):
        head = _stage_line(p)
        assert head.endswith(f"STAGE {stage}\n"), head
    time.sleep(0.3)
    if group:
        os.killpg(p.pid, sig)
    else:
        p.send_signal(sig)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 128 + int(sig), err
    assert "Traceback" not in err and err.strip().splitlines()[-1] == "Aborted!", err
    with pytest.raises(ProcessLookupError):     # the workers end with the command
        for _ in range(100):
            os.killpg(p.pid, 0)
            time.sleep(0.1)
    assert not out.exists() or not list(out.iterdir())    # no log went on running
    assert not [n for n in os.listdir(tmp_path) if n.startswith(".")]


def _warms_up() -> int:
    """Whether ``--jobs`` runs a warm-up log before it forks (numba's kernels): 1 or 0."""
    from softobs.app.warm import load_kernels

    return int(not load_kernels())


def _children(pid: int) -> list:
    """The process ids whose parent is ``pid`` (from /proc)."""
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(entry))
    return out


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc and prctl: Linux")
@pytest.mark.parametrize("victim", ["parent", "worker"])
def test_a_killed_process_of_a_jobs_run_ends_them_all(setup, tmp_path, victim):
    """kill -9 of the command (the workers end with it) or of one worker (the others are
    ended by the pool): no log runs on, nothing half-written is left."""
    d, args, _, _ = setup
    out, jargs = _four_logs(d, tmp_path)
    env = dict(os.environ, SIGTEST_STAGE="computing-slow")
    p = subprocess.Popen([sys.executable, "-c", SHIM, *jargs], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, env=env, text=True, start_new_session=True)
    for _ in range(2 + _warms_up()):            # the warm-up's, if any, both workers'
        head = _stage_line(p)
        assert head.endswith("STAGE computing-slow\n"), head
    workers = _children(p.pid)
    assert len(workers) == 2, workers
    if victim == "parent":
        p.kill()
    else:
        os.kill(workers[0], signal.SIGKILL)
    p.communicate(timeout=60)
    if victim == "worker":
        assert p.returncode == 1                  # every log failed: the pool broke
    tic = time.perf_counter()
    while any(Path(f"/proc/{w}").exists() and "Z" not in
              Path(f"/proc/{w}/stat").read_text().rsplit(")", 1)[1].split()[0]
              for w in workers if Path(f"/proc/{w}").exists()):
        assert time.perf_counter() - tic < 10, "a worker runs on"
        time.sleep(0.1)
    assert not out.exists() or not list(out.iterdir())     # no log finished
    assert not [n for n in os.listdir(tmp_path) if n.startswith(".")]
