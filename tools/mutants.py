"""Mutation testing of the numerical core: does the test suite notice a small wrong change?

``make mutants`` (or ``python tools/mutants.py``) applies one small change at a time to a
core module (an operator, a comparison, a constant, a sign, a boolean, max/min ...), runs
the fast test subset chosen for that module against it, and counts the mutant *killed*
when a test fails (or times out). It prints the kill rate per module and every surviving
mutant. docs/testing.md explains the choices, the measured rates and the kept survivors.

Why an own runner and not mutmut 3: mutmut mutates only function bodies through
trampolines and skips decorated functions, so module-level thresholds (``LONG_GAP_S``)
and the compiled (numba ``@njit``) loops such as the Levenberg-Marquardt iteration
would never be mutated; its statistics pass also runs the whole suite. This runner works
on the AST of one module, loads the mutated copy in place of the original through an
import hook in a fresh interpreter (so numba compiles the mutated source, cached next to
the copy), and keeps a time budget per module.

Usage::

    python tools/mutants.py                         # every core module, default budgets
    python tools/mutants.py -m switching -m checks  # some modules (short names)
    python tools/mutants.py --list -m detect        # the mutants, without running them
    python tools/mutants.py --only detect:17        # one mutant, with the test output
    python tools/mutants.py --budget 120 --jobs 2   # seconds per module, processes

Results are written to ``build/mutants/<module>.json``.
"""

from __future__ import annotations

import argparse
import ast
import concurrent.futures as cf
import importlib.abc
import importlib.util
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "build" / "mutants"

_OBSERVER_FAST = ("not (estimate_writes or estimate_refuses or separate_pressure or "
                  "estimate_rejects or contacts_are_identified)")

#: module (short name) -> (path, pytest arguments of its fast test subset, default budget s)
#: The numba kernel files softobs/model/kernels.py and softobs/observe/smo_kernels.py are
#: not mutated: every mutant recompiles the whole kernel file (30-60 s), and they are
#: checked against finite differences, sympy and energy balances by tests/test_model.py,
#: tests/test_symbolic.py and the observer tests.
MODULES = {
    "switching": ("softobs/model/switching.py", ["tests/test_switching.py"], 45),
    "checks": ("softobs/io/checks.py", ["tests/test_checks.py"], 60),
    "detect": ("softobs/contact/detect.py", ["tests/test_detect.py"], 60),
    "measurement": ("softobs/observe/measurement.py", ["tests/test_measurement.py"], 90),
    "observer": ("softobs/observe/observer.py",
                 ["tests/test_observer_parts.py", "tests/test_linearized.py",
                  "tests/test_observer.py", "-k", _OBSERVER_FAST],
                 90),
    "statics": ("softobs/model/statics.py",
                ["tests/test_statics.py", "tests/test_tables.py"], 60),
    "tables": ("softobs/model/tables.py", ["tests/test_tables_parts.py", "tests/test_tables.py"],
               75),
    "dynamics": ("softobs/model/dynamics.py", ["tests/test_model_checks.py", "tests/test_model.py",
                              "tests/test_tables.py"],
                 100),
    "identify": ("softobs/contact/identify.py",
                 ["tests/test_identify_parts.py", "tests/test_identify.py", "-k",
                  "not through_the_observer"], 150),
}

