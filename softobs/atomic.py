"""Atomic, deterministic file output: nothing softobs writes is ever half-written.

Every file is written to a temporary name in its own directory (``.<name>.<pid>.<rand>.tmp``),
flushed and fsynced, then moved over the target with :func:`os.replace`, which is atomic
on POSIX and Windows. A whole results folder is staged the same way by
:class:`ResultsFolder`: it is built next to the target (``.<name>.tmp-<pid>``) and only
renamed into place when everything in it has been written (FORMATS.md, "Estimation
results").

CSV files are written deterministically (:func:`write_csv`): the same data frame gives the
same bytes, also when gzip-compressed (no time stamp, no file name in the gzip header).
A :class:`Table` (the results tables) is written with the bytes of its data frame without
importing pandas.
"""

from __future__ import annotations

import contextlib
import gzip
import hashlib
import io
import json
import os
import re
import secrets
import shutil
import types
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from softobs import limits
from softobs.errors import DataError
from softobs.interrupts import deferred as deferred_signals

if TYPE_CHECKING:        # pandas is imported only where a DataFrame is written
    import pandas as pd

__all__ = [
    "ResultsFolder",
    "Table",
    "check_writable",
    "clean_stale",
    "lies_in",
    "safe_name",
    "softobs_wrote",
    "atomic_write_bytes",
    "atomic_write_text",
    "csv_bytes",
    "csv_text",
    "sha256_file",
    "write_csv",
]

_CHUNK = 1 << 20


def _fsync_dir(directory: str) -> None:
    """Best-effort fsync of a directory, so a rename in it survives a power cut."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:  # e.g. Windows, where directories cannot be opened
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


_UNSAFE = re.compile(r"[\x00-\x1f\x7f/\\]+")


def safe_name(text: object, fallback: str = "output") -> str:
    """Make a name from data safe as one path component.

    Separators and control characters become ``_``, runs of dots one dot, leading and
    trailing dots and blanks go, at most 100 characters: ``'../../x'`` -> ``'_x'``,
    ``'/etc/passwd'`` -> ``'_etc_passwd'``; ``'run v1'`` stays ``'run v1'``.

    Parameters
    ----------
    text : object
        A scenario, robot, log or marker name.
    fallback : str, optional
        The name used when nothing usable is left.

    Returns
    -------
    str
        Never empty, never ``.`` or ``..``, never with a separator.
    """
    name = re.sub(r"\.{2,}", ".", _UNSAFE.sub("_", str(text)))
    name = name.strip(". ")[:100].strip(". ")
    return name if name.strip("_") else fallback


def _read_small_json(path: str, limit: int = 1 << 22) -> object:
    """Read a small JSON file's value, or None when it is missing, large, deep or not JSON."""
    try:
        with open(path, "rb") as fh:
            data = fh.read(limit + 1)
        if len(data) > limit:
            return None
        text = data.decode("utf-8")
        if limits.json_depth(text) > 64:
            return None
        return json.loads(text)
    except (OSError, ValueError, RecursionError):
        return None


#: the file types of a report folder (softobs report), and its one table
_REPORT_SUFFIXES = (".png", ".pdf", ".gif", ".html", ".svg")
_REPORT_TABLES = ("errors.csv",)


def softobs_wrote(path: str | os.PathLike[str]) -> bool:
    """Whether `path` is a folder softobs itself wrote, which ``--force`` may replace.

    A results folder: its ``manifest.json`` is a JSON object with ``softobs_version``
    and ``files`` and every entry of the folder is one of those files or a folder
    softobs wrote (its ``report/``). A report folder: its ``index.html`` says it was made
    by softobs and it holds only figures, tables and pages. Anything else (the current
    folder, a folder with the user's files in it) is not.

    Parameters
    ----------
    path : str or os.PathLike
        A folder.

    Returns
    -------
    bool
    """
    path = os.fspath(path)
    if not os.path.isdir(path) or os.path.islink(path):
        return False
    try:
        entries = os.listdir(path)
    except OSError:
        return False
    manifest = _read_small_json(os.path.join(path, "manifest.json"))
    if isinstance(manifest, dict) and "softobs_version" in manifest \
            and isinstance(manifest.get("files"), list):
        listed = {str(f).split("/")[0] for f in manifest["files"]}
        return all(e in listed or softobs_wrote(os.path.join(path, e)) for e in entries)
    index = os.path.join(path, "index.html")
    try:
        with open(index, "rb") as fh:
            page = fh.read(1 << 22)
    except OSError:
        return False
    return b"report made by softobs" in page and all(
        (e.endswith(_REPORT_SUFFIXES) or e in _REPORT_TABLES)
        and os.path.isfile(os.path.join(path, e)) for e in entries)


def lies_in(path: str | os.PathLike[str], folder: str | os.PathLike[str]) -> bool:
    """Whether `path` (the name itself, or what it links to) is `folder` or lies in it.

    The folder by its real path: a folder reached through a link is the same folder.
    """
    top = os.path.realpath(folder).rstrip(os.sep) + os.sep
    return any((p.rstrip(os.sep) + os.sep).startswith(top)
               for p in (os.path.abspath(path), os.path.realpath(path)))


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return False          # our own leftover from an earlier process with this pid
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):
        return True
    return True


