"""Baseline estimators of q, qdot and the contact torques, on the observer's own model.

:func:`run_method` runs one of

- ``smo``: the switched sliding-mode observer itself
  (:func:`softobs.observe.observer.run_observer`);
- ``momentum``: the generalized-momentum observer of De Luca et al. (a first-order
  residual with gain K_O), its velocities from Levant's robust exact differentiator of
  q_m (the SMO's own, same L), so it needs no acceleration;
- ``ekf``: an extended Kalman filter on the state (q, qdot, tau), the torque an
  augmented random walk, the measurement the marker positions themselves (missing
  markers drop their rows), discretized exactly for the local linearization
  (exponential Euler), which is stable at the sample rate despite the ~1 kHz modes;
- ``inversion`` (offline): Savitzky-Golay smoothing and derivatives of q_m, then the
  inverse dynamics tau = M qdd - dL/dq - Q + D;
- ``rts`` (offline): the EKF followed by a Rauch-Tung-Striebel smoother.

All of them use the same model as the observer (``cfg.model``: ``frozen``,
``linearized`` or ``nonlinear``), the same measurement (``cfg.measurement``) and the
same switching rule, and return the same :class:`softobs.observe.observer.Estimate`.
``options`` holds each method's tuning knobs (:data:`DEFAULTS`); docs/benchmark.md
explains how the benchmark chooses them.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time as _time

import numpy as np
import scipy.linalg as sla
from scipy.signal import savgol_filter

from softobs.errors import ComputationError, ConfigError, DataError
from softobs.model import switching
from softobs.model.dynamics import Model
from softobs.model.switching import per_subsystem
from softobs.model.tables import OperatingTables, damping_matrix
from softobs.observe import smo_kernels
from softobs.observe.measurement import measure_linear, measure_nonlinear
from softobs.observe.observer import (
    Estimate,
    _diverged,
    gains_array,
    initial_state,
    lpv_theta,
    model_torques,
    run_observer,
)

METHODS = ("smo", "momentum", "ekf", "inversion", "rts")
#: causal (online) methods; the others use the whole log
CAUSAL = {"smo": True, "momentum": True, "ekf": True, "inversion": False, "rts": False}

#: each method's options and their defaults (None: from the observer settings / the log);
#: the tuned knobs are the benchmark's choice on its training log (benchmarks/RESULTS.md)
DEFAULTS = {
    # L (rad/s^3) and the torque low-pass (s): None = the observer settings
    "smo": {"L": None, "torque_filter": None},
    # K_O (1/s): residual bandwidth; L: of the differentiator giving qdot
    "momentum": {"K_O": 32.0, "L": None},
    # sigma_m (m) marker noise and sigma_p (Pa) pressure noise: None = measured noise
    # floor of the log (softobs.observe.tune); q_tau ((N m)^2/s) random-walk intensity of tau;
    # q_v ((rad/s)^2/s) of qdot (model error); relinearize every so many samples or
    # when q moved by dq_relin (rad) or P by dp_relin (Pa); p0: initial std of (q, qdot,
    # tau); switch_reset: add the initial covariance at a switch of a switched model
    "ekf": {"sigma_m": None, "sigma_p": None, "q_tau": 1e-3, "q_v": 1e-6, "relin_every": 12,
            "dq_relin": 0.05, "dp_relin": 350.0, "p0": (0.02, 0.2, 0.02),
            "switch_reset": True},
    # Savitzky-Golay window (s) and polynomial order, on q_m and on P
    # split_at_switches: filter each stretch of one subsystem apart (switched models)
    "inversion": {"window": 0.25, "polyorder": 4, "split_at_switches": True},
    "rts": None,                       # the EKF's options (filled in below)
}
DEFAULTS["rts"] = dict(DEFAULTS["ekf"])

SIGMA_M_FLOOR = 1e-6        # m: marker noise never taken below 1 um (noise-free logs)
SIGMA_P_FLOOR = 1.0         # Pa


def single_thread_blas():
    """A context in which BLAS runs on one thread (threadpoolctl, when installed).

    The filters multiply 45 x 45 matrices thousands of times: a multi-threaded BLAS
    spends far longer starting threads than computing (30x slower on two busy cores).
    """
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:                       # optional: slower, same numbers
        return contextlib.nullcontext()
    return threadpool_limits(limits=1, user_api="blas")


def method_options(method: str, options=None) -> dict:
    """The defaults of ``method`` updated with ``options``; unknown keys are errors."""
    if method not in METHODS:
        raise ConfigError(f"unknown method '{method}'; expected one of {', '.join(METHODS)}")
    opts = dict(DEFAULTS[method])
    for k, v in (options or {}).items():
        if k not in opts:
            raise ConfigError(f"method {method}: unknown option '{k}'; expected one of "
                              f"{', '.join(sorted(opts))}")
        opts[k] = v
    return opts


def with_gains(cfg, L=None, torque_filter=None):
    """The observer settings with every subsystem's L and/or the torque filter replaced."""
    kw = {}
    if L is not None:
        kw["gains"] = tuple(dataclasses.replace(g, L=float(L)) for g in cfg.gains)
    if torque_filter is not None:
        kw["torque_filter"] = float(torque_filter)
    return dataclasses.replace(cfg, **kw) if kw else cfg