#: Mutants judged equivalent (no observable behaviour changes) or harmless, by
#: (module, function, description); the reasons are in docs/testing.md. They are still
#: run and listed, but left out of the kill rate.
EQUIVALENT: dict[tuple[str, str, str], str] = {
    ('switching', 'per_subsystem', '1 -> 2'):
        'mats are square (n, n): shape[1] == shape[2]',
    ('checks', '_runs', 'True -> False'):
        'zip(strict=True): the two index lists of _runs always have the same length',
    ('checks', 'check_marker_scale', '1 -> 2'):
        "reshape(..., -2, 3): numpy reads any negative size as 'the rest'",
    ('detect', 'detect', '0 -> 1'):
        'start is always assigned when a contact begins, before it is read',
    ('detect', 'detect', '1 -> 2'):
        'one more pass with the -inf sentinel: nothing is open any more',
    ('measurement', '_lm_loop', '1e-09 -> 2e-09'):
        'LM damping floor: path only, same converged q',
    ('measurement', '_lm_loop', '1e-09 -> 5e-10'):
        'LM damping floor: path only, same converged q',
    ('measurement', '_lm_loop', 'max() -> min()'):
        'LM damping at its floor: Gauss-Newton, same converged q',
    ('measurement', '_lm_loop', '0.001 -> 0.002'):
        'LM initial damping: path only, same converged q',
    ('measurement', '_lm_loop', '0.001 -> 0.0005'):
        'LM initial damping: path only, same converged q',
    ('measurement', '_lm_loop', '0.1 -> 0.2'):
        'LM damping decrease: path only, same converged q',
    ('measurement', '_lm_loop', '0.1 -> 0.05'):
        'LM damping decrease: path only, same converged q',
    ('measurement', '_lm_loop', '10.0 -> 20.0'):
        'LM damping increase: path only, same converged q',
    ('measurement', '_lm_loop', '10.0 -> 5.0'):
        'LM damping increase: path only, same converged q',
    ('measurement', '_lm_loop', '10 -> 11'):
        'LM tries per iteration: path only',
    ('measurement', '_lm_loop', '<= -> <'):
        'accepting an equal cost: ties only',
    ('measurement', '_lm_loop', 'False -> True'):
        'accepted flag: all 10 tries fail only at round-off',
    ('measurement', '_lm_loop', 'break -> continue'):
        'continuing after convergence: steps of round-off size',
    ('measurement', '_lm_loop', 'or -> and'):
        'stopping later: steps of round-off size',
    ('measurement', '_lm_loop', '< -> <='):
        'step < tol vs <= tol: ties only',
    ('measurement', 'measure_nonlinear', '1e-10 -> 2e-10'):
        'tolerance on the last step: quadratic convergence, q unchanged',
    ('measurement', 'measure_nonlinear', '1e-10 -> 5e-11'):
        'tolerance on the last step: quadratic convergence, q unchanged',
    ('measurement', 'measure_nonlinear', '20 -> 21'):
        'iteration limit 21 instead of 20: converged long before',
    ('measurement', '_lm_loop', '+ -> -'):
        'iteration counts are not an output (discarded)',
    ('measurement', '_lm_loop', '1 -> 2'):
        'iteration counts are not an output (discarded)',
    ('measurement', 'determinability', '1 -> 2'):
        'guard s[-1] > 0: s[0] / 0 is inf anyway',
    ('measurement', 'determinability', 'drop unary -'):
        'guard s[-1] > 0: s[0] / 0 is inf anyway',
    ('measurement', 'determinability', '> -> >='):
        'guard s[-1] > 0: s[0] / 0 is inf anyway',
    ('measurement', 'determinability', '< -> <='):
        'cond == MAX_COND_C1 exactly: ties only',
    ('measurement', 'measure_nonlinear', '0 -> 1'):
        'start when no sample is measured: nothing is solved',
    ('observer', 'run_observer', '0 -> 1'):
        'fail is -1 or a sample >= 1 (the loops start at sample 1)',
    ('observer', 'run_observer', '>= -> >'):
        'fail is -1 or a sample >= 1 (the loops start at sample 1)',
    ('observer', 'run_observer', '+ -> -'):
        'a_hat is not used after the torque-form loop (dead code)',
    ('statics', 'continuation', '1e-09 -> 2e-09'):
        'round-off slack of the step count: ties only',
    ('statics', 'continuation', '50 -> 51'):
        'iteration limit 51 instead of 50: converged long before',
    ('statics', 'continuation', '0.0 -> 1.0'):
        'target == 1 Pa instead of 0: the re-solve at 0 is a repeat',
    ('statics', 'solve_equilibrium', '< -> <='):
        'res < tol vs <= tol: ties only',
    ('tables', 'OperatingTables.to_bytes', 'drop unary not'):
        'np.asarray and np.array give the same array here',
    ('tables', 'OperatingTables.to_bytes', '0 -> 1'):
        'zip time stamps have a 2-second resolution: 1 s is stored as 0',
    ('tables', 'check_point', '0 -> 1'):
        'wording of the message (rank-deficient / nearly singular) at the boundary',
    ('tables', 'check_point', '1e-12 -> 5e-13'):
        'wording of the message (rank-deficient / nearly singular) at the boundary',
    ('tables', 'check_point', '<= -> <'):
        'wording of the message at the boundary: ties only',
    ('tables', 'check_point', '< -> <='):
        'cond == MAX_COND_C1 exactly: ties only',
    ('tables', 'check_point', '> -> >='):
        'guard s[-1] > 0: s[0] / 0 is inf anyway',
    ('tables', 'check_point', 'drop unary -'):
        'guard s[-1] > 0: s[0] / 0 is inf anyway',
    ('tables', 'check_point', '1 -> 2'):
        'guard s[-1] > 0: s[0] / 0 is inf anyway',
    ('tables', '_marker_hint', '360 -> 361'):
        'range(0, 361, 45) adds 360 deg, the same point as 0 deg (strict >)',
    ('tables', 'compute_tables', '50 -> 51'):
        'iteration limit 51 instead of 50: converged long before',
    ('tables', '_marker_hint', '> -> >='):
        'ties of the hint search only',
    ('dynamics', 'Model.marker_jacobian', '1 -> 2'):
        "reshape(-2): numpy reads any negative size as 'the rest'",
    ('dynamics', 'Model.points', '1 -> 2'):
        "reshape(-2): numpy reads any negative size as 'the rest'",
    ('dynamics', 'Model.from_config', '1 -> 2'):
        "reshape(-2): numpy reads any negative size as 'the rest'",
    ('dynamics', 'Model.tip_angle_deg', '1.0 -> 2.0'):
        'clip of a cosine to +-2 instead of +-1: |cos| <= 1',
    ('dynamics', 'Model.static_jacobians', '1e-30 -> 2e-30'):
        'complex-step h: exact for any tiny h',
    ('dynamics', 'Model.static_jacobians', '1e-30 -> 5e-31'):
        'complex-step h: exact for any tiny h',
    ('identify', 'centred_mean', '0 -> 1'):
        'one-sample records: the mean of one sample is itself',
    ('identify', 'centred_mean', '1e-09 -> 2e-09'):
        'round-off slack of the window half-width',
    ('identify', 'centred_mean', '* -> /'):
        'round-off slack of the window half-width',
    ('identify', 'identify_interval', '1 -> 2'):
        'rim grids have hundreds of angles (> 1 and > 2 alike)',
    ('identify', 'correlation_time', '* -> /'):
        'a constant factor of all lag counts cancels in rho / rho[0]',
    ('identify', 'grow_interval', '< -> <='):
        "the interval's first sample is never dropped (min with first)",
    ('identify', '_rim_profile', '<= -> <'):
        'chi2 == best + 1 exactly: ties only',
    ('identify', 'correlation_time', '1e-300 -> 5e-301'):
        'variance floor 1e-300: never reached',
    ('identify', 'noise_model', '1e-12 -> 5e-13'):
        'noise floor 1e-12: never reached',
    ('identify', 'Candidates.__post_init__', '1 -> 2'):
        "reshape(-2): numpy reads any negative size as 'the rest'",
    ('identify', '_rim_profile', '+ -> -'):
        '(x - 180) % 360 == (x + 180) % 360',
    ('identify', 'correlation_time', '1 -> 2'):
        'more zero padding of the FFT: the same linear autocorrelation',
}

