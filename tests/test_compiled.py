"""The kernels compiled ahead of time, and the numba kernels made at their first call.

:mod:`softobs.compiled` (issue 17): a run must call the compiled libraries only with the
types they were built for, give numba's numbers bit for bit, never import numba when the
libraries are there, and fall back to numba's kernels when a library cannot be built.
"""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from softobs import compiled
from softobs.compiled import Library, _conforms, _parse_spec

ROOT = Path(__file__).resolve().parents[1]

DEMO = '''
from softobs.compiled import Library, njit


@njit(cache=True)
def _twice(x):
    return {factor} * x


@njit(cache=True)
def scale(x, out):
    for i in range(x.shape[0]):
        out[i] = _twice(x[i])


AOT = Library(__name__, {{"scale": ("f8[::1]", "f8[::1]")}})
'''


@pytest.fixture
def demo(tmp_path, monkeypatch):
    """A module of two numba kernels and its library, built in a cache folder of its own."""
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("SOFTOBS_KERNELS", raising=False)
    monkeypatch.syspath_prepend(str(tmp_path))
    made = []

    def load(factor=2.0, name="aotdemo"):
        (tmp_path / f"{name}.py").write_text(DEMO.format(factor=factor))
        sys.modules.pop(name, None)
        importlib.invalidate_caches()
        made.append(name)
        return importlib.import_module(name)

    yield load
    for name in made:
        sys.modules.pop(name, None)


def _no_builds(monkeypatch) -> list:
    """Record any build from here on (a build's own error would be taken for a failure)."""
    builds = []

    def record(module, exports, stem, out):
        builds.append(stem)
        raise OSError("not built in this test")

    monkeypatch.setattr(compiled, "_compile", record)
    return builds


def test_specs_and_the_arguments_that_conform_to_them():
    specs = tuple(_parse_spec(s) for s in ("f8[::1]", "i8[:, ::1]", "f8[:, :]!", "i8", "f8",
                                           "b1"))
    x, k, a = np.zeros(3), np.zeros((2, 2), np.int64), np.zeros((4, 3))
    assert _conforms(specs, (x, k, a[::2], 1, 1.0, True))
    assert _conforms(specs, (x, k, a, np.int64(1), np.float64(1.0), np.bool_(False)))
    x.flags.writeable = False                               # read, never written: fine
    assert _conforms(specs, (x, k, a, 1, 1.0, True))
    frozen = a.copy()
    frozen.flags.writeable = False
    bad = [
        (x.astype(np.float32), k, a, 1, 1.0, True),        # dtype
        (x[::2], k, a, 1, 1.0, True),                      # not C order
        (x[None], k, a, 1, 1.0, True),                     # dimensions
        (x, k.astype(np.int32), a, 1, 1.0, True),          # int32 for int64
        (x, k, a, 1.0, 1.0, True),                         # a float for an int
        (x, k, a, True, 1.0, True),                        # a bool for an int
        (x, k, a, 1, 1, True),                             # an int for a float
        (x, k, a, 1, 1.0, 1),                              # an int for a bool
        (list(x), k, a, 1, 1.0, True),                     # not an array
        (x, k, a, 1, 1.0),                                 # one too few
        (x, k, frozen, 1, 1.0, True),                      # written, but read-only
        (x, k, a, 2 ** 63, 1.0, True),                     # beyond int64
    ]
    for args in bad:
        assert not _conforms(specs, args)


def test_a_library_is_built_once_and_gives_numbas_numbers(demo):
    mod = demo()
    x = np.linspace(-1.0, 1.0, 7)
    out = np.empty_like(x)
    assert isinstance(mod.scale, compiled._Deferred)      # no numba yet
    mod.AOT.scale(x, out)
    lib = mod.AOT.functions()
    assert lib is not None and mod.AOT.path().exists()
    np.testing.assert_array_equal(out, 2.0 * x)
    # numba's own kernel, made now, gives the same bits
    ref = np.empty_like(x)
    compiled.dispatcher(mod.scale)(x, ref)
    assert ref.tobytes() == out.tobytes()


