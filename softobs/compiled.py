"""Kernels compiled ahead of time, and numba's kernels made only when they are called.

A numba kernel called from Python is loaded from numba's cache at its first call in a
process. Importing numba, its first such call (which sets up numba's typing and
lowering registries, and imports scipy.linalg), then each kernel's own code: on the
50-s log that was about 0.6 s of every ``softobs estimate``, whose own work is about a
second. Two things here take it away.

- :func:`njit` is numba's ``njit``, applied at a kernel's first call, not at import: a
  process that calls no numba kernel does not import numba.
- A :class:`Library` holds the kernels a module's Python code calls, compiled once,
  ahead of time, by numba's ``pycc`` into a Python extension module: a process loads
  all six of softobs's in about 25 ms and calls the same machine code without numba.

The library:

- The kernels stay numba functions in their modules, the one source of truth. A library
  is built from them at its first call in a process where it is not built yet (a
  minute or two for all of them; numba's own first compile of them took about 45 s),
  and kept in numba's cache folder (``NUMBA_CACHE_DIR`` if set, else the package's
  ``__pycache__``, else the user's cache folder). Its file name is the module's and a
  key of every source file its kernels' code comes from, of numba's, numpy's and
  Python's versions and of the processor: a change of any of them builds another (the
  others stay, for another installation or processor that shares the folder). It is
  compiled for this processor and its features, as numba's kernels are. A source
  changed since its module was imported is not compiled ahead: numba's kernel runs,
  uncached.
- Each kernel is exported with one signature (``exports``). A call whose arguments are
  not of those types (dtype, dimensions, C order, writeable where the kernel writes)
  goes to the numba kernel, which compiles or loads that specialisation as it always
  did: the compiled code never sees an argument it was not built for.
- The exported wrappers release the GIL, as numba's ``nogil`` kernels do, so that the
  threads of :mod:`softobs.parallel` run them side by side.
- Where a library cannot be built (``pycc`` links with a C compiler), the failure is
  recorded beside it (``.failed``, the error inside; delete it to try again) and the
  numba kernels run, as before; a compiler ended by a signal (a Ctrl-C) is not a
  failure. ``SOFTOBS_KERNELS=jit`` skips the libraries. Both give the same numbers, bit
  for bit (the tests check it).
"""

from __future__ import annotations

import functools
import hashlib
import importlib.util
import os
import sys
import sysconfig
import tempfile
import threading
from pathlib import Path
from types import ModuleType

import numpy as np

__all__ = ["Library", "cache_folder", "dispatcher", "njit"]

#: one numba dispatcher made at a time
_MAKING = threading.Lock()


def _stamp(path: str):
    """Return the source file's modification time and size (None if it cannot be read)."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    return st.st_mtime_ns, st.st_size


class _Deferred:
    """A numba kernel whose ``njit`` is applied at its first call (see :func:`njit`)."""

    def __init__(self, py_func, options: dict):
        self.py_func = py_func
        self.options = options
        self.stamp = _stamp(py_func.__code__.co_filename)
        self.made = None
        self.__name__ = py_func.__name__
        self.__qualname__ = py_func.__qualname__
        self.__module__ = py_func.__module__
        self.__doc__ = py_func.__doc__
        self.__wrapped__ = py_func

    def fresh(self) -> bool:
        """Whether the source file is as it was when the kernel was defined."""
        return self.stamp is not None and _stamp(self.py_func.__code__.co_filename) == self.stamp

    def __call__(self, *args):
        return dispatcher(self)(*args)

    def __repr__(self) -> str:
        return f"<deferred numba kernel {self.__module__}.{self.__name__}>"


def njit(**options):
    """Numba's ``njit(**options)``, applied at the kernel's first call.

    The decorated name stands for numba's dispatcher, made at the first call of the
    kernel (or of a kernel that calls it: numba types the stand-in as its dispatcher),
    so that a process that calls no numba kernel never imports numba. A kernel whose
    source file changed since it was defined is compiled without numba's cache, which
    would file the old code under the new file's stamp.
    """
    def decorate(py_func):
        return _Deferred(py_func, dict(options))

    return decorate


@functools.cache
def _numba():
    """Import numba, and teach its typing the stand-ins: each is its dispatcher."""
    import numba
    from numba.extending import typeof_impl

    @typeof_impl.register(_Deferred)
    def _typeof_deferred(val, c):
        return numba.typeof(dispatcher(val), c)

    return numba


def dispatcher(kernel):
    """Return numba's dispatcher of a kernel (made now if it is deferred, see :func:`njit`)."""
    if not isinstance(kernel, _Deferred):
        return kernel
    made = kernel.made
    if made is None:
        numba = _numba()
        with _MAKING:
            if kernel.made is None:
                options = kernel.options if kernel.fresh() else {**kernel.options,
                                                                  "cache": False}
                kernel.made = numba.njit(**options)(kernel.py_func)
            made = kernel.made
    return made


