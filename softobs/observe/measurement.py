"""The measurement q_m from marker positions (MODEL.md 6, "Measurement q_m").

- ``linear`` (the paper): q_m = q_j + C1_j^+ (y - y_j) in the active subsystem j;
- ``nonlinear``: damped Gauss-Newton (Levenberg-Marquardt) on the forward kinematics,
  min |y - x(q)|^2, warm-started from the previous sample (compiled, :func:`_lm_loop`).

Missing markers (NaN) drop their three rows. A sample is *measured* when the rows
left determine q: the condition number of C1_j restricted to them stays below
:data:`softobs.model.tables.MAX_COND_C1`; otherwise the observer runs without correction
there and the output marks it (``measured = 0``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from softobs.compiled import Library, njit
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
    """Return the unique (subsystem, missing-marker pattern) pairs and each sample's group.

    ``uniq`` (G, 1 + n_markers) in lexicographic order, as ``np.unique(axis=0)`` of the
    rows (sub, missing...); ``inverse`` (T,). Each row is coded as one integer, the
    subsystem above the markers' bits (the first marker the highest), whose order is the
    rows' order: a sort of T integers instead of T rows.
    """
    sub = np.asarray(sub, dtype=np.int64)
    missing = np.asarray(missing, dtype=bool)
    T, nm = missing.shape
    if nm > 40 or (T and (sub.min() < 0 or sub.max() >= 1 << 20)):
        key = np.concatenate([sub[:, None], missing.astype(np.int64)], axis=1)
        uniq, inverse = np.unique(key, axis=0, return_inverse=True)
        return uniq, inverse.ravel()
    weights = np.left_shift(1, np.arange(nm - 1, -1, -1, dtype=np.int64))
    code = (sub << nm) + missing.astype(np.int64) @ weights
    codes, inverse = np.unique(code, return_inverse=True)
    uniq = np.empty((len(codes), 1 + nm), np.int64)
    uniq[:, 0] = codes >> nm
    uniq[:, 1:] = (codes[:, None] & weights) != 0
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
def _chol_solve(A, b, x) -> bool:
    """Solve x = A^-1 b for a symmetric positive definite A (Cholesky); A is overwritten.

    Returns False (x untouched) when A is not numerically positive definite.
    """
    n = A.shape[0]
    for c in range(n):
        d = A[c, c]
        for k in range(c):
            d -= A[c, k] * A[c, k]
        if not d > 0.0:
            return False
        d = np.sqrt(d)
        A[c, c] = d
        for r in range(c + 1, n):
            s = A[r, c]
            for k in range(c):
                s -= A[r, k] * A[c, k]
            A[r, c] = s / d
    for c in range(n):                      # L z = b
        s = b[c]
        for k in range(c):
            s -= A[c, k] * x[k]
        x[c] = s / A[c, c]
    for c in range(n - 1, -1, -1):          # L^T x = z
        s = x[c]
        for k in range(c + 1, n):
            s -= A[k, c] * x[k]
        x[c] = s / A[c, c]
    return True


@njit(cache=True)
def _cost(Yk, rows, nr, x, r) -> float:
    """Compute r = y - x(q) over the rows present (eq. of MODEL.md 6); returns |r|^2."""
    c = 0.0
    for i in range(nr):
        r[i] = Yk[rows[i]] - x[rows[i]]
        c += r[i] * r[i]
    return c


@njit(cache=True)
def _normal_equations(J, rows, nr, width, r, A, g):
    """Form A = J^T J and g = J^T r over the rows present, in place.

    J (m, n), with J[row, j] = 0 for j >= width[row]; rows (m,) int, the first ``nr``
    used, in order; r (m,) the residuals of those rows; A (n, n), g (n,) overwritten.
    Each entry is the sum of its products row after row, from 0. Each row adds a rank-one
    update over its whole width, both triangles: A[b, a] adds the same products as
    A[a, b] (commuted) in the same order, so A is exactly symmetric with no copy, and
    the loop is plain enough for the compiler to vectorize.
    """
    n = A.shape[0]
    for a in range(n):
        g[a] = 0.0
        for b in range(n):
            A[a, b] = 0.0
    for i in range(nr):
        Jrow = J[rows[i]]
        w = width[rows[i]]
        ri = r[i]
        for a in range(w):
            Ja = Jrow[a]
            g[a] += Ja * ri                 # g = J^T r
            Aa = A[a]
            for b in range(w):
                Aa[b] += Ja * Jrow[b]       # A = J^T J


@njit(cache=True)
def _lm_loop(Yflat, use, q_start, lengths, mdisc, mlocal, max_iter, tol):
    """Damped Gauss-Newton (Levenberg-Marquardt) per sample, warm-started.

    min |y - x(q)|^2 over the rows present (MODEL.md 6), with the analytic Jacobian
    (:func:`softobs.model.kernels.points_into`) and the normal equations
    (J^T J + mu diag(J^T J)) dq = J^T r solved by Cholesky. Each sample starts from the
    previous solution with a plain Gauss-Newton step (mu = 0); a step that raises the
    cost is retried with mu = 1e-3, then 10x larger (at most 10 tries), an accepted one
    lowers mu 10x (to 0 below 1e-9). A sample stops once a step is below ``tol`` (that
    step is taken if it does not raise the cost) or after ``max_iter`` steps. All
    arrays are allocated once, none per sample.

    Returns (Q (T, n), NaN where not ``use``; iters (T,) steps taken).
    """
    T, m = Yflat.shape
    n = q_start.shape[0]
    N = lengths.shape[0] + 1
    Q = np.full((T, n), np.nan)
    iters = np.zeros(T, np.int64)
    R = np.empty((N, 3, 3))
    o = np.empty((N, 3))
    axes = np.empty((n, 3))
    origins = np.empty((n, 3))
    x = np.empty(m)
    J = np.empty((m, n))
    rows = np.empty(m, np.int64)
    width = np.empty(m, np.int64)       # J[row, j] = 0 for j >= width[row]
    r = np.empty(m)
    rn = np.empty(m)
    A = np.empty((n, n))
    Ad = np.empty((n, n))
    g = np.empty(n)
    dq = np.empty(n)
    q = q_start.copy()
    qn = np.empty(n)
    for i in range(m):
        width[i] = min(5 * mdisc[i // 3], n)
    for k in range(T):
        if not use[k]:
            continue
        Yk = Yflat[k]
        nr = 0
        for i in range(m):
            if not np.isnan(Yk[i]):
                rows[nr] = i
                nr += 1
        kernels.chain_into(q, lengths, R, o, axes, origins)
        kernels.points_into(R, o, axes, origins, mdisc, mlocal, x, J, True)
        cost = _cost(Yk, rows, nr, x, r)
        mu = 0.0
        for it in range(max_iter):
            _normal_equations(J, rows, nr, width, r, A, g)
            accepted = False
            small = False
            for _ in range(10):
                for a in range(n):
                    for b in range(n):
                        Ad[a, b] = A[a, b]
                    Ad[a, a] += mu * A[a, a]
                if not _chol_solve(Ad, g, dq):
                    mu = 1e-3 if mu == 0.0 else 10.0 * mu
                    continue
                step = 0.0
                for a in range(n):
                    qn[a] = q[a] + dq[a]
                    step = max(step, abs(dq[a]))
                small = step < tol
                kernels.chain_into(qn, lengths, R, o, axes, origins)
                kernels.points_into(R, o, axes, origins, mdisc, mlocal, x, J, False)
                cn = _cost(Yk, rows, nr, x, rn)
                if cn <= cost:
                    q, qn = qn, q
                    r, rn = rn, r
                    cost = cn
                    accepted = True
                    if not small:
                        kernels.points_into(R, o, axes, origins, mdisc, mlocal, x, J, True)
                    mu = 0.0 if mu < 1e-8 else 0.1 * mu
                    break
                if small:                   # converged: a rounding-level step
                    break
                mu = 1e-3 if mu == 0.0 else 10.0 * mu
            iters[k] = it + 1
            if small or not accepted:
                break
        for a in range(n):
            Q[k, a] = q[a]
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
    Q, _ = AOT._lm_loop(np.ascontiguousarray(Y.reshape(T, 3 * nm)), use,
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


#: the kernel above that Python calls, compiled ahead of time (:mod:`softobs.compiled`)
AOT = Library(__name__, {
    "_lm_loop": ("f8[:, ::1]", "b1[::1]", "f8[::1]", "f8[::1]", "i8[::1]", "f8[:, ::1]",
                 "i8", "f8"),
})