# ----------------------------------------------------------------------------- shared
def _measure(model, tables, cfg, Y, sub):
    if cfg.measurement == "linear":
        return measure_linear(tables, Y, sub)
    return measure_nonlinear(model, tables, Y, sub)


def _inputs(tables, cfg, time, pressure, markers):
    t = np.ascontiguousarray(time, dtype=float)
    P = np.ascontiguousarray(pressure, dtype=float)
    Y = np.asarray(markers, dtype=float)
    if t.ndim != 1 or t.shape[0] < 2 or np.any(np.diff(t) <= 0):
        raise DataError("the log's time must be strictly increasing, with 2 samples or more")
    sub = switching.sequence(tables.pressures, P, cfg.hysteresis_pa)
    return t, P, Y, sub


def _estimate(model, t, P, sub, meas, q, qd, p, tau, tau_raw, scheme, timings):
    return Estimate(time=t, pressure=P, subsystem=sub, measured=meas.measured, q=q, qd=qd,
                    p=p, tau=tau, tau_raw=tau_raw,
                    q_meas=np.where(meas.measured[:, None], meas.q, np.nan), cond=meas.cond,
                    markers=model.markers_batch(q), scheme=scheme, timings=timings)


def _initial(cfg, model, tables, sub, meas):
    """Initial (q, qd) as the observer takes them (its first q_m where it supports it)."""
    first = np.flatnonzero(meas.measured)
    try:
        return initial_state(cfg, model, tables, int(sub[0]),
                             q_first=meas.q[first[0]] if first.size else None)
    except TypeError:                 # an initial_state without the q_first argument
        return initial_state(cfg, model, tables, int(sub[0]))


def _differentiate(model, tables, cfg, t, qm_meas, sub, L=None):
    """Levant's second-order differentiator of q_m (the SMO's loop): (q, qd, a)."""
    cfg = with_gains(cfg, L=L)
    q0, qd0 = _initial(cfg, model, tables, sub, qm_meas)
    gains = gains_array(cfg, tables.n_points)
    qm = np.where(qm_meas.measured[:, None], qm_meas.q, 0.0)
    z0 = np.stack([q0, qd0, np.zeros(tables.n)])
    method = smo_kernels.IMPLICIT if cfg.method == "implicit" else smo_kernels.EXPLICIT
    Z, fail = smo_kernels.differentiator_loop(t, qm, qm_meas.measured, sub, gains, z0, method,
                                              cfg.substeps)
    if fail >= 0:
        raise _diverged(cfg, t[fail], fail)
    return Z[:, 0].copy(), Z[:, 1].copy(), Z[:, 2].copy()