PYTEST_ARGS = ["-x", "-q", "-p", "no:cacheprovider", "--no-header", "-p", "no:randomly"]
NO_MUTATE = "pragma: no mutate"


# --------------------------------------------------------------------------- mutations
@dataclass
class Mutant:
    """One mutation site: id, line, enclosing function, what changes, and the verdict."""

    id: str
    index: int
    line: int
    function: str
    description: str
    source_line: str
    status: str = "not run"      # killed | survived | timeout | error | not run
    seconds: float = 0.0
    mode: str = ""               # fork (code swapped in a forked interpreter) | fresh
    equivalent: str = ""


_BINOP_SWAP = {ast.Add: ast.Sub, ast.Sub: ast.Add, ast.Mult: ast.Div, ast.Div: ast.Mult,
               ast.FloorDiv: ast.Div, ast.Pow: ast.Mult, ast.Mod: ast.FloorDiv,
               ast.BitAnd: ast.BitOr, ast.BitOr: ast.BitAnd}
_CMP_BOUNDARY = {ast.Lt: ast.LtE, ast.LtE: ast.Lt, ast.Gt: ast.GtE, ast.GtE: ast.Gt}
_CMP_NEGATE = {ast.Lt: ast.GtE, ast.LtE: ast.Gt, ast.Gt: ast.LtE, ast.GtE: ast.Lt,
               ast.Eq: ast.NotEq, ast.NotEq: ast.Eq, ast.Is: ast.IsNot, ast.IsNot: ast.Is,
               ast.In: ast.NotIn, ast.NotIn: ast.In}
_CALL_SWAP = {"max": "min", "min": "max", "argmax": "argmin", "argmin": "argmax",
              "maximum": "minimum", "minimum": "maximum", "any": "all", "all": "any"}
