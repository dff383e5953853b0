"""The extended Kalman filter and its Rauch-Tung-Striebel smoother (``ekf``, ``rts``).

The state is x = (q, qdot, tau), 3n long, the contact torque an augmented random walk;
the measurement z is the marker positions themselves (missing markers drop their rows).
The dynamics are discretized exactly for the local linearization (exponential Euler),
which is stable at the sample rate despite the ~1 kHz modes. Notation as in filterpy:
x the state, P its covariance, F the transition, Q the process noise, H the measurement
Jacobian, R = sigma_m^2 I the measurement noise, K the Kalman gain; the measured
pressure is ``pressure``.
"""

from __future__ import annotations

import time as _time

import numpy as np
import scipy.linalg as sla

from softobs.errors import ComputationError, ConfigError
from softobs.model.dynamics import Model
from softobs.model.switching import per_subsystem
from softobs.model.tables import OperatingTables, damping_matrix
from softobs.observe.inputs import Inputs, assemble, initial
from softobs.observe.observer import Estimate
from softobs.observe.tune import marker_noise_floor, pressure_noise_floor

SIGMA_M_FLOOR = 1e-6        # m: marker noise never taken below 1 um (noise-free logs)
SIGMA_P_FLOOR = 1.0         # Pa


def check_options(opts: dict) -> None:
    """Refuse random-walk intensities that make no filter.

    Parameters
    ----------
    opts : dict
        The method's options (:data:`softobs.observe.baselines.DEFAULTS` ``['ekf']``).

    Raises
    ------
    ConfigError
        Unless q_tau > 0 and q_v >= 0.
    """
    q_tau, q_v = float(opts["q_tau"]), float(opts["q_v"])
    if not (q_tau > 0.0 and q_v >= 0.0):
        raise ConfigError(f"method ekf: need q_tau > 0 and q_v >= 0, got {q_tau}, {q_v}")


class Dynamics:
    """The continuous model x2' = f2(x2, tau, pressure) of x2 = (q, qd).

    Its linearization and exact discretization, for the observer's model of Theta.

    Parameters
    ----------
    model : Model
        The robot.
    tables : OperatingTables
        The operating points.
    kind : {'frozen', 'linearized', 'nonlinear'}
        The model of Theta (``cfg.model``).
    """

    def __init__(self, model: Model, tables: OperatingTables, kind: str):
        self.model, self.tables, self.kind = model, tables, kind
        self.n = tables.n
        self.Minv_j = np.linalg.inv(tables.M)
        self._cache = {}

    def accel(self, q, qd, tau, pressure, j):
        """Return qdd (n,) at the state, and the model terms (nonlinear) or None.

        Parameters
        ----------
        q, qd, tau : ndarray, shape (n,)
            The state.
        pressure : float
            Pa.
        j : int
            The active subsystem.

        Returns
        -------
        qdd : ndarray, shape (n,)
        terms : Terms or None
        """
        if self.kind == "nonlinear":
            tr = self.model.terms(q, qd)
            rhs = -tr.dVdq + pressure * tr.b - tr.D - tr.h + tau
            return np.linalg.solve(tr.M, rhs), tr
        tb = self.tables
        f = tb.Theta[j] + tau
        if self.kind == "linearized":
            f = (f - tb.K[j] @ (q - tb.q[j]) + tb.b[j] * (pressure - tb.pressures[j])
                 - tb.D[j] @ qd)
        return self.Minv_j[j] @ f, None

    def linearize(self, q, pressure, j, h):
        """Linearize at (q, pressure) and discretize over a step h.

        Parameters
        ----------
        q : ndarray, shape (n,)
            The coordinates.
        pressure : float
            Pa.
        j : int
            The active subsystem.
        h : float
            The step, s.

        Returns
        -------
        Phi : ndarray, shape (2n, 2n)
            exp(A h).
        Gamma : ndarray, shape (2n, 2n)
            h phi1(A h), the integral of exp(A s) over the step.
        B : ndarray, shape (2n, n)
            d f2 / d tau.
        Bp : ndarray, shape (2n,)
            d f2 / d pressure.
        """
        n = self.n
        if self.kind == "nonlinear":
            M = self.model.mass_matrix(q)
            Minv = np.linalg.inv(M)
            Kq = self.model.stiffness(q, pressure)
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


