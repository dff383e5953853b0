"""Readers for the marker logs labs export: OptiTrack Motive CSV, Vicon Nexus CSV and C3D.

:func:`read_any` reads a softobs CSV log (by :func:`softobs.io.logs.read_log`) or a
motion-capture export, and returns the same validated :class:`~softobs.io.logs.Log`:

- ``motive``: an OptiTrack Motive CSV export. Line 1 is ``Format Version,...`` with
  key/value pairs (``Length Units`` gives the unit), then a blank line, the ``Type``,
  ``Name`` and ``ID`` lines (``Parent`` too in some versions), the ``Position`` /
  ``Rotation`` line and the ``Frame,Time (Seconds),X,Y,Z,...`` line; then one line per
  frame. The time is the ``Time (Seconds)`` column.
- ``vicon``: a Vicon Nexus CSV export. Its ``Trajectories`` section (which may follow a
  ``Devices`` or other section) has the frame rate on the next line, the marker labels,
  ``Frame,Sub Frame,X,Y,Z,...``, a units line (``mm``), then one line per frame, up to a
  blank line. The time is ``(Frame - 1) / rate``.
- ``c3d``: a C3D file, read with the pure-Python ``c3d`` package. ``POINT:LABELS`` (and
  ``LABELS2``...) name the points, ``POINT:UNITS`` gives the unit (``mm`` when absent,
  as the C3D standard says), ``POINT:RATE`` the frame rate; the time is
  ``(frame - 1) / rate`` with the file's frame numbers (the first is the header's first
  frame). A point whose residual is negative is missing at that frame.

A blank cell (or ``NaN``) is a missing sample; a marker with any coordinate missing is
missing as a whole. Positions are converted to m (``marker_unit`` overrides the unit
the file declares). Exports carry no pressure: it comes from a separate softobs pressure
file (``time,pressure``), interpolated onto the marker times and never extrapolated
unless ``hold_pressure``, exactly as :func:`softobs.io.logs.read_log` does.

The robot's marker names are matched to the export's labels by a marker map,
``{markers: {m1: "Robot:Marker1", ...}}`` in a YAML file or a dict, and otherwise
case-insensitively, first against the whole label and then against the label without
its ``Subject:`` prefix.

Every failure is one :class:`~softobs.errors.DataError` naming the file, the line (or
frame, or key), what was expected and the fix.
"""

from __future__ import annotations

import csv
import dataclasses
import difflib
import gzip
import io
import math
import os
import re
import warnings as _warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
import yaml

from softobs import limits
from softobs.config.schema import check_yaml_text
from softobs.errors import DataError, LimitError
from softobs.io.logs import (
    LENGTH_UNITS,
    PRESSURE_UNITS,
    Log,
    check_marker_names,
    check_marker_range,
    length_factor,
    log_from_arrays,
    lookup_unit,
    pressure_factor,
    pressure_from_file,
    read_log,
    read_log_text,
)

__all__ = ["FORMATS", "detect_format", "load_marker_map", "read_any"]

#: The values of ``fmt`` (``--format``).
FORMATS = ("auto", "softobs", "motive", "vicon", "c3d")

#: Section titles of a Vicon Nexus CSV export (any of them may come first).
VICON_SECTIONS = ("Devices", "Joints", "Model Outputs", "Segments", "Trajectories")

# Spellings of length units in exports (compared lower-case) -> softobs unit.
_UNIT_ALIASES = {
    "m": "m", "meter": "m", "meters": "m", "metre": "m", "metres": "m",
    "cm": "cm", "centimeter": "cm", "centimeters": "cm", "centimetre": "cm",
    "centimetres": "cm",
    "mm": "mm", "millimeter": "mm", "millimeters": "mm", "millimetre": "mm",
    "millimetres": "mm",
}

_NAN_TOKENS = ("nan", "-nan", "+nan")
_MAX_SHOWN = 30
_HEADER_SCAN_LINES = 60
# Motive column types, most preferred first, when one label has several position triples
# (a labelled marker and the rigid-body solver's ideal position of it, say).
_MOTIVE_TYPE_RANK = {"marker": 0, "rigid body marker": 1, "rigid body": 2}


# ---------------------------------------------------------------------------------------
# Small helpers
# ---------------------------------------------------------------------------------------
def _list(items: Sequence[str], limit: int = _MAX_SHOWN) -> str:
    shown = ", ".join(repr(s) for s in items[:limit])
    if len(items) > limit:
        shown += f", ... ({len(items)} in all)"
    return shown or "(none)"


def _strip_subject(label: str) -> str:
    """'Robot:Marker1' -> 'Marker1' (the part after the last ':')."""
    return label.rsplit(":", 1)[-1].strip()


