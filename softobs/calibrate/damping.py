"""Damping from the dynamic response: equation error with the fitted stiffness.

With the statically calibrated model (damping still nominal), the estimator's raw
torque on a calibration log is tau_raw = M a^ + h + dV/dq - P b + D_cur(q^, qd^), all
evaluated on the estimated state (MODEL.md 4, 6). On the true robot
M qdd + h + dV/dq - P b + D_true = tau_load, so, up to noise and the residual stiffness
error,

    tau_raw - tau_load = D_cur(qd^) - D_true(qd^) = -sum_i (c_i - c_cur,i) phi_i(q^, qd^)

is linear in the dampers c (spring dampers, mass damping, joint dampers): phi_s =
g_s (g_s . qd) for a spring with g_s = (J_b - J_a)^T u_s, phi_M = M qd, phi_j = qd_j e_j.
Both sides are low-passed with the estimator's torque filter (the raw torque is noisy),
and the log-dampers are fitted by Gauss-Newton with their prior. The information is
scaled by the number of independent samples (duration / 2 x filter time): the filtered
samples are correlated. Biased a little by the noise in q^ (equation error), which is
why the stiffness comes from the static output-error fit instead.
"""

from __future__ import annotations

import numpy as np

from softobs.model import kernels, switching
from softobs.model.dynamics import Model
from softobs.model.tables import compute_tables
from softobs.observe.measurement import measure_nonlinear

__all__ = ["damping_regressors", "fit_damping", "load_torque"]


def damping_regressors(model: Model, Q, V) -> np.ndarray:
    """Per-sample damping regressors (T, n, S + 1 + n): springs, mass damping, joints.

    Parameters
    ----------
    model : Model
    Q, V : (T, n) configurations and rates.

    Returns
    -------
    (T, n, S + 1 + n) ndarray
        D(q, qd; c) = Phi @ [c_springs, c_M, c_joints].
    """
    T, n = Q.shape
    S = model.spring_pair.shape[0]
    out = np.zeros((T, n, S + 1 + n))
    zeros_s, zeros_n = np.zeros(S), np.zeros(n)
    for k in range(T):
        q = np.ascontiguousarray(Q[k])
        qd = V[k]
        xa, Ja = kernels.AOT.points(q, model.lengths, model.spring_pair, model.spring_a)
        xb, Jb = kernels.AOT.points(q, model.lengths, model.spring_pair + 1, model.spring_b)
        d = xb - xa
        u = d / np.linalg.norm(d, axis=1)[:, None]
        g = np.einsum("si,sij->sj", u, Jb - Ja)             # (S, n)
        out[k, :, :S] = (g * (g @ qd)[:, None]).T
        _, _, _, Dm = kernels.AOT.dynamic_terms(q, np.ascontiguousarray(qd), model.lengths,
                                                model.centroid, model.mass, model.inertia,
                                                model.spring_pair, model.spring_a, model.spring_b,
                                                zeros_s, zeros_n, 1.0)
        out[k, :, S] = Dm
        out[k, :, S + 1:] = np.diag(qd)
    return out


def load_torque(model, q, time, loads) -> np.ndarray:
    """Generalized torque (T, n) of the known loads along q (T, n) at ``time`` (T,).

    ``loads`` as :func:`softobs.calibrate.holds.load_points` gives them.
    """
    tau = np.zeros_like(q)
    for disc, local, force, env in loads:
        s = env(time)
        for k in np.nonzero(s != 0.0)[0]:
            _, J = kernels.AOT.points(np.ascontiguousarray(q[k]), model.lengths,
                                      np.array([disc], np.int64),
                                      np.ascontiguousarray(local.reshape(1, 3)))
            tau[k] += J[0].T @ (s[k] * force)
    return tau


def _derivatives(model, tables, log, window):
    """Estimate q, qd, qdd (T, n) from the markers without lag.

    Inverse kinematics, then a zero-phase cubic Savitzky-Golay fit over ``window`` s
    (no lag, unlike a causal differentiator).
    """
    from scipy.signal import savgol_filter

    t = np.asarray(log.time, float)
    P = np.asarray(log.pressure, float)
    sub = switching.nearest(tables.pressures, P)
    meas = measure_nonlinear(model, tables, np.asarray(log.markers, float), sub)
    Q = meas.q.copy()
    ok = meas.measured
    for j in range(Q.shape[1]):
        Q[:, j] = np.interp(t, t[ok], Q[ok, j])
    dt = float(np.median(np.diff(t)))
    w = max(5, int(round(window / dt)) | 1)
    Qs = savgol_filter(Q, w, 3, axis=0)
    V = savgol_filter(Q, w, 3, deriv=1, delta=dt, axis=0)
    A = savgol_filter(Q, w, 3, deriv=2, delta=dt, axis=0)
    Ps = savgol_filter(P, w, 3)
    h = w // 2
    keep = slice(h, t.size - h)
    return (t[keep], np.ascontiguousarray(Qs[keep]), np.ascontiguousarray(V[keep]),
            np.ascontiguousarray(A[keep]), np.ascontiguousarray(Ps[keep]))


