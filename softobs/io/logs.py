"""Reading input logs: time, chamber pressure and marker positions (FORMATS.md "Input logs").

A log is a CSV file (``.csv`` or ``.csv.gz``) with a header line and the columns

- ``time``: sample time in s, strictly increasing, not necessarily uniform;
- ``pressure``: chamber gauge pressure (psi by default; ``pressure_unit``);
- ``<m>_x``, ``<m>_y``, ``<m>_z`` for every marker ``m`` of the robot, in the root-disc
  frame (m by default; ``marker_unit``);
- optionally ``true_*`` columns (ground truth of simulated logs) and any other columns,
  which are ignored.

The pressure can come from a separate file with its own ``time`` column; it is then
interpolated linearly onto the marker times and never extrapolated (or, on request, held
at its first/last value). An empty cell or ``NaN`` is a missing sample; a marker with any
of its three cells missing is missing as a whole at that sample.

Everything a user can get wrong is reported as one :class:`~softobs.errors.DataError`
whose message names the file, the line (1-based, the header is line 1 when it is the first
line), the column, what was expected and how to fix it. Everything inside is SI.
"""

from __future__ import annotations

import csv
import difflib
import gzip
import io
import math
import os
import re
import stat
import zlib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from softobs import limits
from softobs.errors import DataError, LimitError
from softobs.io.registration import median_of_blocks
from softobs.io.text import check_time, read_bytes, to_float
from softobs.parallel import thread_count
from softobs.units import LENGTH_UNITS, PRESSURE_UNITS, PSI

if TYPE_CHECKING:      # pandas parses only what the compiled reader does not
    import pandas as pd

__all__ = [
    "Log",
    "check_marker_names",
    "check_marker_range",
    "length_factor",
    "log_from_arrays",
    "lookup_unit",
    "pressure_factor",
    "pressure_from_file",
    "read_log",
    "read_log_text",
]

_NA_VALUES = ["", "nan", "NaN", "NAN", "-nan", "-NaN", "+nan", "+NaN"]

# Plausibility window of the median marker distance from the root-disc origin, m.
_MARKER_MAX_M = 5.0
_MARKER_MIN_M = 1.0e-4
_MARKER_TYPICAL_M = 0.1  # the scale a soft-robot marker sits at; picks the suggested unit

_MAX_SHOWN_COLUMNS = 30
_MAX_SHOWN_VALUE = 40


# ---------------------------------------------------------------------------------------
# Units
# ---------------------------------------------------------------------------------------
def lookup_unit(table: Mapping[str, float], unit: object, what: str, option: str) -> str:
    """Canonical spelling of `unit` in `table` (case-insensitive), else DataError."""
    if isinstance(unit, str):
        for name in table:
            if unit.strip().lower() == name.lower():
                return name
    raise DataError(
        f"unknown {what} unit {unit!r}; expected one of {', '.join(table)} "
        f"(e.g. {option} {next(iter(table))})"
    )


def pressure_factor(unit: str) -> float:
    """Factor that converts a pressure in `unit` (psi, kPa or Pa) to Pa.

    Parameters
    ----------
    unit : str
        ``'psi'``, ``'kPa'`` or ``'Pa'`` (case-insensitive).

    Returns
    -------
    float
        Pa per `unit`.

    Raises
    ------
    DataError
        For any other unit.
    """
    return PRESSURE_UNITS[lookup_unit(PRESSURE_UNITS, unit, "pressure", "--pressure-unit")]


def length_factor(unit: str) -> float:
    """Factor that converts a length in `unit` (m, cm or mm) to m.

    Parameters
    ----------
    unit : str
        ``'m'``, ``'cm'`` or ``'mm'`` (case-insensitive).

    Returns
    -------
    float
        m per `unit`.

    Raises
    ------
    DataError
        For any other unit.
    """
    return LENGTH_UNITS[lookup_unit(LENGTH_UNITS, unit, "marker", "--marker-unit")]


# ---------------------------------------------------------------------------------------
# The log
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Log:
    """A validated input log, in SI units. Its arrays are read-only.

    Attributes
    ----------
    path : str
        The file it was read from (the marker file when the pressure came from a separate
        file), or ``'<arrays>'`` for :func:`log_from_arrays`.
    time : numpy.ndarray
        Shape (T,), s, finite and strictly increasing; T >= 2.
    pressure : numpy.ndarray
        Shape (T,), gauge pressure in Pa, finite and >= 0.
    markers : numpy.ndarray
        Shape (T, n_markers, 3), marker positions in the root-disc frame, m. A marker
        missing at a sample is NaN in all three coordinates.
    marker_names : tuple of str
        Length n_markers, the order of the second axis of `markers`.
    truth : dict of str to numpy.ndarray
        Every ``true_*`` column, keyed by its full column name; each of shape (T,), float,
        NaN where the cell was empty.
    warnings : tuple of str
        Human-readable warnings (e.g. ignored columns of markers the robot does not have).
    """

    path: str
    time: np.ndarray
    pressure: np.ndarray
    markers: np.ndarray
    marker_names: tuple[str, ...]
    truth: dict[str, np.ndarray] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()

    @property
    def n_samples(self) -> int:
        """Number of samples T."""
        return int(self.time.shape[0])

    @property
    def n_markers(self) -> int:
        """Number of markers."""
        return len(self.marker_names)

    @property
    def missing(self) -> np.ndarray:
        """Shape (T, n_markers), bool: True where a marker is missing at a sample."""
        return np.isnan(self.markers[:, :, 0])

    @property
    def markers_flat(self) -> np.ndarray:
        """Shape (T, 3 n_markers), m: rows ordered m1_x, m1_y, m1_z, m2_x, ... (as ``C1``)."""
        return self.markers.reshape(self.markers.shape[0], 3 * self.markers.shape[1])


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=float)
    a.flags.writeable = False
    return a


def _make_log(
    path: str,
    time: np.ndarray,
    pressure: np.ndarray,
    markers: np.ndarray,
    marker_names: Sequence[str],
    truth: Mapping[str, np.ndarray],
    warnings: Iterable[str],
    *,
    owned: bool = False,
) -> Log:
    # a copy (we write NaN into it), unless the caller hands over its own new array
    markers = np.asarray(markers, dtype=float) if owned else np.array(markers, dtype=float)
    if markers.size:
        markers[np.isnan(markers).any(axis=2)] = np.nan
    return Log(
        path=path,
        time=_frozen(time),
        pressure=_frozen(pressure),
        markers=_frozen(markers),
        marker_names=tuple(marker_names),
        truth={k: _frozen(v) for k, v in truth.items()},
        warnings=tuple(warnings),
    )