def test_a_library_built_is_found_by_the_next_process(demo, monkeypatch):
    mod = demo()
    assert mod.AOT.functions() is not None

    builds = _no_builds(monkeypatch)
    again = demo()                                  # the module imported afresh
    assert again.AOT is not mod.AOT and again.AOT.path() == mod.AOT.path()
    assert again.AOT.functions() is not None
    assert builds == []


def test_a_call_of_other_types_goes_to_numba(demo):
    mod = demo()
    lib = mod.AOT.functions()
    assert lib is not None

    called = []

    class Spy:
        def scale(self, *args):
            called.append(args)
            return lib.scale(*args)

    mod.AOT._functions = Spy()
    x = np.arange(8.0)
    out = np.empty(4)
    mod.AOT.scale(x[::2], out)                      # strided: numba's kernel
    np.testing.assert_array_equal(out, 2.0 * x[::2])
    assert called == []
    assert mod.scale.made is not None                    # numba's, made at that call
    out32 = np.empty(4, np.float32)
    mod.AOT.scale(x[:4].astype(np.float32), out32)  # float32: numba's
    assert called == []
    mod.AOT.scale(x[:4], out)                       # conforming: the library's
    assert len(called) == 1


def test_a_change_of_the_sources_builds_another_library(demo):
    first = demo(2.0)
    path = first.AOT.path()
    first.AOT.functions()
    second = demo(3.0)
    assert second.AOT.path() != path
    x, out = np.ones(3), np.empty(3)
    second.AOT.scale(x, out)
    np.testing.assert_array_equal(out, 3.0)
    # the other stays: another installation or processor sharing the folder may use it
    assert second.AOT.path().exists() and path.exists()


def test_a_source_changed_since_its_import_is_not_compiled_ahead(demo, tmp_path):
    """The library and numba's cache would file the old code under the new source."""
    mod = demo(2.0)
    src = tmp_path / "aotdemo.py"
    os.utime(src, ns=(src.stat().st_atime_ns, src.stat().st_mtime_ns + 10 ** 9))
    x, out = np.ones(3), np.empty(3)
    mod.AOT.scale(x, out)
    np.testing.assert_array_equal(out, 2.0)          # the imported code, by numba
    assert mod.AOT.functions() is None and not mod.AOT.path().exists()
    assert type(compiled.dispatcher(mod.scale)._cache).__name__ == "NullCache"


def test_a_library_that_cannot_be_built_is_tried_once(demo, monkeypatch):
    def no_compiler(*a, **k):
        raise OSError("no C compiler")

    monkeypatch.setattr(compiled, "_compile", no_compiler)
    mod = demo()
    x, out = np.arange(3.0), np.empty(3)
    mod.AOT.scale(x, out)                              # numba's kernel runs
    np.testing.assert_array_equal(out, 2.0 * x)
    assert mod.AOT.functions() is None
    failed = mod.AOT.path().with_name(mod.AOT.stem + ".failed")
    assert failed.read_text() == "OSError: no C compiler\n"

    builds = _no_builds(monkeypatch)
    again = demo()
    again.AOT.scale(x, out)
    assert again.AOT.functions() is None
    np.testing.assert_array_equal(out, 2.0 * x)
    assert builds == []


def test_softobs_kernels_jit_skips_the_libraries(demo, monkeypatch):
    monkeypatch.setenv("SOFTOBS_KERNELS", "jit")
    builds = _no_builds(monkeypatch)
    mod = demo()
    x, out = np.arange(3.0), np.empty(3)
    mod.AOT.scale(x, out)
    assert mod.AOT.functions() is None
    np.testing.assert_array_equal(out, 2.0 * x)
    assert builds == [] and not mod.AOT.path().parent.exists()