_SYM = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.FloorDiv: "//",
        ast.Pow: "**", ast.Mod: "%", ast.BitAnd: "&", ast.BitOr: "|", ast.Lt: "<",
        ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==", ast.NotEq: "!=",
        ast.Is: "is", ast.IsNot: "is not", ast.In: "in", ast.NotIn: "not in",
        ast.And: "and", ast.Or: "or"}


def _skipped_nodes(tree: ast.AST) -> set[int]:
    """ids of nodes never mutated: docstrings, annotations, f-strings, raise statements."""
    skip: set[int] = set()

    def mark(node):
        for sub in ast.walk(node):
            skip.add(id(sub))

    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if isinstance(body, list) and body and isinstance(body[0], ast.Expr) \
                and isinstance(body[0].value, ast.Constant) \
                and isinstance(body[0].value.value, str):
            mark(body[0])
        if isinstance(node, (ast.JoinedStr, ast.Raise)):
            mark(node)                     # message text: what a user reads, not numbers
        if isinstance(node, ast.AnnAssign) and node.annotation is not None:
            mark(node.annotation)
        if isinstance(node, ast.arg) and node.annotation is not None:
            mark(node.annotation)
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.returns:
            mark(node.returns)
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            for d in node.decorator_list:      # @dataclass(frozen=True), @njit(cache=True)
                mark(d)
        if isinstance(node, ast.ImportFrom):
            mark(node)
    return skip


def _functions(tree: ast.AST) -> dict[int, str]:
    """id(node) -> qualified name of the enclosing function or class ('<module>')."""
    owner: dict[int, str] = {}

    def visit(node, name):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                sub = child.name if name == "<module>" else f"{name}.{child.name}"
                owner[id(child)] = name
                visit(child, sub)
            else:
                owner[id(child)] = name
                visit(child, name)

    visit(tree, "<module>")
    return owner


def _sites(tree: ast.AST, lines: list[str]):
    """Yield (node, kind, payload, description) for every mutation, in a stable order."""
    skip = _skipped_nodes(tree)
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        line = getattr(node, "lineno", None)
        if line is not None and NO_MUTATE in lines[line - 1]:
            continue
        if isinstance(node, ast.BinOp) and type(node.op) in _BINOP_SWAP:
            new = _BINOP_SWAP[type(node.op)]
            yield node, "binop", new, f"{_SYM[type(node.op)]} -> {_SYM[new]}"
        elif isinstance(node, ast.AugAssign) and type(node.op) in _BINOP_SWAP:
            new = _BINOP_SWAP[type(node.op)]
            yield node, "augassign", new, f"{_SYM[type(node.op)]}= -> {_SYM[new]}="
        elif isinstance(node, ast.Compare):
            for i, op in enumerate(node.ops):
                if type(op) in _CMP_BOUNDARY:
                    new = _CMP_BOUNDARY[type(op)]
                    yield node, "compare", (i, new), f"{_SYM[type(op)]} -> {_SYM[new]}"
                if type(op) in _CMP_NEGATE:
                    new = _CMP_NEGATE[type(op)]
                    yield node, "compare", (i, new), f"{_SYM[type(op)]} -> {_SYM[new]}"
        elif isinstance(node, ast.BoolOp):
            new = ast.Or if isinstance(node.op, ast.And) else ast.And
            yield node, "boolop", new, f"{_SYM[type(node.op)]} -> {_SYM[new]}"
        elif isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.Not)):
            what = "-" if isinstance(node.op, ast.USub) else "not"
            yield node, "unary", None, f"drop unary {what}"
        elif isinstance(node, ast.Constant) and type(node.value) in (int, float, bool):
            v = node.value
            if isinstance(v, bool):
                yield node, "const", (not v), f"{v} -> {not v}"
            elif isinstance(v, int):
                yield node, "const", v + 1, f"{v} -> {v + 1}"
            elif v == 0.0:
                yield node, "const", 1.0, f"{v!r} -> 1.0"
            else:                              # a threshold doubled, and halved
                yield node, "const", v * 2.0, f"{v!r} -> {v * 2.0!r}"
                yield node, "const", v * 0.5, f"{v!r} -> {v * 0.5!r}"
        elif isinstance(node, ast.Call):
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", None)
            if name == "range" and len(node.args) == 1 \
                    and not isinstance(node.args[0], ast.Constant):
                yield node, "range1", None, "range(n) -> range(1)"   # a loop capped at one
            if name in _CALL_SWAP:
                yield node, "call", _CALL_SWAP[name], f"{name}() -> {_CALL_SWAP[name]}()"
        elif isinstance(node, ast.Break):
            yield node, "break", None, "break -> continue"


