"""A compiled CSV formatter for numeric tables, byte for byte printf's ``%.<P>g``.

:func:`format_rows` turns a block of float64 columns into CSV bytes: ``%.<P>g`` cells
(correctly rounded, exactly what Python's ``'%.9g' % x`` gives), integer cells, and
cells given as text (for columns written exactly, with ``repr``). NaN is an empty cell.

The decimal digits come from a scaled double, ``y = |x| 10^(P-1-e)``, whose error is a
few units in the last place; a cell whose ``y`` lies so close to a rounding boundary
that this error could matter (about one cell in 10^5) is rounded by Python's own
formatter instead, so every cell is exact.
"""

from __future__ import annotations

import numpy as np

from softobs.compiled import Library, njit

__all__ = ["format_rows", "supported"]

#: cell kinds of :func:`format_rows`
FLOAT, INT, TEXT = 0, 1, 2


def supported(float_format) -> int:
    """Return the precision P of a ``'%.<P>g'`` format the compiled path writes, else 0."""
    if not isinstance(float_format, str) or not float_format.startswith("%.") \
            or not float_format.endswith("g") or not float_format[2:-1].isdigit():
        return 0
    p = int(float_format[2:-1])
    return p if 1 <= p <= 15 else 0


#: the exponents k of the table of 10^k that :func:`_digits` looks up: |x| in
#: [1e-290, 1e290] and P <= 15 need P - 1 - e in [-291, 305] (e -1 and +1 beyond)
POW_LO, POW_HI = -310, 310


@njit(cache=True)
def _powers():
    """Return 10.0 ** k for k = POW_LO..POW_HI, shape (POW_HI - POW_LO + 1,).

    The same arithmetic as ``10.0 ** k`` at each cell, looked up instead of computed.
    """
    out = np.empty(POW_HI - POW_LO + 1)
    for i in range(out.shape[0]):
        k = POW_LO + i
        out[i] = 10.0 ** k
    return out


@njit(cache=True)
def _digits(x, P, tol, p10, lo, hi):
    """(n, e, ok): |x| ~ n 10^(e - P + 1) with 10^(P-1) <= n < 10^P, round-half-even.

    ``p10`` is :func:`_powers`; ``lo``, ``hi`` are 10^(P-1) and 10^P.
    """
    a = abs(x)
    if a < 1e-290 or a > 1e290:
        return 0, 0, False
    e = int(np.floor(np.log10(a)))
    for _ in range(3):
        y = a * p10[P - 1 - e - POW_LO]
        if y < lo:
            e -= 1
        elif y >= hi:
            e += 1
        else:
            break
    y = a * p10[P - 1 - e - POW_LO]
    f = np.floor(y)
    frac = y - f
    if abs(frac - 0.5) < tol or y < lo or y >= hi:
        return 0, 0, False
    n = int(f) + (1 if frac > 0.5 else 0)
    if n >= int(hi):
        n //= 10
        e += 1
    return n, e, True


@njit(cache=True)
def _put_int(buf, pos, v):
    if v < 0:
        buf[pos] = 45             # '-'
        pos += 1
        v = -v
    start = pos
    while True:
        buf[pos] = 48 + v % 10
        pos += 1
        v //= 10
        if v == 0:
            break
    i, j = start, pos - 1
    while i < j:
        buf[i], buf[j] = buf[j], buf[i]
        i += 1
        j -= 1
    return pos


@njit(cache=True)
def _put_g(buf, pos, neg, n, e, P, dig):
    """Write %.<P>g of (-1)^neg n 10^(e-P+1), trailing zeros stripped (``dig``: (P,) scratch)."""
    u = np.uint64(n)            # unsigned: division by 10 without floor corrections
    ten = np.uint64(10)
    for i in range(P - 1, -1, -1):
        qt = u // ten
        dig[i] = 48 + (u - qt * ten)
        u = qt
    k = P
    while k > 1 and dig[k - 1] == 48:
        k -= 1
    if neg:
        buf[pos] = 45
        pos += 1
    if -4 <= e < P:
        if e >= 0:
            for i in range(e + 1):
                buf[pos] = dig[i] if i < k else 48
                pos += 1
            if k > e + 1:
                buf[pos] = 46     # '.'
                pos += 1
                for i in range(e + 1, k):
                    buf[pos] = dig[i]
                    pos += 1
        else:
            buf[pos] = 48
            buf[pos + 1] = 46
            pos += 2
            for _ in range(-e - 1):
                buf[pos] = 48
                pos += 1
            for i in range(k):
                buf[pos] = dig[i]
                pos += 1
    else:
        buf[pos] = dig[0]
        pos += 1
        if k > 1:
            buf[pos] = 46
            pos += 1
            for i in range(1, k):
                buf[pos] = dig[i]
                pos += 1
        buf[pos] = 101            # 'e'
        buf[pos + 1] = 45 if e < 0 else 43
        pos += 2
        ae = -e if e < 0 else e
        if ae < 10:
            buf[pos] = 48
            pos += 1
        pos = _put_int(buf, pos, ae)
    return pos