def test_a_compiler_ended_by_a_signal_is_not_a_failure(demo, monkeypatch):
    """A Ctrl-C during the first build: the next command builds again."""
    def interrupted(*a, **k):
        raise RuntimeError("command '/usr/bin/gcc' terminated by signal 2")

    monkeypatch.setattr(compiled, "_compile", interrupted)
    mod = demo()
    assert mod.AOT.functions() is None
    assert not mod.AOT.path().with_name(mod.AOT.stem + ".failed").exists()


def test_an_unknown_kernel_is_named():
    lib = Library("softobs.csvfmt", {"_scan": ("f8[:, ::1]", "i8[::1]", "i8", "f8")})
    with pytest.raises(AttributeError, match="softobs.csvfmt exports no kernel '_wirte'"):
        lib._wirte  # noqa: B018


@pytest.mark.parametrize("spec", ["f4[::1]", "f8[::1, :]", "u1", "f8!", "f8[:, ::1"])
def test_a_spec_the_guard_cannot_check_is_refused(spec):
    with pytest.raises(ValueError, match="compiled kernel argument"):
        _parse_spec(spec)


def test_an_export_may_not_take_a_name_of_the_library():
    with pytest.raises(ValueError, match="cannot export path"):
        Library("softobs.csvfmt", {"path": ("f8",)})


def test_every_library_is_loaded_before_the_workers_fork():
    """softobs.app.warm.libraries lists every module's library (a forgotten one would be
    built, or numba's kernels loaded, in every worker)."""
    import pkgutil

    import softobs
    from softobs.app.warm import libraries

    found = set()
    for info in pkgutil.walk_packages(softobs.__path__, "softobs."):
        if info.name.endswith("__main__") or ".resources" in info.name:
            continue
        mod = importlib.import_module(info.name)
        if isinstance(getattr(mod, "AOT", None), Library):
            found.add(info.name)
    assert found == {lib.name for lib in libraries()}
    assert len(found) == 6


RUN = textwrap.dedent("""
    import sys
    from softobs import cli, compiled
    from softobs.app.warm import load_kernels
    called = set()
    call = compiled._Kernel.__call__
    def counted(self, *args):
        called.add(self.name)
        return call(self, *args)
    compiled._Kernel.__call__ = counted
    print("libraries:", load_kernels())
    try:
        cli.main(standalone_mode=False, args=sys.argv[1:])
    except SystemExit as exc:
        assert not exc.code, exc.code
    print("kernels:", " ".join(sorted(called)))
    print("numba imported:", "numba" in sys.modules)
""")


def _estimate(log, out, *extra, env=None):
    r = subprocess.run([sys.executable, "-c", RUN, "estimate", str(log), "-o", str(out),
                        "--quiet", *extra], cwd=ROOT, capture_output=True, text=True,
                       env=dict(os.environ, **(env or {})))
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    return [lines[-3], lines[-1]], lines[-2].split()[1:]


def test_an_estimate_imports_no_numba_and_gives_its_bytes(tmp_path):
    """The default estimate calls every kernel with the types it was built for.

    Had one argument another type, its numba kernel would run (and numba be imported).
    The same log through numba's kernels alone gives the same files, byte for byte.
    """
    log = ROOT / "data" / "contact.csv.gz"
    said, called = _estimate(log, tmp_path / "aot", "--forces")
    assert said == ["libraries: True", "numba imported: False"]
    assert {"_lm_loop", "differentiator_loop", "inverse_dynamics_batch", "_write"} <= set(called)
    said, _ = _estimate(log, tmp_path / "jit", "--forces", env={"SOFTOBS_KERNELS": "jit"})
    assert said == ["libraries: False", "numba imported: True"]
    for name in ("estimates.csv", "markers.csv", "contacts.csv", "columns.json"):
        assert (tmp_path / "aot" / name).read_bytes() == (tmp_path / "jit" / name).read_bytes()