def _apply(node, kind, payload):
    """Mutate ``node`` in place; returns a replacement node or None."""
    if kind in ("binop", "augassign"):
        node.op = payload()
    elif kind == "compare":
        i, new = payload
        node.ops[i] = new()
    elif kind == "boolop":
        node.op = payload()
    elif kind == "unary":
        return node.operand
    elif kind == "const":
        node.value = payload
    elif kind == "call":
        if isinstance(node.func, ast.Attribute):
            node.func.attr = payload
        else:
            node.func.id = payload
    elif kind == "range1":
        node.args = [ast.Constant(1)]
    elif kind == "break":
        return ast.Continue()
    return None


class _Replace(ast.NodeTransformer):
    def __init__(self, target, new):
        self.target, self.new = target, new

    def generic_visit(self, node):
        for field, old in ast.iter_fields(node):
            if isinstance(old, list):
                for i, item in enumerate(old):
                    if item is self.target:
                        old[i] = self.new
            elif old is self.target:
                setattr(node, field, self.new)
        return super().generic_visit(node)


def enumerate_mutants(short: str, path: Path) -> list[Mutant]:
    """Every mutation site of one module, numbered in a stable order."""
    text = path.read_text()
    lines = text.splitlines()
    tree = ast.parse(text)
    owner = _functions(tree)
    out = []
    for k, (node, _kind, _payload, desc) in enumerate(_sites(tree, lines)):
        line = node.lineno
        out.append(Mutant(f"{short}:{k}", k, line, owner.get(id(node), "<module>"), desc,
                          lines[line - 1].strip()))
    return out


_JIT = ("njit", "jit")


def _strip_jit(tree: ast.AST) -> None:
    """Drop @njit/@jit from the module's functions: they run as Python in the copy.

    A mutated file would otherwise be compiled afresh by numba for every mutant (about a
    minute for the Levenberg-Marquardt loop); the kernels of other modules stay compiled.
    """
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            keep = []
            for d in node.decorator_list:
                f = d.func if isinstance(d, ast.Call) else d
                name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", None)
                if name not in _JIT:
                    keep.append(d)
            node.decorator_list = keep


def mutated_source(path: Path, index: int | None) -> str:
    """The module's source with mutation number ``index`` applied (None: unmutated),
    numba decorators removed (:func:`_strip_jit`)."""
    text = path.read_text()
    tree = ast.parse(text)
    if index is not None:
        for k, (node, kind, payload, _desc) in enumerate(_sites(tree, text.splitlines())):
            if k == index:
                new = _apply(node, kind, payload)
                if new is not None:
                    ast.copy_location(new, node)
                    _Replace(node, new).visit(tree)
                break
        else:
            raise IndexError(f"{path}: no mutant {index}")
    _strip_jit(tree)
    return ast.unparse(ast.fix_missing_locations(tree)) + "\n"


# --------------------------------------------------------------------------- child
class _Hook(importlib.abc.MetaPathFinder):
    """Load one module from the mutant's file instead of the package."""

    def __init__(self, name: str, file: str):
        self.name, self.file = name, file

    def find_spec(self, fullname, path=None, target=None):
        if fullname == self.name:
            return importlib.util.spec_from_file_location(fullname, self.file)
        return None


def child(module: str, file: str, pytest_args: list[str]) -> int:
    """Run pytest with ``module`` imported from ``file`` (in this fresh interpreter)."""
    sys.meta_path.insert(0, _Hook(module, file))
    import pytest

    return int(pytest.main(pytest_args))


# --------------------------------------------------------------------------- runner
def _module_name(path: str) -> str:
    return path[:-3].replace("/", ".")


def _env():
    env = dict(os.environ)
    for k in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS",
              "MKL_NUM_THREADS"):
        env[k] = "1"
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    # numba's kernels, not the compiled libraries: a mutant of a kernel file would build
    # its library again (softobs.compiled), about a minute, where numba compiles only
    # the kernels a test calls
    env["SOFTOBS_KERNELS"] = "jit"
    # the hypothesis plugin alone costs about 1 s of CPU per pytest session; the test
    # subsets do not need any plugin
    env["PYTEST_DISABLE_PLUGIN_AUTOLOAD"] = "1"
    return env


def _run(cmd, timeout):
    """(returncode or None on timeout, output, seconds); kills only its own process group."""
    tic = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=ROOT, env=_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=timeout)
        return proc.returncode, out, time.perf_counter() - tic
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, _ = proc.communicate()
        return None, out, time.perf_counter() - tic