def clean_stale(path: str | os.PathLike[str]) -> list[str]:
    """Tidy what interrupted runs of dead processes left next to `path`.

    A staging folder ``.<name>.tmp-<pid>`` is deleted; a previous results folder
    ``.<name>.old-<pid>`` is moved back to `path` if `path` is missing (the run died
    between the two renames of its swap), else deleted. Folders of live processes are
    left alone.

    Parameters
    ----------
    path : str or os.PathLike
        A results folder (it need not exist).

    Returns
    -------
    list of str
        What was done, one line each (for a note to the user).
    """
    path = os.path.abspath(os.fspath(path))
    parent, name = os.path.split(path)
    done: list[str] = []
    try:
        entries = os.listdir(parent)
    except OSError:
        return done
    pat = re.compile(r"\." + re.escape(name) + r"\.(tmp|old)-(\d+)\Z")
    for e in sorted(entries):
        m = pat.match(e)
        if not m or _pid_alive(int(m.group(2))):
            continue
        full = os.path.join(parent, e)
        with contextlib.suppress(OSError):
            if m.group(1) == "old" and not os.path.lexists(path):
                os.rename(full, path)
                done.append(f"restored {path} from an interrupted run's {e}")
            elif os.path.isdir(full) and not os.path.islink(full):
                shutil.rmtree(full)
                done.append(f"removed {e} left by an interrupted run")
    return done


def check_writable(path: str | os.PathLike[str], what: str = "output") -> None:
    """Refuse, before any work, an output path that cannot be written.

    Creates and removes a temporary file in the nearest existing folder of `path` (so a
    read-only place such as ``/proc`` is found out first); nothing is left behind.

    Parameters
    ----------
    path : str or os.PathLike
        The file to be written later.
    what : str, optional
        The option, for the message (``'--plot'``).

    Raises
    ------
    DataError
        `path` is a folder, or its folder cannot be written.
    """
    path = os.fspath(path)
    if os.path.isdir(path):
        raise DataError(f"{path}: is a folder; give a file name ({what})")
    missing = _missing_folders(os.path.dirname(os.path.abspath(path)), path,
                               f"give another path ({what})")
    here = os.path.dirname(missing[-1]) if missing else os.path.dirname(os.path.abspath(path))
    try:
        fd, tmp = _open_temp(here, os.path.basename(path) or "probe")
    except OSError as exc:
        raise DataError(f"{path}: cannot write there ({what}): {exc.strerror or exc}"
                        ) from None
    os.close(fd)
    with contextlib.suppress(OSError):
        os.remove(tmp)


def _missing_folders(folder: str, subject: str, fix: str) -> list[str]:
    """Return `folder` and its parents that do not exist yet, deepest first.

    Parameters
    ----------
    folder : str
        An absolute folder path.
    subject, fix : str
        The output the folder is for, and the fix, for the message.

    Raises
    ------
    DataError
        When one of them is a file, or a link to nowhere, in the place of a folder.
    """
    missing = []
    here = folder
    while not os.path.isdir(here):
        if os.path.islink(here) and not os.path.exists(here):
            raise DataError(f"{subject}: a parent of it ({here}) is a link to nowhere; {fix}")
        if os.path.lexists(here):
            raise DataError(f"{subject}: a parent of it ({here}) is a file, not a folder; "
                            f"{fix}")
        missing.append(here)
        here = os.path.dirname(here)
    return missing


def _open_temp(directory: str, name: str) -> tuple[int, str]:
    """Create a fresh temporary file ``.<name>.<pid>.<rand>.tmp`` in `directory`.

    Created with mode 0o666 so the process umask applies, as for an ordinary file
    (``tempfile.mkstemp`` would make it 0o600).
    """
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0)
    while True:
        tmp = os.path.join(directory, f".{name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
        try:
            return os.open(tmp, flags, 0o666), tmp
        except FileExistsError:  # pragma: no cover - 32 random bits collided
            continue


#: bytes written between two flushes of a file's written pages from the page cache
CACHE_FLUSH_BYTES = 1 << 25


class _CacheBounded:
    """The write side of a binary file handle that keeps about ``every`` bytes in the cache.

    Each time ``every`` more bytes have been written, the written part is synced
    (``fdatasync``) and its pages dropped from the cache (``POSIX_FADV_DONTNEED``). A
    one-hour log's results (1.3 GB) would otherwise fill the page cache with freshly
    allocated pages, which costs more than the disk's writes on a virtual machine whose
    host backs guest memory lazily. The bytes are the same; a small file is never synced
    mid-way, and a single write larger than ``every`` is dropped after it. Where the
    system has no ``posix_fadvise`` (macOS, Windows), or it fails (a file system or a
    sandbox that does not implement it), the pages are simply left in the cache. Used by
    :func:`atomic_write_stream` for its ``write(fh)`` callable: ``write``,
    ``writelines`` and ``flush`` are the handle's, any other attribute is delegated.
    """

    def __init__(self, fh) -> None:
        self._fh = fh
        self._every = int(CACHE_FLUSH_BYTES)    # read at the call (tests set it)
        self._pending = 0
        self._drop = hasattr(os, "posix_fadvise") and hasattr(os, "fdatasync")

    def write(self, data) -> int:
        """Write ``data`` (bytes-like); flush the written pages every ``every`` bytes."""
        n = self._fh.write(data)
        self._pending += memoryview(data).nbytes
        if self._drop and self._pending >= self._every:
            self._fh.flush()
            fd = self._fh.fileno()
            os.fdatasync(fd)                        # the written pages: clean (an error is
            try:                                    # the final fsync's too: raised)
                os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)   # ...back to the system
            except OSError:                         # only a hint: never again for this file
                self._drop = False
            self._pending = 0
        return n

    def writelines(self, lines) -> None:
        """Write each bytes-like item of ``lines`` (see :meth:`write`)."""
        for line in lines:
            self.write(line)

    def __getattr__(self, name):
        return getattr(self._fh, name)


