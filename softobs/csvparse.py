"""A compiled reader of plain numeric CSV text, value for value pandas' ``read_csv``.

:func:`parse_columns` turns the data lines of a CSV (no quotes; every line with the
same number of fields) into float64 columns, without pandas. Each cell is a number
(``[+-]digits[.digits][e[+-]digits]``, at least one digit before the exponent), empty,
or one of the NaN tokens pandas is given (:data:`NA_TOKENS`); anything else, and any
infinite value, makes it return None, so that the caller reads the file the general way
(and reports the bad cell as it always did).

The values are correctly rounded, as pandas' parser's are: a cell of at most 19
significant digits whose value is ``m 10^k`` with ``m <= 2^53`` and ``|k| <= 22`` is
``m * 10^k`` or ``m / 10^-k`` in one rounding (both operands exact: Clinger's fast
path); the few others (17-digit reprs, large exponents) are converted by Python's
``float``. A column of integers only (no point, no exponent; missing cells allowed) is
integer-typed in pandas, where ``-0`` reads as ``0``: so it does here.

For a plain ASCII file (``softobs.io.logs``' plain reader) :func:`scan_lines` finds
the lines, the header and the field counts in one pass over the bytes, a block at a
time; :func:`gather_lines` leaves out the blank lines of a block, and
:func:`parse_block_into` parses it straight into the caller's arrays.
"""

from __future__ import annotations

import numpy as np

from softobs.compiled import Library, njit

__all__ = ["MAX_SLOW_CELLS", "MAX_SLOW_SHARE", "NA_TOKENS", "gather_lines", "integer_zeros",
           "kernel_bytes", "parse_block_into", "parse_columns", "scan_lines", "scan_state",
           "slow_budget"]

#: the cells read as missing (NaN), besides the empty cell: those softobs passes to
#: pandas as ``na_values`` (``softobs.io.logs``)
NA_TOKENS = ("nan", "NaN", "NAN", "-nan", "-NaN", "+nan", "+NaN")

#: cell codes of the kernel
NUMBER, MISSING, PYTHON, OTHER = 0, 1, 2, 3

_TWO53 = 2 ** 53


def kernel_bytes(buf: np.ndarray) -> np.ndarray:
    """Return ``buf`` as the kernels take their text: a read-only uint8 view.

    numba compiles, caches and loads a kernel once for each type of its arguments. A
    file's reused buffer is writeable and a gzip log's decompressed bytes are not; with
    one type the same kernels serve every log, and those a process has loaded (the
    warm-up before ``--jobs`` forks its workers, where the compiled library :data:`AOT`
    is not there) are the ones every log calls.

    Parameters
    ----------
    buf : (n,) uint8, C-contiguous

    Returns
    -------
    (n,) uint8, read-only
        ``buf`` itself when it is read-only already, else a view of it.
    """
    if not buf.flags.writeable:
        return buf
    view = buf.view()
    view.flags.writeable = False
    return view


def _tokens() -> tuple[np.ndarray, np.ndarray]:
    raw = [t.encode("ascii") for t in NA_TOKENS]
    off = np.zeros(len(raw) + 1, np.int64)
    np.cumsum([len(t) for t in raw], out=off[1:])
    return np.frombuffer(b"".join(raw), np.uint8).copy(), off


@njit(cache=True)
def _is_token(buf, s, e, tok, toff):
    for i in range(toff.shape[0] - 1):
        n = toff[i + 1] - toff[i]
        if n != e - s:
            continue
        same = True
        for j in range(n):
            if buf[s + j] != tok[toff[i] + j]:
                same = False
                break
        if same:
            return True
    return False


@njit(cache=True)
def _mantissa(buf, i, n, m, sig, ndig, frac, fraction):
    """Take the digits from byte i on into m (at most 19 significant ones).

    Returns (i, m, sig, ndig, frac) after the last digit; ``fraction``: the digits are
    after the point (each one taken counts in ``frac``).
    """
    while i < n:
        d = np.int64(buf[i]) - 48
        if d < 0 or d > 9:
            break
        if sig > 0 or d != 0:
            sig += 1
        if sig <= 19:
            m = m * np.uint64(10) + np.uint64(d)
            if fraction:
                frac += 1
        ndig += 1
        i += 1
    return i, m, sig, ndig, frac