def _run_copy(short, index, timeout):
    """Run the module's test subset with its copy (mutant ``index``, or None) imported."""
    path, tests, _ = MODULES[short]
    (OUT / "work").mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f"{short}_{index}_", dir=OUT / "work"))
    try:
        file = tmp / Path(path).name
        file.write_text(mutated_source(ROOT / path, index))
        cmd = [sys.executable, str(Path(__file__).resolve()), "--child",
               _module_name(path), str(file), "--", *PYTEST_ARGS, *tests]
        return _run(cmd, timeout)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def run_mutant(short, m: Mutant, timeout: float, verbose=False) -> Mutant:
    rc, out, secs = _run_copy(short, m.index, timeout)
    m.seconds = round(secs, 2)
    m.status = _status(rc)
    if verbose:
        print(out)
    return m


def baseline(short) -> float:
    """Seconds of the test subset on the unmutated copy; refuses to go on if it fails."""
    rc, out, secs = _run_copy(short, None, 900)
    if rc != 0:
        print(out)
        raise SystemExit(f"{short}: the test subset fails without a mutation; fix it first")
    return secs


# --------------------------------------------------------------------------- fork server
def _fork_target(mod, function: str):
    """(top-level name, member or None) whose code a mutant of ``function`` changes, or
    None when the mutant is at module or class-body level (those run in a fresh
    interpreter with the import hook, so every importer sees the change)."""
    parts = function.split(".")
    if parts[0] == "<module>" or parts[0] not in vars(mod):
        return None
    top = vars(mod)[parts[0]]
    if isinstance(top, type):
        if len(parts) < 2 or parts[1] not in vars(top):
            return None
        return parts[0], parts[1]
    return parts[0], None


def _unwrap(obj):
    if isinstance(obj, property):
        return obj.fget
    if isinstance(obj, (staticmethod, classmethod)):
        return obj.__func__
    return obj


def _patch(mod, ns, target) -> None:
    """Give the original function object the mutated code, so every reference to it
    (``from module import f`` elsewhere) runs the mutant; a compiled (numba) function
    is replaced by its mutated Python version in the module's namespace."""
    import types

    top, member = target
    if member is None:
        old, new = vars(mod)[top], ns[top]
    else:
        old, new = vars(vars(mod)[top])[member], vars(ns[top])[member]
    old, new = _unwrap(old), _unwrap(new)
    if isinstance(old, types.FunctionType) and isinstance(new, types.FunctionType):
        old.__code__ = new.__code__
        old.__defaults__ = new.__defaults__
        old.__kwdefaults__ = new.__kwdefaults__
    elif member is None:
        setattr(mod, top, new)
    else:
        raise TypeError(f"cannot patch {top}.{member}")


def _fork_child(mod, src: Path, index: int, target, tests) -> int:
    import pytest

    code = mutated_source(src, index)
    ns = {"__name__": mod.__name__, "__file__": str(src), "__package__": mod.__package__}
    exec(compile(code, f"<mutant {index} of {src.name}>", "exec"), ns)
    if target is not None:
        _patch(mod, ns, target)
    else:                              # the control run: every function re-compiled
        for name, old in list(vars(mod).items()):
            if getattr(old, "__module__", None) != mod.__name__ or name not in ns:
                continue
            if isinstance(old, type):
                for member in vars(old):
                    if member in vars(ns[name]) and callable(_unwrap(vars(old)[member])) \
                            and hasattr(_unwrap(vars(old)[member]), "__code__"):
                        _patch(mod, ns, (name, member))
            elif callable(old):
                _patch(mod, ns, (name, None))
    fd = os.open(os.devnull, os.O_WRONLY)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    return int(pytest.main([*PYTEST_ARGS, *tests]))


def _status(rc) -> str:
    if rc is None:
        return "timeout"
    if rc == 0:
        return "survived"
    if rc in (1, 2, 3) or rc < 0:      # failed, collection/import error, crash
        return "killed"
    return "error"