@njit(cache=True, nogil=True)
def _scan(V, kinds, P, tol):
    """Per cell: digits n, exponent e and whether the compiled rounding is safe."""
    T, C = V.shape
    N = np.zeros((T, C), np.int64)
    E = np.zeros((T, C), np.int64)
    ok = np.ones((T, C), np.bool_)
    p10 = _powers()
    lo = 10.0 ** (P - 1)
    hi = 10.0 ** P
    for t in range(T):
        for c in range(C):
            x = V[t, c]
            if kinds[c] != 0 or x != x or x == 0.0 or abs(x) == np.inf:
                continue
            n, e, good = _digits(x, P, tol, p10, lo, hi)
            N[t, c] = n
            E[t, c] = e
            ok[t, c] = good
    return N, E, ok


@njit(cache=True, nogil=True)
def _write(V, N, E, kinds, P, text, toff, ntext, width):
    """Assemble the bytes of the lines; text cells copied from ``text[toff[i]:toff[i + 1]]``."""
    T, C = V.shape
    buf = np.empty(T * (C * width + 1) + text.shape[0] + 16, np.uint8)
    dig = np.empty(P, np.uint8)
    pos = 0
    for t in range(T):
        j = 0
        for c in range(C):
            if c > 0:
                buf[pos] = 44     # ','
                pos += 1
            kind = kinds[c]
            if kind == 2:
                i = t * ntext + j
                for b in range(toff[i], toff[i + 1]):
                    buf[pos] = text[b]
                    pos += 1
                j += 1
                continue
            x = V[t, c]
            if x != x:
                continue
            if kind == 1:
                pos = _put_int(buf, pos, int(x))
            elif x == 0.0:
                if np.signbit(x):
                    buf[pos] = 45
                    pos += 1
                buf[pos] = 48
                pos += 1
            elif abs(x) == np.inf:
                if x < 0:
                    buf[pos] = 45
                    pos += 1
                buf[pos] = 105
                buf[pos + 1] = 110
                buf[pos + 2] = 102
                pos += 3
            else:
                pos = _put_g(buf, pos, x < 0, N[t, c], E[t, c], P, dig)
        buf[pos] = 10             # '\n'
        pos += 1
    return buf[:pos]


def format_rows(V: np.ndarray, kinds: np.ndarray, P: int, text=()) -> bytes:
    r"""Format the CSV lines (no header) of a block of cells.

    Parameters
    ----------
    V : (T, C) float64
        The cells (integer columns as floats, exact below 2^53; TEXT columns ignored).
    kinds : (C,) int64
        FLOAT (``%.<P>g``), INT or TEXT per column.
    P : int
        Significant digits, 1-15 (:func:`supported`).
    text : sequence of lists of str
        One list of T cells per TEXT column, in column order ('' for NaN).

    Returns
    -------
    bytes
        ``T`` lines, each ending in ``'\\n'``.
    """
    V = np.ascontiguousarray(V, dtype=np.float64)
    kinds = np.ascontiguousarray(kinds, dtype=np.int64)
    T = V.shape[0]
    tol = 8.0 * 2.0 ** -52 * 10.0 ** P + 1e-12
    N, E, ok = AOT._scan(V, kinds, P, tol)
    if not ok.all():                     # near a rounding boundary: Python rounds
        for t, c in zip(*np.nonzero(~ok), strict=True):
            mant, exp = (f"%.{P - 1}e" % abs(V[t, c])).split("e")
            N[t, c] = int(mant.replace(".", ""))
            E[t, c] = int(exp)
    ntext = len(text)
    if ntext:
        cells = list(text[0]) if ntext == 1 else [s for row in zip(*text, strict=True)
                                                  for s in row]
        lens = np.array(list(map(len, cells)), np.int64)
        toff = np.zeros(len(cells) + 1, np.int64)
        np.cumsum(lens, out=toff[1:])
        raw = np.frombuffer("".join(cells).encode("ascii"), np.uint8)
    else:
        toff = np.zeros(1, np.int64)
        raw = np.zeros(0, np.uint8)
    width = max(P + 8, 22)
    return AOT._write(V, N, E, kinds, P, raw, toff, ntext, width).tobytes() if T else b""


#: the kernels above that Python calls, compiled ahead of time (:mod:`softobs.compiled`)
AOT = Library(__name__, {
    "_scan": ("f8[:, ::1]", "i8[::1]", "i8", "f8"),
    "_write": ("f8[:, ::1]", "i8[:, ::1]", "i8[:, ::1]", "i8[::1]", "i8", "u1[::1]",
               "i8[::1]", "i8", "i8"),
})