# ---------------------------------------------------------------------------------------
# Low-level CSV reading with line bookkeeping
# ---------------------------------------------------------------------------------------
def _short(value: object) -> str:
    s = str(value)
    if len(s) > _MAX_SHOWN_VALUE:
        s = s[: _MAX_SHOWN_VALUE - 3] + "..."
    return repr(s)


def _gunzip(raw: bytes, cap: int, subject: str) -> bytes:
    """Decompress gzip data (every member, as ``gzip`` does) to at most ``cap`` bytes.

    A single member (the usual file) in one call into zlib, its output bounded: a gzip
    bomb stops with a LimitError as soon as the text exceeds ``cap``; several members
    through :mod:`gzip`'s stream reader. Corrupt data (a bad header, a CRC or length
    mismatch) is ``zlib.error`` or ``gzip.BadGzipFile``; data that ends inside a
    member, EOFError.
    """
    d = zlib.decompressobj(wbits=31)               # 31: a gzip header and trailer
    text = d.decompress(raw, cap + 1)
    if len(text) > cap or (not d.eof and d.unconsumed_tail):
        raise LimitError(limits.message("input_bytes", subject))
    if not d.eof:
        raise EOFError("compressed file ended before the end-of-stream marker")
    if not d.unused_data.lstrip(b"\x00"):           # one member (zero padding: as gzip)
        return text
    # several members (a logger appending to a file): the stream reader, whose cost
    # does not grow with the number of members
    with gzip.GzipFile(fileobj=io.BytesIO(raw), mode="rb") as gz:
        return _read_capped(gz, cap, subject)


def _read_capped(fh, cap: int, subject: str) -> bytes:
    """At most `cap` bytes from a binary handle; LimitError if there are more."""
    buf = bytearray()
    while True:
        chunk = fh.read(min(1 << 24, cap + 1 - len(buf)))
        if not chunk:
            return bytes(buf)
        buf += chunk
        if len(buf) > cap:
            raise LimitError(limits.message("input_bytes", subject))


def read_log_text(path: str) -> str:
    r"""Return the file's text: gunzipped if gzip, decoded, newlines normalized to ``'\n'``.

    The bytes read and those decompressed are capped (``softobs.limits``,
    ``SOFTOBS_MAX_INPUT_MB``): a gzip bomb or an endless stream stops with an error.
    """
    return _decode_text(_read_raw(path), path)


def _read_raw(path: str) -> bytes:
    """Return the file's bytes, gunzipped if gzip (capped: ``softobs.limits``)."""
    cap = int(limits.value("input_bytes"))
    raw = read_bytes(path, cap + 1)   # the file errors of every reader (devices too)
    if len(raw) > cap:
        raise LimitError(limits.message("input_bytes", f"{path}: the file"))

    if raw[:2] == b"\x1f\x8b":
        try:
            raw = _gunzip(raw, cap, f"{path}: the decompressed text")
        except (OSError, EOFError, zlib.error) as exc:
            raise DataError(
                f"{path}: gzip-compressed but corrupt or truncated ({exc}); "
                "re-export or re-copy the file"
            ) from None
    elif path.lower().endswith(".gz"):
        raise DataError(
            f"{path}: the name ends in .gz but the file is not gzip-compressed; "
            "rename it to .csv or compress it with gzip"
        )
    return raw


def _decode_text(raw: bytes, path: str) -> str:
    r"""Return the text of a file's bytes: decoded, newlines normalized to ``'\n'``."""
    # every line becomes a string: bound their number before splitting (blank-line bombs)
    limits.check("samples", raw.count(b"\n"), f"{path}: the lines of the file")
    if raw[:2] in (b"\xff\xfe", b"\xfe\xff"):
        raise DataError(f"{path}: the file is UTF-16 text; save it as UTF-8 (or ASCII) CSV")
    if b"\x00" in raw:
        line = raw[: raw.index(b"\x00")].count(b"\n") + 1
        raise DataError(
            f"{path}: line {line}: contains a NUL byte; this looks like a binary file "
            "(e.g. a spreadsheet), not CSV text. Export the log as CSV"
        )
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        # Numbers are ASCII; a stray non-UTF-8 byte in an ignored column (a comment in
        # Latin-1, say) should not make the log unreadable.
        text = raw.decode("latin-1")
    return text.replace("\r\n", "\n").replace("\r", "\n")


#: characters per block of lines when a log's text is split (bounded memory)
LINE_BLOCK_CHARS = 1 << 24
#: bytes per block of lines parsed at once (the parser's memory is a few times it)
PARSE_BLOCK_BYTES = 1 << 25
#: bytes per block of lines of the compiled reader (its values: 8 bytes a cell read)
COMPILED_BLOCK_BYTES = 1 << 22


def _line_blocks(text: str, size: int | None = None):
    r"""Yield the lines of ``text`` as lists of about ``size`` characters each.

    Together they are ``text.split("\n")``, in order. ``size``: default
    :data:`LINE_BLOCK_CHARS` (read at the call).
    """
    size = LINE_BLOCK_CHARS if size is None else size
    start, n = 0, len(text)
    while True:
        end = text.find("\n", start + size) if start + size < n else -1
        if end < 0:
            yield text[start:].split("\n")
            return
        yield text[start:end].split("\n")
        start = end + 1


def _body_blocks(body: bytes, size: int):
    """Yield (block, lines): ``body`` cut after the first newline past every ``size`` bytes."""
    start = 0
    while start < len(body):
        end = body.find(b"\n", start + size)
        end = len(body) if end < 0 else end
        block = body[start:end]
        yield block, block.count(b"\n") + 1
        start = end + 1


#: read a plain ASCII log (no quote, carriage return, NUL or byte above 127) by the
#: plain reader (:class:`_PlainText`); False: always the general way (read at the call)
STREAM_PLAIN = True
#: bytes of a file read at a time by the plain reader
STREAM_BLOCK_BYTES = 1 << 22
_BOM = b"\xef\xbb\xbf"


