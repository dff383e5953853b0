"""The mutation runner's own machinery (tools/mutants.py): which mutants, applied how.

Pure AST work on a small module written here; nothing is run.
"""

import ast
import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

SOURCE = '''"""A docstring with 1 < 2 in it."""
from numba import njit

LIMIT = 0.5


def f(x, y=3):
    """Also 1 + 1."""
    if x < LIMIT and not y:
        raise ValueError(f"{x + 1} is bad")
    for _ in range(y):
        x += 1
    return max(x, -y) * 2.0


@njit(cache=True)
def g(a):
    while a > 0:
        a -= 1
        if a == 3:
            break
    return a
'''


@pytest.fixture(scope="module")
def tool():
    spec = importlib.util.spec_from_file_location("mutants_tool", ROOT / "tools" / "mutants.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["mutants_tool"] = mod              # dataclasses look their module up
    try:
        spec.loader.exec_module(mod)
        yield mod
    finally:
        del sys.modules["mutants_tool"]


@pytest.fixture
def module(tmp_path):
    p = tmp_path / "m.py"
    p.write_text(SOURCE)
    return p


def test_the_mutants_of_a_small_module(tool, module):
    ms = tool.enumerate_mutants("m", module)
    got = {(m.function, m.description) for m in ms}
    assert ("<module>", "0.5 -> 1.0") in got and ("<module>", "0.5 -> 0.25") in got
    assert ("f", "3 -> 4") in got                                  # a default argument
    assert ("f", "< -> <=") in got and ("f", "< -> >=") in got     # boundary and negation
    assert ("f", "and -> or") in got and ("f", "drop unary not") in got
    assert ("f", "+= -> -=") in got and ("f", "range(n) -> range(1)") in got
    assert ("f", "max() -> min()") in got and ("f", "drop unary -") in got
    assert ("f", "2.0 -> 4.0") in got and ("f", "* -> /") in got
    assert ("g", "break -> continue") in got and ("g", "== -> !=") in got
    # never: docstrings, f-string contents, raise statements, decorator arguments
    lines = {m.line for m in ms}
    assert 1 not in lines and 8 not in lines and 10 not in lines and 16 not in lines
    assert not any(m.description.startswith("True") for m in ms)   # cache=True untouched
    assert len({m.id for m in ms}) == len(ms)


def test_each_mutant_changes_the_source_once_and_jit_is_dropped(tool, module):
    plain = tool.mutated_source(module, None)
    assert "@njit" not in plain and "from numba import njit" in plain
    assert ast.dump(ast.parse(plain)) != ast.dump(ast.parse(SOURCE))
    ms = tool.enumerate_mutants("m", module)
    seen = set()
    for m in ms:
        src = tool.mutated_source(module, m.index)
        assert src != plain
        seen.add(src)
        compile(src, "m.py", "exec")
    assert len(seen) == len(ms)                                     # all different
    by = {m.description: m for m in ms if m.function == "<module>"}
    assert "LIMIT = 1.0" in tool.mutated_source(module, by["0.5 -> 1.0"].index)
    rng = next(m for m in ms if m.description == "range(n) -> range(1)")
    assert "range(1)" in tool.mutated_source(module, rng.index)
    with pytest.raises(IndexError):
        tool.mutated_source(module, len(ms))


def test_no_mutate_pragma(tool, tmp_path):
    p = tmp_path / "n.py"
    p.write_text("A = 1  # pragma: no mutate\nB = 2\n")
    assert [m.source_line for m in tool.enumerate_mutants("n", p)] == ["B = 2"]


def test_exit_codes_map_to_verdicts(tool):
    assert tool._status(None) == "timeout" and tool._status(0) == "survived"
    assert tool._status(1) == tool._status(2) == tool._status(-11) == "killed"
    assert tool._status(5) == "error"                               # no tests collected


def test_every_core_module_and_its_tests_exist(tool):
    for short, (path, tests, budget) in tool.MODULES.items():
        assert (ROOT / path).is_file(), short
        for t in tests:
            if t.startswith("tests/"):
                assert (ROOT / t).is_file(), t
        assert budget > 0
    assert "kernels" not in " ".join(p for p, _, _ in tool.MODULES.values())
