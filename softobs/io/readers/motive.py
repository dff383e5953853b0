"""OptiTrack Motive CSV exports.

Line 1 is ``Format Version,...`` with key/value pairs (``Length Units`` gives the unit),
then a blank line, the ``Type``, ``Name`` and ``ID`` lines (``Parent`` too in some
versions), the ``Position`` / ``Rotation`` line and the ``Frame,Time (Seconds),X,Y,Z,...``
line; then one line per frame. The time is the ``Time (Seconds)`` column.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from softobs.errors import DataError
from softobs.io.logs import read_log_text
from softobs.io.readers.common import Export, Table, canonical_unit, list_items, parse_rows
from softobs.io.text import check_time

_HEADER_SCAN_LINES = 60
# Motive column types, most preferred first, when one label has several position triples
# (a labelled marker and the rigid-body solver's ideal position of it, say).
_MOTIVE_TYPE_RANK = {"marker": 0, "rigid body marker": 1, "rigid body": 2}

_MOTIVE_LAYOUT = (
    "line 1 'Format Version,...', a blank line, the Type, Name and ID lines, the "
    "Position/Rotation line, then 'Frame,Time (Seconds),X,Y,Z,...'"
)


def read_motive(path: str) -> Export:
    """Read an OptiTrack Motive CSV export into an :class:`Export`.

    Parameters
    ----------
    path : str
        The file.

    Returns
    -------
    Export

    Raises
    ------
    DataError
        For a header that is not Motive's, no time column or bad cells.
    """
    lines = read_log_text(path).split("\n")
    first = parse_rows(path, lines[:1], 1)[0] if lines else []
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
    head = dict(zip(head_idx, parse_rows(path, [lines[i] for i in head_idx], 2), strict=True))
    axis = [c.strip() for c in parse_rows(path, [lines[axis_i]], axis_i + 1)[0]]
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
            f"{list_items(axis[:8])}); re-export from Motive with the time column"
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
    unit = canonical_unit(raw_unit) if raw_unit else None
    table = Table(path, lines, axis_i + 1, len(lines), width, axis_i + 1)
    where = table.where
    t = table.values(time_j, axis[time_j], "a time in s", gaps_ok=False)
    check_time(path, t, where.__getitem__, f"column {time_j + 1} ({axis[time_j]})")

    def load(label: str) -> np.ndarray:
        cols = chosen[label][1]
        return np.column_stack(
            [table.values(cols[a], f"{label} {a}", "a marker coordinate") for a in "XYZ"]
        )

    def prefetch(chosen_labels: Sequence[str]) -> None:
        table.prefetch([j for lb in chosen_labels for j in chosen[lb][1].values()])

    return Export(
        path=path, kind="Motive export", labels=labels,
        label_place=f"line {name_i + 1}", time=t, where=where, loader=load,
        prefetch=prefetch,
        units=dict.fromkeys(labels, unit), unit_text=dict.fromkeys(labels, raw_unit),
        unit_place="line 1, 'Length Units'",
        quiet={lb for lb, (typ, _) in chosen.items() if typ.lower() not in ("marker", "")},
    )