class _PlainText:
    """A log's bytes for the plain reader, read a block at a time and never held whole.

    An uncompressed regular file is read into one reused buffer (no copy of the file in
    memory: on a machine where first-touched memory is costly, that is most of the
    time); the bytes of a gzip-compressed file are sliced. ``start``: the first byte of
    the text (3 after a UTF-8 byte order mark).
    """

    def __init__(self, path: str | None = None, raw: bytes | None = None) -> None:
        self.path = path
        self.raw = raw
        head = raw[:3] if raw is not None else b""
        if path is not None:
            with open(path, "rb") as fh:
                head = fh.read(3)
        self.start = 3 if head == _BOM else 0

    @classmethod
    def of_file(cls, path: str, cap: int) -> _PlainText | None:
        """Return the file when it is regular, uncompressed and <= ``cap`` bytes, else None."""
        try:
            mode = os.stat(path)
        except OSError:
            return None                 # the general way reports it
        if not stat.S_ISREG(mode.st_mode) or mode.st_size > cap or path.lower().endswith(".gz"):
            return None
        try:
            with open(path, "rb") as fh:
                if fh.read(2) == b"\x1f\x8b":
                    return None
            return cls(path=path)
        except OSError:
            return None

    def blocks(self, start: int, end: int | None, size: int):
        """Yield the bytes ``start:end`` (None: to the end) as uint8 arrays of ``size`` at most.

        A file's blocks are views of one buffer: each is valid until the next is asked for.
        """
        if self.raw is not None:
            a = np.frombuffer(self.raw, np.uint8)
            end = a.shape[0] if end is None else end
            for s in range(start, end, size):
                yield a[s:min(s + size, end)]
            return
        buf = bytearray(size)
        a = np.frombuffer(buf, np.uint8)
        with open(self.path, "rb", buffering=0) as fh:
            fh.seek(start)
            left = math.inf if end is None else end - start
            while left > 0:
                n = fh.readinto(memoryview(buf)[:int(min(size, left))])
                if not n:
                    return
                left -= n
                yield a[:n]

    def lines(self, start: int, end: int, size: int):
        """Yield the bytes ``start:end`` as uint8 arrays of whole lines (each cut after a newline).

        The last ends at ``end``; a line longer than ``size`` makes its array longer.
        """
        if self.raw is not None:
            a = np.frombuffer(self.raw, np.uint8)
            s = start
            while s < end:
                e = self.raw.find(b"\n", min(s + size, end) - 1, end)
                e = end if e < 0 else e + 1
                yield a[s:e]
                s = e
            return
        buf = bytearray(size)
        a = np.frombuffer(buf, np.uint8)
        carry = 0
        with open(self.path, "rb", buffering=0) as fh:
            fh.seek(start)
            left = end - start
            while left > 0:
                if carry == len(buf):                       # a line longer than the buffer
                    buf = buf + bytearray(len(buf))
                    a = np.frombuffer(buf, np.uint8)
                n = fh.readinto(memoryview(buf)[carry:carry + min(len(buf) - carry, left)])
                if not n:
                    raise DataError(f"{self.path}: the file changed while it was read; "
                                    "read it again when it is complete")
                left -= n
                have = carry + n
                if left == 0:
                    yield a[:have]
                    return
                k = buf.rfind(b"\n", 0, have) + 1
                if k == 0:
                    carry = have
                    continue
                yield a[:k]
                carry = have - k
                a[:carry] = a[k:have].copy()

    def read(self, start: int, end: int) -> bytes:
        """Return the bytes ``start:end``."""
        if self.raw is not None:
            return self.raw[start:end]
        with open(self.path, "rb") as fh:
            fh.seek(start)
            return fh.read(end - start)

    def scan(self, cap: int) -> np.ndarray | None:
        """Find the lines (:func:`softobs.csvparse.scan_lines`): the state, None if not plain."""
        from softobs import csvparse as cp

        state = cp.scan_state()
        offset = state[cp.START] = self.start
        for block in self.blocks(self.start, None, STREAM_BLOCK_BYTES):
            cp.scan_lines(block, offset, state, False)
            offset += block.shape[0]
            if state[cp.NOT_PLAIN] or offset > cap:
                return None
        cp.scan_lines(np.empty(0, np.uint8), offset, state, True)
        return state


