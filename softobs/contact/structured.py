"""The offline contact estimator: contacts as the structure of the torque estimate.

Uses the whole log (zero-lag: samples after a change count as much as those before it)
and the contact structure (docs/contacts.md has the reasoning and the numbers):

1. the free-motion noise model of the observer's per-sample torque tau^
   (:func:`softobs.contact.identify.noise_model`, two passes) and its whitening;
2. segmentation (:mod:`softobs.contact.segment`): the active runs of the whitened
   torque, cut into blocks, each explained by none, one or two point forces (BIC), or
   flagged "not a point contact" when no such hypothesis explains it within the noise;
3. tracks: the blocks' forces linked into contacts (same disc, nearby point); each
   contact's point refined on a fine rim grid with the chi^2 summed over its blocks
   (the other contacts of each block fitted jointly);
4. the force time course f_k(t): per-sample weighted least squares of
   tau^_t = sum_k J_k(q^_t)^T f_k(t) over the contacts active at t (whitened), then a
   centred moving mean (a local-constant smoother, zero lag) inside the contact;
   per-component standard deviations from the least-squares covariance;
5. onset and end: where the force along its mean direction crosses 10, 50 and 90 % of
   its level (start = t_50 - 0.8 (t_90 - t_10): the time the force leaves zero), with
   an uncertainty from the noise at the crossing and the ramp's shape;
6. the structured torque sum_k J_k(q^)^T f_k(t) over the active contacts, zero where
   none is active, the observer's own torque where the point-force hypothesis fails.

Discs are 1-based in :class:`Contact` (as in the results) and 0-based in arrays.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np

from softobs.contact.detect import Interval
from softobs.contact.identify import (
    Candidates,
    NoiseModel,
    _whitener,
    noise_model,
    rim_candidates,
)
from softobs.contact.segment import (
    Block,
    active_intervals,
    block_hypotheses,
    chi2_quantile,
    fit_normal,
    select,
)
from softobs.contact.whiten import whiten_into
from softobs.model.dynamics import Model, rim_point

__all__ = ["Contact", "Settings", "StructuredEstimate", "estimate_contacts"]

POINT = "point"
NOT_POINT = "not a point contact"


@dataclass(frozen=True)
class Settings:
    """Settings of the offline contact estimator (s unless noted).

    window : width of the centred mean of the activity test
    level, release : activity thresholds, in units of the noise's own norm
    block : block length of the hypothesis test
    smooth : width of the centred mean of the force time course
    skip : no contact in the first ``skip`` s (the observer's start-up)
    alpha : false-alarm probability of the goodness-of-fit test
    rel_tol : share of the signal energy a point-force fit may leave unexplained
    rim_step : degrees, the coarse rim grid; refine_deg : the fine one
    max_forces : 1 or 2 simultaneous point forces per block
    min_blocks : blocks a contact needs
    """

    window: float = 0.1
    level: float = 3.0
    release: float = 2.0
    block: float = 0.05
    smooth: float = 0.1
    skip: float = 0.3
    alpha: float = 1e-4
    rel_tol: float = 0.02
    rim_step: float = 2.0
    refine_deg: float = 0.25
    max_forces: int = 2
    min_blocks: int = 2


@dataclass(frozen=True, eq=False)
class Contact:
    """One contact found by :func:`estimate_contacts` (SI units, world frame).

    kind : ``'point'`` or ``'not a point contact'`` (then only the times, peak_tau and
    coord are meaningful; the torque there is the observer's)
    start, end : s, when the force leaves and returns to zero; start_std, end_std : s
    first, last : sample indices of [start, end]
    disc : 1-based (0 for a non-point contact); point_local (3,) m in the disc frame;
    rim_deg : the rim angle or None (disc centre); label : 'rim 123.4' or 'centre'
    point_world (3,) m at the mean q^ of the contact
    force (3,) N: the mean of f(t) over the steady part; force_std (3,) its sd
    magnitude, magnitude_std : N
    time (m,) s, f (m, 3) N, f_std (m, 3) N: the force time course over [start, end]
    chi2, dof : the point fit summed over the contact's blocks; confidence : 1 -
    sqrt((chi2 + 1) / (chi2 on the best other disc + 1))
    peak_tau : N m, the largest |tau_observer| in the contact; coord : its coordinate
    """

    kind: str
    start: float
    end: float
    start_std: float
    end_std: float
    first: int
    last: int
    disc: int
    point_local: np.ndarray
    rim_deg: float | None
    label: str
    point_world: np.ndarray
    force: np.ndarray
    force_std: np.ndarray
    magnitude: float
    magnitude_std: float
    time: np.ndarray
    f: np.ndarray
    f_std: np.ndarray
    chi2: float
    dof: int
    confidence: float
    peak_tau: float
    coord: int

    def row(self, coords) -> dict:
        """Return the contacts.csv row (see :data:`softobs.io.results.STRUCTURED_COLUMNS`)."""
        point = self.kind == POINT
        nan = float("nan")
        return {"start": self.start, "end": self.end, "start_std": self.start_std,
                "end_std": self.end_std, "peak_tau": self.peak_tau,
                "coord": coords[self.coord], "kind": self.kind,
                "disc": self.disc if point else None,
                "point": self.label if point else "",
                "rim_deg": (self.rim_deg if self.rim_deg is not None else nan) if point
                else nan,
                "point_x": self.point_world[0] if point else nan,
                "point_y": self.point_world[1] if point else nan,
                "point_z": self.point_world[2] if point else nan,
                "fx": self.force[0] if point else nan, "fy": self.force[1] if point else nan,
                "fz": self.force[2] if point else nan,
                "fx_std": self.force_std[0] if point else nan,
                "fy_std": self.force_std[1] if point else nan,
                "fz_std": self.force_std[2] if point else nan,
                "force": self.magnitude if point else nan,
                "force_std": self.magnitude_std if point else nan,
                "chi2": self.chi2, "dof": self.dof,
                "confidence": self.confidence if point else nan}


@dataclass(frozen=True, eq=False)
class StructuredEstimate:
    """What :func:`estimate_contacts` found in one observer run.

    tau : (T, n) the structured torque estimate; contacts : tuple of Contact in onset
    order; blocks : the segmentation's blocks; score : (T,) the activity statistic;
    noise : the free-motion NoiseModel of tau^; level : dict for summary.json
    """

    tau: np.ndarray
    contacts: tuple
    blocks: tuple
    score: np.ndarray
    noise: NoiseModel
    level: dict = field(default_factory=dict)

    def intervals(self) -> list[Interval]:
        """Return the contacts as :class:`softobs.contact.detect.Interval` (old interface)."""
        return [Interval(c.start, c.end, c.peak_tau, c.coord, c.first, c.last)
                for c in self.contacts]

    def sample_forces(self) -> np.ndarray:
        """Sum of the point contacts' forces per sample, (T, 3) N, NaN where none."""
        T = self.tau.shape[0]
        out = np.zeros((T, 3))
        on = np.zeros(T, dtype=bool)
        for c in self.contacts:
            if c.kind == POINT:
                out[c.first:c.last + 1] += c.f
                on[c.first:c.last + 1] = True
        out[~on] = np.nan
        return out


# --------------------------------------------------------------------------- helpers
def _circ(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


def _crossing(t, g, k0: int, frac_level: float, step: int, stop: int, persist: int = 6
              ) -> tuple[float, int]:
    """Time where g crosses ``frac_level`` walking from k0 by ``step`` (+-1) to ``stop``.

    A crossing counts only if g stays below the level for ``persist`` samples (or up
    to ``stop``): a noise dip on the plateau is none. Linear interpolation between the
    two samples around the crossing; the stop sample's time if there is none.
    Returns (time, index of the first sample past it).
    """
    k = k0
    while k != stop:
        j = k + step
        if g[j] < frac_level:
            end = j + step * (persist - 1)
            end = min(end, stop) if step > 0 else max(end, stop)
            lo, hi = (j, end) if step > 0 else (end, j)
            if np.all(g[lo:hi + 1] < frac_level):
                d = g[k] - g[j]
                x = (g[k] - frac_level) / d if d > 0 else 0.5
                return float(t[k] + x * (t[j] - t[k])), j
        k = j
    return float(t[stop]), stop


def _time_std(sd: float, level: float, width: float, dt: float, gap: float) -> float:
    """Return the sd (s) of a crossing time.

    The noise ``sd`` over the slope 0.8 level / width, the sampling, the ramp shape
    (0.3 of the 10-90 % width) and a dropout ``gap``.
    """
    slope = 0.8 * level / max(width, dt)
    return float(np.sqrt((sd / slope) ** 2 + dt ** 2 / 12 + (0.3 * width) ** 2
                         + gap ** 2 / 12))


def _smooth(x, valid, half: int):
    """Centred mean of x (m, ...) over +-half valid samples (truncated), (m, ...)."""
    m = x.shape[0]
    xv = np.where(valid.reshape((-1,) + (1,) * (x.ndim - 1)), x, 0.0)
    c = np.concatenate([np.zeros((1,) + x.shape[1:]), np.cumsum(xv, axis=0)])
    cv = np.concatenate([[0.0], np.cumsum(valid.astype(float))])
    k = np.arange(m)
    lo, hi = np.maximum(k - half, 0), np.minimum(k + half + 1, m)
    cnt = np.maximum(cv[hi] - cv[lo], 1.0)
    return (c[hi] - c[lo]) / cnt.reshape((-1,) + (1,) * (x.ndim - 1)), cv[hi] - cv[lo]


@dataclass
class _Track:
    disc: int                       # 0-based
    rim: float                      # degrees or NaN (centre)
    blocks: list                    # (block index, slot in the block's forces)


def _tracks(blocks, cands, settings: Settings, valid_cum, size: int) -> list[_Track]:
    """Link the blocks' point forces into contacts.

    A force continues the open contact on its disc (the nearest in rim angle when a
    disc has several: the rim angle of one block alone can be ambiguous, see
    :mod:`softobs.contact.identify`); a contact closes after two blocks' worth of
    valid samples without it (a dropout does not end a contact).
    """
    done, open_ = [], []

    def gap(tr, b):
        last = blocks[tr.blocks[-1][0]].last
        return valid_cum[b.first] - valid_cum[last + 1]

    for bi, b in enumerate(blocks):
        still = []
        for tr in open_:
            (done if gap(tr, b) > 2 * size else still).append(tr)
        open_ = still
        if not b.point_ok:
            continue
        used = set()
        for slot, (disc, ci) in enumerate(b.forces):
            rim = float(cands.rim_deg[ci])
            best, bd = None, np.inf
            for ti, tr in enumerate(open_):
                if ti in used or tr.disc != disc:
                    continue
                d = 0.0 if (np.isnan(rim) or np.isnan(tr.rim)) else _circ(rim, tr.rim)
                if d < bd:
                    best, bd = ti, d
            if best is None:
                open_.append(_Track(disc, rim, [(bi, slot)]))
                used.add(len(open_) - 1)
            else:
                open_[best].blocks.append((bi, slot))
                used.add(best)
    done.extend(open_)
    done.sort(key=lambda tr: tr.blocks[0][0])
    return [t for t in done if len(t.blocks) >= settings.min_blocks]


def _refine_point(model: Model, tr: _Track, blocks, bq, bz, bA, cands, settings,
                  others) -> tuple:
    """Find the point of a track: chi^2 summed over its blocks, other forces joint.

    The coarse candidates of its disc, then a fine rim grid around the best. Returns
    (local (3,), rim or NaN, label, chi2, chi2 on the best other disc, dof).
    """
    k = tr.disc
    on_k = np.flatnonzero(cands.disc == k)
    other = cands.disc != k

    def total(idx_loc, with_other):
        """chi^2 summed over the track's blocks for points (P, 3) on disc k."""
        tot = np.zeros(idx_loc.shape[0])
        tot_o = np.zeros(int(other.sum()))
        dof = 0
        for bi, s in tr.blocks:
            z, A_all = bz[bi], bA[bi]
            sq = np.sqrt(blocks[bi].n_eff)
            _, J = model.points(bq[bi], np.full(idx_loc.shape[0], k), idx_loc)
            A = sq * np.einsum("ij,ckj->cik", others["W"], J)               # (P, n, 3)
            rest = [blocks[bi].forces[j][1] for j in range(len(blocks[bi].forces)) if j != s]
            if rest:
                Ar = np.concatenate([A_all[c] for c in rest], axis=1)        # (n, 3 r)
                A = np.concatenate([A, np.broadcast_to(Ar, (A.shape[0],) + Ar.shape)], axis=2)
            tot += fit_normal(A, z)[1]
            if with_other and other.any():
                Ao = A_all[other]
                if rest:
                    Ao = np.concatenate([Ao, np.broadcast_to(Ar, (Ao.shape[0],) + Ar.shape)],
                                        axis=2)
                tot_o += fit_normal(Ao, z)[1]
            dof += z.shape[0] - 3 * (1 + len(rest))
        return tot, tot_o, dof

    coarse, tot_other, dof = total(cands.local[on_k], True)
    j = int(np.argmin(coarse))
    best_rim = float(cands.rim_deg[on_k[j]])
    c_other = float(tot_other.min()) if tot_other.size else float("inf")
    if not np.isfinite(best_rim):                       # the centre
        return model.centroid[k], float("nan"), "centre", float(coarse[j]), c_other, dof
    fine_rim = (best_rim + np.arange(-settings.rim_step, settings.rim_step + 1e-9,
                                     settings.refine_deg)) % 360.0
    fine_loc = np.array([rim_point(model.radius[k], th) for th in fine_rim])
    fine, _, _ = total(fine_loc, False)
    j = int(np.argmin(fine))
    rim = float(fine_rim[j])
    return fine_loc[j], rim, f"rim {rim:.1f}", float(fine[j]), c_other, dof


# --------------------------------------------------------------------------- torque
#: samples per block of the per-sample torque computations: each block's temporaries
#: are a few MB, and a sample's arithmetic does not depend on the block it falls in
BLOCK_SAMPLES = 32768


def _blocks(T: int, block: int):
    """Yield (lo, hi) ranges of at most ``block`` samples covering 0 .. T."""
    block = max(int(block), 1)
    for lo in range(0, T, block):
        yield lo, min(lo + block, T)


def _poly_block(x, lo: int, hi: int, half: int, Pk):
    """Return the local fit's coefficients (hi - lo, 3, n) at samples lo .. hi - 1 of x (T, n).

    The rows lo - half .. hi - 1 + half of x padded with its first and last rows, as
    one window of the whole padded record: the same einsum per sample.
    """
    T = x.shape[0]
    a, b = lo - half, hi + half
    parts = []
    if a < 0:
        parts.append(np.repeat(x[:1], -a, 0))
    parts.append(x[max(a, 0):min(b, T)])
    if b > T:
        parts.append(np.repeat(x[-1:], b - T, 0))
    xp = np.concatenate(parts) if len(parts) > 1 else parts[0]
    win = np.lib.stride_tricks.sliding_window_view(xp, 2 * half + 1, axis=0)  # (m, n, 2h+1)
    return np.einsum("pk,tnk->tpn", Pk, win)


def local_poly(time, x, half: int, order: int = 3, *, block: int = BLOCK_SAMPLES):
    """Centred local polynomial fit (Savitzky-Golay) of x (T, n) on +-half samples.

    Zero lag: the fit at sample k uses k - half .. k + half (the ends are padded with
    the first and last values). Returns the value, first and second derivative, each
    (T, n), on the median sample interval of ``time``. Computed in blocks of ``block``
    samples (bounded memory; the same numbers for any block size).
    """
    x = np.asarray(x, dtype=float)
    T = x.shape[0]
    dt = float(np.median(np.diff(time))) if T > 1 else 1.0
    if half < 1 or T < 2 * half + 1:
        z = np.zeros_like(x)
        return x.copy(), z, z
    k = np.arange(-half, half + 1) * dt
    P = np.linalg.pinv(np.vander(k, order + 1, increasing=True))      # (order + 1, 2h + 1)
    out = np.empty((3,) + x.shape)
    for lo, hi in _blocks(T, block):
        c = _poly_block(x, lo, hi, half, P[:3])
        out[0, lo:hi] = c[:, 0]
        out[1, lo:hi] = c[:, 1]
        out[2, lo:hi] = 2.0 * c[:, 2]
    return out[0], out[1], out[2]


def _filled(t, qmeas, ok, okidx, lo: int, hi: int):
    """Rows lo .. hi - 1 of q_m (T, n) with the unmeasured ones interpolated linearly.

    The interpolation of a row uses only the measured rows around it, so a block's rows
    are those of the whole record interpolated at once.
    """
    q = np.array(qmeas[lo:hi], dtype=float)
    miss = np.flatnonzero(~ok[lo:hi])
    if miss.size:
        s0 = max(int(np.searchsorted(okidx, lo)) - 1, 0)
        s1 = min(int(np.searchsorted(okidx, hi)) + 1, okidx.size)
        near = okidx[s0:s1]
        for i in range(q.shape[1]):
            q[miss, i] = np.interp(t[lo + miss], t[near], qmeas[near, i])
    return q


def offline_torque(model: Model, est, half: int = 6, order: int = 3, *,
                   block: int = BLOCK_SAMPLES):
    """Compute the zero-lag per-sample torque of a log from the observer's measurement.

    tau = ID(q_s, qd_s, qdd_s) + [S(q_m) - S(q_s)], with ID the inverse dynamics
    M qdd + h + dV/dq - P b + D (MODEL.md 4), S(q) = ID(q, 0, 0) its static part,
    and (q_s, qd_s, qdd_s) a centred local cubic fit of q_m over +-``half`` samples
    (gaps interpolated linearly). The static part, which carries nearly all of the
    torque's information and noise, is evaluated at q_m itself: its noise is white,
    K dq_m, as in the static Cramer-Rao bound; the dynamic part is smoothed without lag.

    Parameters
    ----------
    model : the robot; est : an Estimate (``time``, ``q_meas``, ``measured``,
        ``pressure``, and ``q`` where nothing is measured)
    block : samples per block of the computation (memory; the result does not
        depend on it)

    Returns
    -------
    tau : (T, n) N m; valid : (T,) bool, the measured samples
    """
    t = np.asarray(est.time, dtype=float)
    qmeas = np.asarray(est.q_meas)
    ok = np.asarray(est.measured, dtype=bool) & np.all(np.isfinite(qmeas), axis=1)
    if ok.sum() < 2:
        return np.asarray(est.tau_raw, dtype=float), ok
    T, n = qmeas.shape
    P = np.asarray(est.pressure, dtype=float)
    okidx = np.flatnonzero(ok)
    if half < 1 or T < 2 * half + 1:
        qm = _filled(t, qmeas, ok, okidx, 0, T)
        qs, qds, qdds = local_poly(t, qm, half, order)
        return (model.inverse_dynamics(qs, qds, qdds, P)[0]
                + model.static_batch(qm, P) - model.static_batch(qs, P)), ok
    dt = float(np.median(np.diff(t)))
    k = np.arange(-half, half + 1) * dt
    Pk = np.linalg.pinv(np.vander(k, order + 1, increasing=True))[:3]  # as in local_poly
    tau = np.empty((T, n))
    for lo, hi in _blocks(T, block):
        a, b = max(lo - half, 0), min(hi + half, T)
        qm = _filled(t, qmeas, ok, okidx, a, b)                    # rows a .. b - 1
        # the fit at lo .. hi - 1 from the rows around them (padded at the record's ends)
        c = _poly_block(qm, lo - a, hi - a, half, Pk)
        qs, qds, qdds = c[:, 0], c[:, 1], 2.0 * c[:, 2]
        Pb, qmb = P[lo:hi], qm[lo - a:hi - a]
        tau[lo:hi] = (model.inverse_dynamics(qs, qds, qdds, Pb)[0]
                      + model.static_batch(qmb, Pb) - model.static_batch(qs, Pb))
    return tau, ok


def empirical_noise(time, tau, valid, runs, *, skip: int = 0, margin: float = 0.2,
                    shrink: float = 0.05) -> NoiseModel | None:
    """Estimate the free-motion covariance of tau (T, n), white in time.

    Over the free samples (valid, after ``skip``, outside the ``runs`` widened by
    ``margin`` s), shrunk by ``shrink`` towards its diagonal. None with fewer than
    10 n free samples.
    """
    T, n = tau.shape
    free = np.asarray(valid, dtype=bool).copy()
    free[:skip] = False
    for a, b in runs:
        free &= ~((time >= time[a] - margin) & (time <= time[b] + margin))
    if free.sum() < 10 * n:
        return None
    # the medians a coordinate at a time (each column's own: the same order statistics)
    x = tau[free]
    x -= np.array([np.median(x[:, i]) for i in range(n)])
    # robust scale per coordinate (MAD), correlation from the samples within 5 sigma
    sig = np.maximum(1.4826 * np.array([np.median(np.abs(x[:, i])) for i in range(n)]),
                     1e-300)
    keep = np.ones(x.shape[0], dtype=bool)
    for i in range(n):
        keep &= np.abs(x[:, i]) <= 5.0 * sig[i]
    C = _cov_rows(x, keep if keep.sum() > 10 * n else None)
    C = (1.0 - shrink) * C + shrink * np.diag(np.diag(C))
    return NoiseModel(C, 0.0)


class _Whitened:
    """The rows of ``x @ W.T`` (x (T, n)) made when sliced, for one pass over them.

    ``w[a:b]`` is rows a..b-1 of the whole whitened record, bit for bit: each row is
    computed on its own (:mod:`softobs.contact.whiten`).
    """

    def __init__(self, x, W):
        self.x = x
        self.W = W
        self.shape = x.shape

    def __getitem__(self, rows: slice) -> np.ndarray:
        lo, hi, step = rows.indices(self.shape[0])
        if step != 1:
            raise IndexError("_Whitened: only contiguous row slices")
        hi = max(hi, lo)
        return whiten_into(self.x[lo:hi], self.W, np.empty((hi - lo, self.shape[1])))


def _abs_max(x, valid, block: int = BLOCK_SAMPLES) -> float:
    """Return max |x[valid]| of x (T, n) (a block of samples at a time)."""
    out = 0.0
    for lo, hi in _blocks(x.shape[0], block):
        v = valid[lo:hi]
        if v.any():
            out = max(out, float(np.max(np.abs(x[lo:hi][v]))))
    return out


def _cov_rows(x, keep=None, block: int = BLOCK_SAMPLES) -> np.ndarray:
    """Return ``np.cov(x[keep].T)`` (n, n) for x (N, n), without a copy of x[keep].

    The same arithmetic as np.cov (its layout too): the variables are the columns of
    ``x[keep]``, their means removed in place, the product with the transpose over
    N - 1. ``x`` is overwritten: its kept rows are moved to its front, in order.
    """
    if keep is not None:
        m = 0
        for lo, hi in _blocks(x.shape[0], block):       # rows only move forward
            rows = x[lo:hi][keep[lo:hi]]
            x[m:m + rows.shape[0]] = rows
            m += rows.shape[0]
        x = x[:m]
    X = x.T                                                  # (n, N), a view
    X -= np.average(X, axis=1)[:, None]
    c = np.dot(X, X.T.conj())
    c *= np.true_divide(1, X.shape[1] - 1)
    return c


def _refit_blocks(model: Model, blocks, bq, bz, W, cands, est_pts, settings):
    """Explain every block by none, one or two of the contact points found.

    est_pts : (disc 0-based, local (3,), rim or NaN) of the first pass's contacts. A
    block takes the best such hypothesis (:func:`softobs.contact.segment.select`, 3
    parameters per force) when it passes the goodness-of-fit test and is not
    significantly worse than the block's own free fit. Returns the blocks and the
    candidates extended by the points (their indices in the blocks' forces).
    """
    from itertools import combinations

    E = len(est_pts)
    C0 = len(cands)
    ext = Candidates(np.concatenate([cands.disc, [d for d, _, _ in est_pts]]),
                     np.vstack([cands.local, np.array([x for _, x, _ in est_pts])]),
                     np.concatenate([cands.rim_deg, [r for _, _, r in est_pts]]),
                     cands.label + tuple(f"rim {r:.1f}" if np.isfinite(r) else "centre"
                                         for _, _, r in est_pts), cands.grid)
    hyps = [()] + [(i,) for i in range(E)] + list(combinations(range(E), 2))
    hyps = [h for h in hyps if len(h) <= settings.max_forces]
    out = []
    for b, qb, z in zip(blocks, bq, bz, strict=True):
        n = z.shape[0]
        _, J = model.points(qb, [d for d, _, _ in est_pts], ext.local[C0:])
        Ae = np.sqrt(b.n_eff) * np.einsum("ij,ckj->cik", W, J)            # (E, n, 3)
        best = {}
        for h in hyps:
            if not h:
                best[0] = (float(z @ z), h, np.zeros((0, 3)))
                continue
            A = np.concatenate([Ae[i] for i in h], axis=1)[None]
            f, c2, _ = fit_normal(A, z)
            if len(h) not in best or c2[0] < best[len(h)][0]:
                best[len(h)] = (float(c2[0]), h, f[0].reshape(-1, 3))
        chis = {k: v[0] for k, v in best.items()}
        k, ok = select(chis, n, chis[0], alpha=settings.alpha, rel_tol=settings.rel_tol,
                       per_force=3)
        c2, h, f = best[k]
        if not np.isfinite(b.chi2):
            # a quiet block: a known point only where it is significant (likelihood
            # ratio against none at the selection's level) and the fit is good
            close = k > 0 and chis[0] - c2 > chi2_quantile(3 * k, 1e-3)
        else:
            close = (c2 <= chi2_quantile(max(n - 3 * k, 1), settings.alpha)
                     or c2 - b.chi2 <= chi2_quantile(4, 1e-3))
        if ok and close:
            out.append(Block(b.first, b.last, tuple((est_pts[i][0], C0 + i) for i in h),
                             c2, b.energy, b.n_eff, True, f))
        else:
            out.append(b)
    return out, ext


# --------------------------------------------------------------------------- main
def estimate_contacts(model: Model, est, settings: Settings = Settings(), *,
                      torque=None, valid=None, noise: NoiseModel | None = None,
                      owned: bool = False) -> StructuredEstimate:
    """Find every contact in an observer run and build the structured torque.

    Parameters
    ----------
    model : softobs.model.dynamics.Model
        The robot.
    est : softobs.observe.observer.Estimate
        The observer's run: its ``time`` (T,), ``q`` (T, n), ``tau`` (T, n) (reported
        where the point-force hypothesis fails) and what :func:`offline_torque` reads.
    settings : Settings, optional
    torque : (T, n) N m, optional
        The per-sample torque record to explain; default :func:`offline_torque`.
    valid : (T,) bool, optional
        Its usable samples (default: the measured ones).
    noise : NoiseModel, optional
        Of ``torque``; default its free-motion covariance (:func:`empirical_noise`),
        two passes (the first with a robust model-shaped one,
        :func:`softobs.contact.identify.noise_model`).
    owned : bool, optional
        ``torque`` is the caller's to give away (e.g. :func:`offline_torque`'s): it is
        whitened in place instead of copied.

    Returns
    -------
    StructuredEstimate
    """
    time = np.asarray(est.time, dtype=float)
    q = np.asarray(est.q, dtype=float)
    if torque is None:
        tau_raw, ok = offline_torque(model, est)
        valid = ok if valid is None else np.asarray(valid, dtype=bool) & ok
    else:
        tau_raw = np.asarray(torque, dtype=float)
        valid = (np.asarray(est.measured, dtype=bool) if valid is None
                 else np.asarray(valid, dtype=bool))
    T, n = tau_raw.shape
    valid = valid & np.all(np.isfinite(tau_raw), axis=1)
    dt = float(np.median(np.diff(time))) if T > 1 else 1.0
    skip = int(np.searchsorted(time, time[0] + settings.skip))

    peak = _abs_max(tau_raw, valid) if valid.any() else 0.0

    def runs_for(nm, record, keep="copy"):
        # a floor far below any real noise keeps a noise-free record's whitening finite
        W = _whitener(nm.cov + ((1e-10 * peak) ** 2 + 1e-300) * np.eye(n))
        # each row of the product is its own: the unused rows are zeroed afterwards
        # (no masked copy of the record). keep: 'in place', the record (no longer needed)
        # becomes its whitened self, a row at a time; 'copy', a new array;
        # 'no', the whitened rows are made as the score needs them (the first pass)
        if keep == "no":
            runs, score = active_intervals(_Whitened(record, W), valid, dt,
                                           nm.correlation_time, window=settings.window,
                                           level=settings.level, release=settings.release,
                                           skip=skip)
            return W, None, runs, score
        w = whiten_into(record, W, record if keep == "in place" else
                        np.empty(record.shape))
        w[~valid] = 0.0
        runs, score = active_intervals(w, valid, dt, nm.correlation_time,
                                       window=settings.window, level=settings.level,
                                       release=settings.release, skip=skip)
        return W, w, runs, score

    if noise is None:
        proxy = SimpleNamespace(time=time, q=q, pressure=est.pressure, tau_raw=tau_raw)
        nm = noise_model(model, proxy, (), signal="raw", corr_time=0.0)
        runs = runs_for(nm, tau_raw, keep="no")[2]   # the first pass's record is not kept
        nm = empirical_noise(time, tau_raw, valid, runs, skip=skip) or nm
        del proxy
    else:
        nm = noise
    W, w, runs, score = runs_for(nm, tau_raw,
                                 keep="in place" if torque is None or owned else "copy")
    del tau_raw                             # from here on the whitened record w is used
    cands = rim_candidates(model, settings.rim_step)
    blocks = block_hypotheses(model, q, w, valid, W, runs, cands, dt, nm.correlation_time,
                              block=settings.block, max_forces=settings.max_forces,
                              alpha=settings.alpha, rel_tol=settings.rel_tol)
    noise_ok = not np.median(nm.floor) <= 1e-9 * peak
    if not noise_ok:
        # a noise-free record (the paper's simulated cases): no test can tell a point
        # force from any other torque, so none is claimed
        blocks = [dataclasses.replace(b, point_ok=False) for b in blocks]
    # the blocks' whitened means and candidate matrices, for the point refinement
    bq, bz, bA = [], [], []
    for b in blocks:
        sel = np.arange(b.first, b.last + 1)
        sel = sel[valid[sel]]
        qb = q[sel].mean(axis=0)
        _, J = model.points(qb, cands.disc, cands.local)
        bq.append(qb)
        bz.append(np.sqrt(b.n_eff) * w[sel].mean(axis=0))
        bA.append(np.sqrt(b.n_eff) * np.einsum("ij,ckj->cik", W, J))
    size = max(int(round(settings.block / dt)), 1)
    valid_cum = np.concatenate([[0], np.cumsum(valid)])
    tracks = _tracks(blocks, cands, settings, valid_cum, size)
    points = [_refine_point(model, tr, blocks, bq, bz, bA, cands, settings, {"W": W})
              for tr in tracks]
    # second pass: every block against the points of the contacts found (fewer
    # parameters, no greedy search), then the contacts anew
    est_pts = [(tr.disc, pt[0], pt[1]) for tr, pt in zip(tracks, points, strict=True)
               if len(tr.blocks) >= 2 * settings.min_blocks and noise_ok]
    if est_pts:
        # the quiet parts too, tiled in blocks: against known points a contact is
        # visible below the activity test's level (3 unknowns instead of n)
        inside = np.zeros(T, dtype=bool)
        for a, b in runs:
            inside[a:b + 1] = True
        quiet = []
        for lo in range(skip, T, size):
            hi = min(lo + size, T) - 1
            sel = np.arange(lo, hi + 1)
            sel = sel[valid[sel] & ~inside[sel]]
            if sel.size < max(size // 2, 1):
                continue
            m = sel.size
            quiet.append(Block(int(sel[0]), int(sel[-1]), (), float("inf"), 0.0, float(m),
                               False, np.zeros((0, 3))))
            bq.append(q[sel].mean(axis=0))
            bz.append(np.sqrt(m) * w[sel].mean(axis=0))
        blocks = blocks + quiet
        blocks, cands = _refit_blocks(model, blocks, bq, bz, W, cands, est_pts, settings)
        keep = [i for i, b in enumerate(blocks) if b.forces or i < len(blocks) - len(quiet)]
        order = sorted(keep, key=lambda i: blocks[i].first)
        blocks = [blocks[i] for i in order]
        bq = [bq[i] for i in order]
        bz = [bz[i] for i in order]
        bA = [np.sqrt(b.n_eff) * np.einsum("ij,ckj->cik", W,
                                           model.points(qb, cands.disc, cands.local)[1])
              for b, qb in zip(blocks, bq, strict=True)]
        tracks = _tracks(blocks, cands, settings, valid_cum, size)
        points = [_refine_point(model, tr, blocks, bq, bz, bA, cands, settings, {"W": W})
                  for tr in tracks]

    # extended spans: one block (and the smoothing half-width) beyond the blocks
    size = max(int(round(settings.block / dt)), 1)
    ext = size + int(round(0.5 * settings.smooth / dt))
    spans = []
    vidx = np.flatnonzero(valid)
    for tr in tracks:
        a = blocks[tr.blocks[0][0]].first
        b = blocks[tr.blocks[-1][0]].last
        # ext valid samples beyond the blocks (a dropout does not shorten the reach)
        ia = int(np.searchsorted(vidx, a))
        ib = int(np.searchsorted(vidx, b, side="right")) - 1
        a2 = int(vidx[max(ia - ext, 0)]) if vidx.size else a
        b2 = int(vidx[min(ib + ext, vidx.size - 1)]) if vidx.size else b
        spans.append((max(min(a2, a), skip), min(max(b2, b), T - 1)))

    # per-sample least squares over the tracks active at each sample
    K = len(tracks)
    F = [np.full((b - a + 1, 3), np.nan) for a, b in spans]
    Fcov = [np.full((b - a + 1, 3, 3), np.nan) for a, b in spans]
    Jt = [np.zeros((b - a + 1, n, 3)) for a, b in spans]
    if K:
        lo = min(a for a, _ in spans)
        hi = max(b for _, b in spans)
        for t in range(lo, hi + 1):
            act = [k for k in range(K) if spans[k][0] <= t <= spans[k][1]]
            if not act:
                continue
            _, J = model.points(q[t], [tracks[k].disc for k in act],
                                np.array([points[k][0] for k in act]))   # (a, 3, n)
            for i, k in enumerate(act):
                Jt[k][t - spans[k][0]] = J[i].T
            if not valid[t]:
                continue
            A = (W @ np.concatenate([J[i].T for i in range(len(act))], axis=1))  # (n, 3a)
            N = A.T @ A
            try:
                Ninv = np.linalg.inv(N)
            except np.linalg.LinAlgError:
                Ninv = np.linalg.pinv(N)
            f = Ninv @ (A.T @ w[t])
            for i, k in enumerate(act):
                F[k][t - spans[k][0]] = f[3 * i:3 * i + 3]
                Fcov[k][t - spans[k][0]] = Ninv[3 * i:3 * i + 3, 3 * i:3 * i + 3]

    # not-a-point regions: runs of failed blocks
    bad = []
    for b in blocks:
        if not b.point_ok:
            if bad and b.first <= bad[-1][1] + size + 1:
                bad[-1][1] = b.last
            else:
                bad.append([b.first, b.last])

    tau_s = np.zeros((T, n))
    contacts = []
    half = max(int(round(0.5 * settings.smooth / dt)), 1)
    tc = max(nm.correlation_time, dt)
    obs = np.asarray(est.tau, dtype=float)
    for k, tr in enumerate(tracks):
        a, b = spans[k]
        t_k = time[a:b + 1]
        Fk, Ck = F[k], Fcov[k]
        ok = np.all(np.isfinite(Fk), axis=1)
        if ok.sum() < 3:
            continue
        core_a = blocks[tr.blocks[0][0]].first - a
        core_b = blocks[tr.blocks[-1][0]].last - a
        mid = np.zeros(Fk.shape[0], dtype=bool)
        mid[core_a:core_b + 1] = True
        mid &= ok
        if not mid.any():
            mid = ok
        fbar = np.median(Fk[mid], axis=0)
        L = float(np.linalg.norm(fbar))
        if not L > 0:
            continue
        u = fbar / L
        g = np.where(ok, Fk @ u, 0.0)
        g3, _ = _smooth(g, ok, 1)
        sd_g = np.sqrt(np.maximum(np.einsum("i,mij,j->m", u, np.where(
            ok[:, None, None], Ck, 0.0), u), 0.0)) / np.sqrt(3.0)
        # plateau level: median over the core; walk out from its middle over the valid
        # samples (a dropout is no crossing)
        lev = float(np.median(g3[mid]))
        vi = np.flatnonzero(ok)
        tv, gv, sv = t_k[vi], g3[vi], sd_g[vi]
        pos = np.searchsorted(vi, np.flatnonzero(mid))
        k0 = int(pos[len(pos) // 2])
        m = gv.shape[0]
        # the 50 % crossings outward from the middle, then the 10 % ones further out
        # and the 90 % ones back inward (noise on the plateau is no crossing)
        t50a, j50a = _crossing(tv, gv, k0, 0.5 * lev, -1, 0)
        t10a, _ = _crossing(tv, gv, j50a, 0.1 * lev, -1, 0)
        t90a, _ = _crossing(tv, -gv, j50a, -0.9 * lev, 1, k0)
        t50b, j50b = _crossing(tv, gv, k0, 0.5 * lev, 1, m - 1)
        t10b, _ = _crossing(tv, gv, j50b, 0.1 * lev, 1, m - 1)
        t90b, _ = _crossing(tv, -gv, j50b, -0.9 * lev, -1, k0)
        ra, rb = max(t90a - t10a, 0.0), max(t10b - t90b, 0.0)
        # the 10-90 % width includes the estimator's own blur (~25 ms): half of it
        # (a ramp's half-width for the true 10-90 % width of a smooth step) is the
        # compromise between 10-ms and 50-ms ramps
        start, end = t50a - 0.5 * ra, t50b + 0.5 * rb

        # a crossing inside a dropout is known only to within the gap
        ga_ = float(tv[j50a] - tv[max(j50a - 1, 0)]) if j50a > 0 else dt
        gb_ = float(tv[min(j50b + 1, m - 1)] - tv[j50b]) if j50b < m - 1 else dt
        gap_a = ga_ if ga_ > 1.5 * dt else 0.0
        gap_b = gb_ if gb_ > 1.5 * dt else 0.0
        m = t_k.shape[0]
        start_std = _time_std(sv[j50a], lev, ra, dt, gap_a)
        end_std = _time_std(sv[j50b], lev, rb, dt, gap_b)
        i0 = int(np.clip(np.searchsorted(t_k, start, side="left"), 0, m - 1))
        i1 = int(np.clip(np.searchsorted(t_k, end, side="right") - 1, i0, m - 1))
        inside = np.zeros(m, dtype=bool)
        inside[i0:i1 + 1] = True
        v = ok & inside
        # the time course: centred mean inside [start, end] (zero lag)
        fs, cnt = _smooth(Fk[i0:i1 + 1], v[i0:i1 + 1], half)
        cs, _ = _smooth(np.where(v[i0:i1 + 1, None, None], Ck[i0:i1 + 1], 0.0),
                        v[i0:i1 + 1], half)
        n_eff = np.clip(cnt * dt / tc, 1.0, np.maximum(cnt, 1.0))
        f_std = np.sqrt(np.maximum(np.diagonal(cs, axis1=1, axis2=2), 0.0)
                        / n_eff[:, None])
        have = cnt > 0
        if have.any() and not have.all():
            # a dropout longer than the smoothing window: the force is interpolated
            # across it, its sd grows with the distance to the nearest measured sample
            idx = np.arange(fs.shape[0])
            hv = np.flatnonzero(have)
            dist = np.abs(idx[:, None] - hv[None, :]).min(axis=1)
            for c in range(3):
                fs[~have, c] = np.interp(idx[~have], hv, fs[hv, c])
                f_std[~have, c] = np.interp(idx[~have], hv, f_std[hv, c])
            f_std *= np.sqrt(1.0 + dist / half)[:, None]
        # steady part: between the 90 % crossings
        steady = v & (t_k >= t90a) & (t_k <= t90b)
        if steady.sum() < 3:
            steady = v
        fm = Fk[steady].mean(axis=0)
        ms = int(steady.sum())
        ne = float(np.clip(ms * dt / tc, 1.0, ms))
        cov_m = Ck[steady].mean(axis=0) / ne
        rel = points[k][3] / max(points[k][5], 1)
        cov_m = cov_m * max(1.0, rel)                   # the fit is worse than the noise
        mag = float(np.linalg.norm(fm))
        um = fm / mag if mag > 0 else np.zeros(3)
        # the torque of this contact
        ga, gb = a + i0, a + i1
        tau_s[ga:gb + 1] += np.einsum("mij,mj->mi", Jt[k][i0:i1 + 1], fs)
        qm = q[ga:gb + 1].mean(axis=0)
        xw, _ = model.points(qm, [tr.disc], points[k][0][None, :])
        seg = np.abs(obs[ga:gb + 1])
        pi, pc = np.unravel_index(np.argmax(seg), seg.shape)
        c2, c_other = points[k][3], points[k][4]
        conf = 1.0 - min(1.0, float(np.sqrt((c2 + 1.0) / (c_other + 1.0))))
        contacts.append(Contact(
            kind=POINT, start=float(start), end=float(end), start_std=start_std,
            end_std=end_std, first=ga, last=gb, disc=tr.disc + 1,
            point_local=np.array(points[k][0]),
            rim_deg=points[k][1] if np.isfinite(points[k][1]) else None,
            label=points[k][2], point_world=xw[0], force=fm,
            force_std=np.sqrt(np.maximum(np.diag(cov_m), 0.0)), magnitude=mag,
            magnitude_std=float(np.sqrt(max(um @ cov_m @ um, 0.0))),
            time=time[ga:gb + 1], f=fs, f_std=f_std, chi2=c2, dof=int(points[k][5]),
            confidence=conf, peak_tau=float(seg[pi, pc]), coord=int(pc)))
    for a, b in bad:
        tau_s[a:b + 1] = obs[a:b + 1]
        seg = np.abs(obs[a:b + 1])
        pi, pc = np.unravel_index(np.argmax(seg), seg.shape)
        sel = [bl for bl in blocks if bl.first >= a and bl.last <= b]
        c2 = float(sum(bl.chi2 for bl in sel))
        contacts.append(Contact(
            kind=NOT_POINT, start=float(time[a]), end=float(time[b]),
            start_std=settings.block, end_std=settings.block, first=a, last=b, disc=0,
            point_local=np.full(3, np.nan), rim_deg=None, label="",
            point_world=np.full(3, np.nan), force=np.full(3, np.nan),
            force_std=np.full(3, np.nan), magnitude=float("nan"),
            magnitude_std=float("nan"), time=time[a:b + 1], f=np.zeros((b - a + 1, 3)),
            f_std=np.zeros((b - a + 1, 3)), chi2=c2, dof=len(sel) * n, confidence=0.0,
            peak_tau=float(seg[pi, pc]), coord=int(pc)))
    contacts.sort(key=lambda c: (c.start, c.disc))
    level = {"score": "centred-mean whitened |tau| / its noise norm",
             "threshold": settings.level, "release": settings.release,
             "noise_floor": nm.floor.tolist(),
             "correlation_time_s": nm.correlation_time, "skip": settings.skip,
             "blocks": len(blocks),
             "not_point_blocks": int(sum(not b.point_ok for b in blocks))}
    return StructuredEstimate(tau_s, tuple(contacts), tuple(blocks), score, nm, level)


__all__ += ["POINT", "NOT_POINT", "Block"]
