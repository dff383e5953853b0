"""The start-up's long-lived objects: made without the garbage collector, then frozen.

Only in the console script's own process (``softobs.cli.run``); a ``CliRunner`` run, like
any library call, leaves the collector as it found it. The results are the same bytes.
"""

import gc
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from softobs.app.startup import long_lived
from softobs.cli import main
from tests.cli_checks import SHORT_SCENARIO, tables_and_logs

ROOT = Path(__file__).resolve().parents[1]

@pytest.fixture
def thawed():
    """The collector on and nothing frozen, before and after the test."""
    was = gc.isenabled()
    gc.enable()
    gc.unfreeze()
    yield
    gc.unfreeze()
    if not was:
        gc.disable()


def test_long_lived_collects_nothing_inside_and_freezes_after(thawed):
    class Node:                                   # tracked by the collector
        pass

    made = [Node() for _ in range(100)]
    with long_lived():
        assert not gc.isenabled()
        made += [Node() for _ in range(100)]
    assert gc.isenabled()
    assert gc.get_freeze_count() >= len(made)
    assert not any(any(o is m for m in made[:3]) for o in gc.get_objects())   # frozen


@pytest.mark.parametrize("enabled, on", [(False, True), (True, False)])
def test_long_lived_changes_nothing_when_told_not_to_or_when_the_collector_is_off(
        thawed, enabled, on):
    if not on:
        gc.disable()
    with long_lived(enabled):
        assert gc.isenabled() == on
    assert gc.isenabled() == on
    assert gc.get_freeze_count() == 0


def test_long_lived_turns_the_collector_back_on_after_an_error(thawed):
    with pytest.raises(ValueError, match="bad"), long_lived():
        raise ValueError("bad")
    assert gc.isenabled()


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    return tables_and_logs(tmp_path_factory.mktemp("startup"),
                           {"log": SHORT_SCENARIO.format(seed=7)})


def test_a_cli_runner_estimate_leaves_the_collector_as_it_was(thawed, log, tmp_path):
    r = CliRunner().invoke(main, ["estimate", str(log / "log.csv"), "--tables",
                                  str(log / "t.npz"), "-o", str(tmp_path / "out"), "--quiet"])
    assert r.exit_code == 0, r.output
    assert gc.isenabled()
    assert gc.get_freeze_count() == 0


def test_the_console_script_freezes_its_start_up_and_writes_the_same_bytes(log, tmp_path):
    args = ["estimate", str(log / "log.csv"), "--tables", str(log / "t.npz"), "--quiet"]
    r = CliRunner().invoke(main, [*args, "-o", str(tmp_path / "runner")])
    assert r.exit_code == 0, r.output
    # run() ends the process with os._exit after the exit handlers: one of them reports
    code = ("import atexit, gc; atexit.register(lambda: print('frozen', gc.get_freeze_count(),"
            " 'on', gc.isenabled())); from softobs.cli import run; run()")
    p = subprocess.run([sys.executable, "-c", code, *args, "-o", str(tmp_path / "script")],
                       capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 0, p.stderr
    words = p.stdout.split()
    assert words[0] == "frozen" and int(words[1]) > 10_000, p.stdout  # the imports' objects
    assert words[2:] == ["on", "True"], p.stdout
    for name in ("estimates.csv", "markers.csv", "contacts.csv"):
        assert ((tmp_path / "script" / name).read_bytes()
                == (tmp_path / "runner" / name).read_bytes()), name