# ----------------------------------------------------------------------------- smo
def _run_smo(model, tables, cfg, time, pressure, markers, opts):
    cfg = with_gains(cfg, L=opts["L"], torque_filter=opts["torque_filter"])
    tic = _time.perf_counter()
    est = run_observer(model, tables, cfg, time, pressure, markers)
    L = cfg.gains[0].L
    timings = dict(est.timings)
    timings["total_s"] = _time.perf_counter() - tic
    return dataclasses.replace(
        est, timings=timings,
        scheme=f"smo: sliding-mode observer (eq. 7), L = {L:g} rad/s^3, torque filter "
               f"{cfg.torque_filter:g} s, {cfg.model} model; {est.scheme}")


# ----------------------------------------------------------------------------- momentum
def _run_momentum(model, tables, cfg, time, pressure, markers, opts):
    """De Luca's residual r' = K_O (pdot - beta(q, qd, P) - r), exact for a held input.

    In discrete time, over (t_{k-1}, t_k] of length h_k:
    r_k = r_{k-1} + (1 - exp(-K_O h_k)) ((p_k - p_{k-1}) / h_k - beta_mid - r_{k-1}),
    with beta = dT/dq - dV/dq + P b - D (nonlinear), the frozen Theta_j, or its
    linearization, beta_mid the mean of its two end values. At a switch of subsystem
    the momentum difference uses the new M_j, so r stays continuous.
    """
    tic0 = _time.perf_counter()
    K_O = float(opts["K_O"])
    if not K_O > 0.0:
        raise ConfigError(f"method momentum: K_O must be > 0, got {K_O}")
    t, P, Y, sub = _inputs(tables, cfg, time, pressure, markers)
    timings = {}
    tic = _time.perf_counter()
    meas = _measure(model, tables, cfg, Y, sub)
    timings["measurement_s"] = _time.perf_counter() - tic
    tic = _time.perf_counter()
    L = opts["L"] if opts["L"] is not None else cfg.gains[0].L
    q, qd, _ = _differentiate(model, tables, cfg, t, meas, sub, L=L)
    timings["differentiator_s"] = _time.perf_counter() - tic
    tic = _time.perf_counter()
    T, n = q.shape
    if cfg.model == "nonlinear":
        beta = np.empty_like(q)
        p = np.empty_like(q)
        for k in range(T):
            tr = model.terms(q[k], qd[k])
            beta[k] = tr.dTdq - tr.dVdq + P[k] * tr.b - tr.D     # dL/dq + Q - D
            p[k] = tr.M @ qd[k]
        dp = np.diff(p, axis=0)
    else:
        beta = lpv_theta(tables, cfg.model, sub, q, qd, P)
        p = per_subsystem(tables.M, sub, qd)
        dp = per_subsystem(tables.M, sub[1:], np.diff(qd, axis=0))  # new M_j at a switch
    h = np.diff(t)
    alpha = 1.0 - np.exp(-K_O * h)
    drive = dp / h[:, None] - 0.5 * (beta[1:] + beta[:-1])
    r = np.zeros((T, n))
    for k in range(1, T):
        r[k] = r[k - 1] + alpha[k - 1] * (drive[k - 1] - r[k - 1])
    timings["residual_s"] = _time.perf_counter() - tic
    timings["total_s"] = _time.perf_counter() - tic0
    scheme = (f"momentum: generalized-momentum observer (De Luca), K_O = {K_O:g} 1/s, "
              f"{cfg.model} model; qdot from Levant's differentiator, L = {L:g} rad/s^3")
    return _estimate(model, t, P, sub, meas, q, qd, p, r, r, scheme, timings)


