"""Kernels compiled ahead of time, and numba's kernels made only when they are called.

A numba kernel called from Python is loaded from numba's cache at its first call in a
process. Importing numba, and its first such call (which sets up numba's typing and
lowering registries, and imports scipy.linalg), then each kernel's own code: on the
50-s log that was about 0.8 s of every ``softobs estimate``, whose own work is about a
second. Two things here take it away.

- :func:`njit` is numba's ``njit``, applied at the first call of a kernel of the module
  (or of a module whose kernels it calls), not at import: a process that calls no numba
  kernel does not import numba.
- A :class:`Library` holds the kernels a module's Python code calls, compiled once,
  ahead of time, by numba's ``pycc`` into a Python extension module: a process imports it
  in about a millisecond and calls the same machine code without numba.

The library:

- The kernels stay numba functions in their modules, the one source of truth. A library
  is built from them at its first call in a process where it is not built yet (about a
  minute for all of them: numba's own first compile took as long), and kept in numba's
  cache folder (``NUMBA_CACHE_DIR`` if set, else the package's ``__pycache__``, else the
  user's cache folder). Its file name carries a key of every source file its kernels'
  code comes from, of numba's, numpy's and Python's versions and of the processor: a
  change of any of them builds it again. It is compiled for this processor, as numba's
  kernels are.
- Each kernel is exported with one signature (``exports``). A call whose arguments are
  not of those types (dtype, dimensions, C order) goes to the numba kernel, which
  compiles or loads that specialisation as it always did: the compiled code never sees an
  argument it was not built for.
- The exported wrappers release the GIL, as numba's ``nogil`` kernels do, so that the
  threads of :mod:`softobs.parallel` run them side by side.
- Where a library cannot be built (``pycc`` links with a C compiler), the failure is
  recorded beside it (``.failed``, the error inside; delete it to try again) and the
  numba kernels run, as before. ``SOFTOBS_KERNELS=jit`` skips the libraries. Both give
  the same numbers, bit for bit (the tests check it).
"""

from __future__ import annotations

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

#: one numba set-up at a time (the deferred decorators of several modules at once)
_MAKING = threading.RLock()


class _Deferred:
    """A numba kernel whose ``njit`` is applied at its first call (see :func:`njit`)."""

    def __init__(self, py_func, options: dict):
        self.py_func = py_func
        self.options = options
        self.made = None
        self.__name__ = py_func.__name__
        self.__qualname__ = py_func.__qualname__
        self.__module__ = py_func.__module__
        self.__doc__ = py_func.__doc__
        self.__wrapped__ = py_func

    def __call__(self, *args):
        return dispatcher(self)(*args)

    def __repr__(self) -> str:
        return f"<deferred numba kernel {self.__module__}.{self.__name__}>"


def njit(**options):
    """Numba's ``njit(**options)``, applied to the module's kernels at the first call.

    The decorated name is a stand-in until then; at the first call of any kernel of the
    module, every kernel of it (and of the modules whose kernels they call) becomes
    numba's dispatcher in its module, so that numba compiles their calls of one another
    as always.
    """
    def decorate(py_func):
        return _Deferred(py_func, dict(options))

    return decorate


def _deferred_module(value) -> bool:
    return (isinstance(value, ModuleType) and value.__name__.startswith("softobs")
            and any(isinstance(v, _Deferred) for v in vars(value).values()))


def _make_all(namespace: dict, seen: set) -> None:
    """Apply numba's njit to every deferred kernel of ``namespace`` and those they reach."""
    if id(namespace) in seen:
        return
    seen.add(id(namespace))
    import numba

    for name, value in list(namespace.items()):
        if isinstance(value, _Deferred):
            if value.made is None:
                value.made = numba.njit(**value.options)(value.py_func)
            namespace[name] = value.made
            _make_all(value.py_func.__globals__, seen)
        elif _deferred_module(value):
            _make_all(vars(value), seen)


def dispatcher(kernel):
    """Numba's dispatcher of a kernel (made now if it is deferred, see :func:`njit`)."""
    if not isinstance(kernel, _Deferred):
        return kernel
    if kernel.made is None:
        with _MAKING:
            if kernel.made is None:
                _make_all(kernel.py_func.__globals__, set())
    return kernel.made


def _kernel_function(value):
    """Return the Python function of a numba kernel, deferred or made; else None."""
    if isinstance(value, _Deferred):
        return value.py_func
    if type(value).__name__ == "CPUDispatcher" and hasattr(value, "py_func"):
        return value.py_func
    return None


#: spec codes of the exported arguments and their numpy dtypes
_DTYPES = {"f8": np.dtype(np.float64), "i8": np.dtype(np.int64), "u1": np.dtype(np.uint8),
           "b1": np.dtype(np.bool_)}


def _parse_spec(code: str):
    """Parse one argument's spec: ``'f8'`` (a scalar), ``'f8[:, ::1]'`` (C order), ``'f8[:, :]'``.

    Returns ``(dtype, ndim, c_order)``; ndim 0 for a scalar.
    """
    code = code.replace(" ", "")
    if "[" not in code:
        return _DTYPES[code], 0, False
    name, dims = code[:-1].split("[")
    parts = dims.split(",")
    return _DTYPES[name], len(parts), parts[-1] == "::1"