@pytest.mark.parametrize("case", ["blank lines", "torque state"])
def test_other_paths_import_no_numba(tmp_path, case):
    """A log with blank lines (the parser's line gathering) and the paper's torque state."""
    import gzip

    log, extra = ROOT / "data" / "contact.csv.gz", []
    if case == "blank lines":
        lines = gzip.decompress(log.read_bytes()).decode().splitlines()
        log = tmp_path / "blank.csv"
        log.write_text("\n".join(lines[:40] + [""] + lines[40:]) + "\n")
    else:
        text = (ROOT / "configs" / "observer-paper.yaml").read_text()
        for old, new in (("parameterization: acceleration", "parameterization: torque"),
                         ("method: implicit", "method: explicit")):
            assert old in text
            text = text.replace(old, new)
        (tmp_path / "obs.yaml").write_text(text)
        extra = ["--observer", str(tmp_path / "obs.yaml")]
    said, called = _estimate(log, tmp_path / "out", *extra)
    assert said == ["libraries: True", "numba imported: False"]
    assert ("_gather_lines" if case == "blank lines" else "torque_form_loop") in called


def _written_parameters(tree) -> dict:
    """The parameters each numba kernel of a module writes into (by its syntax).

    A write is an assignment to an element (``out[i] = ...``, ``out[i] += ...``) of a
    parameter or of a name bound to one (``row = out[k]``), or the parameter passed to a
    kernel of the module at a position that kernel writes.
    """
    import ast

    kernels = {n.name: n for n in tree.body if isinstance(n, ast.FunctionDef)
               and any("njit" in ast.unparse(d) for d in n.decorator_list)}

    def base(node):
        while isinstance(node, ast.Subscript):
            node = node.value
        return node.id if isinstance(node, ast.Name) else None

    done: dict = {}

    def writes(name, stack=()):
        if name in done:
            return done[name]
        fn = kernels[name]
        params = [a.arg for a in fn.args.args]
        alias = {p: p for p in params}
        for node in ast.walk(fn):                       # row = out[k]: row is out
            if (isinstance(node, ast.Assign) and len(node.targets) == 1
                    and isinstance(node.targets[0], ast.Name) and base(node.value) in alias):
                alias[node.targets[0].id] = alias[base(node.value)]
        out = set()
        for node in ast.walk(fn):
            targets = (node.targets if isinstance(node, ast.Assign)
                       else [node.target] if isinstance(node, ast.AugAssign) else [])
            for target in targets:
                for sub in ast.walk(target):
                    if isinstance(sub, ast.Subscript) and base(sub) in alias:
                        out.add(alias[base(sub)])
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) \
                    and node.func.id in kernels and node.func.id not in stack:
                callee = [a.arg for a in kernels[node.func.id].args.args]
                inner = writes(node.func.id, (*stack, name))
                for i, arg in enumerate(node.args):
                    if i < len(callee) and callee[i] in inner and base(arg) in alias:
                        out.add(alias[base(arg)])
        done[name] = out
        return out

    return {name: (writes(name), [a.arg for a in kernels[name].args.args])
            for name in kernels}


def test_the_arguments_a_kernel_writes_are_marked():
    """A read-only array given for a written argument must go to numba (which refuses
    it): the compiled code would write into it. The ``!`` marks are checked here against
    the kernels' own code."""
    import ast

    from softobs.app.warm import libraries

    marked_any = 0
    for lib in libraries():
        tree = ast.parse(Path(lib.module.__file__).read_text())
        written = _written_parameters(tree)
        for name, specs in lib.exports.items():
            wrote, params = written[name]
            assert len(params) == len(specs), name
            marked = {p for p, s in zip(params, specs, strict=True) if s.endswith("!")}
            assert marked == wrote, f"{lib.name}.{name}: marked {marked}, writes {wrote}"
            marked_any += len(marked)
    assert marked_any == 14