def serve(short: str, indices: list[int], timeout: float, jobs: int, budget: float) -> None:
    """Run mutants of one module, forking a warmed-up interpreter for each (results as
    JSON lines on stdout). Module- and class-level mutants get a fresh interpreter."""
    import importlib

    path, tests, _ = MODULES[short]
    sys.path.insert(0, str(ROOT))
    import pytest  # noqa: F401  (imported once, before the forks)

    import softobs.cli  # noqa: F401  (everything the tests import, compiled kernels loaded)

    mod = importlib.import_module(_module_name(path))
    src = ROOT / path
    mutants = {m.index: m for m in enumerate_mutants(short, src)}
    pid = os.fork()                    # control: the unmutated code through the same path
    if pid == 0:
        rc = 2
        try:
            rc = _fork_child(mod, src, None, None, tests)
        finally:
            os._exit(rc)
    rc = os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1])
    if rc != 0:
        print(json.dumps({"control": rc}), flush=True)
        return
    queue = list(indices)
    running = {}                       # key -> (index, start, kind, handle)
    tic = time.perf_counter()

    def start(i):
        target = _fork_target(mod, mutants[i].function)
        t0 = time.perf_counter()
        if target is None:
            tmp = Path(tempfile.mkdtemp(prefix=f"{short}_{i}_", dir=OUT / "work"))
            file = tmp / src.name
            file.write_text(mutated_source(src, i))
            cmd = [sys.executable, str(Path(__file__).resolve()), "--child",
                   _module_name(path), str(file), "--", *PYTEST_ARGS, *tests]
            proc = subprocess.Popen(cmd, cwd=ROOT, env=_env(), stdout=subprocess.DEVNULL,
                                    stderr=subprocess.DEVNULL, start_new_session=True)
            running[("p", proc.pid)] = (i, t0, "fresh", (proc, tmp))
            return
        pid = os.fork()
        if pid == 0:                   # the child: never returns
            rc = 2
            try:
                rc = _fork_child(mod, src, i, target, tests)
            except BaseException:      # an exception while applying it: a crash
                rc = 2
            finally:
                os._exit(rc)
        running[("f", pid)] = (i, t0, "fork", pid)

    def finish(key, rc):
        i, t0, kind, handle = running.pop(key)
        if kind == "fresh":
            shutil.rmtree(handle[1], ignore_errors=True)
        print(json.dumps({"index": i, "status": _status(rc), "mode": kind,
                          "seconds": round(time.perf_counter() - t0, 2)}), flush=True)

    while queue or running:
        while queue and len(running) < jobs and time.perf_counter() - tic < budget:
            start(queue.pop(0))
        if not running:
            break
        time.sleep(0.02)
        for key in list(running):
            i, t0, kind, handle = running[key]
            late = time.perf_counter() - t0 > timeout
            if kind == "fork":
                pid, status = os.waitpid(handle, os.WNOHANG)
                if pid:
                    finish(key, os.waitstatus_to_exitcode(status))
                elif late:
                    os.kill(handle, signal.SIGKILL)
                    os.waitpid(handle, 0)
                    finish(key, None)
            else:
                proc = handle[0]
                if proc.poll() is not None:
                    finish(key, proc.returncode)
                elif late:
                    os.killpg(proc.pid, signal.SIGKILL)
                    proc.wait()
                    finish(key, None)


def run_module(short, budget, jobs, max_mutants, seed, only=None):
    path, tests, default_budget = MODULES[short]
    budget = default_budget if budget is None else budget
    mutants = enumerate_mutants(short, ROOT / path)
    for m in mutants:
        m.equivalent = EQUIVALENT.get((short, m.function, m.description), "")
    if only is not None:
        chosen = [m for m in mutants if m.index == only]
        timeout = 600.0
    else:
        base = baseline(short)
        timeout = max(20.0, 3.0 * base + 10.0)
        order = list(mutants)
        random.Random(seed).shuffle(order)
        chosen = order[:max_mutants] if max_mutants else order
        print(f"{short}: {len(mutants)} mutants, test subset {base:.1f} s, timeout "
              f"{timeout:.0f} s, budget {budget:.0f} s", flush=True)
    tic = time.perf_counter()
    if only is not None:
        run_mutant(short, chosen[0], timeout, True)
    elif chosen:
        (OUT / "work").mkdir(parents=True, exist_ok=True)
        cmd = [sys.executable, str(Path(__file__).resolve()), "--serve", short,
               ",".join(str(m.index) for m in chosen), str(timeout), str(jobs), str(budget)]
        proc = subprocess.Popen(cmd, cwd=ROOT, env=_env(), stdout=subprocess.PIPE, text=True)
        for line in proc.stdout:
            if not line.startswith("{"):
                continue
            r = json.loads(line)
            if "control" in r:
                raise SystemExit(f"{short}: the test subset fails on the unmutated code run "
                                 f"through the fork server (exit {r['control']})")
            m = mutants[r["index"]]
            m.status, m.seconds, m.mode = r["status"], r["seconds"], r["mode"]
        proc.wait()
        # a survivor of the fork server is run again in a fresh interpreter (the import
        # hook: every importer sees the mutated module), so no survivor is an artefact
        again = [m for m in chosen if m.mode == "fork" and m.status in ("survived", "error")]
        with cf.ThreadPoolExecutor(max_workers=jobs) as pool:
            for m in again:
                m.mode = "fresh"
            list(pool.map(lambda m: run_mutant(short, m, timeout), again))
        for m in chosen:
            if m.status == "survived":
                print(f"  survived {m.id} line {m.line} ({m.function}): {m.description}"
                      f"   | {m.source_line}", flush=True)
    elapsed = time.perf_counter() - tic
    (OUT / f"{short}.json").write_text(json.dumps(
        {"module": path, "tests": tests, "elapsed_s": round(elapsed, 1),
         "mutants": [asdict(m) for m in mutants]}, indent=1))
    return mutants, elapsed