@njit(cache=True)
def _cell(buf, s, n, p10, tok, toff):
    """Parse the cell starting at byte s: (code, value, integer-like, end).

    ``end`` is the position of the comma or newline after the cell (or n).
    """
    i = s
    neg = False
    if i < n and (buf[i] == 43 or buf[i] == 45):          # '+', '-'
        neg = buf[i] == 45
        i += 1
    # the integer part, then the fraction: m the significant digits taken, sig their
    # count, ndig every digit seen, frac the fraction digits taken into m
    i, m, sig, ndig, frac = _mantissa(buf, i, n, np.uint64(0), 0, 0, 0, False)
    integer = True
    if i < n and buf[i] == 46:                            # '.'
        integer = False
        i, m, sig, ndig, frac = _mantissa(buf, i + 1, n, m, sig, ndig, frac, True)
    k = 0
    huge = False
    good = ndig > 0
    if good and i < n and (buf[i] == 101 or buf[i] == 69):    # 'e', 'E'
        integer = False
        i += 1
        eneg = False
        if i < n and (buf[i] == 43 or buf[i] == 45):
            eneg = buf[i] == 45
            i += 1
        nexp = 0
        while i < n:
            d = np.int64(buf[i]) - 48
            if d < 0 or d > 9:
                break
            if nexp < 6:
                k = k * 10 + d
            nexp += 1
            i += 1
        good = nexp > 0
        if nexp > 6:                                      # a huge exponent: Python's float
            huge = True
        if eneg:
            k = -k
    if i < n and buf[i] != 44 and buf[i] != 10:           # more text in the cell
        e = i
        while e < n and buf[e] != 44 and buf[e] != 10:
            e += 1
        if ndig == 0 and _is_token(buf, s, e, tok, toff):
            return MISSING, 0.0, False, e
        return OTHER, 0.0, False, e
    if i == s:
        return MISSING, 0.0, False, i                     # an empty cell
    if not good or (integer and ndig > 18):               # beyond int64: pandas' rules
        return OTHER, 0.0, False, i
    if sig > 19 or huge:
        return PYTHON, 0.0, integer, i
    k -= frac
    if m == 0:
        return NUMBER, (-0.0 if neg else 0.0), integer, i
    if m > np.uint64(_TWO53) or k < -22 or k > 22:
        return PYTHON, 0.0, integer, i
    x = float(m)
    x = x * p10[k] if k >= 0 else x / p10[-k]
    return NUMBER, (-x if neg else x), integer, i


@njit(cache=True)
def _parse(buf, nf, want, nk, T, p10, tok, toff, max_slow):
    """Cells of the wanted fields: (values (T, nk), integer columns (nk,), slow, ok).

    ``slow`` (S, 4): row, column, start and end byte of the cells left to Python's
    ``float``. ``ok`` is False at the first cell that is neither a number nor missing,
    or when the lines do not hold T x nf fields.
    """
    values = np.empty((T, nk))
    integer = np.ones(nk, np.bool_)
    slow, ok = _parse_into(buf, nf, want, T, p10, tok, toff, max_slow, values,
                           np.empty((0, 0)), 0, integer)
    return values, integer, slow, ok


@njit(cache=True, nogil=True)
def _parse_into(buf, nf, want, T, p10, tok, toff, max_slow, da, db, row0, integer):
    """Write the cells of the wanted fields into rows row0.. of two arrays: (slow, ok).

    Column ``c = want[f]`` of the wanted field f is column c of ``da`` (T, na) when
    ``c < na = da.shape[1]``, else row ``c - na`` of ``db`` (nb, T); ``integer`` (nk,) is
    cleared for a column with a cell that is not an integer. ``slow`` and ``ok`` as
    :func:`_parse`'s (the slow cells hold NaN until the caller converts them).
    """
    na = da.shape[1]
    slow = np.empty((16, 4), np.int64)
    ns = 0
    n = buf.shape[0]
    pos = 0
    for t in range(T):
        r = row0 + t
        for f in range(nf):
            s = pos
            c = want[f]
            if c < 0:                                     # a field not read: skip it
                while pos < n and buf[pos] != 44 and buf[pos] != 10:
                    pos += 1
                code, x, isint = NUMBER, 0.0, False
            else:
                code, x, isint, pos = _cell(buf, s, n, p10, tok, toff)
            e = pos
            last = f == nf - 1
            if pos < n:
                if (buf[pos] == 10) != last:
                    return slow[:ns], False
                pos += 1
            elif not (last and t == T - 1):
                return slow[:ns], False
            if c < 0:
                continue
            if code == MISSING:
                if nf == 1 and e == s:                     # a blank line: pandas skips it
                    return slow[:ns], False
                x = np.nan
            elif code == OTHER:
                return slow[:ns], False
            elif not isint:
                integer[c] = False
            if code == PYTHON:
                x = np.nan
                if ns >= max_slow:                   # mostly slow cells: pandas is faster
                    return slow[:ns], False
                if ns == slow.shape[0]:              # grow the list of slow cells
                    more = np.empty((2 * ns, 4), np.int64)
                    more[:ns] = slow
                    slow = more
                slow[ns, 0] = t
                slow[ns, 1] = c
                slow[ns, 2] = s
                slow[ns, 3] = e
                ns += 1
            if c < na:
                da[r, c] = x
            else:
                db[c - na, r] = x
    return slow[:ns], pos >= n


