"""Noise floors of a log and the gain rule (placeholder, completed below)."""

from __future__ import annotations

import numpy as np

#: white noise: var(third difference) = 20 sigma^2; MAD -> sigma for a Gaussian
_D3 = np.sqrt(20.0)
_MAD = 1.4826


def _d3_sigma(x, valid=None, axis=0):
    """Robust sigma of the white part of x from its third differences (MAD)."""
    x = np.asarray(x, dtype=float)
    d3 = x[3:] - 3.0 * x[2:-1] + 3.0 * x[1:-2] - x[:-3]
    if valid is not None:
        ok = valid[3:] & valid[2:-1] & valid[1:-2] & valid[:-3]
        d3 = d3[ok]
    d3 = d3[np.isfinite(d3).all(axis=tuple(range(1, d3.ndim)))] if d3.ndim > 1 else \
        d3[np.isfinite(d3)]
    if d3.shape[0] == 0:
        return np.full(x.shape[1:], np.nan) if x.ndim > 1 else np.nan
    return _MAD * np.median(np.abs(d3), axis=0) / _D3


def marker_noise_floor(markers) -> float:
    """The marker noise sigma (m, per axis), from third differences of every coordinate."""
    Y = np.asarray(markers, dtype=float)
    T = Y.shape[0]
    flat = Y.reshape(T, -1)
    s = [_d3_sigma(flat[:, c], np.isfinite(flat[:, c])) for c in range(flat.shape[1])]
    s = np.asarray(s)
    s = s[np.isfinite(s)]
    return float(np.median(s)) if s.size else 0.0


def pressure_noise_floor(pressure) -> float:
    """The pressure noise sigma (Pa), from third differences."""
    s = _d3_sigma(np.asarray(pressure, dtype=float))
    return float(s) if np.isfinite(s) else 0.0


def q_noise_floor(q_meas, measured) -> np.ndarray:
    """Per-coordinate noise sigma of q_m (rad), (n,), from third differences."""
    return np.asarray(_d3_sigma(np.asarray(q_meas, float), np.asarray(measured, bool)))
