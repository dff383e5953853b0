"""The parts every export reader shares: cell parsing, unit names and the export record.

An export reader (:mod:`~softobs.io.readers.motive`, :mod:`~softobs.io.readers.vicon`,
:mod:`~softobs.io.readers.c3d`) returns an :class:`Export`: its labels, time and
a loader of each label's positions, which :func:`softobs.io.readers.read.read_any`
matches to the robot's markers and converts to m.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from softobs.errors import DataError
from softobs.io.text import numbers

# Spellings of length units in exports (compared lower-case) -> softobs unit.
_UNIT_ALIASES = {
    "m": "m", "meter": "m", "meters": "m", "metre": "m", "metres": "m",
    "cm": "cm", "centimeter": "cm", "centimeters": "cm", "centimetre": "cm",
    "centimetres": "cm",
    "mm": "mm", "millimeter": "mm", "millimeters": "mm", "millimetre": "mm",
    "millimetres": "mm",
}

_MAX_SHOWN = 30


def list_items(items: Sequence[str], limit: int = _MAX_SHOWN) -> str:
    """Return the items quoted and comma-separated, at most ``limit`` of them."""
    shown = ", ".join(repr(s) for s in items[:limit])
    if len(items) > limit:
        shown += f", ... ({len(items)} in all)"
    return shown or "(none)"


def strip_subject(label: str) -> str:
    """'Robot:Marker1' -> 'Marker1' (the part after the last ':')."""
    return label.rsplit(":", 1)[-1].strip()


def canonical_unit(text: str | None) -> str | None:
    """Return the softobs spelling (m, cm, mm) of an export's length unit, or None."""
    if text is None:
        return None
    return _UNIT_ALIASES.get(text.strip().lower())


def parse_rows(path: str, lines: Sequence[str], first_line: int) -> list[list[str]]:
    """CSV cells of `lines` (the first of which is file line `first_line`)."""
    try:
        return [list(r) for r in csv.reader(lines)]
    except csv.Error as exc:
        raise DataError(
            f"{path}: near line {first_line}: cannot be parsed as CSV ({exc}); "
            "re-export the file as comma-separated text"
        ) from None


@dataclass
class Export:
    """A motion-capture export, its labels known, its positions loaded on demand."""

    path: str
    kind: str  # 'Motive export', ...
    labels: list[str]  # in file order
    label_place: str  # where the labels are, for messages ('line 4')
    time: np.ndarray  # (T,) s
    where: list[str]  # (T,) 'line 9' / 'frame 3', for messages
    loader: Callable[[str], np.ndarray]  # label -> (T, 3) array in the file's unit
    prefetch: Callable[[Sequence[str]], None]  # load these labels' columns in one pass
    units: dict[str, str | None]  # label -> canonical unit (None: undeclared/unknown)
    unit_text: dict[str, str]  # label -> the unit as the file spells it ('' if absent)
    unit_place: str  # where the unit is declared, for messages
    warnings: list[str] = field(default_factory=list)
    quiet: set[str] = field(default_factory=set)  # labels not worth an 'unused' warning


class Table:
    """The data lines[start:stop] (0-based) of an export, blank lines skipped.

    Columns are parsed on demand (only those asked for: exports can be wide).
    """

    def __init__(
        self, path: str, lines: Sequence[str], start: int, stop: int, width: int,
        header_line: int,
    ) -> None:
        self.path = path
        self.width = width
        idx = [i for i in range(start, stop) if lines[i].strip()]
        self.where = [f"line {i + 1}" for i in idx]
        self.body = "\n".join(lines[i] for i in idx)
        self._cache: dict[int, list[str]] = {}
        if '"' in self.body:
            return
        counts = [lines[i].count(",") + 1 for i in idx]
        for k, (i, got) in enumerate(zip(idx, counts, strict=True)):
            if got > width and lines[i].rstrip(", \t").count(",") + 1 > width:
                raise DataError(
                    f"{path}: line {i + 1}: has {got} fields but the column header (line "
                    f"{header_line}) has {width}; the line is damaged. Repair or delete it"
                )
            if k == len(idx) - 1 and k > 0 and got < width <= counts[0]:
                raise DataError(
                    f"{path}: line {i + 1}: has {got} fields but the column header (line "
                    f"{header_line}) has {width}; the file looks truncated (its last line is "
                    "incomplete). Delete the line or re-export"
                )

    @property
    def n_rows(self) -> int:
        """Return the number of data lines."""
        return len(self.where)

    def prefetch(self, js: Sequence[int]) -> None:
        """Parse the columns `js` (0-based) in one pass."""
        todo = sorted({j for j in js if j not in self._cache})
        if not todo or not self.where:
            return
        import pandas as pd  # for export files only: not imported with softobs

        try:
            df = pd.read_csv(
                io.StringIO(self.body), header=None, names=list(range(self.width)),
                usecols=todo, dtype=str, keep_default_na=False, na_filter=False,
                skip_blank_lines=True, index_col=False, engine="c",
            )
        except Exception as exc:  # noqa: BLE001 - any parser failure is bad data
            detail = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            raise DataError(
                f"{self.path}: the data lines cannot be parsed as CSV ({detail}); re-export "
                "the file as comma-separated text"
            ) from None
        if len(df) != self.n_rows:  # quoted cells spanning lines
            raise DataError(
                f"{self.path}: a quoted cell spans several lines; re-export the file"
            )
        for j in todo:
            self._cache[j] = df[j].tolist()

    def values(self, j: int, what: str, expected: str, gaps_ok: bool = True) -> np.ndarray:
        """Return column j (0-based) as floats, NaN where blank.

        Raises a DataError at the first bad cell, naming its line and column.
        """
        self.prefetch([j])
        cells = self._cache.get(j, [])
        values, bad = numbers(cells)
        if bad.any():
            r = int(np.argmax(bad))
            raise DataError(
                f"{self.path}: {self.where[r]}, column {j + 1} ({what}): "
                f"{str(cells[r]).strip()[:40]!r} is not a finite number; expected {expected}. "
                "Correct the cell" + (", or leave it empty for a missing sample" if gaps_ok
                                      else "")
            )
        return values
