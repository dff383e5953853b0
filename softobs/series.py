"""Run-length helpers for sampled series: where a mask is True, where a value holds.

One home for what the warnings (gaps), the plots (shading), the contact identification
(contact runs) and the benchmark (contact windows) each need.
"""

from __future__ import annotations

import numpy as np


def true_runs(mask) -> list[tuple[int, int]]:
    """Return the (start, stop) index pairs of the True runs of a mask (stop exclusive).

    Parameters
    ----------
    mask : array_like of bool, shape (T,)
        The mask.

    Returns
    -------
    list of (int, int)
        In order; ``mask[start:stop]`` is all True and maximal.
    """
    d = np.diff(np.concatenate([[0], np.asarray(mask).astype(np.int8), [0]]))
    return list(zip(np.nonzero(d == 1)[0], np.nonzero(d == -1)[0], strict=True))


def value_runs(values) -> list[tuple[int, int, int]]:
    """Return the (start, stop, value) of the runs of equal values (stop exclusive).

    Parameters
    ----------
    values : array_like of int, shape (T,)
        The series.

    Returns
    -------
    list of (int, int, int)
        In order, covering the whole series.
    """
    v = np.asarray(values)
    if v.size == 0:
        return []
    cut = np.flatnonzero(v[1:] != v[:-1]) + 1
    starts = np.concatenate([[0], cut])
    stops = np.concatenate([cut, [v.size]])
    return [(int(a), int(b), int(v[a])) for a, b in zip(starts, stops, strict=True)]