# ----------------------------------------------------------------------------- ekf
class _Dynamics:
    """The continuous model x2' = f2(x2, tau, P) of x2 = (q, qd), its linearization and
    its exact discretization, for the observer's model of Theta."""

    def __init__(self, model: Model, tables: OperatingTables, kind: str):
        self.model, self.tables, self.kind = model, tables, kind
        self.n = tables.n
        self.Minv_j = np.linalg.inv(tables.M)
        self._cache = {}

    def accel(self, q, qd, tau, P, j):
        """qdd (n,) and M^-1 (n, n) at the state."""
        if self.kind == "nonlinear":
            tr = self.model.terms(q, qd)
            rhs = -tr.dVdq + P * tr.b - tr.D - tr.h + tau
            return np.linalg.solve(tr.M, rhs), tr
        tb = self.tables
        f = tb.Theta[j] + tau
        if self.kind == "linearized":
            f = f - tb.K[j] @ (q - tb.q[j]) + tb.b[j] * (P - tb.pressures[j]) - tb.D[j] @ qd
        return self.Minv_j[j] @ f, None

    def linearize(self, q, P, j, h):
        """(Phi (2n, 2n), Gamma (2n, 2n) = h phi1(A h), B (2n, n) d f2/d tau, Bp (2n,))."""
        n = self.n
        if self.kind == "nonlinear":
            M = self.model.mass_matrix(q)
            Minv = np.linalg.inv(M)
            Kq = self.model.stiffness(q, P)
            Dq = damping_matrix(self.model, q)
            bq = self.model.pressure_vector(q)
        else:
            key = (j, round(h, 9))
            if key in self._cache:
                return self._cache[key]
            tb = self.tables
            Minv = self.Minv_j[j]
            Kq = tb.K[j] if self.kind == "linearized" else np.zeros((n, n))
            Dq = tb.D[j] if self.kind == "linearized" else np.zeros((n, n))
            bq = tb.b[j] if self.kind == "linearized" else np.zeros(n)
        A = np.zeros((2 * n, 2 * n))
        A[:n, n:] = np.eye(n)
        A[n:, :n] = -Minv @ Kq
        A[n:, n:] = -Minv @ Dq
        big = np.zeros((4 * n, 4 * n))
        big[:2 * n, :2 * n] = A * h
        big[:2 * n, 2 * n:] = np.eye(2 * n) * h
        E = sla.expm(big)
        Phi, Gamma = E[:2 * n, :2 * n], E[:2 * n, 2 * n:]
        B = np.zeros((2 * n, n))
        B[n:] = Minv
        Bp = np.zeros(2 * n)
        Bp[n:] = Minv @ bq
        out = (Phi, Gamma, B, Bp)
        if self.kind != "nonlinear":
            self._cache[(j, round(h, 9))] = out
        return out