class Relinearization:
    """The nonlinear model's linearization, recomputed only when it went stale.

    Stale: every ``every`` steps, or when q moved by more than ``dq`` (rad), the
    pressure by more than ``dp`` (Pa) or the step changed by more than 0.1 %.

    Parameters
    ----------
    dyn : Dynamics
        The model to linearize.
    every : int
        Relinearize at least every so many steps.
    dq, dp : float
        The thresholds on q (rad) and the pressure (Pa).
    """

    def __init__(self, dyn: Dynamics, every: int, dq: float, dp: float):
        self.dyn, self.every, self.dq, self.dp = dyn, every, dq, dp
        self.lin = None
        self.q = self.pressure = self.h = None
        self.age = 0

    def at(self, q, pressure, j, h):
        """Return (Phi, Gamma, B, Bp) of :meth:`Dynamics.linearize`, reused when fresh.

        Parameters
        ----------
        q : ndarray, shape (n,)
            The coordinates.
        pressure : float
            Pa.
        j : int
            The active subsystem.
        h : float
            The step, s.

        Returns
        -------
        tuple
            As :meth:`Dynamics.linearize`.
        """
        stale = (self.lin is None or self.age >= self.every
                 or np.max(np.abs(q - self.q)) > self.dq
                 or abs(pressure - self.pressure) > self.dp or abs(h - self.h) > 1e-3 * h)
        if stale:
            self.lin = self.dyn.linearize(q, pressure, j, h)
            self.q, self.pressure, self.h, self.age = q.copy(), pressure, h, 0
        self.age += 1
        return self.lin


def noise_levels(opts: dict, markers, pressure) -> tuple[float, float]:
    """Return (sigma_m, sigma_p): the options', or the log's measured noise floors.

    Parameters
    ----------
    opts : dict
        ``sigma_m`` (m) and ``sigma_p`` (Pa), None for the measured floor.
    markers : ndarray, shape (T, n_markers, 3)
        Marker positions, m.
    pressure : ndarray, shape (T,)
        Pa.

    Returns
    -------
    sigma_m, sigma_p : float
        At least :data:`SIGMA_M_FLOOR` and :data:`SIGMA_P_FLOOR`.
    """
    sigma_m = opts["sigma_m"]
    if sigma_m is None:
        sigma_m = marker_noise_floor(markers)
    sigma_p = opts["sigma_p"]
    if sigma_p is None:
        sigma_p = pressure_noise_floor(pressure)
    return max(float(sigma_m), SIGMA_M_FLOOR), max(float(sigma_p), SIGMA_P_FLOOR)


def transition(dyn: Dynamics, x, j, pressure, lin):
    """Propagate the state over one step: x = f(x), and its Jacobian F.

    Parameters
    ----------
    dyn : Dynamics
        The model.
    x : ndarray, shape (3n,)
        (q, qd, tau) at the step's start.
    j : int
        The active subsystem.
    pressure : float
        The step's mean pressure, Pa.
    lin : tuple
        (Phi, Gamma, B, Bp) of :meth:`Dynamics.linearize` for the step.

    Returns
    -------
    x : ndarray, shape (3n,)
        The predicted state (exponential Euler; tau held).
    F : ndarray, shape (3n, 3n)
        The transition matrix.
    gp : ndarray, shape (2n,)
        How a pressure error reaches (q, qd) over the step.
    """
    n = dyn.n
    N = 3 * n
    Phi, Gamma, B, Bp = lin
    q, qd, tau = x[:n], x[n:2 * n], x[2 * n:]
    qdd, _ = dyn.accel(q, qd, tau, pressure, j)
    f2 = np.concatenate([qd, qdd])
    x2 = x[:2 * n] + Gamma @ f2                      # exponential Euler
    F = np.zeros((N, N))
    F[:2 * n, :2 * n] = Phi
    F[:2 * n, 2 * n:] = Gamma @ B
    F[2 * n:, 2 * n:] = np.eye(n)
    gp = Gamma @ Bp                                  # pressure noise -> (q, qd)
    return np.concatenate([x2, tau]), F, gp


def process_noise(n: int, h: float, q_v: float, q_tau: float, sigma_p: float, gp):
    """Return the process noise Q (3n, 3n) of one step of length h.

    Parameters
    ----------
    n : int
        The number of coordinates.
    h : float
        The step, s.
    q_v, q_tau : float
        Random-walk intensities of qdot ((rad/s)^2/s) and tau ((N m)^2/s).
    sigma_p : float
        Pressure noise, Pa.
    gp : ndarray, shape (2n,)
        How a pressure error reaches (q, qd) (:func:`transition`).

    Returns
    -------
    ndarray, shape (3n, 3n)
    """
    diag = np.zeros(3 * n)
    diag[n:2 * n] = q_v * h
    diag[2 * n:] = q_tau * h
    Q = np.diag(diag)
    Q[:2 * n, :2 * n] += (sigma_p ** 2) * np.outer(gp, gp)
    return Q


