"""Vicon Nexus CSV exports.

The ``Trajectories`` section (which may follow a ``Devices`` or other section) has the
frame rate on the next line, the marker labels, ``Frame,Sub Frame,X,Y,Z,...``, a units
line (``mm``), then one line per frame, up to a blank line. The time is
``(Frame - 1) / rate``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from softobs.errors import DataError
from softobs.io.logs import read_log_text
from softobs.io.readers.common import Export, Table, canonical_unit, parse_rows
from softobs.io.readers.detect import section_title
from softobs.io.text import check_time, numbers


def read_vicon(path: str) -> Export:
    """Read the Trajectories section of a Vicon Nexus CSV export into an :class:`Export`.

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
        For a missing section, a bad frame rate, header or cells.
    """
    lines = read_log_text(path).split("\n")
    titles = {i: s for i, ln in enumerate(lines) if (s := section_title(ln))}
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
    rate_cells = parse_rows(path, [lines[traj + 1]], traj + 2)[0]
    rate_text = rate_cells[0].strip() if rate_cells else ""
    rate = numbers([rate_text])[0][0]
    if not (math.isfinite(rate) and rate > 0):
        raise DataError(
            f"{path}: line {traj + 2}: expected the trajectories' frame rate in Hz under "
            f"'Trajectories' (e.g. 100), got {rate_text!r}. Re-export, or write the rate"
        )
    names, axis = parse_rows(path, lines[traj + 2 : traj + 4], traj + 3)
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
    ucells = parse_rows(path, [lines[start]], start + 1)[0]
    if (
        len(ucells) >= 3
        and not any(c.strip() for c in ucells[:2])
        and any(c.strip() and math.isnan(numbers([c])[0][0]) for c in ucells[2:])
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
    units = {lb: canonical_unit(u) if u else "mm" for lb, u in unit_text.items()}

    table = Table(path, lines, start, stop, width, traj + 4)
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
    check_time(path, t, where.__getitem__, "column 1 (Frame)")

    def load(label: str) -> np.ndarray:
        j = cols[label]
        return np.column_stack(
            [table.values(j + a, f"{label} {'XYZ'[a]}", "a marker coordinate")
             for a in range(3)]
        )

    def prefetch(chosen_labels: Sequence[str]) -> None:
        table.prefetch([cols[lb] + a for lb in chosen_labels for a in range(3)])

    return Export(
        path=path, kind="Vicon Nexus export", labels=labels,
        label_place=f"line {traj + 3}", time=t, where=where, loader=load,
        prefetch=prefetch, units=units,
        unit_text=unit_text,
        unit_place=f"line {traj + 5} (units)" if units_row else "no units line: mm assumed",
    )
