"""Warnings about a log and its estimate: things a user should know, not errors.

Each is one line naming the file; ``softobs estimate`` prints them on stderr and counts
them in ``summary.json``.
"""

from __future__ import annotations

import numpy as np

from softobs.model.statics import PSI

#: a marker gap longer than this (s) is reported
LONG_GAP_S = 0.5
#: measured samples whose marker rows have a condition number above this are reported
POOR_COND = 1e4


def _runs(mask):
    """(start, stop) index pairs of the True runs of a boolean array."""
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.nonzero(d == 1)[0], np.nonzero(d == -1)[0], strict=True))


def pressure_warnings(log, tables) -> list[str]:
    """The pressure outside the operating range: the nearest subsystem is used there."""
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
        gaps = [(a, b) for a, b in _runs(missing[:, i])
                if log.time[b - 1] - log.time[a] >= LONG_GAP_S]
        if gaps:
            longest = max(log.time[b - 1] - log.time[a] for a, b in gaps)
            a0 = gaps[0][0]
            out.append(f"{log.path}: marker {name} missing for more than {LONG_GAP_S:g} s "
                       f"{len(gaps)} time(s), the longest {longest:.2f} s (first at "
                       f"t = {log.time[a0]:.3f} s)")
    return out


def estimate_warnings(log, est) -> list[str]:
    """Samples the markers could not determine, and poorly conditioned ones."""
    out = []
    un = ~est.measured
    if un.any():
        runs = _runs(un)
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


def check_marker_scale(log, tables, marker_unit: str) -> None:
    """DataError when the markers are far larger or smaller than this robot's.

    Compares the median distance of the logged markers from the root with the robot's
    own at its operating points; a ratio beyond 20 in either direction is a unit error
    (the reader's generic range check cannot know the robot's size).
    """
    from softobs.errors import DataError

    y = np.linalg.norm(log.markers, axis=2)
    y = y[np.isfinite(y)]
    if y.size == 0:
        return
    ref = float(np.median(np.linalg.norm(tables.y.reshape(tables.n_points, -1, 3), axis=2)))
    ratio = float(np.median(y)) / ref
    if 1 / 20 < ratio < 20:
        check_each_marker_scale(log, tables, marker_unit)
        return
    to_m = {"m": 1.0, "cm": 1e-2, "mm": 1e-3}
    raw = ratio / to_m[marker_unit]            # the ratio if the numbers were metres
    best = min(to_m, key=lambda u: abs(np.log(raw * to_m[u])))
    raise DataError(f"{log.path}: the markers are {ratio:.3g} times this robot's size (median "
                    f"distance from the root {np.median(y):.3g} m, the robot's {ref:.3g} m) "
                    f"with --marker-unit {marker_unit}; the columns look like {best}: use "
                    f"--marker-unit {best}")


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

    Each marker's median distance from the root against the robot's own for that marker
    (its positions at the operating points); a ratio of 20 or more either way, with the
    other markers in scale, is one column group exported in mm (or cm) among metres.
    """
    from softobs.errors import DataError

    names = list(log.marker_names)
    own = np.linalg.norm(tables.y.reshape(tables.n_points, -1, 3), axis=2)   # (K, n_m)
    listed = [str(m) for m in tables.marker_names]
    to_m = {"m": 1.0, "cm": 1e-2, "mm": 1e-3}
    for i, m in enumerate(names):
        if m not in listed:
            continue
        d = np.linalg.norm(log.markers[:, i], axis=1)
        d = d[np.isfinite(d)]
        ref = float(np.median(own[:, listed.index(m)]))
        if d.size == 0 or ref <= 0:
            continue
        ratio = float(np.median(d)) / ref
        if 1 / 20 < ratio < 20:
            continue
        raw = ratio / to_m[marker_unit]
        best = min(to_m, key=lambda u: abs(np.log(raw * to_m[u])))
        if not 1 / 20 < raw * to_m[best] < 20:
            raise DataError(f"{log.path}: marker {m} is {ratio:.3g} times its distance from "
                            f"the root on this robot (median {np.median(d):.3g} m, expected "
                            f"about {ref:.3g} m) in any unit: its columns {m}_x, {m}_y, "
                            f"{m}_z are not positions of this marker; check them")
        raise DataError(f"{log.path}: marker {m} is {ratio:.3g} times its distance from the "
                        f"root on this robot (median {np.median(d):.3g} m, expected about "
                        f"{ref:.3g} m) while the other markers fit: its columns {m}_x, {m}_y, "
                        f"{m}_z look like {best}, the rest like {marker_unit}; convert them "
                        f"to one unit")


def check_plausible(log) -> None:
    """DataError for values no tracker or sensor gives, whatever the log's format.

    The softobs CSV reader reports these with their line and column; this backstop
    covers the tracker exports: a marker coordinate beyond 1e9 m, a pressure beyond
    1e8 Pa, a time step below 1 ns.
    """
    from softobs.errors import DataError

    big = np.abs(np.nan_to_num(log.markers)) > 1e9
    if big.any():
        r, i, _ = np.argwhere(big)[0]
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