def predict(P, F, Q, P_reset=None):
    """Propagate the covariance: P = F P F' + Q (+ P_reset at a switch), symmetrized.

    Parameters
    ----------
    P : ndarray, shape (N, N)
        The filtered covariance at the step's start.
    F : ndarray, shape (N, N)
        The transition.
    Q : ndarray, shape (N, N)
        The process noise.
    P_reset : ndarray, shape (N, N), optional
        Added at a switch of a switched model (the confidence in the state forgotten).

    Returns
    -------
    ndarray, shape (N, N)
        The predicted covariance.
    """
    P = F @ P @ F.T + Q
    if P_reset is not None:
        P = P + P_reset
    return 0.5 * (P + P.T)


def observation(model: Model, tables: OperatingTables, linear: bool, j: int, q):
    """Return the predicted markers z_hat (3 n_markers,) and their Jacobian H (3 n_markers, n).

    Parameters
    ----------
    model : Model
        The robot (forward kinematics, when not ``linear``).
    tables : OperatingTables
        The operating points (y_j, C1_j, when ``linear``).
    linear : bool
        The paper's linear measurement around the active operating point.
    j : int
        The active subsystem.
    q : ndarray, shape (n,)
        The predicted coordinates.

    Returns
    -------
    z_hat : ndarray, shape (3 n_markers,)
    H : ndarray, shape (3 n_markers, n)
    """
    if linear:
        return tables.y[j] + tables.C1[j] @ (q - tables.q[j]), tables.C1[j]
    return model.marker_jacobian(q)


def update(x, P, y, H, r: float):
    """Correct the state with the innovation y = z - z_hat (Joseph form).

    H acts on q, the first n entries of x: S = H P_qq H' + R, K = P H' S^-1,
    x = x + K y, P = (I - K H) P (I - K H)' + K R K'.

    Parameters
    ----------
    x : ndarray, shape (N,)
        The predicted state.
    P : ndarray, shape (N, N)
        Its covariance.
    y : ndarray, shape (m,)
        The innovation of the markers present.
    H : ndarray, shape (m, n)
        Their Jacobian in q.
    r : float
        The measurement noise variance, m^2 (R = r I).

    Returns
    -------
    x : ndarray, shape (N,)
    P : ndarray, shape (N, N)
    """
    N = x.shape[0]
    n = H.shape[1]
    PHt = P[:, :n] @ H.T
    S = H @ PHt[:n] + r * np.eye(H.shape[0])
    K = np.linalg.solve(S, PHt.T).T
    x = x + K @ y
    IKH = np.eye(N)
    IKH[:, :n] -= K @ H
    P = IKH @ P @ IKH.T + r * (K @ K.T)
    return x, 0.5 * (P + P.T)


def rts_gain(P_filt, P_pred, F):
    """Return the smoother gain C_{k-1} = P_{k-1|k-1} F' P_{k|k-1}^-1, (N, N).

    Parameters
    ----------
    P_filt : ndarray, shape (N, N)
        P_{k-1|k-1}.
    P_pred : ndarray, shape (N, N)
        P_{k|k-1}.
    F : ndarray, shape (N, N)
        The transition from k-1 to k.

    Returns
    -------
    ndarray, shape (N, N)
    """
    return np.linalg.solve(P_pred, F @ P_filt).T


def rts_smooth(X, X_pred, C):
    """Run the Rauch-Tung-Striebel backward pass: x_s[k] = x[k] + C[k] (x_s[k+1] - x_p[k+1]).

    Parameters
    ----------
    X : ndarray, shape (T, N)
        The filtered states.
    X_pred : ndarray, shape (T, N)
        The predicted states (row 0 unused).
    C : ndarray, shape (T - 1, N, N)
        The smoother gains (:func:`rts_gain`).

    Returns
    -------
    ndarray, shape (T, N)
        The smoothed states.
    """
    Xs = X.copy()
    for k in range(X.shape[0] - 2, -1, -1):
        Xs[k] = X[k] + C[k] @ (Xs[k + 1] - X_pred[k + 1])
    return Xs


