"""From generalized contact torques to contacts: which disc, where, and how hard.

For every contact interval (:func:`softobs.contact.detect.detect`) the estimated torques
tau^ are explained by one point force f (world frame, N) at a point fixed on one disc
(MODEL.md 3): tau = J_p(q)^T f. Weighted least squares on whitened torques throughout
(docs/contacts.md has the reasoning and the benchmark numbers):

1. **window**: the detected interval, grown while the zero-lag smoothed raw torque
   stays above the noise (:func:`grow_interval`; detection runs on the lagging
   filtered torque), and inside it the steady core (:func:`steady_core`), which drops
   the rise, the observer's overshoot after the onset and the tail after the release.
   The raw torque (``est.tau_raw``) is averaged over the core: unlike the filtered one
   its mean has no lag bias, and its noise is nearly white, so the noise of the mean
   follows from a short free-motion record (:class:`NoiseModel`).
2. **isolation**: every candidate point (by default the rim of every movable disc every
   degree, plus the disc centre) is a hypothesis with the same unknowns (the 3 force
   components); its force is linear least squares and its residual chi^2 =
   |L (tau_mean - J^T f)|^2, with L^T L the inverse covariance of the mean torque. The
   smallest chi^2 wins (maximum likelihood; no penalty is needed, every hypothesis has
   3 unknowns) and the rim angle is refined on a 0.1-degree grid. ``confidence`` =
   1 - r_best / r_runner-up with r = sqrt(chi^2 + 1), the runner-up being the best
   candidate on any other disc.
3. **identification**: the force at the chosen point, its covariance from the torque
   noise (the least-squares covariance, averaged over the disc's candidate points with
   weights exp(-chi^2 / 2), so that an ambiguous point widens it), and per-sample
   forces from the smoothed torque with q^ of each sample.

A force on disc k (1-based) gives torques only on the first 5 (k - 1) coordinates, and
every coordinate is a revolute joint, so tau_j = a_j . ((p - o_j) x f) depends only on
the line of action of f, not on where along it the force acts. The contact point is
identified only through the constraint that it is a candidate (rim) point: the line
meets the disc plane once, so the point is determined unless f is nearly parallel to
the disc plane (then the line crosses the rim twice). A force along a thread at its
attachment point (rim 0) passes through every axis of that thread, so it acts on the
two discs the thread joins alike (docs/contacts.md, "What is identifiable").
Discs are 0-based in arrays (as in :mod:`softobs.model.dynamics`) and 1-based in the results.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from softobs.contact.detect import Interval, noise_floor
from softobs.model.dynamics import Model, rim_point
from softobs.series import true_runs


# --------------------------------------------------------------------------- candidates
@dataclass(frozen=True, eq=False)
class Candidates:
    """Candidate contact points, C of them.

    disc (C,) 0-based, local (C, 3) m in the disc frame, rim_deg (C,) the rim angle or
    NaN (centre or a given point), label (C,) str.

    ``grid``: the rim points sample a continuous rim (:func:`rim_candidates`), so the
    best angle is refined between grid points; False for a given point set, where
    the answer is one of the points.
    """

    disc: np.ndarray
    local: np.ndarray
    rim_deg: np.ndarray
    label: tuple
    grid: bool = False

    def __post_init__(self):
        """Check and normalize the arrays (C candidates)."""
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
        """Return the number of candidates C."""
        return int(self.disc.shape[0])

    def subset(self, mask) -> Candidates:
        """Return the candidates where ``mask`` (C,) is True."""
        mask = np.asarray(mask)
        return Candidates(self.disc[mask], self.local[mask], self.rim_deg[mask],
                          tuple(np.asarray(self.label, dtype=object)[mask]), self.grid)


def rim_candidates(model: Model, step_deg: float = 1.0, *, centre: bool = True,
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
    return Candidates(np.array(d), np.reshape(loc, (-1, 3)), np.array(rim), tuple(lab),
                      grid=True)


def point_candidates(model: Model, points) -> Candidates:
    """Build candidates from a list of ``{disc (1-based), rim_deg | position, name?}`` dicts.

    The dicts use the marker syntax of MODEL.md 2 (e.g. from a config).
    """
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
        """Return the same noise with every standard deviation multiplied by ``factor``."""
        return NoiseModel(self.cov * factor ** 2, self.correlation_time)

    def n_eff(self, window: float, samples: int) -> float:
        """Return the effective number of independent samples in a mean.

        The mean is over ``samples`` samples spanning ``window`` s.
        """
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
    """Return the samples of free motion, (T,) bool.

    Outside every interval widened by ``before``/``after`` s, and after the first
    ``skip`` s (the observer's start-up).
    """
    time = np.asarray(time, dtype=float)
    free = time >= time[0] + skip
    for iv in intervals:
        free &= ~((time >= iv.start - before) & (time <= iv.end + after))
    return free


def correlation_time(time, tau, mask, max_lag: float = 2.0) -> float:
    """Integrated autocorrelation time (two-sided, s) of tau over the masked samples.

    Pooled over the coordinates (each normalised by its variance) and over the
    contiguous runs of ``mask`` (of 10 samples or more); the sum of the autocorrelation
    stops at its first zero crossing. NaN when fewer than 50 masked samples or no run.
    """
    time = np.asarray(time, dtype=float)
    tau = np.asarray(tau, dtype=float)
    mask = np.asarray(mask, dtype=bool)
    if mask.sum() < 50:
        return float("nan")
    dt = float(np.median(np.diff(time)))
    runs = [(a, b) for a, b in true_runs(mask) if b - a >= 10]
    if not runs:
        return float("nan")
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


SIGNALS = ("raw", "filtered")


def torque_signal(est, signal: str = "raw") -> np.ndarray:
    """Return the torque record that :func:`identify` averages, (T, n) N m.

    'raw' (default): tau^ before the observer's torque low-pass (``est.tau_raw``). Its
    mean over an interval is free of the filter's lag (the filtered mean of a 1.2-s
    contact is ~6 % low with the default 0.25-s filter) and its noise is nearly white
    at low frequency, so the noise of the mean follows from a short free-motion record.
    'filtered': ``est.tau``, the torque contact detection uses.
    """
    if signal == "raw":
        return np.asarray(est.tau_raw, dtype=float)
    if signal == "filtered":
        return np.asarray(est.tau, dtype=float)
    raise ValueError(f"signal must be one of {SIGNALS}, got {signal!r}")


def noise_model(model: Model, est, intervals=(), *, signal: str = "raw", floor=None,
                shape: str = "model", shrinkage: float = 0.3, corr_time=None,
                before: float = 0.1, after: float = 0.5) -> NoiseModel:
    """Model the noise of the torque record ``signal`` of an observer run, for :func:`identify`.

    floor : (n,) per-coordinate sigma (N m) of that record; default the robust spread
        (1.4826 x the median absolute deviation) of its free-motion samples
        (:func:`free_mask`), or with fewer than 50 of those the noise floor of
        :func:`softobs.contact.detect.noise_floor` (the estimator of contact detection)
    shape : 'model' (correlation from :func:`model_correlation` at the mean q^ and
        pressure of the free-motion samples, shrunk towards the identity) or
        'diagonal' (uncorrelated coordinates)
    shrinkage : in [0, 1], the weight of the identity in the 'model' correlation,
        (1 - s) R_model + s I. R_model alone is singular (two zero eigenvalues on the
        reference robot) and would make chi^2 meaningless; 0.3 gives window means of
        free-motion tau^ a chi^2 of mean 14.5 for 15 coordinates (docs/contacts.md)
    corr_time : s, or None to estimate it from the free-motion samples
        (:func:`correlation_time`, falling back to 0.05 s for 'raw', 0.5 s otherwise)
    before, after : s, margins of :func:`free_mask` around the intervals
    """
    time = np.asarray(est.time, dtype=float)
    tau = torque_signal(est, signal)
    free = free_mask(time, intervals, before=before, after=after)
    free &= np.all(np.isfinite(tau), axis=1)
    if floor is not None:
        sigma = np.asarray(floor, dtype=float)
    elif free.sum() >= 50:
        # robust spread (MAD) of the free-motion samples: blind to the observer's
        # ringing that leaks out of the intervals
        # (a coordinate at a time: each column's own order statistics)
        sigma = np.empty(tau.shape[1])
        for i in range(tau.shape[1]):
            x = tau[:, i][free]
            sigma[i] = np.median(np.abs(x - np.median(x)))
        sigma = 1.4826 * sigma
    else:
        sigma = noise_floor(time, tau)
    sigma = np.maximum(sigma, 1e-12)
    if sigma.shape != (model.n,):
        raise ValueError(f"noise_model: floor must have shape ({model.n},)")
    if not free.any():
        free = np.ones(time.shape[0], dtype=bool)
    if shape == "model":
        q = np.asarray(est.q)[free].mean(axis=0)
        if not 0.0 <= shrinkage <= 1.0:
            raise ValueError(f"noise_model: shrinkage must be in [0, 1], got {shrinkage}")
        R = model_correlation(model, q, float(np.mean(np.asarray(est.pressure)[free])))
        R = (1.0 - shrinkage) * R + shrinkage * np.eye(model.n)
    elif shape == "diagonal":
        R = np.eye(model.n)
    else:
        raise ValueError(f"noise_model: shape must be 'model' or 'diagonal', got {shape!r}")
    if corr_time is None:
        corr_time = correlation_time(time, tau, free)
        if not np.isfinite(corr_time):
            corr_time = 0.05 if signal == "raw" else 0.5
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

    start, end : s, the detected interval (``info['window']``: the grown one)
    disc : 1-based; point_local (3,) m in the disc frame; point_world (3,) m at the
    mean q^ of the core; rim_deg : the refined rim angle, or None for a non-rim
    candidate; label : the candidate's name ('rim 123.4', 'centre' or a given name)
    force (3,) N from the mean torque of the core; force_cov (3, 3) N^2 its covariance,
    averaged over the disc's candidate points (see the module docstring), and
    force_cov_point the plain least-squares covariance at the chosen point (both
    inflated by chi2 / dof when that exceeds 1); force_std (3,) from force_cov;
    magnitude, magnitude_std (N); direction_std_deg (one sigma, degrees)
    chi2 : the best fit's chi^2 on the mean torque; dof : n - 3; residual = sqrt(chi2)
    runner_up_disc, runner_up_chi2 : the best hypothesis on any other disc
    ratio = sqrt((chi2 + 1) / (runner_up_chi2 + 1)); confidence = 1 - ratio (0 = tie)
    disc_chi2 : {disc: best chi^2 on it}; disc_probability : {disc: posterior with a
    uniform prior over the candidate points}
    rim_halfwidth_deg : half-width of the run of rim angles around rim_deg with
    chi^2 <= chi2 + 1 (NaN off the rim or for a given point set); alt_label,
    alt_rim_deg, alt_chi2 : the best other point on the chosen disc: on a rim grid the
    profile's other local minimum >= 20 degrees away (typically the second crossing
    of the line of action with the rim), for a given point set its second-best point
    ('', NaN, inf if none); point_confidence = 1 - sqrt((chi2 + 1) / (alt_chi2 + 1)),
    near 0 when the two tie
    time (m,), per_sample_force (m, 3) over the grown window (zero-lag smoothed torque);
    core : record indices of the averaged samples; info : window, core length (s),
    samples, n_eff, correlation_time_s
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
    disc_probability: dict
    force_cov_point: np.ndarray
    rim_halfwidth_deg: float
    alt_label: str
    alt_rim_deg: float
    alt_chi2: float
    point_confidence: float
    time: np.ndarray
    per_sample_force: np.ndarray
    core: np.ndarray
    info: dict = field(default_factory=dict)

    def row(self) -> dict:
        """Return the columns that contacts.csv gains.

        disc, point, fx, fy, fz, force (N), force_std (N, one sigma of the magnitude),
        confidence.
        """
        return {"disc": self.disc,
                "point": self.label,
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


def centred_mean(time, x, width: float) -> np.ndarray:
    """Centred moving average of x (T, ...) over ``width`` s (zero lag), same shape."""
    time = np.asarray(time, dtype=float)
    x = np.asarray(x, dtype=float)
    if width <= 0.0 or x.shape[0] < 2:
        return x.copy()
    c = np.concatenate([np.zeros((1,) + x.shape[1:]), np.cumsum(x, axis=0)])
    h = 0.5 * width + 1e-9 * max(abs(time[-1]), abs(time[0]), width)  # round-off: symmetric
    lo = np.searchsorted(time, time - h, side="left")
    hi = np.searchsorted(time, time + h, side="right")
    cnt = (hi - lo).reshape((-1,) + (1,) * (x.ndim - 1))
    return (c[hi] - c[lo]) / cnt


def steady_core(score_vectors, noise_norm: float, tol: float = 0.05) -> np.ndarray:
    """Mask (m,) of the steady samples of a contact, from whitened smoothed torques (m, n).

    The contact is on where the norm exceeds half its 90th percentile; its level is the
    component-wise median over those samples (the plateau, when it covers more than
    half of them); the core is where the smoothed torque stays within ``tol`` x |level|
    (or 2 x ``noise_norm``, the norm the noise alone gives, if larger) of that level.
    This drops the rise, the observer's overshoot after the onset, the fall and the
    detection's tail after the release. Without 3 such samples: every on sample.
    """
    s = np.linalg.norm(score_vectors, axis=1)
    on = s >= 0.5 * np.percentile(s, 90)
    level = np.median(score_vectors[on], axis=0)
    dev = np.linalg.norm(score_vectors - level, axis=1)
    core = on & (dev <= max(tol * np.linalg.norm(level), 2.0 * noise_norm))
    return core if core.sum() >= 3 else on


def _rim_profile(rims, chi2, best_deg: float, best_chi2: float, sep: float = 20.0):
    """Local precision and the alternative of a rim fit, from the chi^2 profile.

    rims (C,) degrees, chi2 (C,) on a rim grid. Returns the half-width (degrees) of the
    contiguous run of grid angles around ``best_deg`` with chi^2 <= best + 1, and the
    best other local minimum at least ``sep`` degrees away, (angle, chi2) or
    (NaN, inf): for a force nearly in the disc plane the line of action crosses the
    rim twice, and both crossings explain the torques almost equally well.
    """
    order = np.argsort(rims)
    th, c = rims[order], chi2[order]
    m = th.shape[0]
    if m < 3:
        return 0.0, (float("nan"), float("inf"))
    dist = np.abs((th - best_deg + 180.0) % 360.0 - 180.0)
    i0 = int(np.argmin(dist))
    lim = best_chi2 + 1.0
    lo = hi = 0
    while lo < m // 2 and c[(i0 - lo - 1) % m] <= lim:
        lo += 1
    while hi < m // 2 and c[(i0 + hi + 1) % m] <= lim:
        hi += 1
    width = float(max(dist[(i0 - lo) % m], dist[(i0 + hi) % m]))
    is_min = (c <= np.roll(c, 1)) & (c <= np.roll(c, -1)) & (dist >= sep)
    if not is_min.any():
        return width, (float("nan"), float("inf"))
    j = np.flatnonzero(is_min)[np.argmin(c[is_min])]
    return width, (float(th[j]), float(c[j]))


def _smoothed_score(time, tau, noise: NoiseModel, smooth: float):
    """Return the zero-lag smoothed torque (T, n), its whitening W1 (n, n) and the score (T,).

    The score is |W1 smoothed| in units of the norm that noise alone gives it.
    """
    n = tau.shape[1]
    W1 = _whitener(noise.cov)
    SM = centred_mean(time, tau, smooth)
    dt = float(np.median(np.diff(time))) if time.shape[0] > 1 else 1.0
    sm_samples = max(int(round(smooth / dt)), 1)
    noise_norm = float(np.sqrt(n / noise.n_eff(smooth, sm_samples)))
    return SM, W1, np.linalg.norm(SM @ W1.T, axis=1) / noise_norm, noise_norm


def grow_interval(time, tau, interval: Interval, noise, *, smooth: float = 0.25,
                  level: float = 2.5) -> Interval:
    """Extend the interval on both sides while the smoothed torque is above ``level`` x noise.

    The torque is smoothed without lag.

    Detection runs on the filtered torque, whose lag shifts an interval late: with a
    high threshold a 1.2-s contact can be detected only in the last 0.15 s, after the
    force is gone. The raw torque, smoothed without lag, shows where the contact
    really is. ``level`` is in units of the norm the (whitened, smoothed) noise alone
    has; free motion stays below 1.6 (the 99.9th percentile of chi_15 / sqrt(15)).
    """
    time = np.asarray(time, dtype=float)
    tau = np.asarray(tau, dtype=float)
    noise = _as_noise(noise, tau.shape[1])
    _, _, score, _ = _smoothed_score(time, tau, noise, smooth)
    below = np.flatnonzero(score < level)
    before = below[below < interval.first]
    after = below[below > interval.last]
    a = int(before[-1]) + 1 if before.size else 0
    b = int(after[0]) - 1 if after.size else time.shape[0] - 1
    a, b = min(a, interval.first), max(b, interval.last)
    return Interval(float(time[a]), float(time[b]), interval.peak_tau, interval.coord, a, b)


@dataclass(frozen=True, eq=False)
class _Fit:
    """The best force fit at one candidate point of a disc.

    Attributes
    ----------
    chi2 : float
        The whitened residual's squared norm.
    force : ndarray, shape (3,)
        The fitted force, N.
    cov : ndarray, shape (3, 3)
        Its least-squares covariance.
    local : ndarray, shape (3,)
        The point in the disc frame, m.
    rim : float
        Its rim angle, degrees (NaN for a non-rim point).
    label : str
        Its name (``'rim 42.0'``, ``'centre'``...).
    """

    chi2: float
    force: np.ndarray
    cov: np.ndarray
    local: np.ndarray
    rim: float
    label: str


def _refine(model: Model, q_bar, W, tau_w, k: int, rim: float, step: float,
            refine_deg: float) -> _Fit:
    """Return the best fit on disc k on a fine grid of rim angles rim +- step."""
    fine = rim + np.arange(-step, step + 1e-9, refine_deg)
    loc = np.array([rim_point(model.radius[k], th) for th in fine])
    c2f, Ff, Gf = _score(model, q_bar, W, tau_w, np.full(fine.shape, k), loc)
    j = int(np.argmin(c2f))
    th = float(fine[j] % 360.0)
    return _Fit(c2f[j], Ff[j], Gf[j], loc[j], th, f"rim {th:.1f}")


def identify_interval(model: Model, time, q_hat, tau_hat, interval: Interval, noise,
                      candidates: Candidates | None = None, *, smooth: float = 0.25,
                      grow: float | None = 2.5, core_tol: float = 0.05,
                      refine_deg: float = 0.1) -> ContactEstimate:
    """Isolate and identify the contact of one interval.

    Parameters
    ----------
    model : the robot
    time : (T,) s; q_hat, tau_hat : (T, n) the observer's q^ and a torque record
        (:func:`torque_signal`; the raw one by default in :func:`identify`)
    interval : a :class:`softobs.contact.detect.Interval` (its ``first``/``last`` samples)
    noise : :class:`NoiseModel` of ``tau_hat``, or its per-sample sigma (n,) or
        covariance (n, n) (these two: white in time)
    candidates : default :func:`rim_candidates` every degree plus the centres
    smooth : s, width of the centred (zero-lag) moving average that picks the steady
        core and gives the per-sample forces
    grow : extend the interval while the smoothed torque exceeds this many noise
        levels (:func:`grow_interval`); None = use the interval as given
    core_tol : relative tolerance of the steady core (:func:`steady_core`): the
        samples whose smoothed torque is this close to the plateau are averaged
    refine_deg : step of the fine rim-angle grid around each disc's best rim
        candidate (0 = no refinement)
    """
    n = model.n
    time = np.asarray(time, dtype=float)
    noise = _as_noise(noise, n)
    cands = rim_candidates(model) if candidates is None else candidates
    tau_hat = np.asarray(tau_hat, dtype=float)
    if not 0 <= interval.first <= interval.last < time.shape[0]:
        raise ValueError(f"identify_interval: samples {interval.first}..{interval.last} "
                         f"are outside the record of {time.shape[0]} samples")
    detected = interval
    if grow:
        interval = grow_interval(time, tau_hat, interval, noise, smooth=smooth, level=grow)
    SM_all, W1, _, noise_norm = _smoothed_score(time, tau_hat, noise, smooth)
    sl = slice(interval.first, interval.last + 1)
    t_iv = time[sl]
    Q = np.asarray(q_hat, dtype=float)[sl]
    TAU = tau_hat[sl]
    SM = SM_all[sl]                                          # zero-lag smoothed
    dt = float(np.median(np.diff(time))) if time.shape[0] > 1 else 1.0
    core = np.flatnonzero(steady_core(SM @ W1.T, noise_norm, core_tol))
    m = core.size
    window = m * dt
    W = _whitener(noise.mean_cov(window, m))
    q_bar = Q[core].mean(axis=0)
    tau_w = W @ TAU[core].mean(axis=0)

    chi2, F, G = _score(model, q_bar, W, tau_w, cands.disc, cands.local)
    disc_of = cands.disc
    best: dict[int, _Fit] = {}                    # disc0 -> its best candidate
    for k in np.unique(disc_of):
        idx = np.flatnonzero(disc_of == k)
        i = idx[np.argmin(chi2[idx])]
        best[k] = _Fit(chi2[i], F[i], G[i], cands.local[i], cands.rim_deg[i], cands.label[i])
    # refine the rim angle of each disc's best rim candidate on a fine grid
    halfwidth, alternative = {}, {}
    for k in list(best):
        rim = best[k].rim
        if not np.isfinite(rim):
            continue
        sel = (disc_of == k) & np.isfinite(cands.rim_deg)
        rims = np.unique(cands.rim_deg[sel])
        step = float(np.min(np.diff(rims))) if rims.size > 1 else 0.0
        fine = cands.grid and refine_deg > 0.0 and step > refine_deg
        if fine:
            r = _refine(model, q_bar, W, tau_w, k, rim, step, refine_deg)
            if r.chi2 < best[k].chi2:
                best[k] = r
        if not cands.grid:
            continue
        halfwidth[k], alternative[k] = _rim_profile(cands.rim_deg[sel], chi2[sel],
                                                    best[k].rim, best[k].chi2)
        if fine and np.isfinite(alternative[k][0]):
            r = _refine(model, q_bar, W, tau_w, k, alternative[k][0], step, refine_deg)
            alternative[k] = (r.rim, min(float(r.chi2), alternative[k][1]))

    order = sorted(best, key=lambda j: best[j].chi2)
    k = order[0]
    fit = best[k]
    c2, f, Gk, loc, rim, label = fit.chi2, fit.force, fit.cov, fit.local, fit.rim, fit.label
    runner = order[1] if len(order) > 1 else None
    c2r = float(best[runner].chi2) if runner is not None else float("inf")
    # residual ratio; the +1 (one noise unit) keeps an exact tie of two noise-free fits
    # at ratio 1 instead of a ratio of round-off
    ratio = float(np.sqrt((c2 + 1.0) / (c2r + 1.0))) if np.isfinite(c2r) else 0.0
    ratio = min(ratio, 1.0)
    # the best other point on the chosen disc: the rim profile's other local minimum,
    # or for a given point set its second-best point
    if cands.grid:
        alt_rim, alt_c2 = alternative.get(k, (float("nan"), float("inf")))
        alt_label = f"rim {alt_rim:.1f}" if np.isfinite(alt_rim) else ""
    else:
        on_k = np.flatnonzero(disc_of == k)
        on_k = on_k[[cands.label[i] != label for i in on_k]]
        if on_k.size:
            i = on_k[np.argmin(chi2[on_k])]
            alt_rim, alt_c2, alt_label = float(cands.rim_deg[i]), float(chi2[i]), \
                str(cands.label[i])
        else:
            alt_rim, alt_c2, alt_label = float("nan"), float("inf"), ""
    point_conf = 1.0 - min(1.0, float(np.sqrt((c2 + 1.0) / (alt_c2 + 1.0))))
    dof = n - 3
    infl = max(1.0, c2 / dof)        # inflate when the fit is worse than the noise says
    cov_point = Gk * infl            # the LS covariance at the chosen point
    # the covariance around f, averaged over the disc's candidate points with weights
    # exp(-chi^2 / 2) (a uniform prior on the candidates): it grows where the point is
    # ambiguous (in-plane forces, forces along a thread at its attachment point)
    sel = disc_of == k
    w = np.exp(-0.5 * (chi2[sel] - chi2[sel].min()))
    w /= w.sum()
    dF = F[sel] - f
    cov_f = np.einsum("c,cij->ij", w, G[sel]) * infl + np.einsum("c,ci,cj->ij", w, dF, dF)
    # posterior probability of each disc: evidence summed over its candidates
    cmin = chi2.min()
    ev = {int(j): float(np.mean(np.exp(-0.5 * (chi2[disc_of == j] - cmin))))
          for j in best}
    tot = sum(ev.values())
    mag = float(np.linalg.norm(f))
    u = f / mag if mag > 0 else np.zeros(3)
    var_u = float(u @ cov_f @ u)
    mag_std = float(np.sqrt(max(var_u, 0.0)))
    dir_std = (float(np.degrees(np.sqrt(max(np.trace(cov_f) - var_u, 0.0)) / mag))
               if mag > 0 else float("nan"))
    x_world, _ = model.points(q_bar, [k], loc[None, :])
    # per-sample forces at the chosen point: smoothed torque, q^ of each sample
    Jk = np.stack([model.points(qk, [k], loc[None, :])[1][0] for qk in Q])   # (m, 3, n)
    A = np.einsum("ij,mkj->mik", W1, Jk)
    f_s, _, _ = fit_forces(A, SM @ W1.T)
    return ContactEstimate(
        start=float(detected.start), end=float(detected.end), disc=int(k) + 1,
        point_local=np.array(loc), point_world=x_world[0],
        rim_deg=float(rim) if np.isfinite(rim) else None, label=str(label),
        force=np.array(f), force_cov=cov_f, force_std=np.sqrt(np.diag(cov_f)),
        magnitude=mag, magnitude_std=mag_std, direction_std_deg=dir_std,
        chi2=float(c2), dof=dof, residual=float(np.sqrt(c2)),
        runner_up_disc=None if runner is None else int(runner) + 1,
        runner_up_chi2=c2r, ratio=ratio, confidence=1.0 - ratio,
        disc_probability={j + 1: ev[j] / tot for j in sorted(ev)} if tot > 0 else {},
        force_cov_point=cov_point,
        disc_chi2={int(j) + 1: float(best[j].chi2) for j in sorted(best)},
        rim_halfwidth_deg=halfwidth.get(k, float("nan")),
        alt_label=alt_label, alt_rim_deg=alt_rim, alt_chi2=alt_c2,
        point_confidence=point_conf,
        time=t_iv, per_sample_force=f_s,
        core=interval.first + core,
        info={"window": (float(interval.start), float(interval.end)),
              "core_s": window, "samples": m,
              "n_eff": noise.n_eff(window, m),
              "correlation_time_s": noise.correlation_time})


def identify(model: Model, est, intervals, noise=None, candidates=None, *,
             signal: str = "raw", smooth: float = 0.25, grow: float | None = 2.5,
             noise_options=None, **kwargs) -> list[ContactEstimate]:
    """:func:`identify_interval` for every interval of an observer run ``est``.

    signal : the torque record to explain (:func:`torque_signal`), 'raw' by default
    noise : a :class:`NoiseModel` of that record, sigma (n,), covariance (n, n), or None
        for :func:`noise_model` (model-shaped correlation, free-motion floor and
        correlation time of the record), in two passes: a first with wide margins
        before the intervals, to grow them (:func:`grow_interval`), and a second
        outside the grown intervals; ``noise_options`` (dict) go to :func:`noise_model`
    candidates : default :func:`rim_candidates` (every degree plus the centres)
    smooth, grow and other keywords go to :func:`identify_interval`.
    """
    intervals = list(intervals)
    if not intervals:
        return []
    tau = torque_signal(est, signal)
    if noise is None:
        opts = dict(noise_options or {})
        noise = noise_model(model, est, intervals, signal=signal, **{"before": 1.0, **opts})
        if grow:
            grown = [grow_interval(est.time, tau, iv, noise, smooth=smooth, level=grow)
                     for iv in intervals]
            noise = noise_model(model, est, grown, signal=signal, **opts)
    cands = rim_candidates(model) if candidates is None else candidates
    return [identify_interval(model, est.time, est.q, tau, iv, noise, cands, smooth=smooth,
                              grow=grow, **kwargs) for iv in intervals]