class _Csv:
    """One CSV file, split into header and data lines, columns loaded on demand."""

    def __init__(self, path: str, role: str) -> None:
        self.path = path
        self.role = role  # "log", "marker file" or "pressure file", for messages
        self._plain: _PlainText | None = None     # the plain reader's bytes, or None
        self._body = b""
        # (line index, fields) of the first line with a wrong number of fields
        self._bad_count: tuple[int, int] | None = None
        self.matrix: np.ndarray | None = None     # load(matrix=...): (T, len(matrix))
        raw = None
        if STREAM_PLAIN:
            cap = int(limits.value("input_bytes"))
            src = _PlainText.of_file(path, cap)
            if src is None:
                raw = _read_raw(path)
                src = _PlainText(raw=raw)
            state = src.scan(cap)
            if state is not None and self._init_plain(src, state):
                return
        self._init_text(_decode_text(_read_raw(path) if raw is None else raw, path))

    def _init_plain(self, src: _PlainText, state: np.ndarray) -> bool:
        """Take the lines of a plain text as the general reading would (False: read it so)."""
        from softobs import csvparse as cp

        path = self.path
        limits.check("samples", int(state[cp.NL]), f"{path}: the lines of the file")
        if state[cp.HEADER] < 0:
            raise DataError(
                f"{path}: the file is empty; expected a CSV {self.role} with a header line "
                f"({self._expected_header()}) and one line per sample"
            )
        self.header_line = int(state[cp.HEADER]) + 1
        header = src.read(int(state[cp.HEADER_START]), int(state[cp.HEADER_END]))
        if len(self._parse_header(header.decode("ascii"))) != state[cp.N_FIELDS]:
            return False
        self.n_rows = int(state[cp.ROWS])
        if state[cp.BAD_LINE] >= 0:
            self._bad_count = (int(state[cp.BAD_LINE]), int(state[cp.BAD_FIELDS]))
        if self.n_rows == 0:
            raise DataError(
                f"{path}: has a header (line {self.header_line}) but no data lines; "
                "a log needs at least 2 samples"
            )
        self._plain = src
        self._span = (int(state[cp.BODY_START]), int(state[cp.BODY_END]),
                      int(state[cp.FIRST_BODY]))
        first, last = int(state[cp.FIRST_BODY]), int(state[cp.LAST_BODY])
        self._contiguous = last - first + 1 == self.n_rows   # no blank line in the body
        if self._contiguous:
            self.row_lines = np.arange(first + 1, last + 2, dtype=np.int64)
        else:
            self.row_lines = np.empty(self.n_rows, np.int64)
            for _ in self._kept_blocks():
                pass
        self._check_field_counts(last)
        return True

    def _kept_blocks(self, size: int | None = None):
        r"""Yield (bytes, lines): the body's lines, blank ones left out, each ended by ``\n``.

        Blocks of about ``size`` bytes (default :data:`COMPILED_BLOCK_BYTES`), views of one
        buffer; the lines' numbers go into ``row_lines``.
        """
        from softobs.csvparse import gather_lines

        size = COMPILED_BLOCK_BYTES if size is None else size
        start, end, line = self._span
        out = np.empty(0, np.uint8)
        row = 0
        if self._contiguous:                 # no blank line inside the body: as it is
            for block in self._plain.lines(start, end, size):
                m = int(np.count_nonzero(block == 10)) + (block[-1] != 10)
                row += m
                if row > self.n_rows:
                    break
                yield block, m
            if row != self.n_rows:
                raise DataError(f"{self.path}: the file changed while it was read; "
                                "read it again when it is complete")
            return
        for block in self._plain.lines(start, end, size):
            if out.shape[0] < block.shape[0] + 1:
                out = np.empty(max(block.shape[0] + 1, size + size // 4), np.uint8)
            w, m, line = gather_lines(block, line, out, self.row_lines, row)
            if m < 0:
                raise DataError(f"{self.path}: the file changed while it was read; "
                                "read it again when it is complete")
            row += m
            if m:
                yield out[:w], m
        if row != self.n_rows:
            raise DataError(f"{self.path}: the file changed while it was read; "
                            "read it again when it is complete")

    @property
    def body(self) -> bytes:
        r"""The body's lines that are not blank, joined by ``\n`` (UTF-8)."""
        if self._plain is None:
            return self._body
        return b"\n".join(bytes(b[:-1] if b[-1] == 10 else b) for b, _ in self._kept_blocks())

    @body.setter
    def body(self, value: bytes) -> None:
        self._plain = None
        self._body = value

    def _init_text(self, text: str) -> None:
        path, role = self.path, self.role
        # the lines, a block at a time (a one-hour log has about 860,000): the kept ones
        # (not blank) of the body become one UTF-8 byte string, the text is then dropped
        header = None
        body_idx: list[int] = []
        parts: list[bytes] = []
        nf = 0
        first_line = 0
        for lines in _line_blocks(text):
            kept = [i for i, line in enumerate(lines) if line.strip()]
            if header is None and kept:
                self.header_line = first_line + kept[0] + 1
                header = lines[kept[0]]
                names = self._parse_header(header)
                nf = len(names)
                kept = kept[1:]
            if kept:
                body_idx.extend(first_line + i for i in kept)
                if self._bad_count is None:
                    for i in kept:
                        got = lines[i].count(",") + 1
                        if got != nf:
                            self._bad_count = (first_line + i, got)
                            break
                parts.append("\n".join([lines[i] for i in kept]).encode("utf-8"))
            first_line += len(lines)
        del text
        if header is None:
            raise DataError(
                f"{path}: the file is empty; expected a CSV {role} with a header line "
                f"({self._expected_header()}) and one line per sample"
            )
        # a compact int array: a one-hour log has about 860,000 lines
        self.row_lines: np.ndarray | None = np.asarray(body_idx, dtype=np.int64) + 1
        self.n_rows = len(body_idx)
        last_body = body_idx[-1] if body_idx else -1
        del body_idx
        self.body = b"\n".join(parts)
        del parts
        if self.n_rows == 0:
            raise DataError(
                f"{path}: has a header (line {self.header_line}) but no data lines; "
                "a log needs at least 2 samples"
            )
        if b'"' not in self.body:
            self._check_field_counts(last_body)

    def _parse_header(self, header: str) -> list[str]:
        try:
            names = next(csv.reader([header]))
        except (csv.Error, StopIteration) as exc:
            raise DataError(
                f"{self.path}: line {self.header_line}: the header cannot be parsed as CSV "
                f"({exc})"
            ) from None
        self.names = [n.strip() for n in names]
        self._check_duplicates()
        return self.names

    def _expected_header(self) -> str:
        return (
            "time, pressure"
            if self.role == "pressure file"
            else ("time, pressure, <marker>_x, <marker>_y, <marker>_z, ...")
        )

    def _check_duplicates(self) -> None:
        seen: dict[str, list[int]] = {}
        for j, n in enumerate(self.names):
            if n:
                seen.setdefault(n, []).append(j + 1)
        for n, where in seen.items():
            if len(where) > 1:
                cols = " and ".join(str(w) for w in where)
                raise DataError(
                    f"{self.path}: line {self.header_line}: column {n!r} appears "
                    f"{len(where)} times (columns {cols}); column names must be unique. "
                    "Rename or delete the extra column"
                )

    def _check_field_counts(self, last_body: int) -> None:
        """Refuse the first body line whose field count is not the header's.

        ``last_body``: the index of the last body line (a short last line: truncated).
        """
        if self._bad_count is None:
            return
        i, got = self._bad_count
        nf = len(self.names)
        if got < nf and i == last_body:
            why = "the file looks truncated (its last line is incomplete)"
        else:
            why = "the line is damaged or a cell contains a comma"
        raise DataError(
            f"{self.path}: line {i + 1}: has {got} fields but the header "
            f"(line {self.header_line}) has {nf}; {why}. Repair or delete the line"
        )

    def where(self, row: int) -> str:
        """'line N' of data row `row` (0-based), or 'data row k' if lines are unknown."""
        if self.row_lines is not None:
            return f"line {int(self.row_lines[row])}"
        return f"data row {row + 1}"

    def missing_error(self, missing: Sequence[str], expected: str, hint: str = "") -> DataError:
        found = [n for n in self.names if n]
        shown = ", ".join(found[:_MAX_SHOWN_COLUMNS])
        if len(found) > _MAX_SHOWN_COLUMNS:
            shown += f", ... ({len(found)} in all)"
        hints = []
        lower = {n.lower(): n for n in found}
        for m in missing:
            close = lower.get(m.lower()) or next(
                iter(difflib.get_close_matches(m, found, n=1, cutoff=0.8)), None
            )
            if close is not None:
                hints.append(f"{close!r} for {m!r}? (names are case-sensitive)")
        msg = (
            f"{self.path}: line {self.header_line}: missing column(s) {', '.join(missing)}; "
            f"expected {expected}. Found columns: {shown or '(none)'}."
        )
        if hints:
            msg += " Did you mean " + "; ".join(hints[:5])
        if len(found) == 1 and any(c in found[0] for c in ";\t|"):
            msg += (
                " The header looks separated by ';', tab or '|': softobs reads "
                "comma-separated files."
            )
        if hint:
            msg += " " + hint
        return DataError(msg)

    def load(self, columns: Mapping[str, str], matrix: Sequence[str] = ()
             ) -> dict[str, np.ndarray]:
        """Parse `columns` (name -> what the column should hold) to float arrays (T,).

        Empty and NaN cells become NaN; the first non-numeric or infinite cell (lowest line,
        then leftmost column) is a DataError. Called once: the body's text is then dropped.
        The columns named in ``matrix`` (some of `columns`, each once) are the columns of
        one C-contiguous (T, len(matrix)) array, ``self.matrix`` (the plain reader parses
        into it: no copy).
        """
        idx = [self.names.index(c) for c in columns]
        mat_idx = [self.names.index(c) for c in matrix]
        plain = self._plain is not None
        cells = self._load_plain(idx, mat_idx) if plain else None
        if cells is None:
            body, self.body = self.body, b""      # parsed once: its text is not kept
            # the plain reader's refusal is the compiled parser's (the same kernel, blocks
            # and budget): not tried twice
            cells = None if plain else self._load_compiled(body, idx)
            if cells is None:                     # anything but plain numbers: pandas reads it
                fast = self._load_blocks(body, idx)
                cells = fast if fast is not None else self._parse(body, idx)
            del body
        self._plain = None
        if len(cells[idx[0]]) != self.n_rows:  # quoted cells spanning lines: lines unknown
            self.row_lines = None
            self.n_rows = len(cells[idx[0]])

        out: dict[str, np.ndarray] = {}
        first_bad: tuple[int, int, str, str] | None = None  # (row, column index, name, value)
        for name, j in zip(columns, idx, strict=True):
            values, bad, raw = to_float(cells[j])
            out[name] = values
            if bad.any():
                r = int(np.argmax(bad))
                if first_bad is None or (r, j) < first_bad[:2]:
                    first_bad = (r, j, name, raw(r))
        if first_bad is not None:
            r, _, name, value = first_bad
            raise DataError(
                f"{self.path}: {self.where(r)}, column {name!r}: {_short(value)} is not a "
                f"finite number; expected {columns[name]}. Correct the cell"
                + (
                    ""
                    if name in ("time", "pressure")
                    else ", or leave it empty for a missing sample"
                )
            )
        if matrix:
            mat = self.matrix                     # the plain reader's, parsed into place
            if mat is None:
                mat = np.empty((self.n_rows, len(matrix)))
                for c, name in enumerate(matrix):
                    mat[:, c] = out[name]
            self.matrix = mat
            for c, name in enumerate(matrix):
                out[name] = mat[:, c]
        return out

    def _load_plain(self, idx: list[int], mat_idx: list[int]) -> dict[int, np.ndarray] | None:
        """Parse the plain reader's body with the compiled reader, straight into the columns.

        As :meth:`_load_compiled` (the same values, None in the same cases); the fields
        ``mat_idx`` go into ``self.matrix`` (T, len(mat_idx)), the others into the rows
        of one (len, T) array.
        """
        from softobs.csvparse import integer_zeros, parse_block_into, slow_budget

        T, nf = self.n_rows, len(self.names)
        others = [j for j in idx if j not in set(mat_idx)]
        want = np.full(nf, -1, np.int64)
        for c, j in enumerate(mat_idx + others):
            want[j] = c
        da = np.empty((T, len(mat_idx)))
        db = np.empty((len(others), T))         # its rows are the columns
        integer = np.ones(len(mat_idx) + len(others), dtype=bool)
        budget = slow_budget(T * len(idx))   # Python's float for the whole body
        threads = thread_count()
        start, end, _ = self._span
        if threads > 1 and end - start > COMPILED_BLOCK_BYTES:
            if not self._parse_in_threads(threads, nf, want, da, db, integer, budget):
                return None
        else:
            row = 0
            for block, m in self._kept_blocks():
                slow = parse_block_into(block, nf, want, m, da, db, row, integer, budget)
                if slow is None:
                    return None
                budget -= slow
                row += m
        cols = {j: da[:, c] for c, j in enumerate(mat_idx)}
        cols.update({j: db[c] for c, j in enumerate(others)})
        for c, j in enumerate(mat_idx + others):
            if integer[c]:
                integer_zeros(cols[j])
        if mat_idx:
            self.matrix = da
        return cols

    def _load_compiled(self, body: bytes, idx: list[int],
                       size: int | None = None) -> dict[int, np.ndarray] | None:
        """Parse a plain numeric body with the compiled reader, a block of lines at a time.

        The values are pandas' (:mod:`softobs.csvparse`); None when a cell is anything
        but a number or a missing value (or a value is infinite), for the general parse
        and its messages.
        """
        from softobs.csvparse import integer_zeros, parse_columns, slow_budget

        size = COMPILED_BLOCK_BYTES if size is None else size
        if b'"' in body:
            return None
        nf = len(self.names)
        cols = {j: np.empty(self.n_rows) for j in idx}
        integer = np.ones(len(idx), dtype=bool)     # over the whole body, as pandas types
        budget = slow_budget(self.n_rows * len(idx))   # Python's float for the whole body
        row = 0
        for block, m in _body_blocks(body, size):
            if row + m > self.n_rows:
                return None
            values, ints, slow = parse_columns(block, nf, idx, m, with_integer=True,
                                               max_slow=budget)
            if values is None:
                return None
            budget -= slow
            for c, j in enumerate(idx):
                cols[j][row:row + m] = values[:, c]
            integer &= ints
            row += m
        if row != self.n_rows:
            return None
        for c, j in enumerate(idx):
            if integer[c]:
                integer_zeros(cols[j])
        return cols

    def _parse_in_threads(self, threads: int, nf: int, want: np.ndarray, da: np.ndarray,
                          db: np.ndarray, integer: np.ndarray, budget: int) -> bool:
        """Parse the blocks of :meth:`_load_plain` in ``threads`` threads (False: pandas).

        Each block is copied out of the reader's buffer and parsed into its own rows (the
        compiled parser releases the GIL), while the next is read: the same values and
        integer flags as one block after the other. A block may use the budget of slow
        cells left when it starts; the sum is then held against the whole budget, so
        the result is None exactly when it is one block after the other.
        """
        from concurrent.futures import ThreadPoolExecutor

        from softobs.csvparse import parse_block_into

        left = budget
        ok = True
        spare: list[np.ndarray] = []
        running: list = []

        def finish() -> None:
            nonlocal left, ok
            fut, buf, ints = running.pop(0)
            slow = fut.result()
            spare.append(buf)
            if slow is None:
                ok = False
                return
            left -= slow
            integer[:] &= ints

        with ThreadPoolExecutor(max_workers=threads) as pool:
            row = 0
            for block, m in self._kept_blocks():
                n = block.shape[0]
                buf = spare.pop() if spare else np.empty(0, np.uint8)
                if buf.shape[0] < n:
                    buf = np.empty(n + n // 4, np.uint8)
                buf[:n] = block
                ints = np.ones(integer.shape[0], dtype=bool)
                fut = pool.submit(parse_block_into, buf[:n], nf, want, m, da, db, row, ints,
                                  left)
                running.append((fut, buf, ints))
                row += m
                while len(running) >= threads:
                    finish()
                if not ok:
                    break
            while running:
                finish()
        return ok and left >= 0

    def _read_csv(self, data: bytes, idx: list[int]) -> pd.DataFrame:
        import pandas as pd  # the general parse only: plain logs do without it

        return pd.read_csv(
            # bytes, not StringIO: a StringIO of a large text may hold 4 bytes a char
            io.BytesIO(data),
            encoding="utf-8",
            header=None,
            names=list(range(len(self.names))),
            usecols=idx,
            index_col=False,
            keep_default_na=False,
            na_values=_NA_VALUES,
            skip_blank_lines=True,
            engine="c",
            low_memory=False,
        )

    def _load_blocks(self, body: bytes, idx: list[int],
                     size: int | None = None) -> dict[int, np.ndarray] | None:
        """Parse a large body a block of lines at a time, or None to parse it whole.

        Only when every block's every column comes out as float64 (each cell is then
        parsed as the whole body's parse would: the same numbers) and no cell is quoted;
        anything else (text cells, integers, parser errors) is left to the whole parse,
        whose messages are the reader's.
        """
        size = PARSE_BLOCK_BYTES if size is None else size
        if len(body) <= size or b'"' in body:
            return None
        cols: dict[int, np.ndarray] = {j: np.empty(self.n_rows) for j in idx}
        row = 0
        for block, _ in _body_blocks(body, size):
            try:
                df = self._read_csv(block, idx)
            except Exception:  # noqa: BLE001 - the whole parse says what is wrong
                return None
            m = len(df)
            if row + m > self.n_rows or any(df[j].dtype != np.float64 for j in idx):
                return None
            for j in idx:
                cols[j][row:row + m] = df[j].to_numpy()
            row += m
        return cols if row == self.n_rows else None

    def _parse(self, body: bytes, idx: list[int]) -> pd.DataFrame:
        try:
            return self._read_csv(body, idx)
        except Exception as exc:  # any parser failure is bad data
            lines = str(exc).strip().splitlines()
            detail = lines[0] if lines else type(exc).__name__
            raise DataError(
                f"{self.path}: cannot be parsed as CSV ({detail}); "
                "check that it is a comma-separated text file with one line per sample"
            ) from None


# ---------------------------------------------------------------------------------------
# Checks shared by the log and the pressure file
# ---------------------------------------------------------------------------------------
#: the largest plausible gauge pressure (Pa, about 14500 psi): beyond it a cell is an error
MAX_PRESSURE_PA = 1.0e8
#: the largest |marker coordinate| in the file's unit: beyond it a cell is an error (an
#: implausible but smaller value is a measurement outlier, see softobs.io.outliers)
MAX_ABS_MARKER = 1.0e9


def _check_marker_cells(table: _Csv, cols: Mapping[str, np.ndarray], names, unit: str
                        ) -> None:
    """Refuse a marker cell so large that it cannot be a position (e.g. 1e308)."""
    for m in names:
        for ax in "xyz":
            c = f"{m}_{ax}"
            big = np.abs(cols[c]) > MAX_ABS_MARKER
            if big.any():
                r = int(np.argmax(big))
                raise DataError(
                    f"{table.path}: {table.where(r)}, column {c!r}: {cols[c][r]:.6g} {unit} is "
                    f"not a plausible marker coordinate (|value| > {MAX_ABS_MARKER:g}). Correct "
                    "the cell, or leave it empty for a missing sample"
                )


#: negative gauge readings down to this (Pa, 0.05 psi) are sensor noise around zero:
#: clipped to 0 with a warning; anything lower is an error
NEGATIVE_PRESSURE_TOLERANCE_PA = 0.05 * PSI


def _check_pressure(table: _Csv, p: np.ndarray, unit: str, warnings: list | None = None
                    ) -> np.ndarray:
    """Refuse NaN or clearly negative pressures; clip noise around zero (returns p)."""
    nan = np.isnan(p)
    if nan.any():
        r = int(np.argmax(nan))
        raise DataError(
            f"{table.path}: {table.where(r)}, column 'pressure': empty or NaN; every sample "
            f"needs a pressure ({unit}). Fill it in (e.g. interpolate) or delete the line"
        )
    big = p > MAX_PRESSURE_PA / pressure_factor(unit)
    if big.any():
        r = int(np.argmax(big))
        raise DataError(
            f"{table.path}: {table.where(r)}, column 'pressure': {p[r]:.6g} {unit} is not a "
            f"plausible chamber pressure (above {MAX_PRESSURE_PA / pressure_factor(unit):.6g} "
            f"{unit}). Check the cell and --pressure-unit"
        )
    tol = NEGATIVE_PRESSURE_TOLERANCE_PA / pressure_factor(unit)
    neg = p < -tol
    if neg.any():
        r = int(np.argmax(neg))
        raise DataError(
            f"{table.path}: {table.where(r)}, column 'pressure': {p[r]:.9g} {unit} is "
            "negative; expected a gauge pressure >= 0. Check --pressure-unit and the "
            "sensor's zero offset, or clip small negative readings to 0"
        )
    small = p < 0
    if small.any():
        if warnings is not None:
            warnings.append(f"{table.path}: {int(small.sum())} slightly negative pressure "
                            f"reading(s) (down to {p.min():.3g} {unit}) clipped to 0")
        p = np.maximum(p, 0.0)
    return p


#: samples per block of the marker range check
_RANGE_BLOCK = 1 << 16


def check_marker_range(path: str, markers_m: np.ndarray, unit: str) -> None:
    """DataError if the median marker distance from the origin suggests a wrong unit."""
    # np.median of the distances, computed a block of samples at a time (exact): a long
    # log's distances and their temporaries would be several times the markers' size
    def distances():
        for s in range(0, markers_m.shape[0], _RANGE_BLOCK):
            b = markers_m[s:s + _RANGE_BLOCK]
            with np.errstate(over="ignore", invalid="ignore"):
                d = np.sqrt(np.sum(b * b, axis=2)).ravel()
            yield d[~np.isnan(d)]

    median = median_of_blocks(distances)
    if math.isnan(median):
        return
    if _MARKER_MIN_M <= median <= _MARKER_MAX_M:
        return
    raw = median / LENGTH_UNITS[unit]
    best, best_score = None, math.inf
    for other, factor in LENGTH_UNITS.items():
        cand = raw * factor
        if other == unit or not (_MARKER_MIN_M <= cand <= _MARKER_MAX_M):
            continue
        score = abs(math.log10(cand / _MARKER_TYPICAL_M))
        if score < best_score:
            best, best_score = other, score
    side = "more than 5 m" if median > _MARKER_MAX_M else "less than 0.1 mm"
    # (in m already: the value once)
    value = f"{raw:.4g} {unit}" + ("" if unit == "m" else f" = {median:.4g} m")
    msg = (
        f"{path}: the markers' median distance from the root-disc origin is {value}, "
        f"{side}; the marker columns look like the wrong unit."
    )
    if best is not None:
        msg += (
            f" Pass --marker-unit {best} (then {raw * LENGTH_UNITS[best]:.4g} m), "
            "or convert the columns to m"
        )
    else:
        msg += " Check the marker columns (expected positions in m, cm or mm)"
    raise DataError(msg)


_MARKER_COL = re.compile(r"^(.+)_([xyz])$")


# ---------------------------------------------------------------------------------------
# Public readers
# ---------------------------------------------------------------------------------------
def read_log(
    path: str | os.PathLike[str],
    marker_names: Sequence[str],
    *,
    pressure_path: str | os.PathLike[str] | None = None,
    pressure_unit: str = "psi",
    marker_unit: str = "m",
    hold_pressure: bool = False,
) -> Log:
    """Read and validate an input log (FORMATS.md "Input logs").

    Parameters
    ----------
    path : str or os.PathLike
        The log (``.csv`` or ``.csv.gz``; gzip is recognized by its content). It holds
        ``time``, ``pressure`` (unless `pressure_path` is given) and ``<m>_x``, ``<m>_y``,
        ``<m>_z`` for every name in `marker_names`.
    marker_names : sequence of str
        The robot's marker names, length n_markers, in the order wanted on the second axis
        of :attr:`Log.markers`.
    pressure_path : str or os.PathLike, optional
        A separate pressure file with ``time`` and ``pressure`` columns. Its pressure is
        linearly interpolated onto the log's times; a ``pressure`` column of the log is
        then ignored (with a warning).
    pressure_unit : {'psi', 'kPa', 'Pa'}, optional
        Unit of the ``pressure`` column (1 psi = 6894.757293168361 Pa). Case-insensitive.
    marker_unit : {'m', 'cm', 'mm'}, optional
        Unit of the marker columns. Case-insensitive.
    hold_pressure : bool, optional
        With `pressure_path`, hold the pressure file's first/last value for log times
        before/after it, instead of refusing to extrapolate.

    Returns
    -------
    Log
        Time (T,) s, pressure (T,) Pa, markers (T, n_markers, 3) m with NaN where missing,
        the ``true_*`` columns (T,) each, and warnings.

    Raises
    ------
    DataError
        For an unknown unit, a missing, empty, unreadable or malformed file, missing
        columns, non-numeric or infinite cells, a bad ``time`` column (empty, not strictly
        increasing), an empty or negative pressure, fewer than 2 samples, marker values
        whose scale suggests a wrong ``marker_unit``, or log times outside the pressure
        file's time range (without `hold_pressure`).
    """
    path = os.fspath(path)
    p_factor = pressure_factor(pressure_unit)
    p_unit = lookup_unit(PRESSURE_UNITS, pressure_unit, "pressure", "--pressure-unit")
    l_factor = length_factor(marker_unit)
    l_unit = lookup_unit(LENGTH_UNITS, marker_unit, "marker", "--marker-unit")
    names = check_marker_names(marker_names, "marker_names")

    separate = pressure_path is not None
    table = _Csv(path, "marker file" if separate else "log")
    warnings: list[str] = []

    # Which columns are there?
    required = ["time"] if separate else ["time", "pressure"]
    for m in names:
        required += [f"{m}_x", f"{m}_y", f"{m}_z"]
    present = set(table.names)
    missing = [c for c in required if c not in present]
    if missing:
        expected = "time" + ("" if separate else ", pressure")
        if names:
            expected += f" and <m>_x, <m>_y, <m>_z for the robot's markers {', '.join(names)}"
        hint = ""
        if separate:
            hint = f"(The pressure comes from {os.fspath(pressure_path)}.)"
        elif "pressure" in missing:
            hint = "If the pressure is in a separate file, give it with --pressure."
        raise table.missing_error(missing, expected, hint)
    if separate and "pressure" in present:
        warnings.append(
            f"{path}: its 'pressure' column is ignored; the pressure comes from "
            f"{os.fspath(pressure_path)}"
        )
    known = set(names)
    foreign: dict[str, list[str]] = {}
    for c in table.names:
        mt = _MARKER_COL.match(c)
        if mt and not c.startswith("true_") and mt.group(1) not in known:
            foreign.setdefault(mt.group(1), []).append(c)
    if foreign:
        listed = "; ".join(f"{m} ({', '.join(cols)})" for m, cols in foreign.items())
        warnings.append(
            f"{path}: ignored columns of markers the robot does not have: {listed}. "
            f"The robot's markers are {', '.join(names) or '(none)'}"
        )
    truth_cols = [c for c in table.names if c.startswith("true_")]

    # Parse the cells.
    spec: dict[str, str] = {"time": "a time in s"}
    if not separate:
        spec["pressure"] = f"a pressure in {p_unit}"
    for m in names:
        for ax in "xyz":
            spec[f"{m}_{ax}"] = f"a marker coordinate in {l_unit}"
    for c in truth_cols:
        spec[c] = "a number (ground truth)"
    mcols = [f"{m}_{ax}" for m in names for ax in "xyz"]
    direct = bool(mcols) and not any(c.startswith("true_") for c in mcols)  # parsed in place
    cols = table.load(spec, mcols if direct else ())
    n = table.n_rows
    t = cols["time"]
    check_time(table.path, t, table.where, "column 'time'")

    if separate:
        pressure_pa = pressure_from_file(
            os.fspath(pressure_path), t, path, p_unit, p_factor, hold_pressure
        )
    else:
        pressure_pa = _check_pressure(table, cols["pressure"], p_unit, warnings) * p_factor

    _check_marker_cells(table, cols, names, l_unit)
    if direct:
        markers = table.matrix.reshape(n, len(names), 3)
        table.matrix = None
        for c in mcols:
            del cols[c]
    else:
        markers = np.empty((n, len(names), 3))
        for k, m in enumerate(names):
            for a, ax in enumerate("xyz"):
                c = f"{m}_{ax}"
                markers[:, k, a] = cols[c] if c.startswith("true_") else cols.pop(c)
    markers *= l_factor
    markers[np.isnan(markers).any(axis=2)] = np.nan
    check_marker_range(path, markers, l_unit)
    for k, m in enumerate(names):
        if np.isnan(markers[:, k, 0]).all():
            warnings.append(f"{path}: marker {m!r} has no valid sample (all its cells are empty)")

    truth = {c: cols[c] for c in truth_cols}
    return _make_log(path, t, pressure_pa, markers, names, truth, warnings, owned=True)


def pressure_from_file(
    ppath: str,
    t: np.ndarray,
    log_path: str,
    unit: str,
    factor: float,
    hold: bool,
) -> np.ndarray:
    """Pressure (T,) in Pa at the log times `t`, interpolated from a pressure file."""
    ptable = _Csv(ppath, "pressure file")
    missing = [c for c in ("time", "pressure") if c not in ptable.names]
    if missing:
        raise ptable.missing_error(missing, "time and pressure")
    cols = ptable.load({"time": "a time in s", "pressure": f"a pressure in {unit}"})
    tp, p = cols["time"], cols["pressure"]
    check_time(ptable.path, tp, ptable.where, "column 'time'")
    p = _check_pressure(ptable, p, unit)
    early = tp[0] - t[0]
    late = t[-1] - tp[-1]
    if (early > 0 or late > 0) and not hold:
        short = []
        if early > 0:
            short.append(f"starts {early:.6g} s after the first log sample")
        if late > 0:
            short.append(f"ends {late:.6g} s before the last log sample")
        raise DataError(
            f"{ppath}: covers {tp[0]:.9g} s to {tp[-1]:.9g} s but the log {log_path} runs "
            f"from {t[0]:.9g} s to {t[-1]:.9g} s: it {' and '.join(short)}. The pressure is "
            "never extrapolated: trim the log to the pressure's time range, or pass "
            "--hold-pressure to hold its first/last value"
        )
    return np.interp(t, tp, p) * factor


def check_marker_names(marker_names: object, argname: str) -> tuple[str, ...]:
    """Check a sequence of marker names: non-empty strings, no duplicates.

    Parameters
    ----------
    marker_names : sequence of str
        The names.
    argname : str
        The argument, for messages.

    Returns
    -------
    tuple of str

    Raises
    ------
    DataError
        Naming the argument and the bad name.
    """
    if isinstance(marker_names, str) or not isinstance(marker_names, Iterable):
        raise DataError(
            f"{argname}: expected a sequence of marker names (e.g. ['m1', 'm2']), "
            f"got {marker_names!r}"
        )
    names = tuple(marker_names)
    for m in names:
        if not isinstance(m, str) or not m.strip():
            raise DataError(f"{argname}: marker names must be non-empty strings, got {m!r}")
    dupes = sorted({m for m in names if names.count(m) > 1})
    if dupes:
        raise DataError(f"{argname}: duplicated marker name(s) {', '.join(dupes)}")
    return names


def _as_float_array(value: object, argname: str, expected: str) -> np.ndarray:
    try:
        return np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise DataError(
            f"log_from_arrays: {argname} must be a float array of shape {expected} ({exc})"
        ) from None


def log_from_arrays(
    time: object,
    pressure_pa: object,
    markers: object,
    marker_names: Sequence[str],
    truth: Mapping[str, object] | None = None,
) -> Log:
    """Build a validated :class:`Log` from arrays (SI units), for programmatic use.

    Parameters
    ----------
    time : array_like
        Shape (T,), s, finite, strictly increasing, T >= 2.
    pressure_pa : array_like
        Shape (T,), gauge pressure in Pa, finite, >= 0.
    markers : array_like
        Shape (T, n_markers, 3), m, NaN where missing (a NaN in any of a marker's three
        coordinates makes all three NaN). Shape (T, 3 n_markers), ordered m1_x, m1_y,
        m1_z, m2_x, ..., is accepted too.
    marker_names : sequence of str
        Length n_markers, unique.
    truth : mapping of str to array_like, optional
        Ground-truth columns, names starting with ``true_``, each of shape (T,).

    Returns
    -------
    Log
        With ``path='<arrays>'`` and no warnings. The arrays are copies.

    Raises
    ------
    DataError
        Naming the argument and the expected shape or property when one is violated.
    """
    names = check_marker_names(marker_names, "marker_names")
    nm = len(names)
    t = _as_float_array(time, "time", "(T,)")
    if t.ndim != 1:
        raise DataError(f"log_from_arrays: time must have shape (T,), got shape {t.shape}")
    n = t.shape[0]
    check_time("log_from_arrays", t, lambda r: f"time[{r}]")

    p = _as_float_array(pressure_pa, "pressure_pa", f"(T,) = ({n},)")
    if p.shape != (n,):
        raise DataError(
            f"log_from_arrays: pressure_pa must have shape (T,) = ({n},), got shape {p.shape}"
        )
    if not np.isfinite(p).all():
        r = int(np.argmax(~np.isfinite(p)))
        raise DataError(f"log_from_arrays: pressure_pa[{r}] = {p[r]} is not finite")
    if (p < 0).any():
        r = int(np.argmax(p < 0))
        raise DataError(
            f"log_from_arrays: pressure_pa[{r}] = {p[r]:.9g} Pa is negative; expected a "
            "gauge pressure >= 0"
        )

    mk = _as_float_array(markers, "markers", f"(T, n_markers, 3) = ({n}, {nm}, 3)")
    if mk.ndim == 2 and mk.shape == (n, 3 * nm):
        mk = mk.reshape(n, nm, 3)
    if mk.shape != (n, nm, 3):
        raise DataError(
            f"log_from_arrays: markers must have shape (T, n_markers, 3) = ({n}, {nm}, 3) "
            f"(or (T, 3 n_markers) = ({n}, {3 * nm})), got shape {mk.shape}"
        )
    if np.isinf(mk).any():
        r, k, a = (int(i) for i in np.argwhere(np.isinf(mk))[0])
        raise DataError(
            f"log_from_arrays: markers[{r}, {k}, {a}] (marker {names[k]!r}) is infinite; "
            "use NaN for a missing sample"
        )

    tr: dict[str, np.ndarray] = {}
    for key, val in (truth or {}).items():
        if not isinstance(key, str) or not key.startswith("true_"):
            raise DataError(
                f"log_from_arrays: truth keys must be column names starting with 'true_', "
                f"got {key!r}"
            )
        a = _as_float_array(val, f"truth[{key!r}]", f"(T,) = ({n},)")
        if a.shape != (n,):
            raise DataError(
                f"log_from_arrays: truth[{key!r}] must have shape (T,) = ({n},), "
                f"got shape {a.shape}"
            )
        tr[key] = a
    return _make_log("<arrays>", t, p, mk, names, tr, ())
