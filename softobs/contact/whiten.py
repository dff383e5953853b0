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

from softobs.compiled import Library, njit

__all__ = ["whiten_into"]


@njit(cache=True, nogil=True)
def _whiten_kernel(x, Wt, out, row):          # pragma: no cover - compiled
    T, n = x.shape
    for i in range(T):
        row[:] = 0.0
        for j in range(n):                     # w_ik = sum_j x_ij W_kj, j in order
            xij = x[i, j]
            for k in range(n):
                row[k] += xij * Wt[j, k]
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
    out : (T, n) float64 array, C order, writeable
        Where the product goes; may be ``x`` itself (each row is read whole before it is
        written).

    Returns
    -------
    out : (T, n) ndarray

    Raises
    ------
    ValueError
        For arrays of other shapes, or an ``out`` that is not a writeable float64 array
        in C order.
    """
    x = out if x is out else np.ascontiguousarray(x, dtype=np.float64)
    Wt = np.ascontiguousarray(np.asarray(W, dtype=np.float64).T)
    if x.ndim != 2 or Wt.shape != (x.shape[1],) * 2 or out.shape != x.shape:
        raise ValueError(f"whiten_into: x {x.shape}, W {np.shape(W)} and out {out.shape} "
                         f"must be (T, n), (n, n) and (T, n)")
    if out.dtype != np.float64 or not out.flags.c_contiguous or not out.flags.writeable:
        raise ValueError(f"whiten_into: out must be a writeable float64 array in C order "
                         f"(got {out.dtype}, C order {out.flags.c_contiguous}, writeable "
                         f"{out.flags.writeable})")
    AOT._whiten_kernel(x, Wt, out, np.empty(x.shape[1]))
    return out


#: the kernel above, compiled ahead of time (:mod:`softobs.compiled`)
AOT = Library(__name__, {
    "_whiten_kernel": ("f8[:, ::1]", "f8[:, ::1]", "f8[:, ::1]!", "f8[::1]!"),
})