def fit_damping(space, theta, logs, loads, ocfg, *, skip: float = 1.0, every: int = 2,
                iters: int = 8, window: float = 0.15, say=None):
    """Fit the damping parameters of ``space`` on the dynamic part of the logs.

    Parameters
    ----------
    space : ParameterSpace
    theta : (p_all,) ndarray
        The parameters so far (stiffness fitted; damping entries are the start).
    logs : sequence of Log
        The logs to use (free, or with known loads).
    loads : sequence of lists
        For each log, its load points (:func:`softobs.calibrate.holds.load_points`).
    ocfg : ObserverConfig
        The estimator (its torque filter low-passes both sides).
    skip : float
        Start-up time left out of each log, s.
    every : int
        Use every ``every``-th sample.
    iters : int
        Gauss-Newton iterations.
    say : callable, optional

    Returns
    -------
    theta : (p_all,) ndarray
        With the damping entries fitted.
    sd : (k,) ndarray
        Their posterior standard deviations.
    idx : (k,) ndarray
        Their indices in theta.
    stats : dict
        ``rms_before``, ``rms_after`` (N m, the filtered equation error) and
        ``samples``.
    """
    tell = say or (lambda _m: None)
    ic, jc = space.kind_index("c")
    im, _ = space.kind_index("cm")
    iq, jq = space.kind_index("cq")
    idx = np.concatenate([ic, im, iq]).astype(np.int64)
    theta = np.array(theta, float)
    if idx.size == 0 or not logs:
        return theta, np.zeros(0), idx, {}
    cfg = space.config(theta)
    model = Model.from_config(cfg)
    S = model.spring_pair.shape[0]
    cols = np.concatenate([jc, [S] * im.size, S + 1 + jq]).astype(np.int64)
    c_cur = np.concatenate([model.spring_c, [model.mass_damping], model.joint_damping])[cols]
    tables = compute_tables(model, ocfg.operating_points_pa, step=ocfg.pressure_step_pa,
                            tol=ocfg.tolerance, max_iter=ocfg.max_iterations)
    E, F, W = [], [], []
    n_ind = 0.0
    for log, ld in zip(logs, loads, strict=True):
        t, Qd, Vd, Ad, P = _derivatives(model, tables, log, window)
        tau_raw, _ = model.inverse_dynamics(Qd, Vd, Ad, P)
        e = tau_raw - load_torque(model, Qd, t, ld)
        sel = np.nonzero(t >= t[0] + skip)[0][::every]
        Phi = damping_regressors(model, Qd[sel], Vd[sel])[:, :, cols]
        E.append(e[sel])
        F.append(Phi)
        W.append(np.full(sel.size, (t[-1] - t[0] - skip) / window / max(sel.size, 1)))
        n_ind += (t[-1] - t[0] - skip) / window
        tell(f"damping: {log.path}: {sel.size} samples")
    E = np.concatenate(E)           # (N, n)
    F = np.concatenate(F)           # (N, n, k)
    W = np.concatenate(W)           # (N,) effective-sample weights
    sd_prior = space.sd[idx]
    th = theta[idx].copy()
    c_nom = c_cur * np.exp(-theta[idx])
    sig = None
    for it in range(iters):
        dc = c_nom * (np.exp(th) - np.exp(theta[idx]))       # change from the current c
        res = E + np.einsum("tjk,k->tj", F, dc)              # (N, n)
        if sig is None or it == 1:
            sig = np.sqrt(np.mean(res ** 2, axis=0)) + 1e-12   # per coordinate, N m
        Jm = F * (c_nom * np.exp(th))[None, None, :]          # d res / d theta
        wr = np.sqrt(W)[:, None] / sig[None, :]
        A = (Jm * wr[:, :, None]).reshape(-1, th.size)
        b = (res * wr).reshape(-1)
        A = np.vstack([A, np.diag(1.0 / sd_prior)])
        b = np.concatenate([b, th / sd_prior])
        step = np.linalg.lstsq(A, -b, rcond=None)[0]
        th = th + step
        if np.abs(step).max() < 1e-6:
            break
    dc0 = np.zeros_like(c_cur)
    before = E + np.einsum("tjk,k->tj", F, dc0)
    dc = c_nom * (np.exp(th) - np.exp(theta[idx]))
    after = E + np.einsum("tjk,k->tj", F, dc)
    Jm = F * (c_nom * np.exp(th))[None, None, :]
    wr = np.sqrt(W)[:, None] / sig[None, :]
    A = (Jm * wr[:, :, None]).reshape(-1, th.size)
    cov = np.linalg.inv(A.T @ A + np.diag(1.0 / sd_prior ** 2))
    theta[idx] = th
    stats = {"rms_before": float(np.sqrt(np.mean(before ** 2))),
             "rms_after": float(np.sqrt(np.mean(after ** 2))), "samples": int(E.shape[0]),
             "independent_samples": float(n_ind)}
    return theta, np.sqrt(np.diag(cov)), idx, stats