def _canonical_unit(text: str | None) -> str | None:
    if text is None:
        return None
    return _UNIT_ALIASES.get(text.strip().lower())


def _numbers(cells: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """Float values of text cells (blank or NaN -> NaN) and a mask of bad (non-numeric,
    infinite) cells."""
    cells = list(cells)
    values = np.array(pd.to_numeric(pd.Series(cells, dtype=object), errors="coerce"),
                      dtype=float)
    bad = np.isinf(values)
    for i in np.flatnonzero(np.isnan(values)):  # blanks, NaN tokens and non-numbers
        text = str(cells[i]).strip()
        if text == "" or text.lower() in _NAN_TOKENS:
            continue
        try:
            values[i] = float(text)
        except ValueError:
            bad[i] = True
        else:
            bad[i] = not math.isfinite(values[i])
    return values, bad


def _parse_rows(path: str, lines: Sequence[str], first_line: int) -> list[list[str]]:
    """CSV cells of `lines` (the first of which is file line `first_line`)."""
    try:
        return [list(r) for r in csv.reader(lines)]
    except csv.Error as exc:
        raise DataError(
            f"{path}: near line {first_line}: cannot be parsed as CSV ({exc}); "
            "re-export the file as comma-separated text"
        ) from None


def _open_bytes(path: str, n: int | None = None) -> bytes:
    """The first `n` bytes of the file (all when None), with softobs's file errors."""
    try:
        with open(path, "rb") as fh:
            return fh.read() if n is None else fh.read(n)
    except FileNotFoundError:
        raise DataError(
            f"{path}: file not found (looked for {os.path.abspath(path)}); check the path"
        ) from None
    except IsADirectoryError:
        raise DataError(f"{path}: is a folder, not a log; give the log file") from None
    except OSError as exc:
        raise DataError(f"{path}: cannot read the file: {exc.strerror or exc}") from None


# ---------------------------------------------------------------------------------------
# Format detection
# ---------------------------------------------------------------------------------------
def _looks_c3d(head: bytes) -> bool:
    # Byte 1 of a C3D file is 0x50 ('P'); byte 0 is the parameter block number (2 as a
    # rule), never a printable character as in a text file.
    return len(head) >= 2 and head[1] == 0x50 and 1 <= head[0] < 0x20


def detect_format(path: str | os.PathLike[str]) -> str:
    """The format of a log file: ``'c3d'``, ``'motive'``, ``'vicon'`` or ``'softobs'``.

    A ``.c3d`` name or a C3D header (byte 1 is 0x50) is C3D; a first line starting with
    ``Format Version`` is a Motive export; a first line that is a Vicon section title
    (``Trajectories``, ``Devices``, ...) is a Vicon Nexus export; anything else is read as
    a softobs CSV log (gzip-compressed or not).

    Raises
    ------
    DataError
        When the file cannot be opened.
    """
    path = os.fspath(path)
    head = _open_bytes(path, 4096)
    if path.lower().endswith(".c3d") or _looks_c3d(head):
        return "c3d"
    if head[:2] == b"\x1f\x8b":
        try:
            with gzip.open(path, "rb") as fh:
                head = fh.read(4096)
        except (OSError, EOFError):
            return "softobs"  # read_log reports the corrupt gzip
    text = head.decode("utf-8-sig", errors="replace").replace("\r", "\n")
    first = next((ln for ln in text.split("\n") if ln.strip()), "")
    if first.lstrip().startswith("Format Version"):
        return "motive"
    cells = [c.strip().strip('"') for c in first.split(",")]
    if cells and cells[0] in VICON_SECTIONS and not any(cells[1:]):
        return "vicon"
    return "softobs"


# ---------------------------------------------------------------------------------------
# Marker map
# ---------------------------------------------------------------------------------------
def load_marker_map(
    marker_map: str | os.PathLike[str] | Mapping[str, object],
    marker_names: Sequence[str] | None = None,
) -> dict[str, str]:
    """The marker map: softobs marker name -> the export's marker label.

    Parameters
    ----------
    marker_map : str, os.PathLike or mapping
        A YAML file ``{markers: {m1: "Robot:Marker1", ...}}``, or the same as a dict
        (with or without the ``markers`` level).
    marker_names : sequence of str, optional
        The robot's marker names; an entry for any other name is an error.

    Returns
    -------
    dict of str to str
        Possibly a subset of the robot's markers: the others are matched by name.

    Raises
    ------
    DataError
        Naming the file and the key: an unreadable or malformed file, unknown keys, a
        label that is not a non-empty string, a marker the robot does not have, two
        markers mapped to one label.
    """
    if isinstance(marker_map, Mapping):
        src = "marker_map"
        doc: object = dict(marker_map)
        if isinstance(doc, dict) and set(doc) == {"markers"} and isinstance(
            doc["markers"], Mapping
        ):
            doc = dict(doc["markers"])
        entries = doc
        prefix = ""
    else:
        src = os.fspath(marker_map)
        raw = _open_bytes(src, int(limits.value("config_bytes")) + 1)
        if len(raw) > limits.value("config_bytes"):
            raise LimitError(limits.message("config_bytes", f"{src}: the marker map"))
        try:
            text = raw.decode("utf-8-sig")
            check_yaml_text(text, src)            # bounded: no alias bombs
            doc = yaml.safe_load(text)
        except UnicodeDecodeError:
            raise DataError(f"{src}: is not UTF-8 text; save the marker map as UTF-8 YAML"
                            ) from None
        except yaml.YAMLError as exc:
            mark = getattr(exc, "problem_mark", None)
            where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
            problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
            raise DataError(
                f"{src}: {where}not valid YAML ({problem}); expected a marker map like "
                "'markers: {m1: \"Robot:Marker1\", m2: \"Robot:Marker2\"}'"
            ) from None
        if not isinstance(doc, dict) or "markers" not in doc:
            raise DataError(
                f"{src}: expected a mapping with the key 'markers' (e.g. 'markers: "
                "{m1: \"Robot:Marker1\"}'), got "
                + (f"the keys {', '.join(map(str, doc))}" if isinstance(doc, dict)
                   else type(doc).__name__)
            )
        extra = [str(k) for k in doc if k != "markers"]
        if extra:
            raise DataError(
                f"{src}: unknown key(s) {', '.join(extra)}; a marker map has only 'markers'. "
                "Remove them"
            )
        entries = doc["markers"]
        prefix = "markers."
        if not isinstance(entries, dict):
            raise DataError(
                f"{src}: markers: expected a mapping of softobs marker names to the "
                f"export's labels (e.g. m1: \"Robot:Marker1\"), got {type(entries).__name__}"
            )
    if not isinstance(entries, dict):
        raise DataError(f"{src}: expected a mapping of marker names to labels")

    names = None if marker_names is None else tuple(marker_names)
    out: dict[str, str] = {}
    for key, label in entries.items():
        where = f"{src}: {prefix}{key}"
        if not isinstance(key, str) or not key.strip():
            raise DataError(f"{where}: marker names must be non-empty strings")
        if not isinstance(label, str) or not label.strip():
            raise DataError(
                f"{where}: expected the export's marker label as a non-empty string, got "
                f"{label!r}; quote it (e.g. {key}: \"Robot:Marker1\")"
            )
        if names is not None and key not in names:
            close = difflib.get_close_matches(key, names, n=1, cutoff=0.6)
            raise DataError(
                f"{where}: the robot has no marker {key!r} (its markers: "
                f"{', '.join(names) or '(none)'})"
                + (f"; did you mean {close[0]!r}?" if close else "")
                + " Fix the name or remove the entry"
            )
        out[key] = label.strip()
    seen: dict[str, str] = {}
    for key, label in out.items():
        if label in seen:
            raise DataError(
                f"{src}: {prefix}{seen[label]} and {prefix}{key} both map to {label!r}; "
                "each marker needs its own label"
            )
        seen[label] = key
    return out


# ---------------------------------------------------------------------------------------
# What a reader of an export hands over
# ---------------------------------------------------------------------------------------
@dataclass
class _Export:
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


def _check_time(path: str, t: np.ndarray, where: Sequence[str], what: str) -> None:
    if t.shape[0] < 2:
        raise DataError(
            f"{path}: only {t.shape[0]} frame(s); a log needs at least 2 samples"
        )
    nan = np.isnan(t)
    if nan.any():
        r = int(np.argmax(nan))
        raise DataError(
            f"{path}: {where[r]}, {what}: empty or NaN; every frame needs it. "
            "Fill it in or delete the line"
        )
    bad = ~(np.diff(t) > 0)
    if bad.any():
        r = int(np.argmax(bad)) + 1
        raise DataError(
            f"{path}: {where[r]}, {what}: time {t[r]:.9g} s is not after {t[r - 1]:.9g} s "
            f"on {where[r - 1]}; times must be strictly increasing. Delete the duplicated "
            "or out-of-order frame"
        )


class _Table:
    """The data lines[start:stop] (0-based) of an export, blank lines skipped; columns
    parsed on demand (only those asked for: exports can be wide)."""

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
        return len(self.where)

    def prefetch(self, js: Sequence[int]) -> None:
        """Parse the columns `js` (0-based) in one pass."""
        todo = sorted({j for j in js if j not in self._cache})
        if not todo or not self.where:
            return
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
        """Column j (0-based) as floats, NaN where blank; a DataError at the first bad
        cell naming its line and column."""
        self.prefetch([j])
        cells = self._cache.get(j, [])
        values, bad = _numbers(cells)
        if bad.any():
            r = int(np.argmax(bad))
            raise DataError(
                f"{self.path}: {self.where[r]}, column {j + 1} ({what}): "
                f"{str(cells[r]).strip()[:40]!r} is not a finite number; expected {expected}. "
                "Correct the cell" + (", or leave it empty for a missing sample" if gaps_ok
                                      else "")
            )
        return values


# ---------------------------------------------------------------------------------------
# OptiTrack Motive CSV
# ---------------------------------------------------------------------------------------
_MOTIVE_LAYOUT = (
    "line 1 'Format Version,...', a blank line, the Type, Name and ID lines, the "
    "Position/Rotation line, then 'Frame,Time (Seconds),X,Y,Z,...'"
)


def _read_motive(path: str) -> _Export:
    lines = read_log_text(path).split("\n")
    first = _parse_rows(path, lines[:1], 1)[0] if lines else []
    if not first or not first[0].strip().startswith("Format Version"):
        raise DataError(
            f"{path}: line 1: expected 'Format Version,...' (a Motive CSV export: "
            f"{_MOTIVE_LAYOUT}), got {lines[0][:60]!r}. Check --format"
        )
    meta = {
        first[i].strip(): (first[i + 1].strip() if i + 1 < len(first) else "")
        for i in range(0, len(first), 2)
    }
    axis_i = next(
        (
            i
            for i in range(1, min(len(lines), _HEADER_SCAN_LINES))
            if lines[i].split(",", 1)[0].strip().strip('"').lower() == "frame"
        ),
        None,
    )
    if axis_i is None:
        raise DataError(
            f"{path}: no 'Frame,Time (Seconds),X,Y,Z,...' line in its first "
            f"{_HEADER_SCAN_LINES} lines; expected a Motive CSV export ({_MOTIVE_LAYOUT}). "
            "Re-export from Motive as CSV with markers"
        )
    head_idx = [i for i in range(1, axis_i) if lines[i].strip()]
    head = dict(zip(head_idx, _parse_rows(path, [lines[i] for i in head_idx], 2), strict=True))
    axis = [c.strip() for c in _parse_rows(path, [lines[axis_i]], axis_i + 1)[0]]
    width = len(axis)

    def label_of(i: int) -> str:
        r = head[i]
        return r[1].strip() if len(r) > 1 and not r[0].strip() else ""

    by_label = {label_of(i).lower(): i for i in head_idx if label_of(i)}
    if "name" in by_label:
        name_i = by_label["name"]
        type_i = by_label.get("type")
    elif len(head_idx) >= 3:  # older exports: rows without the Type/Name/ID labels
        type_i, name_i = head_idx[0], head_idx[1]
    else:
        raise DataError(
            f"{path}: lines 2-{axis_i}: expected the Type, Name, ID and Position lines "
            f"above line {axis_i + 1} ({_MOTIVE_LAYOUT}); found {len(head_idx)} line(s). "
            "Re-export from Motive with the header"
        )
    comp_i = head_idx[-1]

    def cell(i: int | None, j: int) -> str:
        if i is None:
            return ""
        r = head[i]
        return r[j].strip() if j < len(r) else ""

    time_j = next((j for j, a in enumerate(axis) if a.lower().startswith("time")), None)
    if time_j is None:
        raise DataError(
            f"{path}: line {axis_i + 1}: no 'Time (Seconds)' column (found "
            f"{_list(axis[:8])}); re-export from Motive with the time column"
        )

    triples: dict[tuple[str, str], dict[str, int]] = {}
    for j, a in enumerate(axis):
        if a.upper() not in ("X", "Y", "Z") or cell(comp_i, j).lower() != "position":
            continue
        name = cell(name_i, j)
        if name:
            triples.setdefault((cell(type_i, j), name), {})[a.upper()] = j
    chosen: dict[str, tuple[str, dict[str, int]]] = {}
    for (typ, name), cols in triples.items():
        if len(cols) != 3:
            continue
        rank = _MOTIVE_TYPE_RANK.get(typ.lower(), 9)
        old = chosen.get(name)
        if old is None or rank < _MOTIVE_TYPE_RANK.get(old[0].lower(), 9):
            chosen[name] = (typ, cols)
    labels = list(chosen)

    raw_unit = meta.get("Length Units", "")
    unit = _canonical_unit(raw_unit) if raw_unit else None
    table = _Table(path, lines, axis_i + 1, len(lines), width, axis_i + 1)
    where = table.where
    t = table.values(time_j, axis[time_j], "a time in s", gaps_ok=False)
    _check_time(path, t, where, f"column {time_j + 1} ({axis[time_j]})")

    def load(label: str) -> np.ndarray:
        cols = chosen[label][1]
        return np.column_stack(
            [table.values(cols[a], f"{label} {a}", "a marker coordinate") for a in "XYZ"]
        )

    def prefetch(chosen_labels: Sequence[str]) -> None:
        table.prefetch([j for lb in chosen_labels for j in chosen[lb][1].values()])

    return _Export(
        path=path, kind="Motive export", labels=labels,
        label_place=f"line {name_i + 1}", time=t, where=where, loader=load,
        prefetch=prefetch,
        units=dict.fromkeys(labels, unit), unit_text=dict.fromkeys(labels, raw_unit),
        unit_place="line 1, 'Length Units'",
        quiet={lb for lb, (typ, _) in chosen.items() if typ.lower() not in ("marker", "")},
    )


# ---------------------------------------------------------------------------------------
# Vicon Nexus CSV
# ---------------------------------------------------------------------------------------
def _section_title(line: str) -> str | None:
    cells = [c.strip().strip('"') for c in line.split(",")]
    if cells and cells[0] in VICON_SECTIONS and not any(cells[1:]):
        return cells[0]
    return None


def _read_vicon(path: str) -> _Export:
    lines = read_log_text(path).split("\n")
    titles = {i: s for i, ln in enumerate(lines) if (s := _section_title(ln))}
    traj = next((i for i, s in titles.items() if s == "Trajectories"), None)
    if traj is None:
        found = ", ".join(f"{s!r} (line {i + 1})" for i, s in titles.items())
        raise DataError(
            f"{path}: no 'Trajectories' section (found {found or 'no Vicon section'}); "
            "expected a Vicon Nexus CSV export with a line 'Trajectories', the frame rate, "
            "the marker labels, 'Frame,Sub Frame,X,Y,Z,...' and the units. Export the "
            "trajectories from Nexus, or check --format"
        )
    if traj + 4 >= len(lines):
        raise DataError(
            f"{path}: the 'Trajectories' section (line {traj + 1}) ends before its header "
            "(frame rate, labels, 'Frame,Sub Frame,X,Y,Z,...', units); re-export the file"
        )
    rate_cells = _parse_rows(path, [lines[traj + 1]], traj + 2)[0]
    rate_text = rate_cells[0].strip() if rate_cells else ""
    rate = _numbers([rate_text])[0][0]
    if not (math.isfinite(rate) and rate > 0):
        raise DataError(
            f"{path}: line {traj + 2}: expected the trajectories' frame rate in Hz under "
            f"'Trajectories' (e.g. 100), got {rate_text!r}. Re-export, or write the rate"
        )
    names, axis = _parse_rows(path, lines[traj + 2 : traj + 4], traj + 3)
    axis = [c.strip() for c in axis]
    if len(axis) < 2 or axis[0].lower() != "frame" or axis[1].lower() != "sub frame":
        raise DataError(
            f"{path}: line {traj + 4}: expected 'Frame,Sub Frame,X,Y,Z,...' under the "
            f"labels of the 'Trajectories' section, got {lines[traj + 3][:60]!r}; re-export "
            "the file"
        )
    width = len(axis)
    start = traj + 4
    units_row: list[str] = []
    ucells = _parse_rows(path, [lines[start]], start + 1)[0]
    if (
        len(ucells) >= 3
        and not any(c.strip() for c in ucells[:2])
        and any(c.strip() and math.isnan(_numbers([c])[0][0]) for c in ucells[2:])
    ):
        units_row = [c.strip() for c in ucells]
        start += 1
    stop = next((i for i in range(start, len(lines)) if not lines[i].strip()), len(lines))

    labels: list[str] = []
    cols: dict[str, int] = {}
    for j in range(2, width):
        name = names[j].strip() if j < len(names) else ""
        if name and [a.upper() for a in axis[j : j + 3]] == ["X", "Y", "Z"]:
            if name in cols:
                raise DataError(
                    f"{path}: line {traj + 3}: the label {name!r} appears twice (columns "
                    f"{cols[name] + 1} and {j + 1}); rename one in Nexus and re-export"
                )
            labels.append(name)
            cols[name] = j
    unit_text = {
        lb: (units_row[cols[lb]] if cols[lb] < len(units_row) else "") for lb in labels
    }
    units = {lb: _canonical_unit(u) if u else "mm" for lb, u in unit_text.items()}

    table = _Table(path, lines, start, stop, width, traj + 4)
    where = table.where
    table.prefetch([0, 1])
    frame = table.values(0, "Frame", "a frame number", gaps_ok=False)
    sub = table.values(1, "Sub Frame", "a sub-frame number")
    nonzero = ~np.isnan(sub) & (sub != 0)
    if nonzero.any():
        r = int(np.argmax(nonzero))
        raise DataError(
            f"{path}: {where[r]}, column 2 (Sub Frame): {sub[r]:g}; the Trajectories "
            "section has one line per frame (Sub Frame 0). Re-export the trajectories at "
            "their own rate"
        )
    t = (frame - 1.0) / rate
    _check_time(path, t, where, "column 1 (Frame)")

    def load(label: str) -> np.ndarray:
        j = cols[label]
        return np.column_stack(
            [table.values(j + a, f"{label} {'XYZ'[a]}", "a marker coordinate")
             for a in range(3)]
        )

    def prefetch(chosen_labels: Sequence[str]) -> None:
        table.prefetch([cols[lb] + a for lb in chosen_labels for a in range(3)])

    return _Export(
        path=path, kind="Vicon Nexus export", labels=labels,
        label_place=f"line {traj + 3}", time=t, where=where, loader=load,
        prefetch=prefetch, units=units,
        unit_text=unit_text,
        unit_place=f"line {traj + 5} (units)" if units_row else "no units line: mm assumed",
    )


# ---------------------------------------------------------------------------------------
# C3D
# ---------------------------------------------------------------------------------------
def _c3d_strings(reader: object, key: str) -> list[str]:
    param = reader.get(key)  # type: ignore[attr-defined]
    if param is None:
        return []
    try:
        arr = param.string_array
    except Exception:  # noqa: BLE001 - a damaged parameter: treat as absent
        return []
    return [str(s).strip() for s in np.ravel(arr)]


def _read_c3d(path: str) -> _Export:
    try:
        import c3d  # noqa: PLC0415 - optional at import time of softobs
    except ImportError:
        raise DataError(
            f"{path}: reading C3D files needs the 'c3d' package; install it with "
            "'pip install c3d' (or reinstall softobs)"
        ) from None
    if not _looks_c3d(_open_bytes(path, 512)):
        raise DataError(
            f"{path}: not a C3D file (byte 2 of a C3D file is 0x50, 'P'); check the file, "
            "or --format"
        )
    limits.check("input_bytes", os.path.getsize(path), f"{path}: the file")
    caught: list[_warnings.WarningMessage] = []
    try:
        with open(path, "rb") as fh, _warnings.catch_warnings(record=True) as caught:
            _warnings.simplefilter("always")
            reader = c3d.Reader(fh)
            n_points = int(reader.point_used)
            rate = float(reader.point_rate)
            n_expected = int(reader.frame_count)
            labels_all: list[str] = []
            for suffix in ("", *(str(k) for k in range(2, 100))):
                more = _c3d_strings(reader, f"POINT:LABELS{suffix}")
                if not more and suffix:
                    break
                labels_all += more
            units_param = reader.get("POINT:UNITS")
            unit_raw = units_param.string_value.strip() if units_param is not None else ""
            frames: list[int] = []
            blocks: list[np.ndarray] = []
            for frame_no, points, _analog in reader.read_frames(copy=False):
                blocks.append(np.array(points[:, :4], dtype=float))
                frames.append(int(frame_no))
    except DataError:
        raise
    except Exception as exc:  # noqa: BLE001 - the library raises anything on bad bytes
        raise DataError(
            f"{path}: cannot be read as a C3D file ({type(exc).__name__}: {exc}); the file "
            "is damaged or not C3D. Re-export it"
        ) from None
    truncated = [w for w in caught if "end of file" in str(w.message).lower()]
    if truncated or len(frames) < n_expected:
        raise DataError(
            f"{path}: the header announces {n_expected} frames but only {len(frames)} could "
            "be read; the file is truncated. Re-export or re-copy it"
        )
    if not (math.isfinite(rate) and rate > 0):
        raise DataError(
            f"{path}: POINT:RATE is {rate!r}; expected the frame rate in Hz (> 0). "
            "Re-export the file"
        )
    data = np.stack(blocks) if blocks else np.empty((0, n_points, 4))
    labels = labels_all[:n_points] + [
        f"(unlabelled point {k + 1})" for k in range(len(labels_all), n_points)
    ]
    dupes = sorted({lb for lb in labels if labels.count(lb) > 1})
    if dupes:
        # Keep the first; a duplicated label cannot be mapped unambiguously.
        seen: set[str] = set()
        keep = []
        for k, lb in enumerate(labels):
            if lb not in seen:
                seen.add(lb)
                keep.append(k)
        warn = [f"{path}: POINT:LABELS has duplicated label(s) {_list(dupes)}; the first "
                "point of each is used"]
    else:
        keep, warn = list(range(len(labels))), []
    index = {labels[k]: k for k in keep}
    t = (np.asarray(frames, dtype=float) - 1.0) / rate
    where = [f"frame {f}" for f in frames]
    _check_time(path, t, where, "frame number")
    unit = _canonical_unit(unit_raw) if unit_raw else "mm"

    def load(label: str) -> np.ndarray:
        k = index[label]
        xyz = data[:, k, :3].copy()
        xyz[data[:, k, 3] < 0] = np.nan
        return xyz

    return _Export(
        path=path, kind="C3D file", labels=[labels[k] for k in keep],
        label_place="POINT:LABELS", time=t, where=where, loader=load,
        prefetch=lambda _labels: None,
        units=dict.fromkeys(index, unit), unit_text=dict.fromkeys(index, unit_raw),
        unit_place="POINT:UNITS" if unit_raw else "no POINT:UNITS: mm assumed",
        warnings=warn,
    )


# ---------------------------------------------------------------------------------------
# Matching the robot's markers to the export's labels
# ---------------------------------------------------------------------------------------
def _resolve(
    exp: _Export, names: Sequence[str], mapping: Mapping[str, str], map_src: str | None
) -> dict[str, str]:
    labels = exp.labels
    found = f"Labels found ({exp.label_place}): {_list(labels)}"
    out: dict[str, str] = {}
    for m in names:
        if m in mapping:
            want = mapping[m]
            hit = [lb for lb in labels if lb == want] or [
                lb for lb in labels if lb.lower() == want.lower()
            ]
            if len(hit) != 1:
                close = difflib.get_close_matches(want, labels, n=1, cutoff=0.6)
                raise DataError(
                    f"{exp.path}: the marker map {map_src} gives {want!r} for the marker "
                    f"{m!r}, but the {exp.kind} has no such label. {found}."
                    + (f" Did you mean {close[0]!r}?" if close else "")
                    + f" Correct markers.{m} in the map"
                )
            out[m] = hit[0]
            continue
        hit = [lb for lb in labels if lb.lower() == m.lower()] or [
            lb for lb in labels if _strip_subject(lb).lower() == m.lower()
        ]
        if len(hit) > 1:
            raise DataError(
                f"{exp.path}: the robot's marker {m!r} matches several labels of the "
                f"{exp.kind}: {_list(hit)}. Say which with a marker map "
                f"(--marker-map MAP.yaml with 'markers: {{{m}: \"{hit[0]}\"}}')"
            )
        if not hit:
            close = difflib.get_close_matches(
                m.lower(), [_strip_subject(lb).lower() for lb in labels], n=1, cutoff=0.6
            )
            raise DataError(
                f"{exp.path}: no label of the {exp.kind} matches the robot's marker {m!r} "
                f"(expected {m!r} or '<Subject>:{m}', any case). {found}."
                + (f" Close: {close[0]!r}." if close else "")
                + " Map the robot's markers to these labels with --marker-map MAP.yaml "
                f"('markers: {{{m}: \"<label>\"}}')"
                + (f", or add {m} to {map_src}" if map_src else "")
            )
        out[m] = hit[0]
    by_label: dict[str, str] = {}
    for m, lb in out.items():
        if lb in by_label:
            raise DataError(
                f"{exp.path}: the robot's markers {by_label[lb]!r} and {m!r} both read the "
                f"label {lb!r}; give each its own label with a marker map"
            )
        by_label[lb] = m
    return out


# ---------------------------------------------------------------------------------------
# The public reader
# ---------------------------------------------------------------------------------------
_READERS = {"motive": _read_motive, "vicon": _read_vicon, "c3d": _read_c3d}


def read_any(
    path: str | os.PathLike[str],
    marker_names: Sequence[str],
    *,
    fmt: str = "auto",
    marker_map: str | os.PathLike[str] | Mapping[str, object] | None = None,
    pressure_path: str | os.PathLike[str] | None = None,
    pressure_unit: str = "psi",
    marker_unit: str | None = None,
    hold_pressure: bool = False,
) -> Log:
    """Read a softobs log or a Motive, Vicon Nexus or C3D export into a :class:`Log`.

    Parameters
    ----------
    path : str or os.PathLike
        The log or export.
    marker_names : sequence of str
        The robot's marker names, in the order wanted on the second axis of
        :attr:`Log.markers`.
    fmt : {'auto', 'softobs', 'motive', 'vicon', 'c3d'}, optional
        The file's format; ``'auto'`` uses :func:`detect_format`.
    marker_map : str, os.PathLike or mapping, optional
        Marker map (see :func:`load_marker_map`): softobs marker name -> export label
        (for a softobs log: -> the column prefix, ``tip`` for ``tip_x``...). Markers not
        in it are matched by name.
    pressure_path : str or os.PathLike, optional
        Separate pressure file (``time``, ``pressure``); required for exports, which have
        no pressure. Interpolated onto the marker times, never extrapolated.
    pressure_unit : {'psi', 'kPa', 'Pa'}, optional
        Unit of the pressure column.
    marker_unit : {'m', 'cm', 'mm'}, optional
        Unit of the marker positions. Default: the unit the export declares (Motive's
        ``Length Units``, Vicon's units line, C3D's ``POINT:UNITS``), and m for a softobs
        log. Given, it overrides the declared unit (with a warning when they differ).
    hold_pressure : bool, optional
        Hold the pressure file's first/last value outside its time range.

    Returns
    -------
    Log
        Time (T,) s, pressure (T,) Pa, markers (T, n_markers, 3) m with NaN where missing.
        ``path`` is the export; ``warnings`` lists ignored labels, unit overrides and
        markers with no valid sample.

    Raises
    ------
    DataError
        For an unknown format or unit, an unreadable or malformed file or marker map, a
        missing pressure file, a robot marker without a label (or with several), a map
        label the export does not have, non-numeric cells, bad times, a unit the export
        does not declare (Motive without ``Length Units``: pass ``marker_unit``), a
        marker scale that suggests the wrong unit, or marker times outside the pressure
        file's range.
    """
    path = os.fspath(path)
    if fmt not in FORMATS:
        raise DataError(
            f"unknown log format {fmt!r}; expected one of {', '.join(FORMATS)} (--format)"
        )
    names = check_marker_names(marker_names, "marker_names")
    p_unit = lookup_unit(PRESSURE_UNITS, pressure_unit, "pressure", "--pressure-unit")
    p_factor = pressure_factor(pressure_unit)
    override = None
    if marker_unit is not None:
        override = lookup_unit(LENGTH_UNITS, marker_unit, "marker", "--marker-unit")
    mapping: dict[str, str] = {}
    map_src = None
    if marker_map is not None:
        mapping = load_marker_map(marker_map, names)
        map_src = "marker_map" if isinstance(marker_map, Mapping) else os.fspath(marker_map)

    kind = detect_format(path) if fmt == "auto" else fmt
    if kind == "softobs":
        cols = [mapping.get(m, m) for m in names]
        log = read_log(
            path, cols, pressure_path=pressure_path, pressure_unit=pressure_unit,
            marker_unit=override or "m", hold_pressure=hold_pressure,
        )
        return dataclasses.replace(log, marker_names=names) if mapping else log

    exp = _READERS[kind](path)
    if pressure_path is None:
        raise DataError(
            f"{path}: a {exp.kind} has no pressure; give the pressure file (time, pressure) "
            "with --pressure P.csv"
        )
    chosen = _resolve(exp, names, mapping, map_src)
    warnings = list(exp.warnings)

    n = exp.time.shape[0]
    markers = np.empty((n, len(names), 3))
    exp.prefetch([chosen[m] for m in names])
    shown_unit = override
    warned_override = False
    for k, m in enumerate(names):
        label = chosen[m]
        declared = exp.units.get(label)
        text = exp.unit_text.get(label, "")
        if override is None:
            if declared is None:
                if text:
                    raise DataError(
                        f"{exp.path}: {exp.unit_place}: unknown length unit {text!r} for "
                        f"{label!r}; softobs reads m, cm and mm. Re-export in mm or m, or "
                        "pass --marker-unit m|cm|mm if you know the unit"
                    )
                raise DataError(
                    f"{exp.path}: the {exp.kind} does not say its length unit (line 1 has no "
                    "'Length Units'); pass --marker-unit m|cm|mm, or re-export with "
                    "Length Units set"
                )
            unit = declared
        else:
            unit = override
            if declared is not None and declared != override and not warned_override:
                warned_override = True
                warnings.append(
                    f"{exp.path}: --marker-unit {override} overrides the unit the file "
                    f"declares ({exp.unit_place}: {text or declared})"
                )
        shown_unit = shown_unit or unit
        markers[:, k, :] = exp.loader(label) * length_factor(unit)
    markers[np.isnan(markers).any(axis=2)] = np.nan
    check_marker_range(path, markers, shown_unit or "m")
    for k, m in enumerate(names):
        if np.isnan(markers[:, k, 0]).all():
            warnings.append(
                f"{path}: marker {m!r} ({chosen[m]!r}) has no valid sample (all gaps)"
            )
    used = set(chosen.values())
    unused = [
        lb for lb in exp.labels
        if lb not in used and lb not in exp.quiet and not re.match(r"(?i)unlabell?ed", lb)
    ]
    if unused:
        warnings.append(f"{path}: labels not used (not mapped to a robot marker): "
                        f"{_list(unused, 10)}")

    pressure_pa = pressure_from_file(
        os.fspath(pressure_path), exp.time, path, p_unit, p_factor, hold_pressure
    )
    log = log_from_arrays(exp.time, pressure_pa, markers, names)
    return dataclasses.replace(log, path=path, warnings=tuple(warnings))

