"""Numerical helpers shared by the tests."""

import numpy as np

H = 1e-6


def fd(f, x, h=H):
    """Central finite differences of f at x, columns = d f / d x_j."""
    cols = []
    for j in range(x.size):
        e = np.zeros_like(x)
        e[j] = h
        cols.append((np.asarray(f(x + e)) - np.asarray(f(x - e))) / (2 * h))
    return np.stack(cols, axis=-1)


def rel_err(a, b):
    """Largest absolute difference relative to the largest |b|."""
    return np.abs(a - b).max() / max(np.abs(b).max(), 1e-300)