#: cells left to Python's float (17-19 digit reprs, values below 1e-22 or above 1e22,
#: about 1 us each) that a body may have before it is left to pandas, whose parser is
#: then faster: about what pandas' import costs (0.2 s), plus this share of the cells
#: (the two parsers' difference a cell). A log's first seconds of near-zero true
#: velocities reach 15-20 %, a 50-s log 3 %.
MAX_SLOW_CELLS = 200_000
MAX_SLOW_SHARE = 0.02


def slow_budget(cells: int) -> int:
    """Return how many of ``cells`` may be left to Python's float (see MAX_SLOW_CELLS)."""
    return MAX_SLOW_CELLS + int(MAX_SLOW_SHARE * cells)


def parse_columns(body: bytes, n_fields: int, fields, n_rows: int, *,
                  with_integer: bool = False, max_slow: int | None = None):
    """Read columns of a plain numeric CSV body, or None where pandas must read it.

    Parameters
    ----------
    body : bytes
        The data lines, one per sample (no header, no blank lines).
    n_fields : int
        Fields per line (the header's).
    fields : sequence of int
        The 0-based fields to read, in the order of the result's columns.
    n_rows : int
        Number of lines T.
    with_integer : bool, optional
        Return the columns' integer flags and the number of slow cells too, and leave
        the zeros' signs alone, for a caller that reads a body in blocks (see
        :func:`integer_zeros`).
    max_slow : int, optional
        The cells beyond the exact fast path above which None is returned (default
        :func:`slow_budget` of the body's cells).

    Returns
    -------
    values : numpy.ndarray or None
        Shape (T, len(fields)), float64, NaN where missing; None when a cell is not a
        number, a value is infinite, the lines do not hold ``n_rows`` x ``n_fields``
        fields, more than ``max_slow`` cells are beyond the exact fast path (pandas is
        faster then), or the body has quotes.
    integer : numpy.ndarray of bool, shape (len(fields),)
        With ``with_integer``: the columns of integers only (missing cells allowed).
    slow : int
        With ``with_integer``: the cells left to Python's float.
    """
    fields = [int(f) for f in fields]
    if b'"' in body or n_rows < 1 or len(set(fields)) != len(fields):
        return (None, None, 0) if with_integer else None
    want = np.full(n_fields, -1, np.int64)
    for c, f in enumerate(fields):
        if not 0 <= f < n_fields:
            raise ValueError(f"parse_columns: field {f} is not in 0..{n_fields - 1}")
        want[f] = c
    buf = kernel_bytes(np.frombuffer(body, np.uint8))
    p10 = np.array([10.0 ** k for k in range(23)])          # exact: 10^22 < 2^53 5^22
    tok, toff = _tokens()
    if max_slow is None:
        max_slow = slow_budget(n_rows * len(fields))
    values, integer, slow, ok = AOT._parse(buf, n_fields, want, len(fields), n_rows, p10,
                                           tok, toff, max(int(max_slow), 0))
    if not ok:
        return (None, None, 0) if with_integer else None
    if slow.shape[0]:                          # beyond the exact fast path: Python's float
        values[slow[:, 0], slow[:, 1]] = [float(body[a:b]) for a, b in slow[:, 2:].tolist()]
    if np.isinf(values).any():
        return (None, None, 0) if with_integer else None
    if with_integer:
        return values, integer, int(slow.shape[0])
    for c in np.nonzero(integer)[0]:
        integer_zeros(values[:, c])
    return values