def _ekf(model, tables, cfg, t, P, Y, sub, opts, smooth: bool, meas):
    """The EKF over a log; with ``smooth`` also the RTS backward pass.

    Returns (X, Xf, (sigma_m, sigma_p)): X (T, 3n) the filtered or smoothed states
    (q, qdot, tau), Xf the filtered ones, and the noise levels used.
    """
    from softobs.observe.tune import marker_noise_floor, pressure_noise_floor

    n = tables.n
    N = 3 * n
    T = t.shape[0]
    sigma_m = opts["sigma_m"]
    if sigma_m is None:
        sigma_m = marker_noise_floor(Y)
    sigma_m = max(float(sigma_m), SIGMA_M_FLOOR)
    sigma_p = opts["sigma_p"]
    if sigma_p is None:
        sigma_p = pressure_noise_floor(P)
    sigma_p = max(float(sigma_p), SIGMA_P_FLOOR)
    q_tau, q_v = float(opts["q_tau"]), float(opts["q_v"])
    if not (q_tau > 0.0 and q_v >= 0.0):
        raise ConfigError(f"method ekf: need q_tau > 0 and q_v >= 0, got {q_tau}, {q_v}")
    every = max(int(opts["relin_every"]), 1)
    dyn = _Dynamics(model, tables, cfg.model)
    linear_out = cfg.measurement == "linear"
    q0, qd0 = _initial(cfg, model, tables, sub, meas)
    x = np.concatenate([q0, qd0, np.zeros(n)])
    s0 = np.asarray(opts["p0"], dtype=float)
    P0 = np.diag(np.repeat(s0 ** 2, n))
    Pc = P0.copy()
    nm = Y.shape[1]
    Yf = Y.reshape(T, 3 * nm)
    X = np.empty((T, N))
    Cs = np.empty((T - 1, N, N)) if smooth else None
    Xp = np.empty((T, N)) if smooth else None
    lin = None
    lin_q = lin_P = None
    lin_age = 0
    eye = np.eye(N)
    qv_blk = np.zeros(N)
    for k in range(T):
        if k > 0:
            h = t[k] - t[k - 1]
            j = int(sub[k - 1])
            Pm = 0.5 * (P[k - 1] + P[k])
            q, qd, tau = x[:n], x[n:2 * n], x[2 * n:]
            # at a switch of a switched model the matrices change (and the LPV plant
            # may even be re-seated on the new operating point): forget the confidence
            # in the state, as process noise of this step (so that the smoother sees it)
            reset = cfg.model != "nonlinear" and sub[k] != sub[k - 1] and opts["switch_reset"]
            if cfg.model == "nonlinear":
                stale = (lin is None or lin_age >= every
                         or np.max(np.abs(q - lin_q)) > opts["dq_relin"]
                         or abs(Pm - lin_P) > opts["dp_relin"] or abs(h - lin[4]) > 1e-3 * h)
                if stale:
                    lin = (*dyn.linearize(q, Pm, j, h), h)
                    lin_q, lin_P, lin_age = q.copy(), Pm, 0
                lin_age += 1
                Phi, Gamma, B, Bp, _ = lin
            else:
                Phi, Gamma, B, Bp = dyn.linearize(q, Pm, j, h)
            qdd, _ = dyn.accel(q, qd, tau, Pm, j)
            f2 = np.concatenate([qd, qdd])
            x2 = x[:2 * n] + Gamma @ f2                      # exponential Euler
            F = np.zeros((N, N))
            F[:2 * n, :2 * n] = Phi
            F[:2 * n, 2 * n:] = Gamma @ B
            F[2 * n:, 2 * n:] = np.eye(n)
            gp = Gamma @ Bp                                  # pressure noise -> (q, qd)
            qv_blk[n:2 * n] = q_v * h
            qv_blk[2 * n:] = q_tau * h
            Qd = np.diag(qv_blk)
            Qd[:2 * n, :2 * n] += (sigma_p ** 2) * np.outer(gp, gp)
            x_prev_P = Pc
            x = np.concatenate([x2, tau])
            Pc = F @ Pc @ F.T + Qd
            if reset:
                Pc = Pc + P0
            Pc = 0.5 * (Pc + Pc.T)
            if smooth:
                # RTS gain C_{k-1} = P_{k-1|k-1} F^T P_{k|k-1}^-1
                Cs[k - 1] = np.linalg.solve(Pc, F @ x_prev_P).T
                Xp[k] = x
        # update with the marker rows present
        rows = np.nonzero(~np.isnan(Yf[k]))[0]
        if rows.size:
            q = x[:n]
            if linear_out:
                j = int(sub[k])
                yhat = tables.y[j] + tables.C1[j] @ (q - tables.q[j])
                C = tables.C1[j]
            else:
                yhat, C = model.marker_jacobian(q)
            H = C[rows]
            innov = Yf[k, rows] - yhat[rows]
            PHt = Pc[:, :n] @ H.T
            S = H @ PHt[:n] + (sigma_m ** 2) * np.eye(rows.size)
            Kg = np.linalg.solve(S, PHt.T).T
            x = x + Kg @ innov
            IKH = eye.copy()
            IKH[:, :n] -= Kg @ H
            Pc = IKH @ Pc @ IKH.T + (sigma_m ** 2) * (Kg @ Kg.T)
            Pc = 0.5 * (Pc + Pc.T)
        X[k] = x
        if not np.all(np.abs(x) < 1e6):
            raise ComputationError(f"the EKF diverged at t = {t[k]:.6g} s (sample {k + 1}); "
                                   f"try a smaller q_tau or a larger sigma_m")
    if not smooth:
        return X, X, (sigma_m, sigma_p)
    Xs = X.copy()
    for k in range(T - 2, -1, -1):
        Xs[k] = X[k] + Cs[k] @ (Xs[k + 1] - Xp[k + 1])
    return Xs, X, (sigma_m, sigma_p)


