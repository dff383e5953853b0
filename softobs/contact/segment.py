"""Segmentation of a torque record into contact hypotheses, with zero-lag boundaries.

The observer's per-sample torque tau^ (before its low-pass, ``est.tau_raw``) is
whitened with the free-motion noise model (:class:`softobs.contact.identify.NoiseModel`):
w_t = W tau^_t, so that in free motion w_t ~ N(0, I_n), correlated in time over the
model's correlation time t_c. Then

1. **activity** (:func:`active_intervals`): a centred (zero-lag: samples after a
   change count as much as those before it) moving mean of w over ``window`` s gives
   the likelihood-ratio statistic of "a constant torque" against "none",
   S_t = N_eff |mean w|^2 ~ chi^2_n in free motion. Where sqrt(S_t / n) exceeds
   ``level`` (with hysteresis down to ``release``) the record is active;
2. **hypotheses per block** (:func:`block_hypotheses`): the active intervals are cut
   into blocks of ``block`` s; each block's mean torque is explained by none, one or
   two point forces on the candidate points (every rim point and disc centre), each
   hypothesis scored by its chi^2 on the whitened mean; a force is added while the
   likelihood ratio (the drop of chi^2) is significant for its 4 parameters (3
   components and the point along the rim; :func:`select`). A block whose best
   hypothesis still fails the goodness-of-fit test (chi^2 above the chi^2_{n-p}
   quantile and above ``rel_tol`` of the block's signal energy |z|^2) is "not a point
   contact".

Discs are 0-based here, as in :mod:`softobs.model.dynamics`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from softobs.contact.identify import Candidates
from softobs.model.dynamics import Model

__all__ = ["Block", "active_intervals", "block_hypotheses", "centred_sum", "chi2_quantile",
           "fit_normal", "select"]


def chi2_quantile(dof: float, alpha: float) -> float:
    """Return the chi^2 value that ``dof`` degrees of freedom exceed with probability alpha.

    ``scipy.special.chdtri``, imported at the first call: nothing else in the pipeline
    needs scipy.special, and a log in which nothing is active never asks.

    Parameters
    ----------
    dof : float
        Degrees of freedom, > 0.
    alpha : float
        The probability of exceeding it, in (0, 1).

    Returns
    -------
    float
        The (1 - alpha) quantile of the chi^2 distribution (chdtri's own float64).
    """
    from scipy.special import chdtri

    return chdtri(dof, alpha)


#: samples per block of the per-sample computations (bounded temporaries; a sample's
#: arithmetic does not depend on the block it falls in)
BLOCK_SAMPLES = 65536


def _centred_blocks(x, valid, half: int, block: int = BLOCK_SAMPLES):
    """Yield (lo, hi, s): the centred sums s (hi - lo, ...) of the valid rows of x (T, ...).

    The sums over samples k - half .. k + half of ``np.where(valid[:, None], x, 0)``
    (``valid`` (T,) bool for a 2-D x, or None: every row), a block at a time: the running
    sums (np.cumsum's order, row after row) are carried from block to block, and only the
    ones a block's windows reach are kept.
    """
    T = x.shape[0]
    block = max(int(block), 1)
    c = np.zeros((1,) + x.shape[1:])        # running sums c[c0 .. c0 + len(c) - 1]
    c0 = 0
    for lo in range(0, T, block):
        hi = min(lo + block, T)
        top = min(hi + half, T)             # the windows of lo .. hi - 1 reach c[top]
        have = c0 + c.shape[0] - 1          # the last running sum computed
        if top > have:
            xb = (x[have:top] if valid is None else
                  np.where(valid[have:top, None], x[have:top], 0.0))
            new = (np.cumsum(xb, axis=0) if have == 0 else
                   np.cumsum(np.concatenate([c[-1:], xb]), axis=0)[1:])
            c = np.concatenate([c, new])
        a, b = _window(T, half, lo, hi)
        yield lo, hi, c[b - c0] - c[a - c0]
        keep = max(hi - half, 0)            # the next block's windows start there
        if keep > c0:
            c = c[keep - c0:].copy()
            c0 = keep


def _window(T: int, half: int, lo: int, hi: int):
    k = np.arange(lo, hi)
    return np.maximum(k - half, 0), np.minimum(k + half + 1, T)


def centred_sum(x, half: int, *, block: int = BLOCK_SAMPLES) -> tuple[np.ndarray, np.ndarray]:
    """Centred moving sum of x (T, ...) over samples k - half .. k + half, and counts.

    Parameters
    ----------
    x : (T, ...) array
    half : int
        Half-width of the window, samples.
    block : int, optional
        Samples per block of the computation (memory; the result does not depend on it).

    Returns
    -------
    s : (T, ...) the sums (truncated at the ends); cnt : (T,) samples in each.
    """
    x = np.asarray(x, dtype=float)
    T = x.shape[0]
    s = np.empty_like(x)
    for lo, hi, sb in _centred_blocks(x, None, half, block):
        s[lo:hi] = sb
    a, b = _window(T, half, 0, T)
    return s, (b - a).astype(float)


def active_intervals(w, valid, dt: float, corr_time: float, *, window: float = 0.1,
                     level: float = 3.0, release: float = 2.0, min_duration: float = 0.04,
                     merge: float = 0.1, skip: int = 0, block: int = BLOCK_SAMPLES
                     ) -> tuple[list, np.ndarray]:
    """Active sample ranges of a whitened torque record.

    Parameters
    ----------
    w : (T, n) whitened torques; valid : (T,) bool, the samples to use
    dt : s, the sample interval; corr_time : s, the noise's correlation time
    window : s, width of the centred mean; level, release : thresholds on
        sqrt(S_t / n) (free motion: ~1 +- 0.2 for n = 15)
    min_duration : s, shorter runs are dropped; merge : s, runs closer than this join
    skip : samples at the start never active (the observer's start-up)
    block : samples per block of the score (memory; the result does not depend on it)

    Returns
    -------
    runs : list of (first, last) sample indices, inclusive
    score : (T,) sqrt(S_t / n)
    """
    T, n = w.shape
    half = max(int(round(0.5 * window / dt)), 1)
    m, _ = centred_sum(valid.astype(float), half)
    m = np.maximum(m, 1.0)
    n_eff = np.clip(m * dt / max(corr_time, dt), 1.0, m)
    score = np.empty(T)
    for lo, hi, s in _centred_blocks(w, valid, half, block):
        mean = s / m[lo:hi, None]
        score[lo:hi] = np.sqrt(n_eff[lo:hi] * np.einsum("ti,ti->t", mean, mean) / n)
    score[:skip] = 0.0
    runs, on, start = [], False, 0
    for k in range(T + 1):
        v = score[k] if k < T else -np.inf
        if not on and v > level:
            on, start = True, k
        elif on and v < release:
            on = False
            runs.append([start, k - 1])
    merged = []
    for a, b in runs:
        if merged and (a - merged[-1][1]) * dt <= merge:
            merged[-1][1] = b
        else:
            merged.append([a, b])
    out = [(a, b) for a, b in merged if (b - a) * dt >= min_duration]
    return out, score


@dataclass(frozen=True)
class Block:
    """The hypothesis chosen for one block of samples.

    first, last : sample indices (inclusive); forces : tuple of (disc 0-based,
    candidate index) of the chosen point forces (empty: none); chi2 : of the chosen
    hypothesis; energy : |z|^2 of the block's whitened mean (the chi^2 of 'none');
    n_eff : effective samples; point_ok : the chosen hypothesis passes the
    goodness-of-fit test; f : (k, 3) the forces, N.
    """

    first: int
    last: int
    forces: tuple
    chi2: float
    energy: float
    n_eff: float
    point_ok: bool
    f: np.ndarray


def fit_normal(A, b):
    """Batched least squares min |A_c f - b| by the normal equations.

    A (C, n, k), b (n,). Returns f (C, k), chi2 (C,) and (A^T A)^-1 (C, k, k);
    singular systems get a tiny ridge. Much faster than an SVD for k << n.
    """
    N = np.einsum("cni,cnj->cij", A, A)
    r = np.einsum("cni,n->ci", A, b)
    scale = np.maximum(np.einsum("cii->c", N) / N.shape[1], 1e-300)
    N = N + (1e-12 * scale)[:, None, None] * np.eye(N.shape[1])
    G = np.linalg.inv(N)
    f = np.einsum("cij,cj->ci", G, r)
    # the residual itself, not |b|^2 - f.r: that cancels catastrophically for nearly
    # collinear columns (two candidate points close together)
    res = np.einsum("cni,ci->cn", A, f) - b
    chi2 = np.einsum("cn,cn->c", res, res)
    return f, chi2, G


def _jac(model: Model, q, cands: Candidates) -> np.ndarray:
    """J^T of every candidate at q, (C, n, 3)."""
    _, J = model.points(q, cands.disc, cands.local)
    return np.transpose(J, (0, 2, 1))


def select(chis: dict, n: int, energy: float, *, alpha: float = 1e-4,
           alpha_add: float = 1e-3, rel_tol: float = 0.02, per_force: int = 4
           ) -> tuple[int, bool]:
    """Model selection among {0, 1, 2} forces, and the goodness-of-fit test.

    Forces are added while the likelihood ratio (the drop of chi^2) exceeds the
    chi^2_{per_force} quantile of ``alpha_add`` (a nested test of the hypotheses), the
    first force when 'none' fails the goodness-of-fit test.

    Parameters
    ----------
    chis : {k forces: chi^2}
    n : coordinates; energy : |z|^2, the chi^2 of 'none'
    alpha : false-alarm probability of the goodness-of-fit test
    alpha_add : false-alarm probability of adding a force
    rel_tol : a fit leaving less than this share of the signal energy passes (model
        errors grow with the signal: the torque record is not exact)

    Returns
    -------
    k : the number of forces chosen; ok : whether that hypothesis passes the test
    """
    def passes(j):
        return bool(chis[j] <= chi2_quantile(max(n - per_force * j, 1), alpha)
                    or chis[j] <= rel_tol * energy)

    k = 0 if passes(0) else 1
    add = chi2_quantile(per_force, alpha_add)
    while k + 1 in chis and chis[k] - chis[k + 1] > add:
        k += 1
    if not passes(k) and k + 1 in chis and passes(k + 1):
        k += 1
    return k, passes(k)


def block_hypotheses(model: Model, q, w, valid, W, runs, cands: Candidates, dt: float,
                     corr_time: float, *, block: float = 0.05, max_forces: int = 2,
                     alpha: float = 1e-4, rel_tol: float = 0.02) -> list[Block]:
    """Choose none, one or two point forces for each block of the active runs.

    Parameters
    ----------
    model : the robot; q : (T, n) the observer's q^; w : (T, n) whitened torques
    valid : (T,) bool; W : (n, n) the whitener (w = W tau)
    runs : (first, last) active ranges (:func:`active_intervals`)
    cands : candidate points; dt, corr_time : s
    block : s, block length; max_forces : 1 or 2

    Returns
    -------
    list of Block, in time order
    """
    n = w.shape[1]
    size = max(int(round(block / dt)), 1)
    out = []
    for a, b in runs:
        nb = max(int(round((b - a + 1) / size)), 1)
        edges = np.linspace(a, b + 1, nb + 1).round().astype(int)
        for i in range(nb):
            lo, hi = int(edges[i]), int(edges[i + 1]) - 1
            sel = np.arange(lo, hi + 1)
            sel = sel[valid[sel]]
            if sel.size == 0:
                continue
            m = sel.size
            n_eff = float(np.clip(m * dt / max(corr_time, dt), 1.0, m))
            z = np.sqrt(n_eff) * w[sel].mean(axis=0)
            qb = q[sel].mean(axis=0)
            A = np.sqrt(n_eff) * np.einsum("ij,cjk->cik", W, _jac(model, qb, cands))
            f1, c1, _ = fit_normal(A, z)
            i1 = int(np.argmin(c1))
            chis = {0: float(z @ z), 1: float(c1[i1])}
            picks = {0: (), 1: (i1,)}
            fs = {0: np.zeros((0, 3)), 1: f1[i1][None]}
            if max_forces >= 2 and len(cands) > 1:
                pair, c2, f2 = _best_pair(A, z, i1)
                chis[2], picks[2], fs[2] = c2, pair, f2
            k, ok = select(chis, n, chis[0], alpha=alpha, rel_tol=rel_tol)
            forces = tuple((int(cands.disc[j]), int(j)) for j in picks[k])
            out.append(Block(lo, hi, forces, chis[k], chis[0], n_eff, ok, fs[k]))
    return out


def _best_pair(A, z, i1: int, sweeps: int = 2):
    """Greedy two-force fit: the best partner of i1, then the best partner of that.

    A (C, n, 3) whitened J^T of the candidates, z (n,). Returns ((i, j), chi2, f (2, 3)).
    """
    C = A.shape[0]
    first = i1
    best = (None, np.inf, None)
    for _ in range(sweeps):
        AA = np.concatenate([np.broadcast_to(A[first], (C,) + A.shape[1:]), A], axis=2)
        f, c, _ = fit_normal(AA, z)
        c = np.where(np.arange(C) == first, np.inf, c)
        j = int(np.argmin(c))
        if c[j] < best[1] - 1e-12:
            best = ((first, j), float(c[j]), f[j].reshape(2, 3))
            first = j
        else:
            break
    return best
