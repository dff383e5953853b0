"""What every reader of a user's file shares: opening it, and checking its time column.

:func:`read_bytes` turns the operating system's errors into one
:class:`~softobs.errors.DataError` naming the file and the fix, and :func:`check_file`
gives the same errors without opening the file (and refuses a pipe where a file is read
more than once); :func:`check_time` refuses
a time column that is too short, not finite or not strictly increasing, naming the
sample (a line, a frame or an array index) where it goes wrong.
"""

from __future__ import annotations

import errno
import math
import os
import stat
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np

from softobs.errors import DataError, device_message, file_message

if TYPE_CHECKING:      # pandas is imported where a cell needs it, not with the module
    import pandas as pd

#: Cells read as a missing sample (besides an empty or blank cell), compared lower-case.
NAN_TOKENS = ("nan", "-nan", "+nan")


def read_bytes(path: str, n: int | None = None) -> bytes:
    """Read the first ``n`` bytes of a file (all when None).

    Parameters
    ----------
    path : str
        The file (a pipe's stream too: it is read once).
    n : int, optional
        How many bytes; None reads the whole file.

    Returns
    -------
    bytes

    Raises
    ------
    DataError
        When the file is missing, a folder, a device or unreadable.
    """
    _refuse_device(path, _mode(path))
    try:
        with open(path, "rb") as fh:
            return fh.read() if n is None else fh.read(n)
    except OSError as exc:
        raise _file_error(path, exc) from None


def check_file(path: str, stream_ok: bool = True) -> None:
    """Refuse what :func:`read_bytes` refuses, with its messages, without opening the file.

    A missing file, a folder, a device or a file this process may not read; and, with
    ``stream_ok=False``, a named pipe: a log is read more than once (its start tells its
    format, then it is read whole, then hashed for the manifest), and a pipe's stream
    would end after the first (a second opening waits for ever). A pressure file or a
    marker map is read once and may be a pipe.

    Parameters
    ----------
    path : str
        The file.
    stream_ok : bool, optional
        Whether a named pipe will do.

    Raises
    ------
    DataError
        With :func:`read_bytes`' message for the same fault, or the pipe's.
    """
    mode = _mode(path)
    _refuse_device(path, mode)
    if not stream_ok and stat.S_ISFIFO(mode):
        raise DataError(f"{path}: is a pipe, not a file (a log is read more than once); "
                        "save the stream to a file and give that")
    if stat.S_ISDIR(mode):
        raise _file_error(path, IsADirectoryError(errno.EISDIR, os.strerror(errno.EISDIR)))
    if not os.access(path, os.R_OK):
        raise _file_error(path, PermissionError(errno.EACCES, os.strerror(errno.EACCES)))


def _mode(path: str) -> int:
    try:
        return os.stat(path).st_mode
    except OSError as exc:
        raise _file_error(path, exc) from None


def _refuse_device(path: str, mode: int) -> None:
    """Refuse a device (``/dev/zero``, a disk): it is not a file and may never end."""
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        raise DataError(device_message(path))


def _file_error(path: str, exc: OSError) -> DataError:
    """Return the DataError of a file that cannot be read (:func:`~softobs.errors.file_message`)."""
    return DataError(file_message(path, exc))


#: the largest plausible |time| (s), and the smallest time step read as a sampling interval
MAX_ABS_TIME_S = 1.0e15
MIN_TIME_STEP_S = 1.0e-9


