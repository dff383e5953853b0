"""The switching rule v(P) of the switched LPV system (eq. 4, MODEL.md 5).

The active subsystem is the one whose operating pressure is nearest to the measured
pressure: boundaries at the midpoints between neighbouring operating pressures. An
optional hysteresis band of half-width ``hysteresis`` (Pa) around each boundary keeps
a noisy pressure from chattering between neighbours: the rule leaves subsystem j only
once P is more than ``hysteresis`` past the boundary.
"""

from __future__ import annotations

import numpy as np


def boundaries(pressures) -> np.ndarray:
    """Midpoints between neighbouring operating pressures, (K-1,) Pa."""
    p = np.asarray(pressures, dtype=float)
    return 0.5 * (p[1:] + p[:-1])


def nearest(pressures, P) -> np.ndarray:
    """0-based index of the nearest operating point for each P (no hysteresis)."""
    return np.searchsorted(boundaries(pressures), np.asarray(P, dtype=float), side="right")


def step(mid: np.ndarray, j: int, P: float, hysteresis: float) -> int:
    """One update of the rule with hysteresis: the new 0-based subsystem index.

    Parameters
    ----------
    mid : (K-1,) boundaries (``boundaries(pressures)``)
    j : current subsystem; P : measured pressure, Pa; hysteresis : half-width, Pa
    """
    K = mid.shape[0] + 1
    while j < K - 1 and P > mid[j] + hysteresis:
        j += 1
    while j > 0 and P < mid[j - 1] - hysteresis:
        j -= 1
    return j


def sequence(pressures, P, hysteresis: float = 0.0) -> np.ndarray:
    """Subsystem indices (T,) along a pressure record P (T,), starting at the nearest."""
    P = np.asarray(P, dtype=float)
    mid = boundaries(pressures)
    if hysteresis <= 0.0:
        return nearest(pressures, P)
    out = np.empty(P.shape[0], dtype=np.int64)
    j = int(nearest(pressures, P[0]))
    for k in range(P.shape[0]):
        j = step(mid, j, P[k], hysteresis)
        out[k] = j
    return out


def per_subsystem(mats, sub, X) -> np.ndarray:
    """Rows mats[sub[t]] @ X[t], (T, n), without building the (T, n, n) stack.

    ``mats`` (K, n, n), ``sub`` (T,) 0-based, ``X`` (T, n): one matrix product per
    subsystem (a one-hour log's mats[sub] would be 1.5 GB).
    """
    out = np.empty((X.shape[0], mats.shape[1]))
    for j in np.unique(sub):
        rows = sub == j
        out[rows] = X[rows] @ mats[j].T
    return out
