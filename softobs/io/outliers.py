"""Marker outliers: a single absurd cell is dropped for that sample, counted and reported.

A pre-step on the marker array, before any estimation (the measurement itself is not
touched): a marker position is an outlier at a sample when it is far from the median of
its neighbours in time, many noise floors away and more than :data:`FLOOR_M`. A soft
robot's markers move smoothly at the tracker's rate, so the median of five consecutive
samples follows them (exactly on a straight stretch) while a spike of one or two samples
stands out. The outlier is treated as a missing marker at that sample.
"""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["FLOOR_M", "NOISE_FLOORS", "WINDOW", "find_outliers", "reject_outliers"]

#: samples of the running median (odd); spikes up to (WINDOW - 1) / 2 samples long are found
WINDOW = 5
#: an outlier is this many noise floors (robust sigma of the residual) off the median ...
NOISE_FLOORS = 25.0
#: ... and at least this far off, m
FLOOR_M = 0.02


def _median3(x, y, z):
    return np.maximum(np.minimum(x, y), np.minimum(np.maximum(x, y), z))


def running_median(pad: np.ndarray, width: int) -> np.ndarray:
    """Median of every ``width`` consecutive rows of ``pad`` (m + width - 1, ...), (m, ...).

    ``np.median`` over a sliding window; for windows of 5 without NaN, by comparisons of
    the five shifted rows (the same values: a median of an odd count is one of them).
    """
    m = pad.shape[0] - width + 1
    if width != 5 or np.isnan(pad).any():
        win = np.lib.stride_tricks.sliding_window_view(pad, width, axis=0)
        return np.median(win, axis=-1)
    a, b, c, d, e = (pad[i:i + m] for i in range(5))
    # the lowest of a, b, c, d and the highest of them are not the median of the five
    return _median3(e, np.maximum(np.minimum(a, b), np.minimum(c, d)),
                    np.minimum(np.maximum(a, b), np.maximum(c, d)))


#: samples per block of :func:`_distances`
BLOCK = 1 << 16


def _distances(xs: np.ndarray, h: int, block: int | None = None) -> np.ndarray:
    """Distance of each sample from the running median around it, (n,) for xs (n, 3).

    The median of the ``2 h + 1`` samples centred on each (the ends repeated, as
    ``np.pad``'s edge mode), a block of samples at a time: the same values as the whole
    array's, without its padded copy and full-size temporaries.
    """
    block = BLOCK if block is None else block
    n = xs.shape[0]
    width = 2 * h + 1
    if np.isnan(xs).any():                    # not blockwise: running_median's NaN path
        pad = np.pad(xs, ((h, h), (0, 0)), mode="edge")
        return np.linalg.norm(xs - running_median(pad, width), axis=1)
    dist = np.empty(n)
    for s in range(0, n, block):
        e = min(s + block, n)
        pad = xs[np.clip(np.arange(s - h, e + h), 0, n - 1)]
        dist[s:e] = np.linalg.norm(xs[s:e] - running_median(pad, width), axis=1)
    return dist


def find_outliers(markers: np.ndarray) -> np.ndarray:
    """Outlying marker samples.

    Parameters
    ----------
    markers : numpy.ndarray
        Shape (T, n_markers, 3), m, NaN where missing.

    Returns
    -------
    numpy.ndarray
        Shape (T, n_markers), bool: True where the marker is an outlier.
    """
    T, nm, _ = markers.shape
    out = np.zeros((T, nm), dtype=bool)
    if T < WINDOW:
        return out
    h = WINDOW // 2
    for k in range(nm):
        x = markers[:, k, :]
        ok = ~np.isnan(x[:, 0])
        if ok.sum() < WINDOW:
            continue
        xs = x if ok.all() else x[ok]                # the marker's valid samples in order
        dist = _distances(xs, h)
        sigma = 1.4826 * np.median(dist) + 1e-12
        bad = dist > max(NOISE_FLOORS * sigma, FLOOR_M)
        out[np.flatnonzero(ok)[bad], k] = True
    return out


def reject_outliers(log):
    """Make the log's marker outliers missing, and return a warning about them.

    Parameters
    ----------
    log : softobs.io.logs.Log
        A log as read.

    Returns
    -------
    log : softobs.io.logs.Log
        The same log if nothing was found, else a copy whose outlying markers are NaN
        at those samples.
    warning : str or None
        ``'<path>: 3 marker sample(s) rejected as outliers ...'``, or None.
    """
    bad = find_outliers(log.markers)
    if not bad.any():
        return log, None
    markers = np.array(log.markers, dtype=float)
    markers[bad] = np.nan
    markers.flags.writeable = False
    per = {m: int(bad[:, i].sum()) for i, m in enumerate(log.marker_names) if bad[:, i].any()}
    r, i = np.argwhere(bad)[0]
    err = float(np.linalg.norm(log.markers[r, i]))
    warning = (f"{log.path}: {int(bad.sum())} marker sample(s) rejected as outliers "
               f"(far from their neighbours in time: "
               f"{', '.join(f'{m} {n}x' for m, n in per.items())}; first "
               f"{log.marker_names[i]} at t = {log.time[r]:.4g} s, {err:.3g} m from the "
               f"root); they are treated as missing")
    return dataclasses.replace(log, markers=markers), warning
