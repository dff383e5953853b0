"""The whitened torque record, w = x W^T, a row at a time in a fixed order.

Each row of w is that row of x times the whitener W (n, n): ``w[i, k] = sum_j x[i, j]
W[k, j]``, summed over j = 0, 1, ..., n-1 and nothing else. A row's bits are then its
own whatever rows are computed with it: the same for the whole record, a block of it,
or one row. A BLAS matrix product does not promise that; its kernels handle the rows
of a tile's edge in another order, which changes the last bits of a row with the
number of rows around it (seen with one CPU's kernels and not another's).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["whiten_into"]


@njit(cache=True, nogil=True)
def _whiten_kernel(x, W, out, row):           # pragma: no cover - compiled
    T, n = x.shape
    for i in range(T):
        for k in range(n):
            s = 0.0
            for j in range(n):
                s += x[i, j] * W[k, j]         # w_ik = sum_j x_ij W_kj, j in order
            row[k] = s
        for k in range(n):                     # then written: out may be x itself
            out[i, k] = row[k]


def whiten_into(x, W, out) -> np.ndarray:
    """Write ``x @ W.T`` into ``out``, each row on its own, in the order of the sum.

    Parameters
    ----------
    x : (T, n) float64 array
        The record, one row per sample.
    W : (n, n) float64 array
        The whitener.
    out : (T, n) float64 array
        Where the product goes; may be ``x`` itself (each row is read whole before it is
        written).

    Returns
    -------
    out : (T, n) ndarray
    """
    x = np.asarray(x, dtype=np.float64)
    W = np.ascontiguousarray(W, dtype=np.float64)
    T, n = x.shape
    if W.shape != (n, n) or out.shape != (T, n) or out.dtype != np.float64:
        raise ValueError(f"whiten_into: x {x.shape}, W {W.shape} and out {out.shape} "
                         f"({out.dtype}) must be (T, n), (n, n) and (T, n) float64")
    _whiten_kernel(x, W, out, np.empty(n))
    return out