#: spec codes of the exported arguments and their numpy dtypes (arrays: all; scalars:
#: float64, int64, bool)
_DTYPES = {"f8": np.dtype(np.float64), "i8": np.dtype(np.int64), "u1": np.dtype(np.uint8),
           "b1": np.dtype(np.bool_)}
_SCALARS = ("f8", "i8", "b1")
_INT64 = (-(2 ** 63), 2 ** 63)


def _parse_spec(code: str):
    """Parse one argument's spec.

    A scalar ``'f8'``, an array ``'f8[:, ::1]'`` (C order) or ``'f8[:, :]'`` (any
    strides); a trailing ``!`` marks an array the kernel writes. Returns ``(dtype, ndim,
    c_order, written)``; ndim 0 for a scalar.

    Raises
    ------
    ValueError
        For any other spec (another dtype, Fortran order, a written scalar).
    """
    text = code.replace(" ", "")
    written = text.endswith("!")
    text = text.rstrip("!")
    if "[" not in text:
        if text not in _SCALARS or written:
            raise ValueError(f"compiled kernel argument {code!r}: a scalar is one of "
                             f"{', '.join(_SCALARS)} (and never written)")
        return _DTYPES[text], 0, False, False
    name, _, dims = text.partition("[")
    parts = dims.rstrip("]").split(",")
    if (name not in _DTYPES or not text.endswith("]")
            or any(p != ":" for p in parts[:-1]) or parts[-1] not in (":", "::1")):
        raise ValueError(f"compiled kernel argument {code!r}: an array is "
                         f"'{{f8,i8,u1,b1}}[:, ..., ::1]' (C order) or '[:, ..., :]'")
    return _DTYPES[name], len(parts), parts[-1] == "::1", written


def _conforms(specs, args) -> bool:
    """Whether ``args`` are exactly of the exported types (the compiled code checks none)."""
    if len(args) != len(specs):
        return False
    for (dtype, ndim, c_order, written), a in zip(specs, args, strict=True):
        if ndim == 0:
            if dtype.kind == "f":
                if not isinstance(a, (float, np.float64)):
                    return False
            elif dtype.kind == "b":
                if not isinstance(a, (bool, np.bool_)):
                    return False
            elif (isinstance(a, (bool, np.bool_)) or not isinstance(a, (int, np.int64))
                  or not _INT64[0] <= a < _INT64[1]):
                return False
            continue
        if (not isinstance(a, np.ndarray) or a.dtype != dtype or a.ndim != ndim
                or not a.flags.aligned or (c_order and not a.flags.c_contiguous)
                or (written and not a.flags.writeable)):
            return False
    return True


def cache_folder(package_dir: Path | None = None) -> Path:
    """Return where the libraries are kept: numba's cache folder for this package's kernels."""
    env = os.environ.get("NUMBA_CACHE_DIR")
    if env:
        return Path(env) / "softobs-kernels"
    here = Path(package_dir or Path(__file__).parent) / "__pycache__"
    try:
        here.mkdir(exist_ok=True)
        if os.access(here, os.W_OK):
            return here
    except OSError:
        pass
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"),
                                                              ".cache")
    return Path(base) / "softobs"


