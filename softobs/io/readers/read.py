"""The public reader: :func:`read_any` reads a softobs log or any export into a Log."""

from __future__ import annotations

import dataclasses
import os
import re
from collections.abc import Mapping, Sequence

import numpy as np

from softobs.errors import DataError
from softobs.io.logs import (
    Log,
    check_marker_names,
    check_marker_range,
    length_factor,
    log_from_arrays,
    lookup_unit,
    pressure_factor,
    pressure_from_file,
)
from softobs.io.readers.c3d import read_c3d
from softobs.io.readers.common import list_items
from softobs.io.readers.detect import FORMATS, detect_format
from softobs.io.readers.markermap import load_marker_map, resolve_markers
from softobs.io.readers.motive import read_motive
from softobs.io.readers.softobs_log import read_softobs
from softobs.io.readers.vicon import read_vicon
from softobs.io.text import check_file
from softobs.units import LENGTH_UNITS, PRESSURE_UNITS

_READERS = {"motive": read_motive, "vicon": read_vicon, "c3d": read_c3d}


def check_inputs(
    path: str | os.PathLike[str] | None,
    *,
    marker_map: str | os.PathLike[str] | Mapping[str, object] | None = None,
    pressure_path: str | os.PathLike[str] | None = None,
) -> None:
    """Refuse a missing or unreadable file among those :func:`read_any` would read.

    The marker map, the log (None: not checked) and the pressure file, in the order
    :func:`read_any` reads them, with its messages; none is opened. A command can so
    refuse a typo in a path before it spends a second on the model and tables.

    Raises
    ------
    DataError
        The first file that is missing, a folder, a device or not readable, or a log
        that is a pipe.
    """
    if marker_map is not None and not isinstance(marker_map, Mapping):
        check_file(os.fspath(marker_map))
    if path is not None:
        check_file(os.fspath(path), stream_ok=False)          # read more than once
    if pressure_path is not None:
        check_file(os.fspath(pressure_path))


def input_files(logs, *, marker_map=None, pressure_path=None, tables_path=None,
                configs=()) -> list[str]:
    """Return the files a run reads that are there (links and pipes too), in one order.

    The logs, the pressure file, the tables file, the marker map (a path, not a
    mapping) and the configs' files: what ``--force`` must never delete with an old
    results folder, and (the regular files among them) what ``manifest.json`` hashes.

    Parameters
    ----------
    logs : sequence of str or path-like
    marker_map, pressure_path, tables_path : str, path-like or None, optional
    configs : sequence of str or path-like, optional
        The robot and observer configs' files (a name that is not a file is left out).

    Returns
    -------
    list of str
    """
    given = (*logs, pressure_path, tables_path, marker_map, *configs)
    return [os.fspath(p) for p in given if p is not None and not isinstance(p, Mapping)
            and os.fspath(p) and os.path.lexists(p)]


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

    check_file(os.fspath(path), stream_ok=False)   # after the marker map: check_inputs' order
    kind = detect_format(path) if fmt == "auto" else fmt
    if kind == "softobs":
        return read_softobs(path, names, mapping, pressure_path=pressure_path,
                            pressure_unit=pressure_unit, marker_unit=override or "m",
                            hold_pressure=hold_pressure)

    exp = _READERS[kind](path)
    if pressure_path is None:
        raise DataError(
            f"{path}: a {exp.kind} has no pressure; give the pressure file (time, pressure) "
            "with --pressure P.csv"
        )
    chosen = resolve_markers(exp, names, mapping, map_src)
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
                        f"{list_items(unused, 10)}")

    pressure_pa = pressure_from_file(
        os.fspath(pressure_path), exp.time, path, p_unit, p_factor, hold_pressure
    )
    log = log_from_arrays(exp.time, pressure_pa, markers, names)
    return dataclasses.replace(log, path=path, warnings=tuple(warnings))