def ekf_pass(model: Model, tables: OperatingTables, cfg, inp: Inputs, opts: dict,
             smooth: bool):
    """Run the EKF over a log; with ``smooth`` also the RTS backward pass.

    Parameters
    ----------
    model : Model
        The robot.
    tables : OperatingTables
        The operating points.
    cfg : ObserverConfig
        The observer settings (``model``, ``measurement``, initial state).
    inp : Inputs
        The prepared log.
    opts : dict
        The EKF's options (noise levels, relinearization, ``p0``, ``switch_reset``).
    smooth : bool
        Also run the smoother.

    Returns
    -------
    X : ndarray, shape (T, 3n)
        The filtered (or smoothed) states (q, qdot, tau).
    X_filt : ndarray, shape (T, 3n)
        The filtered states.
    noise : tuple of float
        (sigma_m, sigma_p) used.

    Raises
    ------
    ComputationError
        When the filter diverges.
    """
    t, pressure, sub = inp.time, inp.pressure, inp.subsystem
    n = tables.n
    N = 3 * n
    T = t.shape[0]
    sigma_m, sigma_p = noise_levels(opts, inp.markers, pressure)
    r = sigma_m ** 2
    q_tau, q_v = float(opts["q_tau"]), float(opts["q_v"])
    dyn = Dynamics(model, tables, cfg.model)
    relin = None
    if cfg.model == "nonlinear":
        relin = Relinearization(dyn, max(int(opts["relin_every"]), 1), opts["dq_relin"],
                                opts["dp_relin"])
    linear_out = cfg.measurement == "linear"
    q0, qd0 = initial(cfg, model, tables, inp)
    x = np.concatenate([q0, qd0, np.zeros(n)])
    s0 = np.asarray(opts["p0"], dtype=float)
    P0 = np.diag(np.repeat(s0 ** 2, n))
    P = P0.copy()
    Z = inp.markers.reshape(T, 3 * inp.markers.shape[1])
    X = np.empty((T, N))
    C = np.empty((T - 1, N, N)) if smooth else None
    X_pred = np.empty((T, N)) if smooth else None
    for k in range(T):
        if k > 0:
            h = t[k] - t[k - 1]
            j = int(sub[k - 1])
            p_mid = 0.5 * (pressure[k - 1] + pressure[k])
            # at a switch of a switched model the matrices change (and the LPV plant
            # may even be re-seated on the new operating point): forget the confidence
            # in the state, as process noise of this step (so that the smoother sees it)
            reset = cfg.model != "nonlinear" and sub[k] != sub[k - 1] and opts["switch_reset"]
            lin = (relin.at(x[:n], p_mid, j, h) if relin is not None
                   else dyn.linearize(x[:n], p_mid, j, h))
            x, F, gp = transition(dyn, x, j, p_mid, lin)             # x = f(x)
            Q = process_noise(n, h, q_v, q_tau, sigma_p, gp)
            P_filt = P
            P = predict(P, F, Q, P0 if reset else None)               # P = F P F' + Q
            if smooth:
                C[k - 1] = rts_gain(P_filt, P, F)
                X_pred[k] = x
        rows = np.nonzero(~np.isnan(Z[k]))[0]        # the marker rows present
        if rows.size:
            z_hat, H = observation(model, tables, linear_out, int(sub[k]), x[:n])
            x, P = update(x, P, Z[k, rows] - z_hat[rows], H[rows], r)
        X[k] = x
        if not np.all(np.abs(x) < 1e6):
            raise ComputationError(f"the EKF diverged at t = {t[k]:.6g} s (sample {k + 1}); "
                                   f"try a smaller q_tau or a larger sigma_m")
    if not smooth:
        return X, X, (sigma_m, sigma_p)
    return rts_smooth(X, X_pred, C), X, (sigma_m, sigma_p)


def run_ekf(model: Model, tables: OperatingTables, cfg, inp: Inputs, opts: dict,
            timings: dict, smooth: bool = False) -> Estimate:
    """Estimate q, qdot, p and tau with the EKF (``smooth``: and the RTS smoother).

    Parameters
    ----------
    model : Model
        The robot.
    tables : OperatingTables
        The operating points.
    cfg : ObserverConfig
        The observer settings.
    inp : Inputs
        The prepared log.
    opts : dict
        The EKF's options.
    timings : dict
        Receives ``filter_s`` (or ``filter_smoother_s``).
    smooth : bool, optional
        The offline ``rts`` method.

    Returns
    -------
    Estimate
    """
    tic = _time.perf_counter()
    X, _, (sm, sp) = ekf_pass(model, tables, cfg, inp, opts, smooth)
    timings["filter_s" if not smooth else "filter_smoother_s"] = _time.perf_counter() - tic
    n = tables.n
    q, qd, tau = X[:, :n].copy(), X[:, n:2 * n].copy(), X[:, 2 * n:].copy()
    if cfg.model == "nonlinear":
        p = np.array([model.mass_matrix(q[k]) @ qd[k] for k in range(q.shape[0])])
    else:
        p = per_subsystem(tables.M, inp.subsystem, qd)
    name = "rts: EKF + Rauch-Tung-Striebel smoother (offline)" if smooth else \
        "ekf: extended Kalman filter, tau a random walk"
    scheme = (f"{name}; {cfg.model} model, exponential-Euler discretization of the local "
              f"linearization; q_tau = {opts['q_tau']:g} (N m)^2/s, sigma_m = {sm:.3g} m, "
              f"sigma_p = {sp:.3g} Pa")
    return assemble(model, inp, q, qd, p, tau, scheme, timings)