def _conforms(specs, args) -> bool:
    """Whether ``args`` are exactly of the exported types (the compiled code checks none)."""
    if len(args) != len(specs):
        return False
    for (dtype, ndim, c_order), a in zip(specs, args, strict=True):
        if ndim == 0:
            if dtype.kind == "f":
                if not isinstance(a, (float, np.float64)):
                    return False
            elif dtype.kind == "b":
                if not isinstance(a, (bool, np.bool_)):
                    return False
            elif isinstance(a, (bool, np.bool_)) or not isinstance(a, (int, np.int64)):
                return False
            continue
        if (not isinstance(a, np.ndarray) or a.dtype != dtype or a.ndim != ndim
                or not a.flags.aligned or (c_order and not a.flags.c_contiguous)):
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
        strides) arrays of float64, int64 (``i8``), uint8 (``u1``) and bool (``b1``).

    Attributes
    ----------
    Each exported name is a callable kernel: ``Library(...).points(q, ...)``.
    """

    def __init__(self, module: str, exports: dict):
        self.name = module
        self.exports = {k: tuple(v) for k, v in exports.items()}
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

    def sources(self) -> list[Path]:
        """Return the source files of every numba kernel the exported kernels reach."""
        seen, files = set(), set()
        todo = [_kernel_function(getattr(self.module, n)) for n in self.exports]
        while todo:
            fn = todo.pop()
            if fn is None or id(fn) in seen:
                continue
            seen.add(id(fn))
            files.add(Path(fn.__code__.co_filename))
            for name in fn.__code__.co_names:
                value = fn.__globals__.get(name)
                if isinstance(value, ModuleType):
                    todo.extend(_kernel_function(v) for v in vars(value).values())
                else:
                    todo.append(_kernel_function(value))
        return sorted(files)

    def key(self) -> str:
        """Return the library's key: its sources, exports and the tools that compile it."""
        from importlib.metadata import version

        h = hashlib.sha256()
        for path in self.sources():
            h.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
        h.update(repr(sorted(self.exports.items())).encode())
        h.update(Path(__file__).read_bytes())
        for part in (version("numba"), version("llvmlite"), np.__version__, sys.version,
                     sysconfig.get_platform(), _processor()):
            h.update(part.encode() + b"\0")
        return h.hexdigest()[:16]

    def path(self) -> Path:
        """Return the library's file (there or not)."""
        folder = cache_folder(Path(self.module.__file__).parent)
        return folder / (self._stem() + sysconfig.get_config_var("EXT_SUFFIX"))

    def _prefix(self) -> str:
        return f"_kernels_{self.name.rsplit('.', 1)[-1]}_"

    def _stem(self) -> str:
        return self._prefix() + self.key()

    def _load_or_build(self):
        path = self.path()
        failed = path.with_name(self._stem() + ".failed")
        if not path.exists() and not failed.exists():
            try:
                self._build(path)
            except Exception as exc:      # noqa: BLE001 - no compiler, a full disk: say
                try:                      # so once, beside it, and run numba's kernels
                    failed.write_text(f"{type(exc).__name__}: {exc}\n")
                except OSError:
                    pass
                return None
        if not path.exists():
            return None
        spec = importlib.util.spec_from_file_location(self._stem(), path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module

    def _build(self, path: Path) -> None:
        """Compile the exports into ``path``, one process at a time, atomically."""
        folder, stem = path.parent, self._stem()
        folder.mkdir(parents=True, exist_ok=True)
        with _file_lock(folder / (stem + ".lock")):
            if path.exists():                       # another process built it meanwhile
                return
            with tempfile.TemporaryDirectory(prefix=stem, dir=folder) as tmp:
                built = _compile(self.module, self.exports, stem, Path(tmp))
                os.replace(built, path)
        for old in folder.glob(self._prefix() + "*"):
            if old.name.split(".")[0] != stem:      # libraries of earlier sources
                try:
                    old.unlink()
                except OSError:
                    pass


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
            os.close(self.fd)        # closing releases the lock; the file stays (another
                                     # process may hold it open, waiting on it)


def _compile(module, exports: dict, stem: str, out: Path) -> Path:
    """Build the extension module ``stem`` of ``module``'s kernels in the folder ``out``."""
    import warnings
    from unittest import mock

    from numba.core import sigutils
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

    cc = CC(stem)
    cc.output_dir = str(out)
    cc.target_cpu = "host"                          # as numba compiles its own kernels
    for name, specs in exports.items():
        disp = dispatcher(getattr(module, name))
        args, _ = sigutils.normalize_signature("(" + ", ".join(specs) + ",)")
        disp.compile(args)                          # its return type, by numba's typing
        cc.export(name, disp.overloads[args].signature)(disp.py_func)
    with warnings.catch_warnings(), mock.patch.object(pycc_compiler, "Flags", _NogilFlags):
        warnings.simplefilter("ignore")
        cc.compile()
    [built] = out.glob(stem + "*" + sysconfig.get_config_var("EXT_SUFFIX"))
    return built