def check_time(source: str, t: np.ndarray, where: Callable[[int], str], column: str = "",
               ) -> None:
    """Refuse a time column of fewer than 2 samples, or a non-finite, absurd or unordered time.

    Parameters
    ----------
    source : str
        The file (or function) the times come from, first in the message.
    t : ndarray, shape (T,)
        The times, s.
    where : callable
        Sample index (0-based) -> where it is, for messages (``'line 9'``, ``'frame 3'``,
        ``'time[2]'``).
    column : str, optional
        The column, for messages (``"column 'time'"``).

    Raises
    ------
    DataError
        Naming the sample, the value and the fix.
    """
    n = t.shape[0]
    if n < 2:
        at = f" ({where(0)})" if n else ""
        raise DataError(f"{source}: only {n} sample(s){at}; a log needs at least 2 samples")
    place = (lambda r: f"{where(r)}, {column}") if column else where
    bad = ~np.isfinite(t)
    if bad.any():
        r = int(np.argmax(bad))
        what = "empty or NaN" if np.isnan(t[r]) else repr(float(t[r]))
        raise DataError(
            f"{source}: {place(r)}: {what}, not finite; every sample needs a time in s. "
            "Fill it in or delete the line"
        )
    big = np.abs(t) > MAX_ABS_TIME_S
    if big.any():
        r = int(np.argmax(big))
        raise DataError(
            f"{source}: {place(r)}: {t[r]:.6g} s is not a plausible time "
            f"(|t| > {MAX_ABS_TIME_S:g} s); times are in seconds. Fix the cell or the time unit"
        )
    with np.errstate(invalid="ignore", over="ignore"):
        d = np.diff(t)
    tiny = (d > 0) & (d < MIN_TIME_STEP_S)
    if tiny.any():
        r = int(np.argmax(tiny)) + 1
        raise DataError(
            f"{source}: {place(r)}: {d[r - 1]:.3g} s after {where(r - 1)}; time steps below "
            f"{MIN_TIME_STEP_S:g} s are not a sampling rate (times are in seconds). Fix the "
            "time column or its unit"
        )
    bad = ~(d > 0)
    if bad.any():
        r = int(np.argmax(bad)) + 1
        dup = " (duplicated)" if d[r - 1] == 0 else ""
        raise DataError(
            f"{source}: {place(r)}: time {t[r]:.9g} s is not after {t[r - 1]:.9g} s on "
            f"{where(r - 1)}{dup}; times must be strictly increasing. Sort by time, or delete "
            "the duplicated or out-of-order sample"
        )


def to_float(series: pd.Series) -> tuple[np.ndarray, np.ndarray, Callable[[int], str]]:
    """Convert a column of cells to floats: blank or NaN cells are missing (NaN).

    Parameters
    ----------
    series : pandas.Series or float64 ndarray, length T
        The cells, numeric (parsed by pandas or by softobs's compiled reader) or text.

    Returns
    -------
    values : ndarray, shape (T,)
        NaN where missing or bad.
    bad : ndarray of bool, shape (T,)
        The non-numeric or infinite cells.
    raw : callable
        Row -> the cell's text, for messages.
    """
    if isinstance(series, np.ndarray) and series.dtype == np.float64:
        values = series                              # parsed floats: without pandas
    else:
        import pandas as pd

        dtype = series.dtype
        if not (pd.api.types.is_numeric_dtype(dtype) and not pd.api.types.is_bool_dtype(dtype)
                and not pd.api.types.is_complex_dtype(dtype)):
            return _text_to_float(series)
        values = series.to_numpy(dtype=float, na_value=np.nan)
    bad = np.isinf(values)
    return values, bad, lambda r: repr(float(values[r]))


def _text_to_float(series) -> tuple[np.ndarray, np.ndarray, Callable[[int], str]]:
    """:func:`to_float` of a column of text cells (a pandas Series)."""
    import pandas as pd

    texts = [
        "" if (v is None or (isinstance(v, float) and math.isnan(v))) else str(v).strip()
        for v in series.astype(object).tolist()
    ]
    stripped = pd.Series(texts, dtype=object)
    missing = (stripped == "") | stripped.str.lower().isin(NAN_TOKENS)
    candidates = stripped.where(~missing, None)
    try:
        values = np.array(pd.to_numeric(candidates, errors="coerce"), dtype=float)
    except (ValueError, TypeError, OverflowError):
        values = np.array(
            [_py_float(t) if not m else np.nan for t, m in zip(texts, missing, strict=True)]
        )
    missing_arr = missing.to_numpy(dtype=bool)
    values[missing_arr] = np.nan
    bad = (~missing_arr & np.isnan(values)) | np.isinf(values)
    return values, bad, lambda r: texts[r]


def _py_float(text: str) -> float:
    try:
        return float(text)
    except (ValueError, OverflowError):
        return math.nan


def numbers(cells: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """Convert text cells to floats (blank or NaN -> NaN) and flag the bad ones.

    Parameters
    ----------
    cells : sequence of str, length T
        The cells.

    Returns
    -------
    values : ndarray, shape (T,)
    bad : ndarray of bool, shape (T,)
        The non-numeric or infinite cells.
    """
    import pandas as pd

    values, bad, _ = to_float(pd.Series(list(cells), dtype=object))
    return values, bad
