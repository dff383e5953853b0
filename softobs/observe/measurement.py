"""The measurement q_m from marker positions (MODEL.md 6, "Measurement q_m").

- ``linear`` (the paper): q_m = q_j + C1_j^+ (y - y_j) in the active subsystem j;
- ``nonlinear``: Levenberg-Marquardt on the forward kinematics, min |y - x(q)|^2,
  warm-started from the previous sample (compiled, :func:`_lm_loop`).

Missing markers (NaN) drop their three rows. A sample is *measured* when the rows
left determine q: the condition number of C1_j restricted to them stays below
:data:`softobs.model.tables.MAX_COND_C1`; otherwise the observer runs without correction
there and the output marks it (``measured = 0``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from softobs.errors import ComputationError
from softobs.model import kernels
from softobs.model.dynamics import Model
from softobs.model.tables import MAX_COND_C1, OperatingTables


@dataclass(frozen=True, eq=False)
class Measurement:
    """q_m (T, n), measured (T,) bool, and cond (T,) of the rows used (inf if none)."""

    q: np.ndarray
    measured: np.ndarray
    cond: np.ndarray


def _groups(missing, sub):
    """Return the unique (subsystem, missing-marker pattern) pairs and each sample's group."""
    key = np.concatenate([sub[:, None], missing.astype(np.int64)], axis=1)
    uniq, inverse = np.unique(key, axis=0, return_inverse=True)
    return uniq, inverse.ravel()


def determinability(tables: OperatingTables, missing, sub):
    """Per sample: the pseudo-inverse group and the condition number of C1_j[rows].

    Returns (uniq, inverse, conds (G,), pinvs list of (n, rows) or None).
    """
    uniq, inverse = _groups(missing, sub)
    conds = np.empty(len(uniq))
    pinvs = []
    for g, row in enumerate(uniq):
        j, miss = row[0], row[1:].astype(bool)
        rows = np.repeat(~miss, 3)
        C = tables.C1[j][rows]
        if C.shape[0] < C.shape[1]:
            conds[g] = np.inf
            pinvs.append(None)
            continue
        s = np.linalg.svd(C, compute_uv=False)
        conds[g] = s[0] / s[-1] if s[-1] > 0 else np.inf
        pinvs.append(np.linalg.pinv(C) if conds[g] < MAX_COND_C1 else None)
    return uniq, inverse, conds, pinvs


def measure_linear(tables: OperatingTables, Y, sub) -> Measurement:
    """Measure the paper's q_m = q_j + C1_j^+ (y - y_j), rows of missing markers dropped.

    Parameters
    ----------
    Y : (T, n_markers, 3) marker positions, NaN where missing
    sub : (T,) 0-based active subsystem
    """
    T, nm, _ = Y.shape
    missing = np.isnan(Y).any(axis=2)
    uniq, inverse, conds, pinvs = determinability(tables, missing, sub)
    q = np.full((T, tables.n), np.nan)
    flat = Y.reshape(T, 3 * nm)
    for g, row in enumerate(uniq):
        if pinvs[g] is None:
            continue
        j = row[0]
        rows = np.repeat(~row[1:].astype(bool), 3)
        idx = np.nonzero(inverse == g)[0]
        dy = flat[idx][:, rows] - tables.y[j][rows]        # y - y_j
        q[idx] = tables.q[j] + dy @ pinvs[g].T             # q_j + C1^+ (y - y_j)
    measured = np.array([pinvs[g] is not None for g in inverse], dtype=bool)
    return Measurement(q, measured, conds[inverse])