def integer_zeros(column) -> None:
    """Make the zeros of an integer column +0, in place: pandas reads ``-0`` so there.

    Parameters
    ----------
    column : (T,) float64
        A column of integers only (over the whole body).
    """
    column[column == 0.0] = 0.0


# ---------------------------------------------------------------------------------------
# Plain ASCII text: its lines found in one compiled pass, a block of bytes at a time
# ---------------------------------------------------------------------------------------
#: the fields of :func:`scan_lines`' state (int64 array of SCAN_STATE): the line count
#: (newlines seen), a byte that is not plain (0/1), the current line's blankness, commas
#: and first byte, the header's line, first and end byte and field count, the body's line
#: count, first and last line, the first body line whose field count is not the header's
#: (its line and field count; -1 if none), and the body's first and end byte
(NL, NOT_PLAIN, BLANK, COMMAS, START, HEADER, HEADER_START, HEADER_END, N_FIELDS, ROWS,
 FIRST_BODY, LAST_BODY, BAD_LINE, BAD_FIELDS, BODY_START, BODY_END, SCAN_STATE) = range(17)


def scan_state() -> np.ndarray:
    """Return the state of :func:`scan_lines` before the first byte, (SCAN_STATE,) int64."""
    state = np.full(SCAN_STATE, -1, np.int64)
    state[[NL, NOT_PLAIN, COMMAS, START, ROWS]] = 0
    state[BLANK] = 1
    return state


@njit(cache=True)
def _blank_byte(b):
    """Whitespace for ``str.strip`` among the plain bytes (tab, VT, FF, FS..US, space)."""
    return b == 32 or b == 9 or b == 11 or b == 12 or (28 <= b <= 31)


@njit(cache=True)
def _end_line(state, end):
    if state[BLANK]:
        return
    line = state[NL]
    if state[HEADER] < 0:
        state[HEADER] = line
        state[HEADER_START] = state[START]
        state[HEADER_END] = end
        state[N_FIELDS] = state[COMMAS] + 1
        return
    state[ROWS] += 1
    if state[FIRST_BODY] < 0:
        state[FIRST_BODY] = line
        state[BODY_START] = state[START]
    state[LAST_BODY] = line
    state[BODY_END] = end
    if state[BAD_LINE] < 0 and state[COMMAS] + 1 != state[N_FIELDS]:
        state[BAD_LINE] = line
        state[BAD_FIELDS] = state[COMMAS] + 1


@njit(cache=True)
def _scan_lines(buf, offset, state, final):
    r"""Take the bytes ``buf`` (from byte ``offset`` of the text on) into the line state.

    The lines are the text's ``split("\n")``; those of whitespace only (``str.strip``)
    are skipped, the first other one is the header, the rest the body. A NUL, a carriage
    return, a quote or a byte above 127 sets NOT_PLAIN and stops (the text is then read
    the general way). ``final``: ``buf`` ends the text (its last line ends there).

    Parameters
    ----------
    buf : (n,) uint8
        The next bytes of the text.
    offset : int
        Their position in the file.
    state : (SCAN_STATE,) int64
        The state (:func:`scan_state` before the first bytes), updated in place.
    final : bool
        ``buf`` ends the text.
    """
    n = buf.shape[0]
    blank = state[BLANK]
    commas = state[COMMAS]
    for i in range(n):
        b = buf[i]
        if b == 10:
            state[BLANK] = blank
            state[COMMAS] = commas
            _end_line(state, offset + i)
            state[NL] += 1
            state[START] = offset + i + 1
            blank = 1
            commas = 0
        elif b == 0 or b == 13 or b == 34 or b > 127:
            state[NOT_PLAIN] = 1
            return
        elif b == 44:
            commas += 1
            blank = 0
        elif blank and not _blank_byte(b):
            blank = 0
    state[BLANK] = blank
    state[COMMAS] = commas
    if final:
        _end_line(state, offset + n)


def scan_lines(buf: np.ndarray, offset: int, state: np.ndarray, final: bool) -> None:
    """Take ``buf`` into the line state: :func:`_scan_lines` on :func:`kernel_bytes`."""
    AOT._scan_lines(kernel_bytes(buf), offset, state, final)


