"""C3D files, read with the pure-Python ``c3d`` package.

``POINT:LABELS`` (and ``LABELS2``...) name the points, ``POINT:UNITS`` gives the unit
(``mm`` when absent, as the C3D standard says), ``POINT:RATE`` the frame rate; the time is
``(frame - 1) / rate`` with the file's frame numbers (the first is the header's first
frame). A point whose residual is negative is missing at that frame.
"""

from __future__ import annotations

import math
import os
import warnings as _warnings

import numpy as np

from softobs import limits
from softobs.errors import DataError
from softobs.io.readers.common import Export, canonical_unit, list_items
from softobs.io.readers.detect import looks_c3d
from softobs.io.text import check_time, read_bytes


def _c3d_strings(reader: object, key: str) -> list[str]:
    param = reader.get(key)  # type: ignore[attr-defined]
    if param is None:
        return []
    try:
        arr = param.string_array
    except Exception:  # noqa: BLE001 - a damaged parameter: treat as absent
        return []
    return [str(s).strip() for s in np.ravel(arr)]


def read_c3d(path: str) -> Export:
    """Read a C3D file into an :class:`Export`.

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
        For a damaged, truncated or non-C3D file, a bad frame rate or bad times.
    """
    try:
        import c3d  # noqa: PLC0415 - optional at import time of softobs
    except ImportError:
        raise DataError(
            f"{path}: reading C3D files needs the 'c3d' package; install it with "
            "'pip install c3d' (or reinstall softobs)"
        ) from None
    if not looks_c3d(read_bytes(path, 512)):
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
        warn = [f"{path}: POINT:LABELS has duplicated label(s) {list_items(dupes)}; the first "
                "point of each is used"]
    else:
        keep, warn = list(range(len(labels))), []
    index = {labels[k]: k for k in keep}
    t = (np.asarray(frames, dtype=float) - 1.0) / rate
    where = [f"frame {f}" for f in frames]
    check_time(path, t, where.__getitem__, "frame number")
    unit = canonical_unit(unit_raw) if unit_raw else "mm"

    def load(label: str) -> np.ndarray:
        k = index[label]
        xyz = data[:, k, :3].copy()
        xyz[data[:, k, 3] < 0] = np.nan
        return xyz

    return Export(
        path=path, kind="C3D file", labels=[labels[k] for k in keep],
        label_place="POINT:LABELS", time=t, where=where, loader=load,
        prefetch=lambda _labels: None,
        units=dict.fromkeys(index, unit), unit_text=dict.fromkeys(index, unit_raw),
        unit_place="POINT:UNITS" if unit_raw else "no POINT:UNITS: mm assumed",
        warnings=warn,
    )
