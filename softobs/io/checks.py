"""Warnings about a log and its estimate: things a user should know, not errors.

Each is one line naming the file; ``softobs estimate`` prints them on stderr and counts
them in ``summary.json``.
"""

from __future__ import annotations

import warnings

import numpy as np

from softobs.series import true_runs
from softobs.units import LENGTH_UNITS, PSI

#: a marker gap longer than this (s) is reported
LONG_GAP_S = 0.5
#: measured samples whose marker rows have a condition number above this are reported
POOR_COND = 1e4


def pressure_warnings(log, tables) -> list[str]:
    """Warn of the pressure outside the operating range: the nearest subsystem is used there."""
    out = []
    dt = np.diff(log.time, append=log.time[-1])
    lo, hi = tables.pressures[0], tables.pressures[-1]
    total = log.time[-1] - log.time[0]
    for mask, side, ref in ((log.pressure < lo, "below", lo), (log.pressure > hi, "above", hi)):
        if mask.any():
            far = np.max(np.abs(log.pressure[mask] - ref)) / PSI
            out.append(f"{log.path}: pressure {side} the operating range ({ref / PSI:g} psi) "
                       f"for {dt[mask].sum():.2f} s of {total:.2f} s, by up to {far:.3g} psi; "
                       f"the nearest subsystem is used there")
    return out


def gap_warnings(log) -> list[str]:
    """Markers missing for longer than LONG_GAP_S."""
    out = []
    missing = np.isnan(log.markers).any(axis=2)
    for i, name in enumerate(log.marker_names):
        gaps = [(a, b) for a, b in true_runs(missing[:, i])
                if log.time[b - 1] - log.time[a] >= LONG_GAP_S]
        if gaps:
            longest = max(log.time[b - 1] - log.time[a] for a, b in gaps)
            a0 = gaps[0][0]
            out.append(f"{log.path}: marker {name} missing for more than {LONG_GAP_S:g} s "
                       f"{len(gaps)} time(s), the longest {longest:.2f} s (first at "
                       f"t = {log.time[a0]:.3f} s)")
    return out


def estimate_warnings(log, est) -> list[str]:
    """Warn of the samples the markers could not determine, and poorly conditioned ones."""
    out = []
    un = ~est.measured
    if un.any():
        runs = true_runs(un)
        out.append(f"{log.path}: the markers left could not determine q at {int(un.sum())} "
                   f"sample(s) in {len(runs)} stretch(es) (first at t = "
                   f"{log.time[runs[0][0]]:.3f} s); the observer ran without correction there "
                   f"(measured = 0)")
    poor = est.measured & (est.cond > POOR_COND)
    if poor.any():
        out.append(f"{log.path}: the measurement is poorly conditioned (cond > {POOR_COND:g}) "
                   f"at {int(poor.sum())} sample(s), worst {est.cond[poor].max():.3g}: markers "
                   f"missing there leave q barely determined")
    return out


def _median_spacing(Y) -> float:
    """Median distance between two markers of a sample (m): a size no frame changes."""
    iu = np.triu_indices(Y.shape[1], 1)
    d = np.linalg.norm(Y[:, iu[0]] - Y[:, iu[1]], axis=2)
    d = d[np.isfinite(d)]
    return float(np.median(d)) if d.size else float("nan")


def check_marker_scale(log, tables, marker_unit: str) -> None:
    """DataError when the markers are far larger or smaller than this robot's.

    Compares the median distance between the logged markers with the robot's own at its
    operating points (a distance between markers, so the check holds in any frame: a
    tracker's too); a ratio beyond 20 in either direction is a unit error (the reader's
    generic range check cannot know the robot's size).
    """
    from softobs.errors import DataError

    Y = np.asarray(log.markers, dtype=float)
    if Y.shape[1] < 2:
        return
    Y = Y[np.unique(np.linspace(0, Y.shape[0] - 1, min(Y.shape[0], 2000)).astype(int))]
    y = _median_spacing(Y)
    if not np.isfinite(y):
        return
    ref = _median_spacing(tables.y.reshape(tables.n_points, -1, 3))
    ratio = y / ref
    if 1 / 20 < ratio < 20:
        check_each_marker_scale(log, tables, marker_unit)
        return
    to_m = LENGTH_UNITS
    raw = ratio / to_m[marker_unit]            # the ratio if the numbers were metres
    best = min(to_m, key=lambda u: abs(np.log(raw * to_m[u])))
    raise DataError(f"{log.path}: the markers are {ratio:.3g} times this robot's size (median "
                    f"distance between markers {y:.3g} m, the robot's {ref:.3g} m) "
                    f"with --marker-unit {marker_unit} (a marker unit error); the columns "
                    f"look like {best}: use --marker-unit {best}")