@njit(cache=True)
def _lm_loop(Yflat, use, q_start, lengths, mdisc, mlocal, max_iter, tol):
    """Levenberg-Marquardt per sample, warm-started from the previous solution."""
    T = Yflat.shape[0]
    n = q_start.shape[0]
    Q = np.full((T, n), np.nan)
    q = q_start.copy()
    iters = np.zeros(T, np.int64)
    for k in range(T):
        if not use[k]:
            continue
        rows = np.nonzero(~np.isnan(Yflat[k]))[0]
        mu = 1e-3
        x, J = kernels.points(q, lengths, mdisc, mlocal)
        xf = x.reshape(-1)
        Jf = J.reshape(-1, n)
        r = Yflat[k][rows] - xf[rows]                      # residual y - x(q)
        cost = r @ r
        for it in range(max_iter):
            Jr = Jf[rows]
            A = Jr.T @ Jr
            g = Jr.T @ r
            accepted = False
            for _ in range(10):
                Ad = A.copy()
                for i in range(n):
                    Ad[i, i] += mu * A[i, i]
                dq = np.linalg.solve(Ad, g)
                qn = q + dq
                xn, Jn = kernels.points(qn, lengths, mdisc, mlocal)
                rn = Yflat[k][rows] - xn.reshape(-1)[rows]
                cn = rn @ rn
                if cn <= cost:
                    q, r, cost = qn, rn, cn
                    Jf = Jn.reshape(-1, n)
                    mu = max(mu * 0.1, 1e-9)
                    accepted = True
                    break
                mu *= 10.0
            iters[k] = it + 1
            if not accepted or np.max(np.abs(dq)) < tol:
                break
        Q[k] = q
    return Q, iters


def measure_nonlinear(model: Model, tables: OperatingTables, Y, sub, q_start=None,
                      max_iter: int = 20, tol: float = 1e-10) -> Measurement:
    """q_m from the forward kinematics by Levenberg-Marquardt (MODEL.md 6).

    ``q_start`` (n,) seeds the first measured sample (default: its q_j); later samples
    start from the previous solution.
    """
    T, nm, _ = Y.shape
    missing = np.isnan(Y).any(axis=2)
    uniq, inverse, conds, pinvs = determinability(tables, missing, sub)
    use = np.array([pinvs[g] is not None for g in inverse], dtype=bool)
    if q_start is None:
        first = int(np.argmax(use)) if use.any() else 0
        q_start = tables.q[sub[first]]
    Q, _ = _lm_loop(np.ascontiguousarray(Y.reshape(T, 3 * nm)), use,
                    np.asarray(q_start, dtype=float), model.lengths, model.marker_disc,
                    model.marker_local, max_iter, tol)
    return Measurement(Q, use, conds[inverse])


def measure(kind: str, model: Model, tables: OperatingTables, Y, sub) -> Measurement:
    """Measure q_m by the method ``kind`` of the observer settings (``cfg.measurement``).

    Parameters
    ----------
    kind : {'linear', 'nonlinear'}
        :func:`measure_linear` or :func:`measure_nonlinear`.
    model : Model
        The robot (its forward kinematics, for ``nonlinear``).
    tables : OperatingTables
        The operating points.
    Y : ndarray, shape (T, n_markers, 3)
        Marker positions in m, NaN where missing.
    sub : ndarray of int, shape (T,)
        The 0-based active subsystem.

    Returns
    -------
    Measurement
        q_m (T, n), measured (T,), cond (T,).
    """
    if kind == "linear":
        return measure_linear(tables, Y, sub)
    return measure_nonlinear(model, tables, Y, sub)


def fill_gaps(t, q, measured):
    """Interpolate q_m linearly over the unmeasured samples (held at the ends).

    Parameters
    ----------
    t : ndarray, shape (T,)
        Sample times, s.
    q : ndarray, shape (T, n)
        q_m, anything where not measured.
    measured : ndarray of bool, shape (T,)
        Where q_m is valid.

    Returns
    -------
    ndarray, shape (T, n)

    Raises
    ------
    ComputationError
        When no sample is measured.
    """
    if measured.all():
        return q.copy()
    if not measured.any():
        raise ComputationError("no sample of the log determines q: every sample misses "
                               "too many markers")
    out = np.empty_like(q)
    tm = t[measured]
    for i in range(q.shape[1]):
        out[:, i] = np.interp(t, tm, q[measured, i])
    return out