def summarize(results) -> str:
    rows = [f"{'module':<12} {'mutants':>7} {'run':>5} {'killed':>6} {'timeout':>7} "
            f"{'survived':>8} {'equiv.':>6} {'kill rate':>9} {'time s':>7}"]
    tot = dict(run=0, killed=0, survived=0)
    survivors = []
    for short, (mutants, elapsed) in results.items():
        run = [m for m in mutants if m.status != "not run"]
        killed = sum(m.status in ("killed", "timeout") for m in run)
        timeout = sum(m.status == "timeout" for m in run)
        surv = [m for m in run if m.status in ("survived", "error")]
        equiv = [m for m in surv if m.equivalent]
        counted = len(run) - len(equiv)
        rate = 100.0 * killed / counted if counted else float("nan")
        rows.append(f"{short:<12} {len(mutants):>7} {len(run):>5} {killed:>6} {timeout:>7} "
                    f"{len(surv):>8} {len(equiv):>6} {rate:>8.1f}% {elapsed:>7.0f}")
        tot["run"] += counted
        tot["killed"] += killed
        survivors += surv
    if tot["run"]:
        rows.append(f"{'all':<12} {'':>7} {'':>5} {tot['killed']:>6} {'':>7} {'':>8} {'':>6} "
                    f"{100.0 * tot['killed'] / tot['run']:>8.1f}%")
    rows.append("")
    rows.append("surviving mutants (equivalent ones marked [eq]):")
    for m in survivors:
        mark = " [eq]" if m.equivalent else ""
        rows.append(f"  {m.id:<16} line {m.line:<4} {m.function:<28} {m.description:<22}"
                    f"{mark} | {m.source_line}")
    return "\n".join(rows)


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "--child":
        module, file = argv[1], argv[2]
        rest = argv[argv.index("--") + 1:]
        sys.path.insert(0, str(ROOT))
        raise SystemExit(child(module, file, rest))
    if argv and argv[0] == "--serve":
        short, idx, timeout, jobs, budget = argv[1:6]
        serve(short, [int(i) for i in idx.split(",")], float(timeout), int(jobs),
              float(budget))
        return
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-m", "--module", action="append", choices=sorted(MODULES),
                    help="short module name (repeatable); default all")
    ap.add_argument("--budget", type=float, default=None,
                    help="seconds per module (default: per module, about 12 min in all)")
    ap.add_argument("--jobs", type=int, default=2, help="parallel test processes")
    ap.add_argument("--max", type=int, default=0, help="at most this many mutants per module")
    ap.add_argument("--seed", type=int, default=19, help="order in which mutants are tried")
    ap.add_argument("--list", action="store_true", help="list the mutants, run nothing")
    ap.add_argument("--only", help="run one mutant, e.g. detect:17, showing the test output")
    args = ap.parse_args(argv)
    if args.only:
        short, idx = args.only.split(":")
        mutants, _ = run_module(short, None, 1, 0, args.seed, only=int(idx))
        m = mutants[int(idx)]
        print(f"{m.id} line {m.line} ({m.function}): {m.description} -> {m.status}")
        return
    names = args.module or list(MODULES)
    if args.list:
        for short in names:
            for m in enumerate_mutants(short, ROOT / MODULES[short][0]):
                print(f"{m.id:<16} line {m.line:<4} {m.function:<28} {m.description:<22} | "
                      f"{m.source_line}")
        return
    results = {}
    for short in names:
        results[short] = run_module(short, args.budget, args.jobs, args.max, args.seed)
    text = summarize(results)
    print()
    print(text)
    (OUT / "summary.txt").write_text(text + "\n")


if __name__ == "__main__":
    main()