def check_cost(log, substeps: int) -> None:
    """Refuse a run whose cost exceeds the limits, before it starts (softobs.limits).

    Parameters
    ----------
    log : softobs.io.logs.Log
        The log as read, T samples.
    substeps : int
        The observer's integration substeps per sample.

    Raises
    ------
    LimitError
        More than ``SOFTOBS_MAX_SAMPLES`` samples, or more than ``SOFTOBS_MAX_STEPS``
        integration steps (T x substeps).
    """
    from softobs import limits

    T = int(log.time.shape[0])
    limits.check("samples", T, f"{log.path}: {T} samples")
    limits.check("steps", float(T) * float(substeps),
                 f"{log.path}: {T} samples x observer.discretization.substeps {substeps}")


def check_each_marker_scale(log, tables, marker_unit: str) -> None:
    """DataError naming a marker whose numbers are in another unit than the others.

    Each marker's median distance from the others' centre (their coordinate-wise median,
    so one bad marker does not move it) against the robot's own (its positions at the
    operating points); a ratio of 20 or more either way, with the other markers in scale,
    is one column group exported in mm (or cm) among metres. Distances between markers do
    not depend on the frame, so a log in a tracker's frame is judged the same way.
    """
    from softobs.errors import DataError

    names = list(log.marker_names)
    listed = [str(m) for m in tables.marker_names]
    cols = [i for i, m in enumerate(names) if m in listed]
    if len(cols) < 3:
        return
    rows = np.unique(np.linspace(0, log.markers.shape[0] - 1,
                                 min(log.markers.shape[0], 2000)).astype(int))
    Y = np.asarray(log.markers, dtype=float)[rows][:, cols]                   # (T', k, 3)
    own = tables.y.reshape(tables.n_points, -1, 3)[:, [listed.index(names[i]) for i in cols]]
    to_m = {"m": 1.0, "cm": 1e-2, "mm": 1e-3}
    for a, i in enumerate(cols):
        m = names[i]
        others = [b for b in range(len(cols)) if b != a]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)        # all-NaN samples
            centre = np.nanmedian(Y[:, others], axis=1)
        d = np.linalg.norm(Y[:, a] - centre, axis=1)
        d = d[np.isfinite(d)]
        ref = float(np.median(np.linalg.norm(own[:, a] - np.median(own[:, others], axis=1),
                                             axis=1)))
        if d.size == 0 or ref < 5e-3:          # a marker near the others' centre: no scale
            continue
        ratio = float(np.median(d)) / ref
        if 1 / 20 < ratio < 20:
            continue
        raw = ratio / to_m[marker_unit]
        best = min(to_m, key=lambda u: abs(np.log(raw * to_m[u])))
        if not 1 / 20 < raw * to_m[best] < 20:
            raise DataError(f"{log.path}: marker {m} is {ratio:.3g} times its distance from "
                            f"the other markers on this robot (median {np.median(d):.3g} m, "
                            f"expected about {ref:.3g} m) in any unit: its columns {m}_x, {m}_y, "
                            f"{m}_z are not positions of this marker; check them")
        raise DataError(f"{log.path}: marker {m} is {ratio:.3g} times its distance from the "
                        f"other markers on this robot (median {np.median(d):.3g} m, expected "
                        f"about {ref:.3g} m) while the other markers fit: its columns {m}_x, "
                        f"{m}_y, {m}_z look like {best}, the rest like {marker_unit}; convert them "
                        f"to one unit")


#: samples per block of check_plausible
_BLOCK = 1 << 16


def check_plausible(log) -> None:
    """DataError for values no tracker or sensor gives, whatever the log's format.

    The softobs CSV reader reports these with their line and column; this backstop
    covers the tracker exports: a marker coordinate beyond 1e9 m, a pressure beyond
    1e8 Pa, a time step below 1 ns.
    """
    from softobs.errors import DataError

    for s in range(0, log.markers.shape[0], _BLOCK):        # a block of samples at a time
        big = np.abs(np.nan_to_num(log.markers[s:s + _BLOCK])) > 1e9
        if not big.any():
            continue
        r, i, _ = np.argwhere(big)[0]
        r += s
        raise DataError(f"{log.path}: marker {log.marker_names[i]} at t = {log.time[r]:.6g} s "
                        f"(sample {r + 1}): {np.abs(log.markers[r, i]).max():.3g} m is not a "
                        "plausible position; correct the export")
    if np.any(log.pressure > 1e8):
        r = int(np.argmax(log.pressure > 1e8))
        raise DataError(f"{log.path}: pressure {log.pressure[r]:.3g} Pa at t = "
                        f"{log.time[r]:.6g} s (sample {r + 1}) is not a plausible chamber "
                        "pressure; check the pressure column and its unit")
    d = np.diff(log.time)
    if d.size and float(d.min()) < 1e-9:
        r = int(np.argmin(d)) + 1
        raise DataError(f"{log.path}: time step {d[r - 1]:.3g} s at sample {r + 1} is below "
                        "1 ns; times must be in seconds")