def atomic_write_stream(path: str | os.PathLike[str], write) -> None:
    """Write a file atomically through ``write(fh)``, a callable given a binary handle.

    The bytes go to a temporary file in the same directory (its name starts with ``.``
    and ends with ``.tmp``), which is fsynced and then renamed over `path` with
    :func:`os.replace`. A reader sees the old file or the new one, never a partial one.
    On any exception (KeyboardInterrupt included) the temporary file is removed and the
    exception propagates; an existing `path` is left untouched. Missing parent folders
    are created. A large file's pages are flushed from the page cache as it is written
    (:class:`_CacheBounded`).
    """
    path = os.fspath(path)
    if os.path.isdir(path) or path.endswith(("/", os.sep)):
        raise DataError(f"{path}: is a folder; give a file name")
    directory = os.path.dirname(os.path.abspath(path))
    try:
        os.makedirs(directory, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise DataError(f"{path}: a parent of it is a file, not a folder") from None
    try:
        fd, tmp = _open_temp(directory, os.path.basename(path))
    except OSError as exc:
        raise _write_error(path, exc) from None
    try:
        with os.fdopen(fd, "wb") as fh:
            write(_CacheBounded(fh))
            fh.flush()
            os.fsync(fh.fileno())
        with deferred_signals():
            os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.remove(tmp)
        if isinstance(exc, OSError) and exc.filename in (None, tmp, path):
            raise _write_error(path, exc) from None
        raise
    _fsync_dir(directory)


def _write_error(path: str, exc: OSError) -> DataError:
    """Report a failed write under the user's name for the file, not the temp file's."""
    return DataError(f"{path}: cannot write the file: {exc.strerror or exc}")


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write `data` to `path` atomically (see :func:`atomic_write_stream`).

    Parameters
    ----------
    path : str or os.PathLike
        Target file. Missing parent folders are created.
    data : bytes
        The complete new contents.
    """
    atomic_write_stream(path, lambda fh: fh.write(data))


def atomic_write_text(path: str | os.PathLike[str], text: str, *, encoding: str = "utf-8") -> None:
    r"""Write `text` to `path` atomically (see :func:`atomic_write_bytes`).

    The text is encoded as is: no newline translation, so ``"\n"`` stays ``"\n"`` on
    every platform and the bytes are reproducible.

    Parameters
    ----------
    path : str or os.PathLike
        Target file. Its directory must exist.
    text : str
        The complete new contents.
    encoding : str, optional
        Text encoding, UTF-8 by default.
    """
    atomic_write_bytes(path, text.encode(encoding))


def _gzip_bytes(data: bytes) -> bytes:
    """Gzip `data` deterministically: level 6, mtime 0, no file name in the header."""
    buf = io.BytesIO()
    with gzip.GzipFile(fileobj=buf, mode="wb", mtime=0, filename="", compresslevel=6) as gz:
        gz.write(data)
    return buf.getvalue()


#: column kinds of a :class:`Table`
FLOAT, INT, BOOL, TEXT, OTHER = "float", "int", "bool", "text", "other"


def _text_values(values) -> tuple | None:
    """Return `values` as a tuple of str/None if every item is a str, None or NaN, else None."""
    out = []
    for v in values:
        if v is None or isinstance(v, str):
            out.append(v)
        elif isinstance(v, float) and v != v:
            out.append(None)
        else:
            return None
    return tuple(out)


def _column(name: str, values) -> tuple[str, object]:
    """Return (kind, stored column) for the values of one column (see :class:`Table`)."""
    if not isinstance(values, np.ndarray):
        if isinstance(values, (str, bytes)) or not hasattr(values, "__iter__"):
            values = [values]                   # a scalar: refused as not 1-D below
            shape = ()
        else:
            values = list(values)
            text = _text_values(values)
            if text is not None:
                return TEXT, text
            shape = None
        try:
            arr = (np.array(values, dtype=object) if any(isinstance(v, str) for v in values)
                   else np.asarray(values))
        except ValueError:
            arr, shape = None, "ragged"
        if shape is not None:
            raise ValueError(f"Table column {name!r}: expected a 1-D column, shape "
                             f"(n_rows,); got {'a scalar' if shape == () else 'ragged rows'}")
    else:
        arr = values
    if arr.ndim != 1:
        raise ValueError(f"Table column {name!r}: expected a 1-D column, shape (n_rows,); "
                         f"got shape {arr.shape}")
    if arr.dtype.kind == "U":
        return TEXT, tuple(arr.tolist())
    if arr.dtype.kind == "O":
        text = _text_values(arr.tolist())
        if text is not None:
            return TEXT, text
    kind = {"f": FLOAT, "i": INT, "u": INT, "b": BOOL}.get(arr.dtype.kind, OTHER)
    if kind == OTHER and arr.dtype.kind != "O":
        arr = arr.astype(object)
    if arr.flags.writeable:
        arr = arr.view()
        arr.flags.writeable = False
    return kind, arr


def _infer(values: list) -> object:
    """Return one column's values as pandas infers them from records (see Table.from_rows).

    Only ints -> int64 (uint64 beyond); ints, floats or NaN, with None -> float64 (None
    as NaN); only bools -> bool; str with None or NaN -> text; nothing but None -> text
    of None; any other mixture -> an object array (its CSV is then written by pandas).
    """
    seen = set()
    for v in values:
        if v is None:
            seen.add("none")
        elif isinstance(v, (bool, np.bool_)):
            seen.add("bool")
        elif isinstance(v, (int, np.integer)):
            seen.add("int")
        elif isinstance(v, (float, np.floating)):
            seen.add("nan" if v != v else "float")
        elif isinstance(v, str):
            seen.add("str")
        else:
            seen.add("other")
    if not seen or seen == {"none"}:
        return [None] * len(values)
    if "str" in seen and seen <= {"str", "none", "nan"}:
        return values
    if seen == {"bool"}:
        return np.array(values, dtype=bool)
    if seen == {"int"}:
        for dtype in (np.int64, np.uint64):     # pandas: uint64 beyond int64, then object
            with contextlib.suppress(OverflowError):
                return np.array(values, dtype=dtype)
        return np.array(values, dtype=object)
    if seen <= {"int", "float", "none", "nan"}:
        return np.array([np.nan if v is None else v for v in values], dtype=np.float64)
    return np.array(values, dtype=object)


class Table:
    """An immutable table of named columns, written as CSV without pandas.

    The results tables of ``softobs estimate`` (:mod:`softobs.io.results`) are Tables:
    :func:`csv_text`, :func:`csv_bytes`, :func:`write_csv` and :func:`write_csv_frames`
    write them with the same bytes as the equivalent :class:`pandas.DataFrame`, and
    pandas is imported only by :meth:`to_pandas` (parquet, and columns of mixed kinds).

    Parameters
    ----------
    columns : mapping or iterable of (str, column)
        Ordered ``name -> column``. A column is a 1-D numpy array of floats, integers
        or booleans, shape (n_rows,), or a sequence of n_rows str or None (a text
        column; None, and NaN, are empty cells). An object array of other values (a
        mixture of kinds) is kept as it is and written through pandas.

    Attributes
    ----------
    columns : tuple of str
        The column names, in order.
    kinds : tuple of str
        Per column ``'float'``, ``'int'``, ``'bool'``, ``'text'`` or ``'other'``.

    Raises
    ------
    ValueError
        A name is not a str or is repeated, a column is not 1-D, or the columns'
        lengths differ (the message names the column and the shape expected).

    Notes
    -----
    Numeric columns are read-only views of the arrays given (no copy); text columns are
    tuples.
    """

    __slots__ = ("_names", "_kinds", "_cols", "_n")

    def __init__(self, columns) -> None:
        items = list(columns.items()) if hasattr(columns, "items") else list(columns)
        names, kinds, cols = [], [], []
        n = None
        for name, values in items:
            if not isinstance(name, str):
                raise ValueError(f"Table column names must be str, got {name!r}")
            if name in names:
                raise ValueError(f"Table column {name!r}: the name is given twice")
            kind, col = _column(name, values)
            if n is None:
                n = len(col)
            elif len(col) != n:
                raise ValueError(f"Table column {name!r}: expected shape ({n},) like column "
                                 f"{names[0]!r}, got {len(col)} rows")
            names.append(name)
            kinds.append(kind)
            cols.append(col)
        object.__setattr__(self, "_names", tuple(names))
        object.__setattr__(self, "_kinds", tuple(kinds))
        object.__setattr__(self, "_cols", tuple(cols))
        object.__setattr__(self, "_n", 0 if n is None else n)

    @classmethod
    def from_rows(cls, rows, columns) -> Table:
        """Build a Table from records, each column typed the way pandas infers it.

        ``Table.from_rows(rows, columns)`` holds what ``pandas.DataFrame(rows,
        columns=columns)`` holds: a key missing from a row is NaN; a column of ints is
        int64, of ints or floats with None/NaN float64 (NaN for None), of bools bool,
        of str with None/NaN text; a column of nothing but None (or no rows) is text.

        Parameters
        ----------
        rows : iterable of mapping
            One ``{name: value}`` per row; values float, int, bool, str or None (numpy
            scalars too).
        columns : sequence of str
            The columns, in order; other keys of the rows are ignored.

        Returns
        -------
        Table
            Shape (len(rows), len(columns)).
        """
        rows = list(rows)
        nan = float("nan")
        return cls((c, _infer([r.get(c, nan) for r in rows])) for c in columns)

    def __setattr__(self, name, value):
        """Refuse: a Table cannot be changed."""
        raise AttributeError("a Table is immutable")

    @property
    def columns(self) -> tuple[str, ...]:
        """The column names, in order."""
        return self._names

    @property
    def kinds(self) -> tuple[str, ...]:
        """Per column: ``'float'``, ``'int'``, ``'bool'``, ``'text'`` or ``'other'``."""
        return self._kinds

    @property
    def shape(self) -> tuple[int, int]:
        """(n_rows, n_columns)."""
        return self._n, len(self._names)

    def __len__(self) -> int:
        """Return the number of rows."""
        return self._n

    def __getitem__(self, key):
        """Return a column by name, or the rows of a slice as a new Table.

        Parameters
        ----------
        key : str or slice
            A column name, or rows (``t[i:j]``).

        Returns
        -------
        numpy.ndarray or tuple or Table
            The column, shape (n_rows,) (text columns: a tuple of str/None), or a Table
            of the rows selected.
        """
        if isinstance(key, slice):
            return Table(zip(self._names, (c[key] for c in self._cols), strict=True))
        try:
            return self._cols[self._names.index(key)]
        except ValueError:
            raise KeyError(key) from None

    def __repr__(self) -> str:
        """Return the shape and the column names."""
        return f"Table({self._n} rows: {', '.join(self._names)})"

    def to_pandas(self):
        """Return the table as a :class:`pandas.DataFrame` (imports pandas).

        Returns
        -------
        pandas.DataFrame
            Shape (n_rows, n_columns), a RangeIndex; text columns inferred by pandas
            (str, or object when they hold only None).
        """
        import pandas as pd

        data = {}
        for name, kind, col in zip(self._names, self._kinds, self._cols, strict=True):
            if kind == TEXT:      # str where a str is given, else object (as from records)
                col = (list(col) if any(v is not None for v in col)
                       else np.array(col, dtype=object).reshape(len(col)))
            data[name] = col
        return pd.DataFrame(data, index=pd.RangeIndex(self._n), columns=list(self._names))


#: rows per chunk when streaming a CSV to disk
CSV_CHUNK_ROWS = 50_000

#: columns written exactly (shortest round-trip repr), not with the float format: a
#: time of 1.7e9 s (a logger's epoch clock) needs more than 9 significant digits
EXACT_COLUMNS = ("time", "start", "end")


def _exact(df: pd.DataFrame) -> pd.DataFrame:
    import pandas as pd

    cols = [c for c in EXACT_COLUMNS if c in df.columns and pd.api.types.is_float_dtype(df[c])]
    if not cols:
        return df
    df = df.copy()
    for c in cols:
        df[c] = [("" if x != x else repr(x)) for x in df[c].to_numpy(dtype=float).tolist()]
    return df


def _needs_quote(name: str) -> bool:
    return any(c in name for c in ',"\n\r') or name != name.strip()


def _fast_columns(df: pd.DataFrame, float_format) -> list[str] | None:
    """Return the printf specs per column for the fast path, or None where pandas must write.

    The fast path covers frames whose columns are all float, integer or boolean, with
    plain names and a ``%``-format string: every cell is then what pandas writes with
    ``float_format=lambda x: float_format % x`` (exact columns: ``repr``; NaN: empty).
    """
    import pandas as pd

    if not isinstance(float_format, str) or not isinstance(df.index, pd.RangeIndex):
        return None
    specs = []
    for name, dtype in df.dtypes.items():
        if not isinstance(name, (str, int)) or _needs_quote(str(name)):
            return None
        if pd.api.types.is_bool_dtype(dtype) or pd.api.types.is_integer_dtype(dtype):
            if not isinstance(dtype, np.dtype):        # nullable extension integers
                return None
            specs.append("%d")
        elif isinstance(dtype, np.dtype) and dtype.kind == "f":
            specs.append("%r" if name in EXACT_COLUMNS else float_format)
        else:
            return None
    return specs


#: rows formatted per call of the compiled formatter at most (its scratch arrays are ~40
#: bytes a cell)
FORMAT_ROWS = 8192
#: rows per call at least, but the last block of a table (a shorter block is not worth
#: a thread's start)
FORMAT_ROWS_MIN = 1024


def format_block_rows(n_rows: int, threads: int) -> int:
    """Return the rows per block of a table of ``n_rows`` formatted in ``threads`` threads.

    As few blocks as :data:`FORMAT_ROWS` allows, rounded up to a whole number of rounds
    of the threads, of nearly equal size (12,001 rows on two threads: 6,001 and 6,000,
    not 8,192 and 3,809), and at least :data:`FORMAT_ROWS_MIN` rows where that bound
    allows.

    Parameters
    ----------
    n_rows : int
        Rows of the table, T >= 0.
    threads : int
        Threads formatting it, >= 1.

    Returns
    -------
    int
        Rows per block (the last block may have fewer), >= 1.
    """
    blocks = max(-(-n_rows // FORMAT_ROWS), 1)
    blocks = -(-blocks // threads) * threads          # a whole number of rounds
    return min(max(-(-n_rows // blocks), FORMAT_ROWS_MIN), FORMAT_ROWS)


def csvfmt_precision(float_format) -> int:
    """Return the precision the compiled formatter writes ``float_format`` with, else 0."""
    from softobs import csvfmt

    return csvfmt.supported(float_format)


def _compiled(cols: list, specs: list[str], float_format: str) -> bytes | None:
    """Format the body through the compiled formatter (softobs.csvfmt), or None if it cannot.

    ``cols``: the columns of a block of rows, each a 1-D array, shape (T,).
    """
    from softobs import csvfmt

    P = csvfmt.supported(float_format)
    if not P:
        return None
    kinds = np.array([csvfmt.INT if sp == "%d" else csvfmt.TEXT if sp == "%r"
                      else csvfmt.FLOAT for sp in specs], np.int64)
    V = np.empty((len(cols[0]) if cols else 0, len(specs)))
    text = []
    for c, arr in enumerate(cols):
        if kinds[c] == csvfmt.INT:
            arr = arr.astype(np.int64)
            if arr.size and np.abs(arr).max() >= 2**53:
                return None
        if kinds[c] == csvfmt.TEXT:
            text.append([("" if x != x else repr(x)) for x in arr.tolist()])
        else:
            V[:, c] = arr
    return csvfmt.format_rows(V, kinds, P, text)


def _numeric_bytes(names, cols, specs: list[str], float_format: str, header: bool) -> bytes:
    """Return the UTF-8 CSV bytes of numeric columns (1-D arrays, shape (T,)) with their specs.

    The compiled formatter's where it can (ASCII after the header), else one ``%``
    format per row.
    """
    head = (",".join(str(c) for c in names) + "\n").encode("utf-8") if header else b""
    T = len(cols[0]) if len(cols) else 0
    if T == 0:
        return head
    if csvfmt_precision(float_format):
        from softobs.parallel import map_in_threads, thread_count

        # bounded scratch memory per block; the blocks are formatted in threads (the
        # formatter releases the GIL) and joined in order: the same bytes
        rows = format_block_rows(T, thread_count())
        parts = map_in_threads(lambda i: _compiled([a[i:i + rows] for a in cols],
                                                   specs, float_format),
                               range(0, T, rows))
        if all(p is not None for p in parts):
            return head + b"".join(parts)
    lists = []
    for arr, spec in zip(cols, specs, strict=True):
        lists.append(arr.astype(np.int64).tolist() if spec == "%d" else arr.tolist())
    row = ",".join(specs)
    body = "\n".join(map(row.__mod__, zip(*lists, strict=True))) + "\n"
    if "nan" in body:
        # the only letters a formatted number has are e, inf and nan: 'nan' is a NaN cell
        body = body.replace("nan", "")
    return head + body.encode("utf-8")


def _numeric_text(names, cols, specs: list[str], float_format: str, header: bool) -> str:
    """Return the CSV text of numeric columns (1-D arrays, shape (T,)) with their specs."""
    return _numeric_bytes(names, cols, specs, float_format, header).decode("utf-8")


def csv_text(df: pd.DataFrame | Table, *, float_format: str = "%.9g", header: bool = True) -> str:
    r"""Return the CSV text of a data frame, as :func:`csv_bytes` encodes it.

    Numeric frames are formatted row by row with one ``%`` format per row (C speed,
    the same characters as pandas with the same float format); anything else (text
    columns, quoted names) goes through pandas' writer. A :class:`Table` is written
    without pandas, with the same bytes as its DataFrame (:meth:`Table.to_pandas`).

    Parameters
    ----------
    df : pandas.DataFrame or Table
        Shape (T, n_columns).
    float_format : str, optional
        printf-style format of floating-point cells.
    header : bool, optional
        Start with the line of column names.

    Returns
    -------
    str
        ``'\\n'`` line ends, NaN as an empty cell, boolean columns as 0/1.
    """
    if isinstance(df, Table):
        return _table_text(df, float_format, header)
    import pandas as pd

    specs = _fast_columns(df, float_format)
    if specs is None:
        bool_cols = [c for c in df.columns if pd.api.types.is_bool_dtype(df[c])]
        if bool_cols:
            df = df.astype({c: "int8" for c in bool_cols})
        fmt = (lambda x: float_format % x) if isinstance(float_format, str) else float_format
        return _exact(df).to_csv(None, index=False, header=header, lineterminator="\n",
                                 float_format=fmt, na_rep="")
    return _numeric_text(df.columns, [col.to_numpy() for _, col in df.items()], specs,
                         float_format, header)


def _table_numeric(t: Table, float_format) -> list[str] | None:
    """Return the printf specs of a Table for the fast path (as :func:`_fast_columns`)."""
    if not isinstance(float_format, str):
        return None
    specs = []
    for name, kind in zip(t.columns, t.kinds, strict=True):
        if _needs_quote(name) or kind in (TEXT, OTHER):
            return None
        if kind == FLOAT:
            specs.append("%r" if name in EXACT_COLUMNS else float_format)
        else:
            specs.append("%d")
    return specs


def _table_cells(t: Table, float_format) -> list[list[str]]:
    """Return the cells of every column as pandas' CSV writer gets them, (n_columns, T).

    What ``csv_text`` of the DataFrame does: floats with the float format (exact columns
    with ``repr``), NaN and None as ``''``, ints with ``str``, bools as 0/1, text as is.
    """
    fmt = (lambda x: float_format % x) if isinstance(float_format, str) else float_format
    cells = []
    for name, kind, col in zip(t.columns, t.kinds, t._cols, strict=True):
        if kind == TEXT:
            cells.append(["" if x is None else x for x in col])
        elif kind == FLOAT:
            f = repr if name in EXACT_COLUMNS else fmt
            cells.append([("" if x != x else f(x)) for x in col.tolist()])
        elif kind == BOOL:
            cells.append(["1" if x else "0" for x in col.tolist()])
        else:
            cells.append([str(x) for x in col.tolist()])
    return cells


def _table_text(t: Table, float_format, header: bool) -> str:
    """Return the CSV text of a Table: the bytes pandas writes for its DataFrame."""
    if OTHER in t.kinds or not (isinstance(float_format, str) or callable(float_format)):
        return csv_text(t.to_pandas(), float_format=float_format, header=header)
    specs = _table_numeric(t, float_format)
    if specs is not None:          # numeric: the fast path of a numeric DataFrame
        return _numeric_text(t.columns, t._cols, specs, float_format, header)
    # text columns: the cells pandas would hand to the csv module, written by it with
    # pandas' settings (QUOTE_MINIMAL: ',', '"' (doubled) and line ends are quoted)
    import csv

    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n", quoting=csv.QUOTE_MINIMAL,
                        quotechar='"', doublequote=True, escapechar=None, delimiter=",")
    if header:
        writer.writerow(t.columns)
    if len(t):
        writer.writerows(zip(*_table_cells(t, float_format), strict=True))
    return buf.getvalue()


def _chunk_bytes(df: pd.DataFrame | Table, float_format, header: bool) -> bytes:
    """Return ``csv_text(df).encode('utf-8')``; a numeric Table's without making the text."""
    specs = _table_numeric(df, float_format) if isinstance(df, Table) else None
    if specs is not None:               # the numeric Table of _table_text, as bytes
        return _numeric_bytes(df.columns, df._cols, specs, float_format, header)
    return csv_text(df, float_format=float_format, header=header).encode("utf-8")


def csv_bytes(df: pd.DataFrame | Table, *, float_format: str = "%.9g", gz: bool = False) -> bytes:
    r"""Render a data frame as deterministic CSV bytes (what :func:`write_csv` writes).

    Parameters
    ----------
    df : pandas.DataFrame or Table
        Shape (T, n_columns). Written without its index; boolean columns are written as
        0/1 integers (FORMATS.md uses 0/1 flags, e.g. ``measured``).
    float_format : str, optional
        printf-style format of floating-point cells, ``'%.9g'`` by default.
    gz : bool, optional
        Gzip the result deterministically.

    Returns
    -------
    bytes
        UTF-8 CSV, ``'\\n'`` line ends, NaN as an empty cell.
    """
    data = _chunk_bytes(df, float_format, header=True)
    return _gzip_bytes(data) if gz else data


def write_csv_frames(path: str | os.PathLike[str], frames, *, float_format: str = "%.9g"
                     ) -> None:
    """Write consecutive row blocks as one deterministic CSV file, atomically.

    The blocks are an iterable of DataFrames or Tables with the same columns; the bytes equal
    :func:`write_csv` of their concatenation.

    The blocks are made one at a time, so a long log's table never sits in memory whole.
    """
    path = os.fspath(path)

    def write(fh):
        out = (gzip.GzipFile(fileobj=fh, mode="wb", mtime=0, filename="", compresslevel=6)
               if path.endswith(".gz") else fh)
        try:
            for k, df in enumerate(frames):
                if k > 0 and len(df) == 0:
                    continue
                out.write(_chunk_bytes(df, float_format, header=(k == 0)))
        finally:
            if out is not fh:
                out.close()

    atomic_write_stream(path, write)


def write_csv(
    path: str | os.PathLike[str], df: pd.DataFrame | Table, *, float_format: str = "%.9g"
) -> None:
    r"""Write a data frame as a deterministic CSV file, atomically.

    Same data, same bytes: no index, ``'\n'`` line ends, NaN as an empty cell, floats
    formatted with `float_format`. A path ending in ``.gz`` is gzip-compressed at level
    6 with mtime 0 and no file name in the header, so the compressed bytes are
    reproducible too.

    Parameters
    ----------
    path : str or os.PathLike
        Target file (``.csv`` or ``.csv.gz``). Its directory must exist.
    df : pandas.DataFrame or Table
        Shape (T, n_columns).
    float_format : str, optional
        printf-style format of floating-point cells, ``'%.9g'`` by default (about 1e-9
        relative; pass ``'%.17g'`` for an exact float64 round trip).
    """
    # streamed in chunks of rows: a one-hour log's CSV text never sits in memory whole;
    # the bytes are those of csv_bytes (one header, the same formatting)
    rows = df if isinstance(df, Table) else df.iloc
    blocks = (rows[i:i + CSV_CHUNK_ROWS] for i in range(0, max(len(df), 1), CSV_CHUNK_ROWS))
    write_csv_frames(path, blocks, float_format=float_format)


def sha256_file(path: str | os.PathLike[str]) -> str:
    """SHA-256 of a file's bytes, as 64 lowercase hex digits.

    Parameters
    ----------
    path : str or os.PathLike
        File to hash (read in 1 MiB chunks).

    Returns
    -------
    str
        The hex digest.

    Raises
    ------
    DataError
        If the file cannot be read.
    """
    h = hashlib.sha256()
    try:
        with open(path, "rb") as fh:
            for chunk in iter(lambda: fh.read(_CHUNK), b""):
                h.update(chunk)
    except OSError as exc:
        raise DataError(
            f"{os.fspath(path)}: cannot read file to hash it: {exc.strerror or exc}"
        ) from exc
    return h.hexdigest()


class ResultsFolder:
    """A results directory that appears complete or not at all.

    ``with ResultsFolder(path, force=False) as rf: rf.write_csv('estimates.csv', df)``
    writes every file into a staging directory next to the target,
    ``<parent>/.<name>.tmp-<pid>``, and only on a clean exit from the block moves it
    into place. If the block raises (KeyboardInterrupt included) the staging directory
    is deleted and whatever was at `path` before is left as it was.

    Parameters
    ----------
    path : str or os.PathLike
        The results folder. Missing parent directories are created (and removed again
        when the block fails, if they are still empty).
    force : bool, optional
        Allow replacing an existing, non-empty folder that softobs wrote
        (:func:`softobs_wrote`); any other folder is always refused. Without it a
        non-empty folder is an error raised on entering the block, before any work. With it the old
        folder is replaced only at the very end (renamed away, the new one renamed in,
        the old one deleted). An existing empty folder is replaced without `force`.
    keep : sequence of str or os.PathLike, optional
        Files that must outlive the run (its inputs): `force` never replaces a folder
        that holds one of them.

    Attributes
    ----------
    path : str
        The final folder, absolute.
    staging : str
        The staging folder, absolute (exists only inside the ``with`` block).
    files : list of str
        Names (relative, ``/``-separated) of the files written so far, in the order
        first written; for the manifest.
    notes : list of str
        What was tidied on entering (stale staging folders of dead runs removed, an
        interrupted swap undone; see :func:`clean_stale`).

    Raises
    ------
    DataError
        On entering: `path` exists and is not a directory, or is a non-empty directory
        and `force` is False, or a parent of it is a file; with `force`, the folder was
        not written by softobs or holds a file of `keep`.
    """

    def __init__(self, path: str | os.PathLike[str], force: bool = False,
                 keep: Sequence[str | os.PathLike[str]] = ()) -> None:
        self._given = os.fspath(path)
        self._keep = tuple(os.fspath(k) for k in keep)
        if not self._given.strip():
            raise DataError("the results folder name is empty; give a folder name with -o")
        self.path = os.path.abspath(self._given)
        self.force = bool(force)
        parent, name = os.path.split(self.path)
        self._parent = parent
        self._name = name
        self.staging = os.path.join(parent, f".{name}.tmp-{os.getpid()}")
        self._files: list[str] = []
        self._state = "new"  # new -> open -> done
        self.notes: list[str] = []
        self._made: list[str] = []  # the missing parents this block created, deepest first

    # -- checks ------------------------------------------------------------------------
    def _target_state(self) -> str:
        """'missing', 'empty' or 'full' (raises DataError if it is not a directory)."""
        if not os.path.lexists(self.path):
            return "missing"
        if not os.path.isdir(self.path) or os.path.islink(self.path):
            raise DataError(
                f"{self._given}: exists and is not a folder; choose another -o "
                "(softobs writes a results folder there)"
            )
        with os.scandir(self.path) as it:
            return "full" if any(True for _ in it) else "empty"

    def _refuse(self) -> DataError:
        return DataError(
            f"{self._given}: results folder exists; pass --force to overwrite or choose another -o"
        )

    def _check_replaceable(self) -> None:
        """Refuse to replace the current folder, a stranger's, or one that holds an input.

        A folder softobs did not write is refused, and so is one of softobs's that holds
        a file of ``keep`` (an input of the run, such as an old ``estimates.csv`` read as
        the pressure file).
        """
        if lies_in(os.getcwd(), self.path):
            raise DataError(
                f"{self._given}: is the current folder or one of its parents; --force "
                "replaces only a folder softobs wrote: choose another -o"
            )
        if not softobs_wrote(self.path):
            raise DataError(
                f"{self._given}: exists and was not written by softobs (no softobs "
                "manifest.json, or it holds other files); --force replaces only softobs's "
                "own results: choose another -o or move the folder away"
            )
        for k in self._keep:          # a file softobs wrote there, read by this run
            if lies_in(k, self.path):
                raise DataError(
                    f"{self._given}: holds {k}, an input of this run; --force would delete "
                    "it with the old results: move it out of the folder or choose another -o"
                )

    def _missing_parents(self) -> list[str]:
        """Return the parents of the folder that do not exist yet (:func:`_missing_folders`)."""
        return _missing_folders(self._parent, self._given, "choose another -o")

    def check(self) -> ResultsFolder:
        """Raise now what entering the block would raise; nothing is created or removed.

        For a command to refuse an output before any work.

        Returns
        -------
        ResultsFolder
            self.

        Raises
        ------
        DataError
            As on entering (see the class).
        """
        self._missing_parents()
        if self._target_state() == "full":
            if not self.force:
                raise self._refuse()
            self._check_replaceable()
        return self

    # -- context manager ---------------------------------------------------------------
    def __enter__(self) -> ResultsFolder:
        """Create the staging folder (refused if the target is full and not ``force``)."""
        if self._state != "new":
            raise RuntimeError("a ResultsFolder can be entered only once")
        self.notes = clean_stale(self.path)
        if self._target_state() == "full":
            if not self.force:
                raise self._refuse()
            self._check_replaceable()
        self._made = self._missing_parents()
        try:
            if os.path.lexists(self.staging):  # left over by an earlier run with our pid
                _remove(self.staging)
            for attempt in (1, 2, 3):
                try:
                    os.makedirs(self._parent, exist_ok=True)
                    os.mkdir(self.staging)
                    break
                except FileNotFoundError:
                    # a run beside this one (another log of --jobs) failed and removed
                    # the parents it had made while these were made: make them again
                    if attempt == 3:
                        raise
        except OSError as exc:
            self._remove_made()
            raise DataError(
                f"{self._given}: cannot create the results folder: {exc.strerror or exc}"
            ) from exc
        self._state = "open"
        return self

    def _remove_made(self) -> None:
        """Remove the parents this block made, while they are empty (a failed run)."""
        for d in self._made:
            try:
                os.rmdir(d)
            except FileNotFoundError:   # gone already (another failed run): its parents next
                continue
            except OSError:             # another run's folder is in it now: it stays
                break

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: types.TracebackType | None,
    ) -> None:
        """Publish the staging folder on success; remove it on an exception."""
        if self._state != "open":
            return
        self._state = "done"
        if exc_type is not None:
            with deferred_signals():   # a second Ctrl-C does not stop the clean-up
                shutil.rmtree(self.staging, ignore_errors=True)
                self._remove_made()
            return
        try:
            self._commit()
        except BaseException:
            with deferred_signals():
                shutil.rmtree(self.staging, ignore_errors=True)
                self._remove_made()
            raise

    def _commit(self) -> None:
        with deferred_signals():      # the swap is never cut in half by a signal
            self._swap()

    def _swap(self) -> None:
        state = self._target_state()
        if state == "full":
            if not self.force:
                # Someone filled the folder while we worked: do not clobber it.
                raise self._refuse()
            self._check_replaceable()
        try:
            if state == "missing":
                os.rename(self.staging, self.path)
            elif state == "empty":
                os.rmdir(self.path)
                os.rename(self.staging, self.path)
            else:
                old = os.path.join(self._parent, f".{self._name}.old-{os.getpid()}")
                if os.path.lexists(old):
                    _remove(old)
                os.rename(self.path, old)
                try:
                    os.rename(self.staging, self.path)
                except BaseException:
                    os.rename(old, self.path)  # put the previous results back
                    raise
                shutil.rmtree(old, ignore_errors=True)
        except OSError as exc:
            raise DataError(
                f"{self._given}: cannot move the new results into place: {exc.strerror or exc}"
            ) from exc
        _fsync_dir(self._parent)

    # -- writing -----------------------------------------------------------------------
    def _staged(self, name: str) -> str:
        if self._state != "open":
            raise RuntimeError("write to a ResultsFolder only inside its 'with' block")
        rel = str(name).replace("\\", "/")
        parts = rel.split("/")
        if not rel or os.path.isabs(rel) or any(p in ("", ".", "..") for p in parts):
            raise ValueError(f"results file name must be a plain relative path, got {name!r}")
        full = os.path.join(self.staging, *parts)
        if len(parts) > 1:
            os.makedirs(os.path.dirname(full), exist_ok=True)
        if rel not in self._files:
            self._files.append(rel)
        return full

    def file_path(self, name: str) -> str:
        """Register `name` and return its path in the staging folder.

        For writers that need a path (e.g. ``matplotlib``'s ``savefig``). The file is
        listed in :attr:`files` whether or not it is then written.

        Parameters
        ----------
        name : str
            Relative name, may contain ``/`` (sub-folders are created).

        Returns
        -------
        str
            Absolute path inside :attr:`staging`.
        """
        return self._staged(name)

    def write_bytes(self, name: str, data: bytes) -> str:
        """Write `data` to `name` in the folder; return the staged path."""
        full = self._staged(name)
        with self._as_given():
            atomic_write_bytes(full, data)
        return full

    def write_text(self, name: str, text: str) -> str:
        """Write UTF-8 `text` to `name` in the folder; return the staged path."""
        full = self._staged(name)
        with self._as_given():
            atomic_write_text(full, text)
        return full

    def write_csv_frames(self, name: str, frames, *, float_format: str = "%.9g") -> str:
        """Write row blocks as one CSV; see :func:`write_csv_frames`."""
        full = self._staged(name)
        with self._as_given():
            write_csv_frames(full, frames, float_format=float_format)
        return full

    def write_csv(self, name: str, df: pd.DataFrame | Table, *, float_format: str = "%.9g") -> str:
        """Write `df` (shape (T, n_columns)) as deterministic CSV; see :func:`write_csv`."""
        full = self._staged(name)
        with self._as_given():
            write_csv(full, df, float_format=float_format)
        return full

    @contextlib.contextmanager
    def _as_given(self):
        """Name the file in the user's folder, not in the staging one, in a failed write."""
        try:
            yield
        except DataError as exc:
            raise DataError(str(exc).replace(self.staging, self._given.rstrip("/\\"))
                            ) from None

    @property
    def files(self) -> list[str]:
        """Names of the files written, in the order first written (a copy)."""
        return list(self._files)


def _remove(path: str) -> None:
    if os.path.isdir(path) and not os.path.islink(path):
        shutil.rmtree(path)
    else:
        os.remove(path)