def _run_ekf(model, tables, cfg, time, pressure, markers, opts, smooth=False):
    tic0 = _time.perf_counter()
    t, P, Y, sub = _inputs(tables, cfg, time, pressure, markers)
    timings = {}
    tic = _time.perf_counter()
    meas = _measure(model, tables, cfg, Y, sub)      # q_m for the output (and 'measured')
    timings["measurement_s"] = _time.perf_counter() - tic
    tic = _time.perf_counter()
    X, _, (sm, sp) = _ekf(model, tables, cfg, t, P, Y, sub, opts, smooth, meas)
    timings["filter_s" if not smooth else "filter_smoother_s"] = _time.perf_counter() - tic
    n = tables.n
    q, qd, tau = X[:, :n].copy(), X[:, n:2 * n].copy(), X[:, 2 * n:].copy()
    if cfg.model == "nonlinear":
        p = np.array([model.mass_matrix(q[k]) @ qd[k] for k in range(q.shape[0])])
    else:
        p = per_subsystem(tables.M, sub, qd)
    timings["total_s"] = _time.perf_counter() - tic0
    name = "rts: EKF + Rauch-Tung-Striebel smoother (offline)" if smooth else \
        "ekf: extended Kalman filter, tau a random walk"
    scheme = (f"{name}; {cfg.model} model, exponential-Euler discretization of the local "
              f"linearization; q_tau = {opts['q_tau']:g} (N m)^2/s, sigma_m = {sm:.3g} m, "
              f"sigma_p = {sp:.3g} Pa")
    return _estimate(model, t, P, sub, meas, q, qd, p, tau, tau, scheme, timings)


# ----------------------------------------------------------------------------- inversion
def _fill_gaps(t, q, measured):
    """q_m with the unmeasured samples interpolated linearly (held at the ends)."""
    if measured.all():
        return q.copy()
    if not measured.any():
        raise ComputationError("inversion: no sample of the log determines q")
    out = np.empty_like(q)
    tm = t[measured]
    for i in range(q.shape[1]):
        out[:, i] = np.interp(t, tm, q[measured, i])
    return out


def _nearest(t, tu):
    """Index of the sample of t nearest to each time of tu."""
    i = np.clip(np.searchsorted(t, tu), 1, t.shape[0] - 1)
    return np.where(np.abs(tu - t[i - 1]) <= np.abs(t[i] - tu), i - 1, i)


def _window(samples, order, T) -> int:
    """An odd Savitzky-Golay window near ``samples``, > order, at most T."""
    w = int(round(samples)) | 1
    w = max(w, order + 2 if (order + 2) % 2 else order + 3)
    return min(w, T if T % 2 else T - 1)