def _processor() -> str:
    """Name this processor and its features (a library is compiled for them)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            lines = f.read(1 << 16).split("\n\n", 1)[0].splitlines()
        info = dict(line.split(":", 1) for line in lines if ":" in line)
        return (info.get("model name", "") + info.get("flags", "")
                + info.get("Features", "") + info.get("CPU part", ""))
    except OSError:                # not Linux: LLVM's own name (numba's, for its cache)
        from llvmlite import binding

        return binding.get_host_cpu_name() + binding.get_host_cpu_features().flatten()


class _Kernel:
    """One exported kernel: the compiled function for conforming calls, else numba's."""

    __slots__ = ("_library", "name", "specs")

    def __init__(self, library: Library, name: str, specs):
        self._library = library
        self.name = name
        self.specs = tuple(_parse_spec(s) for s in specs)

    def __call__(self, *args):
        compiled = self._library.functions()
        if compiled is not None and _conforms(self.specs, args):
            return getattr(compiled, self.name)(*args)
        return getattr(self._library.module, self.name)(*args)

    def __repr__(self) -> str:
        return f"<compiled kernel {self._library.name}.{self.name}>"


class Library:
    """A module's exported kernels, compiled ahead of time (see the module's text).

    Parameters
    ----------
    module : str
        The name of the module that defines the kernels (:func:`njit` functions).
    exports : dict of str to tuple of str
        Each exported kernel's argument types, in numba's notation: ``'f8'``, ``'i8'``,
        ``'b1'`` scalars, ``'f8[::1]'``, ``'f8[:, ::1]'`` (C order), ``'f8[:, :]'`` (any
        strides) arrays of float64, int64 (``i8``), uint8 (``u1``) and bool (``b1``),
        with a trailing ``!`` for an array the kernel writes (a read-only one goes to
        numba's kernel, which refuses it).

    Attributes
    ----------
    Each exported name is a callable kernel: ``Library(...).points(q, ...)``.
    """

    def __init__(self, module: str, exports: dict):
        self.name = module
        self.exports = {k: tuple(v) for k, v in exports.items()}
        taken = [k for k in self.exports if k in vars(Library) or not k.isidentifier()]
        if taken:
            raise ValueError(f"Library {module}: cannot export {', '.join(taken)} "
                             f"(a name of the library itself)")
        self._kernels = {k: _Kernel(self, k, v) for k, v in self.exports.items()}
        self._lock = threading.Lock()
        self._loaded = False
        self._functions = None

    def __getattr__(self, name):
        """Return the exported kernel ``name``."""
        kernels = self.__dict__.get("_kernels", {})
        if name in kernels:
            return kernels[name]
        raise AttributeError(f"{self.__dict__.get('name', 'Library')} exports no kernel "
                             f"{name!r}")

    @property
    def module(self):
        """The defining module (its numba kernels)."""
        return sys.modules[self.name]

    def functions(self):
        """Return the compiled extension module, built at its first need; None: numba's."""
        if self._loaded:
            return self._functions
        with self._lock:
            if not self._loaded:
                if os.environ.get("SOFTOBS_KERNELS", "").lower() != "jit":
                    self._functions = self._load_or_build()
                self._loaded = True
        return self._functions

    # -- what the library is built from, and where it is -------------------------------

    def kernels(self) -> list:
        """Return every numba kernel (:func:`njit`) the exported kernels reach."""
        seen, found = set(), []
        todo = [getattr(self.module, n) for n in self.exports]
        while todo:
            value = todo.pop()
            if not isinstance(value, _Deferred) or id(value) in seen:
                continue
            seen.add(id(value))
            found.append(value)
            fn = value.py_func
            for name in fn.__code__.co_names:
                ref = fn.__globals__.get(name)
                if isinstance(ref, ModuleType):
                    if id(ref) not in seen:             # kernels.f: the module's kernels
                        seen.add(id(ref))
                        todo.extend(vars(ref).values())
                else:
                    todo.append(ref)
        return found

    def sources(self) -> list[Path]:
        """Return the source files of every numba kernel the exported kernels reach."""
        return sorted({Path(k.py_func.__code__.co_filename) for k in self.kernels()})

    @functools.cached_property
    def key(self) -> str:
        """The library's key: its sources, exports and the tools that compile it."""
        h = hashlib.sha256()
        for path in self.sources():
            h.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
        h.update(repr(sorted(self.exports.items())).encode())
        h.update(Path(__file__).read_bytes())
        h.update(_tools().encode())
        return h.hexdigest()[:16]

    @property
    def stem(self) -> str:
        """The library's file name without its suffix: the module's name and the key."""
        return "_kernels_" + self.name.replace(".", "_") + "_" + self.key

    def path(self) -> Path:
        """Return the library's file (there or not)."""
        folder = cache_folder(Path(self.module.__file__).parent)
        return folder / (self.stem + sysconfig.get_config_var("EXT_SUFFIX"))

    def _load_or_build(self):
        """Load the library, building it first if need be; None where it cannot be."""
        try:
            if not all(k.fresh() for k in self.kernels()):
                return None          # a source changed since it was imported: numba's
            path = self.path()
            if not path.exists():
                self._build(path)
            if not path.exists():
                return None
            spec = importlib.util.spec_from_file_location(self.stem, path)
            module = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(module)
            return module
        except Exception:     # noqa: BLE001 - a file gone, an unreadable source: numba's
            return None

    def _build(self, path: Path) -> None:
        """Compile the exports into ``path``, one process at a time, atomically.

        A failure is recorded beside it (``.failed``, the error inside), so that no
        later process tries again, except a compiler ended by a signal (a Ctrl-C).
        """
        folder, stem = path.parent, self.stem
        failed = folder / (stem + ".failed")
        folder.mkdir(parents=True, exist_ok=True)
        with _file_lock(folder / (stem + ".lock")):
            if path.exists() or failed.exists():    # built, or failed, meanwhile
                return
            try:
                with tempfile.TemporaryDirectory(prefix=stem + ".", dir=folder) as tmp:
                    built = _compile(self.module, self.exports, stem, Path(tmp))
                    os.replace(built, path)
            except Exception as exc:      # noqa: BLE001 - no compiler, a full disk
                if "terminated by signal" not in str(exc):
                    failed.write_text(f"{type(exc).__name__}: {exc}\n")


