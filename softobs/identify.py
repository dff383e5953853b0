"""From generalized contact torques to contacts: which disc, where, and how hard.

For every contact interval (:func:`softobs.contacts.detect`) the estimated torques
tau^ are explained by one point force f (world frame, N) at a point fixed on one disc
(MODEL.md 3): tau = J_p(q)^T f. Two steps, both weighted least squares on the whitened
torques (docs/contacts.md):

- **isolation**: every candidate point (by default the rim of every movable disc every
  5 degrees, plus the disc centre) is a hypothesis with the same number of unknowns
  (the 3 force components); its best force is linear least squares and its residual
  chi^2 = |L (tau^ - J^T f)|^2, with L^T L the inverse noise covariance of the
  averaged torque. The disc of the smallest chi^2 wins (maximum likelihood); the rim
  angle is then refined on a fine grid. ``confidence`` = 1 - r_best / r_runner-up with
  r = sqrt(chi^2) and the runner-up the best candidate on any other disc.
- **identification**: the force at the chosen point, from the torque averaged over the
  steady core of the interval (and per sample, with q^ of each sample), with the
  covariance of the least-squares solution propagated from the torque noise.

A force on disc k (1-based) gives torques only on the first 5 (k - 1) coordinates;
every coordinate is a revolute joint, so tau_j = a_j . ((p - o_j) x f) depends only on
the line of action of f (the wrench), not on where along that line the force acts. The
contact point is identified only through the constraint that it lies on a candidate
(rim) point of a disc: the line of action meets the disc plane once, so the point is
well determined unless f is nearly parallel to the disc plane (docs/contacts.md).
Discs are 0-based in arrays (as in :mod:`softobs.model`) and 1-based in the results.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from softobs.contacts import Interval, noise_floor
from softobs.model import Model, rim_point


# --------------------------------------------------------------------------- candidates
@dataclass(frozen=True, eq=False)
class Candidates:
    """Candidate contact points: disc (C,) 0-based, local (C, 3) m in the disc frame,
    rim_deg (C,) the rim angle or NaN (centre or a given point), label (C,) str."""

    disc: np.ndarray
    local: np.ndarray
    rim_deg: np.ndarray
    label: tuple

    def __post_init__(self):
        d = np.asarray(self.disc, dtype=np.int64).reshape(-1)
        loc = np.asarray(self.local, dtype=float).reshape(-1, 3)
        rim = np.asarray(self.rim_deg, dtype=float).reshape(-1)
        if not (d.shape[0] == loc.shape[0] == rim.shape[0] == len(self.label)):
            raise ValueError("Candidates: disc, local, rim_deg and label need one entry "
                             "per point")
        if d.shape[0] == 0:
            raise ValueError("Candidates: need at least one point")
        object.__setattr__(self, "disc", d)
        object.__setattr__(self, "local", loc)
        object.__setattr__(self, "rim_deg", rim)
        object.__setattr__(self, "label", tuple(self.label))

    def __len__(self) -> int:
        return int(self.disc.shape[0])

    def subset(self, mask) -> Candidates:
        mask = np.asarray(mask)
        return Candidates(self.disc[mask], self.local[mask], self.rim_deg[mask],
                          tuple(np.asarray(self.label, dtype=object)[mask]))


def rim_candidates(model: Model, step_deg: float = 5.0, *, centre: bool = True,
                   discs=None) -> Candidates:
    """Rim points every ``step_deg`` on each disc, plus its centre (0, r, 0).

    ``discs`` : 1-based disc numbers; default every disc but the fixed root (2..N).
    """
    if not step_deg > 0.0:
        raise ValueError(f"rim_candidates: step_deg must be > 0, got {step_deg}")
    discs = range(2, model.n_discs + 1) if discs is None else discs
    angles = np.arange(0.0, 360.0 - 1e-9, step_deg)
    d, loc, rim, lab = [], [], [], []
    for k in discs:
        k = int(k)
        if not 2 <= k <= model.n_discs:
            raise ValueError(f"rim_candidates: disc {k} is not a movable disc "
                             f"(2..{model.n_discs})")
        r = model.radius[k - 1]
        for th in angles:
            d.append(k - 1)
            loc.append(rim_point(r, th))
            rim.append(th)
            lab.append(f"rim {th:g}")
        if centre:
            d.append(k - 1)
            loc.append(model.centroid[k - 1])
            rim.append(np.nan)
            lab.append("centre")
    return Candidates(np.array(d), np.reshape(loc, (-1, 3)), np.array(rim), tuple(lab))


def point_candidates(model: Model, points) -> Candidates:
    """Candidates from a list of ``{disc (1-based), rim_deg | position, name?}`` dicts
    (the marker syntax of MODEL.md 2, e.g. from a config)."""
    d, loc, rim, lab = [], [], [], []
    for i, p in enumerate(points):
        k = int(p["disc"])
        if not 2 <= k <= model.n_discs:
            raise ValueError(f"point_candidates: point {i + 1}: disc {k} is not a movable "
                             f"disc (2..{model.n_discs})")
        if "rim_deg" in p:
            th = float(p["rim_deg"])
            loc.append(rim_point(model.radius[k - 1], th, float(p.get("height", 0.0))))
            rim.append(th)
        else:
            loc.append(np.asarray(p["position"], dtype=float).reshape(3))
            rim.append(np.nan)
        d.append(k - 1)
        lab.append(str(p.get("name", f"point {i + 1}")))
    return Candidates(np.array(d), np.reshape(loc, (-1, 3)), np.array(rim), tuple(lab))


# --------------------------------------------------------------------------- noise
@dataclass(frozen=True, eq=False)
class NoiseModel:
    """Noise of the estimated torques tau^.

    cov : (n, n) per-sample covariance, N^2 m^2
    correlation_time : s, the integrated autocorrelation time (two-sided) of the noise:
        a mean of m samples over W s has the covariance cov / N_eff with
        N_eff = clip(W / correlation_time, 1, m); 0 = white noise (N_eff = m)
    """

    cov: np.ndarray
    correlation_time: float

    @property
    def floor(self) -> np.ndarray:
        """Per-coordinate standard deviation, (n,) N m."""
        return np.sqrt(np.diag(self.cov))

    def scaled(self, factor: float) -> NoiseModel:
        """The same noise with every standard deviation multiplied by ``factor``."""
        return NoiseModel(self.cov * factor ** 2, self.correlation_time)

    def n_eff(self, window: float, samples: int) -> float:
        """Effective number of independent samples in a mean of ``samples`` over
        ``window`` s."""
        if self.correlation_time <= 0.0:
            return float(samples)
        return float(np.clip(window / self.correlation_time, 1.0, samples))

    def mean_cov(self, window: float, samples: int) -> np.ndarray:
        """Covariance of a mean of ``samples`` samples over ``window`` s, (n, n)."""
        return self.cov / self.n_eff(window, samples)


def model_correlation(model: Model, q, pressure) -> np.ndarray:
    """Correlation (n, n) of tau^ noise predicted by the model: K (C1^T C1)^-1 K^T.

    The noise of tau^ comes mostly from the potential term dV/dq(q^) - P b(q^), i.e.
    K dq with dq = C1^+ dy the marker noise seen through the measurement.
    """
    K = model.stiffness(q, float(pressure))
    _, C1 = model.marker_jacobian(q)
    S = K @ np.linalg.solve(C1.T @ C1, K.T)
    s = np.sqrt(np.maximum(np.diag(S), 1e-300))
    return S / np.outer(s, s)


def free_mask(time, intervals, *, before: float = 0.1, after: float = 0.5,
              skip: float = 0.3) -> np.ndarray:
    """Samples of free motion: outside every interval widened by ``before``/``after``
    s, and after the first ``skip`` s (the observer's start-up), (T,) bool."""
    time = np.asarray(time, dtype=float)
    free = time >= time[0] + skip
    for iv in intervals:
        free &= ~((time >= iv.start - before) & (time <= iv.end + after))
    return free


def correlation_time(time, tau, mask, max_lag: float = 2.0) -> float:
    """Integrated autocorrelation time (two-sided, s) of tau over the masked samples.

    Pooled over the coordinates (each normalised by its variance) and over the
    contiguous runs of ``mask``; the sum of the autocorrelation stops at its first
    zero crossing. NaN when fewer than 50 masked samples.
    """
    time = np.asarray(time, dtype=float)
    tau = np.asarray(tau, dtype=float)
    mask = np.asarray(mask, dtype=bool)
    if mask.sum() < 50:
        return float("nan")
    dt = float(np.median(np.diff(time)))
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    runs = [(a, b) for a, b in zip(edges[::2], edges[1::2], strict=True) if b - a >= 10]
    x = tau[mask]
    mu, var = x.mean(axis=0), np.maximum(x.var(axis=0), 1e-300)
    L = min(int(max_lag / dt) + 1, max(b - a for a, b in runs))
    num = np.zeros(L)
    cnt = np.zeros(L)
    for a, b in runs:
        z = (tau[a:b] - mu) / np.sqrt(var)
        m = b - a
        nfft = 1 << int(np.ceil(np.log2(2 * m)))
        F = np.fft.rfft(z, nfft, axis=0)
        ac = np.fft.irfft(F * np.conj(F), nfft, axis=0)[:min(L, m)].sum(axis=1)
        num[:ac.shape[0]] += ac
        cnt[:ac.shape[0]] += (m - np.arange(ac.shape[0])) * tau.shape[1]
    rho = num / np.maximum(cnt, 1)
    rho = rho / rho[0]
    neg = np.flatnonzero(rho <= 0.0)
    stop = neg[0] if neg.size else L
    return float(dt * (1.0 + 2.0 * rho[1:stop].sum()))


def noise_model(model: Model, est, intervals=(), *, floor=None, shape: str = "model",
                corr_time=None) -> NoiseModel:
    """The torque noise of an observer run, for :func:`identify`.

    floor : (n,) per-coordinate sigma (N m); default the free-motion noise floor of
        :func:`softobs.contacts.noise_floor` (the one contact detection uses)
    shape : 'model' (correlation from :func:`model_correlation` at the mean q^ and
        pressure of the free-motion samples) or 'diagonal' (uncorrelated coordinates)
    corr_time : s, or None to estimate it from the free-motion samples
        (:func:`correlation_time`, falling back to 0.5 s)
    """
    time = np.asarray(est.time, dtype=float)
    tau = np.asarray(est.tau, dtype=float)
    sigma = noise_floor(time, tau) if floor is None else np.asarray(floor, dtype=float)
    if sigma.shape != (model.n,):
        raise ValueError(f"noise_model: floor must have shape ({model.n},)")
    free = free_mask(time, intervals)
    if not free.any():
        free = np.ones(time.shape[0], dtype=bool)
    if shape == "model":
        q = np.asarray(est.q)[free].mean(axis=0)
        R = model_correlation(model, q, float(np.mean(np.asarray(est.pressure)[free])))
    elif shape == "diagonal":
        R = np.eye(model.n)
    else:
        raise ValueError(f"noise_model: shape must be 'model' or 'diagonal', got {shape!r}")
    if corr_time is None:
        corr_time = correlation_time(time, tau, free)
        if not np.isfinite(corr_time):
            corr_time = 0.5
    return NoiseModel(R * np.outer(sigma, sigma), float(corr_time))


def _as_noise(noise, n: int) -> NoiseModel:
    if isinstance(noise, NoiseModel):
        return noise
    a = np.asarray(noise, dtype=float)
    if a.shape == (n,):
        return NoiseModel(np.diag(np.maximum(a, 1e-300) ** 2), 0.0)
    if a.shape == (n, n):
        return NoiseModel(a, 0.0)
    raise ValueError(f"noise: expected a NoiseModel, sigma ({n},) or a covariance "
                     f"({n}, {n}), got shape {a.shape}")


def _whitener(cov) -> np.ndarray:
    """W (n, n) with W^T W = cov^-1 (eigen-decomposition, tiny modes floored)."""
    w, V = np.linalg.eigh(0.5 * (cov + cov.T))
    w = np.maximum(w, w.max() * 1e-12)
    return (V / np.sqrt(w)).T


# --------------------------------------------------------------------------- estimates
@dataclass(frozen=True, eq=False)
class ContactEstimate:
    """One identified contact (SI units, world frame).

    disc : 1-based; point_local (3,) m in the disc frame; point_world (3,) m at the
    mean q^; rim_deg : the refined rim angle, or None for a non-rim candidate;
    label : the candidate's name; force (3,) N and force_cov (3, 3) from the mean
    torque of the core; force_std (3,); magnitude, magnitude_std (N);
    direction_std_deg : one-sigma angular uncertainty of the direction;
    chi2 : the best fit's chi^2 on the averaged torque; dof : n - 3; residual = sqrt(chi2);
    runner_up_disc, runner_up_chi2 : the best hypothesis on any other disc;
    ratio = residual / runner-up residual; confidence = 1 - ratio (0 = undecided);
    disc_chi2 : {disc: best chi^2 on that disc}; rim_halfwidth_deg : angular half-width
    of the rim angles with chi^2 <= chi2 + 1 (NaN off the rim);
    time (m,), per_sample_force (m, 3) over the whole interval; core (first, last)
    sample indices of the averaged samples.
    """

    start: float
    end: float
    disc: int
    point_local: np.ndarray
    point_world: np.ndarray
    rim_deg: float | None
    label: str
    force: np.ndarray
    force_cov: np.ndarray
    force_std: np.ndarray
    magnitude: float
    magnitude_std: float
    direction_std_deg: float
    chi2: float
    dof: int
    residual: float
    runner_up_disc: int | None
    runner_up_chi2: float
    ratio: float
    confidence: float
    disc_chi2: dict
    rim_halfwidth_deg: float
    time: np.ndarray
    per_sample_force: np.ndarray
    core: tuple
    info: dict = field(default_factory=dict)

    def row(self) -> dict:
        """The columns that contacts.csv gains (FORMATS.md): one dict."""
        return {"disc": self.disc,
                "point": self.label if self.rim_deg is None else f"rim {self.rim_deg:.1f}",
                "fx": float(self.force[0]), "fy": float(self.force[1]),
                "fz": float(self.force[2]), "force": self.magnitude,
                "force_std": self.magnitude_std, "confidence": self.confidence}


def fit_forces(A, b):
    """Batched least squares min |A_c f - b| for A (C, n, 3), b (n,) or (C, n).

    Returns f (C, 3), chi2 (C,), and the pseudo-inverse of A^T A (C, 3, 3).
    """
    U, S, Vt = np.linalg.svd(A, full_matrices=False)
    tol = S[:, :1] * 1e-10
    Sinv = np.where(S > tol, 1.0 / np.where(S > tol, S, 1.0), 0.0)
    bb = np.broadcast_to(b, A.shape[:2])
    Ub = np.einsum("cni,cn->ci", U, bb)
    f = np.einsum("cij,ci->cj", Vt, Sinv * Ub)
    r = bb - np.einsum("cni,ci->cn", A, f)
    G = np.einsum("cij,ci,cik->cjk", Vt, Sinv ** 2, Vt)
    return f, np.einsum("cn,cn->c", r, r), G


def _score(model, q, W, tau_w, disc, local):
    """chi2 (C,), f (C, 3), (A^T A)^+ (C, 3, 3) of candidate points at one q."""
    _, J = model.points(q, disc, local)                      # (C, 3, n)
    A = np.einsum("ij,ckj->cik", W, J)                       # W J^T, (C, n, 3)
    f, chi2, G = fit_forces(A, tau_w)
    return chi2, f, G


def _core(tau_w, fraction: float):
    """Indices of the steady core: whitened |tau| >= fraction x its 90th percentile."""
    s = np.linalg.norm(tau_w, axis=1)
    keep = np.flatnonzero(s >= fraction * np.percentile(s, 90))
    if keep.size < 3:
        keep = np.arange(s.shape[0])
    return keep[0], keep[-1]


def identify_interval(model: Model, time, q_hat, tau_hat, interval: Interval, noise,
                      candidates: Candidates | None = None, *, refine_deg: float = 0.5,
                      core_fraction: float = 0.8) -> ContactEstimate:
    """Isolate and identify the contact of one interval.

    Parameters
    ----------
    model : the robot
    time : (T,) s; q_hat, tau_hat : (T, n) the observer's q^ and tau^
    interval : a :class:`softobs.contacts.Interval` (its ``first``/``last`` samples)
    noise : :class:`NoiseModel`, per-coordinate sigma (n,) or a covariance (n, n) of
        the per-sample torque noise (the last two: uncorrelated in time)
    candidates : default :func:`rim_candidates` every 5 degrees plus the centres
    refine_deg : step of the fine rim-angle grid around each disc's best rim
        candidate (0 = no refinement)
    core_fraction : the averaged core is where the whitened |tau^| exceeds this
        fraction of its 90th percentile over the interval
    """
    n = model.n
    time = np.asarray(time, dtype=float)
    noise = _as_noise(noise, n)
    cands = rim_candidates(model) if candidates is None else candidates
    sl = slice(interval.first, interval.last + 1)
    t_iv = time[sl]
    Q = np.asarray(q_hat, dtype=float)[sl]
    TAU = np.asarray(tau_hat, dtype=float)[sl]
    W1 = _whitener(noise.cov)                                 # per sample
    c0, c1 = _core(TAU @ W1.T, core_fraction)
    window = float(t_iv[c1] - t_iv[c0]) + float(np.median(np.diff(time)))
    cov_mean = noise.mean_cov(window, c1 - c0 + 1)
    W = _whitener(cov_mean)
    q_bar = Q[c0:c1 + 1].mean(axis=0)
    tau_w = W @ TAU[c0:c1 + 1].mean(axis=0)

    chi2, F, G = _score(model, q_bar, W, tau_w, cands.disc, cands.local)
    disc_of = cands.disc
    # refine the rim angle of each disc's best rim candidate on a fine grid
    best = {}                                     # disc0 -> (chi2, f, G, local, rim, label)
    for k in np.unique(disc_of):
        idx = np.flatnonzero(disc_of == k)
        i = idx[np.argmin(chi2[idx])]
        best[k] = (chi2[i], F[i], G[i], cands.local[i], cands.rim_deg[i], cands.label[i])
    halfwidth = {}
    for k, (c2, _f, _g, _loc, rim, _lab) in list(best.items()):
        if not np.isfinite(rim):
            continue
        rims = cands.rim_deg[(disc_of == k) & np.isfinite(cands.rim_deg)]
        step = np.min(np.diff(np.unique(rims))) if rims.size > 1 else 0.0
        if refine_deg > 0.0 and step > refine_deg:
            fine = rim + np.arange(-step, step + 1e-9, refine_deg)
            r = model.radius[k]
            loc = np.array([rim_point(r, th) for th in fine])
            c2f, Ff, Gf = _score(model, q_bar, W, tau_w, np.full(fine.shape, k), loc)
            j = int(np.argmin(c2f))
            if c2f[j] < c2:
                best[k] = (c2f[j], Ff[j], Gf[j], loc[j], float(fine[j] % 360.0),
                           f"rim {fine[j] % 360.0:.1f}")
    # chi^2 profile on the rim of each disc for the angular half-width
    for k, (c2, *_r) in best.items():
        sel = (disc_of == k) & np.isfinite(cands.rim_deg)
        if not sel.any() or not np.isfinite(best[k][4]):
            continue
        ok = cands.rim_deg[sel][chi2[sel] <= c2 + 1.0]
        d = np.abs((ok - best[k][4] + 180.0) % 360.0 - 180.0)
        halfwidth[k] = float(d.max()) if d.size else 0.0

    discs = sorted(best, key=lambda k: best[k][0])
    k = discs[0]
    c2, f, Gk, loc, rim, label = best[k]
    runner = discs[1] if len(discs) > 1 else None
    c2r = best[runner][0] if runner is not None else np.inf
    ratio = float(np.sqrt(c2) / np.sqrt(c2r)) if np.isfinite(c2r) and c2r > 0 else 0.0
    ratio = min(ratio, 1.0)
    dof = n - 3
    # covariance of the LS force, inflated when the fit is worse than the noise predicts
    cov_f = Gk * max(1.0, c2 / dof)
    mag = float(np.linalg.norm(f))
    u = f / mag if mag > 0 else np.zeros(3)
    mag_std = float(np.sqrt(max(u @ cov_f @ u, 0.0)))
    perp = cov_f - np.outer(u, u) * (u @ cov_f @ u)
    dir_std = float(np.degrees(np.sqrt(max(np.trace(perp), 0.0)) / mag)) if mag > 0 \
        else float("nan")
    x_world, _ = model.points(q_bar, [k], loc[None, :])
    # per-sample forces at the chosen point, with q^ of each sample
    Jk = np.stack([model.points(qk, [k], loc[None, :])[1][0] for qk in Q])   # (m, 3, n)
    A = np.einsum("ij,mkj->mik", W1, Jk)
    f_s, _, _ = fit_forces(A, TAU @ W1.T)
    return ContactEstimate(
        start=float(interval.start), end=float(interval.end), disc=int(k) + 1,
        point_local=np.array(loc), point_world=x_world[0],
        rim_deg=float(rim) if np.isfinite(rim) else None, label=str(label),
        force=np.array(f), force_cov=cov_f, force_std=np.sqrt(np.diag(cov_f)),
        magnitude=mag, magnitude_std=mag_std, direction_std_deg=dir_std,
        chi2=float(c2), dof=dof, residual=float(np.sqrt(c2)),
        runner_up_disc=None if runner is None else int(runner) + 1,
        runner_up_chi2=float(c2r), ratio=ratio, confidence=1.0 - ratio,
        disc_chi2={int(j) + 1: float(best[j][0]) for j in best},
        rim_halfwidth_deg=halfwidth.get(k, float("nan")),
        time=t_iv, per_sample_force=f_s,
        core=(interval.first + int(c0), interval.first + int(c1)),
        info={"window_s": window, "correlation_time_s": noise.correlation_time})


def identify(model: Model, est, intervals, noise=None, candidates=None,
             **kwargs) -> list[ContactEstimate]:
    """:func:`identify_interval` for every interval of an observer run ``est``.

    ``noise`` : a :class:`NoiseModel`, sigma (n,), covariance (n, n), or None for
    :func:`noise_model` (model-shaped correlation, free-motion floor and correlation
    time of ``est``). Other keywords go to :func:`identify_interval`.
    """
    intervals = list(intervals)
    if noise is None:
        noise = noise_model(model, est, intervals)
    cands = rim_candidates(model) if candidates is None else candidates
    return [identify_interval(model, est.time, est.q, est.tau, iv, noise, cands, **kwargs)
            for iv in intervals]