def _run_inversion(model, tables, cfg, time, pressure, markers, opts):
    """Offline inverse dynamics from Savitzky-Golay derivatives of q_m (and smoothed P).

    The filter needs uniform samples: an irregular log is interpolated onto a uniform
    grid of its mean step, filtered there, and interpolated back.
    """
    tic0 = _time.perf_counter()
    t, P, Y, sub = _inputs(tables, cfg, time, pressure, markers)
    timings = {}
    tic = _time.perf_counter()
    meas = _measure(model, tables, cfg, Y, sub)
    timings["measurement_s"] = _time.perf_counter() - tic
    tic = _time.perf_counter()
    order = int(opts["polyorder"])
    if order < 2:
        raise ConfigError(f"method inversion: polyorder must be >= 2, got {order}")
    qf = _fill_gaps(t, meas.q, meas.measured)
    T = t.shape[0]
    dt = (t[-1] - t[0]) / (T - 1)
    uniform = bool(np.max(np.abs(np.diff(t) - dt)) <= 1e-3 * dt)   # (rounded time stamps)
    tu = t if uniform else t[0] + dt * np.arange(T)
    if not uniform:
        qf = np.column_stack([np.interp(tu, t, qf[:, i]) for i in range(qf.shape[1])])
        Pu = np.interp(tu, t, P)
    else:
        Pu = P
    w = _window(float(opts["window"]) / dt, order, T)
    if w <= order:
        raise ComputationError(f"inversion: the log ({T} samples) is too short for a "
                               f"polynomial of order {order}")
    # a switched model changes at a switch (and the LPV plant may be re-seated there):
    # filter each stretch of one subsystem on its own, as the EKF forgets its state there
    if cfg.model != "nonlinear" and opts["split_at_switches"]:
        sub_u = sub if uniform else sub[_nearest(t, tu)]
        cuts = np.nonzero(np.diff(sub_u))[0] + 1
    else:
        cuts = np.array([], dtype=int)
    q, qd, qdd = (np.empty_like(qf) for _ in range(3))
    Ps = np.empty_like(Pu)
    for a, b in zip(np.concatenate([[0], cuts]), np.concatenate([cuts, [T]]), strict=True):
        ws = _window(w, order, b - a)
        if ws <= order:                                  # a stretch too short to fit
            q[a:b], qd[a:b], qdd[a:b], Ps[a:b] = qf[a:b], 0.0, 0.0, Pu[a:b]
            continue
        kw = dict(window_length=ws, polyorder=order, delta=dt, axis=0, mode="interp")
        q[a:b] = savgol_filter(qf[a:b], deriv=0, **kw)
        qd[a:b] = savgol_filter(qf[a:b], deriv=1, **kw)
        qdd[a:b] = savgol_filter(qf[a:b], deriv=2, **kw)
        Ps[a:b] = savgol_filter(Pu[a:b], deriv=0, **kw)
    if not uniform:
        def back(A):
            return np.column_stack([np.interp(t, tu, A[:, i]) for i in range(A.shape[1])])
        q, qd, qdd = back(q), back(qd), back(qdd)
        Ps = np.interp(t, tu, Ps)
    tau, p = model_torques(model, tables, cfg.model, sub, q, qd, qdd, Ps)
    timings["filter_s"] = _time.perf_counter() - tic
    timings["total_s"] = _time.perf_counter() - tic0
    scheme = (f"inversion: Savitzky-Golay (window {w} samples = {w * dt:.3g} s, order "
              f"{order}) derivatives of q_m, {cfg.model} inverse dynamics (offline)")
    return _estimate(model, t, P, sub, meas, q, qd, p, tau, tau, scheme, timings)


# ----------------------------------------------------------------------------- entry
def run_method(method: str, model: Model, tables: OperatingTables, cfg, time, pressure,
               markers, *, options=None) -> Estimate:
    """Estimate q, qdot, p and tau along a log with one of :data:`METHODS`.

    Parameters
    ----------
    method : 'smo', 'momentum', 'ekf', 'inversion' or 'rts'
    model, tables, cfg : the robot, its operating points and the observer settings
        (``cfg.model``, ``cfg.measurement``, switching, initial state and, for smo and
        momentum, the differentiator gains)
    time : (T,) s; pressure : (T,) Pa; markers : (T, n_markers, 3) m, NaN where missing
    options : dict of the method's options (:data:`DEFAULTS`), or None

    Returns
    -------
    Estimate (its ``scheme`` a one-line description of the method and its settings)
    """
    opts = method_options(method, options)
    with single_thread_blas():
        return _dispatch(method, model, tables, cfg, time, pressure, markers, opts)


def _dispatch(method, model, tables, cfg, time, pressure, markers, opts):
    if method == "smo":
        return _run_smo(model, tables, cfg, time, pressure, markers, opts)
    if method == "momentum":
        return _run_momentum(model, tables, cfg, time, pressure, markers, opts)
    if method == "ekf":
        return _run_ekf(model, tables, cfg, time, pressure, markers, opts)
    if method == "rts":
        return _run_ekf(model, tables, cfg, time, pressure, markers, opts, smooth=True)
    return _run_inversion(model, tables, cfg, time, pressure, markers, opts)


__all__ = ["CAUSAL", "DEFAULTS", "METHODS", "method_options", "model_torques",
           "run_method", "with_gains"]