@functools.cache
def _tools() -> str:
    """Return the versions of the tools that compile the libraries, and this processor."""
    from importlib.metadata import version

    return "\0".join((version("numba"), version("llvmlite"), np.__version__, sys.version,
                      sysconfig.get_platform(), _processor()))


class _file_lock:
    """An exclusive lock on a file (POSIX ``flock``; elsewhere no lock)."""

    def __init__(self, path: Path):
        self.path = path
        self.fd = None

    def __enter__(self):
        try:
            import fcntl
        except ImportError:          # pragma: no cover - Windows
            return self
        self.fd = os.open(self.path, os.O_CREAT | os.O_RDWR, 0o644)
        fcntl.flock(self.fd, fcntl.LOCK_EX)
        return self

    def __exit__(self, *exc):
        if self.fd is not None:
            # the work is done: a process waiting on this file, or one that makes it
            # anew, finds the library (or its failure) built and leaves at once
            try:
                os.unlink(self.path)
            except OSError:
                pass
            os.close(self.fd)        # closing releases the lock


#: one build at a time in a process: it patches two of numba's classes while it runs
_BUILDING = threading.Lock()


def _compile(module, exports: dict, stem: str, out: Path) -> Path:
    """Build the extension module ``stem`` of ``module``'s kernels in the folder ``out``."""
    import warnings
    from unittest import mock

    from numba.core import sigutils
    from numba.core.codegen import AOTCPUCodegen
    from numba.core.compiler import Flags

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")            # pycc's pending-deprecation notice
        from numba.pycc import CC
        from numba.pycc import compiler as pycc_compiler

    class _NogilFlags(Flags):
        """pycc's flags, with the wrappers releasing the GIL (numba's ``nogil``)."""

        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            self.release_gil = True

    with _BUILDING:
        cc = CC(stem)
        cc.output_dir = str(out)
        cc.target_cpu = "host"                      # as numba compiles its own kernels,
        for name, specs in exports.items():         # with the processor's features
            disp = dispatcher(getattr(module, name))
            args, _ = sigutils.normalize_signature(
                "(" + ", ".join(sp.rstrip("!") for sp in specs) + ",)")
            disp.compile(args)                      # its return type, by numba's typing
            cc.export(name, disp.overloads[args].signature)(disp.py_func)
        with (warnings.catch_warnings(),
              mock.patch.object(pycc_compiler, "Flags", _NogilFlags),
              mock.patch.object(AOTCPUCodegen, "_customize_tm_features",
                                lambda self: self._get_host_cpu_features())):
            warnings.simplefilter("ignore")
            cc.compile()
    [built] = out.glob(stem + "*" + sysconfig.get_config_var("EXT_SUFFIX"))
    return built
