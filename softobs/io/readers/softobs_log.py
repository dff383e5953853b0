"""softobs CSV logs (``time``, ``pressure``, ``<m>_x``...), through the marker map.

The parsing and validation are :func:`softobs.io.logs.read_log`'s; this module only
renames the marker columns the map points at to the robot's marker names.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping, Sequence

from softobs.io.logs import Log, read_log


def read_softobs(path: str, names: Sequence[str], mapping: Mapping[str, str], *,
                 pressure_path: str | os.PathLike[str] | None, pressure_unit: str,
                 marker_unit: str, hold_pressure: bool) -> Log:
    """Read a softobs log whose marker columns may carry other prefixes (the map's).

    Parameters
    ----------
    path : str
        The log.
    names : sequence of str
        The robot's marker names.
    mapping : mapping of str to str
        Marker name -> column prefix (``tip`` for ``tip_x``...); names not in it are
        their own prefix.
    pressure_path : str or os.PathLike, optional
        A separate pressure file.
    pressure_unit : str
        Unit of the pressure column.
    marker_unit : str
        Unit of the marker columns.
    hold_pressure : bool
        Hold the pressure file's first/last value outside its time range.

    Returns
    -------
    Log
        With ``marker_names`` the robot's names.
    """
    cols = [mapping.get(m, m) for m in names]
    log = read_log(path, cols, pressure_path=pressure_path, pressure_unit=pressure_unit,
                   marker_unit=marker_unit, hold_pressure=hold_pressure)
    return dataclasses.replace(log, marker_names=tuple(names)) if mapping else log