@njit(cache=True)
def _gather_lines(buf, line0, out, row_lines, k0):
    r"""Copy the lines of ``buf`` that are not blank into ``out``, each ended by ``\n``.

    ``buf`` holds whole lines, the first being line ``line0`` (0-based) of the text; the
    1-based number of each line kept goes into ``row_lines[k0:]``. Returns the bytes and
    lines written into ``out`` (whose size is at least ``buf``'s plus one; lines -1 when
    ``row_lines`` is too short) and the line after ``buf``'s last.

    Parameters
    ----------
    buf : (n,) uint8
        Whole lines of the text (the last one may lack its newline).
    line0 : int
        The 0-based line of ``buf``'s first byte.
    out : (>= n + 1,) uint8
        Where the kept lines go.
    row_lines : (T,) int64
        The 1-based line of every kept line, filled from ``k0`` on.
    k0 : int
        The kept lines before ``buf``.
    """
    n = buf.shape[0]
    w = 0
    k = k0
    line = line0
    s = 0
    while s < n:
        e = s
        blank = True
        while e < n and buf[e] != 10:
            if blank and not _blank_byte(buf[e]):
                blank = False
            e += 1
        if not blank:
            if k >= row_lines.shape[0]:
                return w, -1, line
            for j in range(s, e):
                out[w] = buf[j]
                w += 1
            out[w] = 10
            w += 1
            row_lines[k] = line + 1
            k += 1
        line += 1
        s = e + 1
    return w, k - k0, line


def gather_lines(buf: np.ndarray, line0: int, out: np.ndarray, row_lines: np.ndarray,
                 k0: int) -> tuple[int, int, int]:
    """Copy the lines that are not blank: :func:`_gather_lines` on :func:`kernel_bytes`."""
    return AOT._gather_lines(kernel_bytes(buf), line0, out, row_lines, k0)


def parse_block_into(block, n_fields: int, want: np.ndarray, n_rows: int, da: np.ndarray,
                     db: np.ndarray, row0: int, integer: np.ndarray, max_slow: int):
    """Parse ``n_rows`` lines of ``block`` into rows ``row0..`` of ``da`` and ``db``.

    Parameters
    ----------
    block : (n,) uint8
        Lines of a plain body (no quotes), each ended by a newline but perhaps the last.
    n_fields : int
        Fields per line.
    want : (n_fields,) int64
        The column of each field (-1: not read): columns ``0..na-1`` are ``da``'s
        columns, the next ``db``'s rows (``na = da.shape[1]``).
    n_rows : int
        The lines of ``block``.
    da, db : (T, na), (nb, T) float64
        The destinations, C-contiguous: ``da``'s columns, ``db``'s rows.
    row0 : int
        The row of the block's first line.
    integer : (na + nb,) bool
        Cleared, in place, for the columns with a cell that is not an integer.
    max_slow : int
        The cells beyond the exact fast path allowed in this block.

    Returns
    -------
    int or None
        The cells converted by Python's ``float``; None when a cell is not a number, a
        value is infinite or the lines do not hold ``n_rows`` x ``n_fields`` fields
        (pandas must read the body).
    """
    p10 = np.array([10.0 ** k for k in range(23)])
    tok, toff = _tokens()
    block = kernel_bytes(block)
    slow, ok = AOT._parse_into(block, n_fields, want, n_rows, p10, tok, toff,
                           max(int(max_slow), 0), da, db, row0, integer)
    if not ok:
        return None
    na = da.shape[1]
    for t, c, a, b in slow.tolist():
        x = float(block[a:b].tobytes())
        if x in (np.inf, -np.inf):
            return None
        if c < na:
            da[row0 + t, c] = x
        else:
            db[c - na, row0 + t] = x
    return int(slow.shape[0])


#: the kernels above that Python calls, compiled ahead of time (:mod:`softobs.compiled`)
AOT = Library(__name__, {
    "_parse_into": ("u1[::1]", "i8", "i8[::1]", "i8", "f8[::1]", "u1[::1]", "i8[::1]", "i8",
                    "f8[:, ::1]!", "f8[:, ::1]!", "i8", "b1[::1]!"),
    "_scan_lines": ("u1[::1]", "i8", "i8[::1]!", "b1"),
    "_gather_lines": ("u1[::1]", "i8", "u1[::1]!", "i8[::1]!", "i8"),
    "_parse": ("u1[::1]", "i8", "i8[::1]", "i8", "i8", "f8[::1]", "u1[::1]", "i8[::1]", "i8"),
})
