"""The switched third-order sliding-mode observer (eq. 7 of the paper, MODEL.md 6).

:func:`run_observer` estimates q, qdot, p = M qdot and the generalized contact torques
tau (on the robot, MODEL.md 4) from a marker log. Its stages, each a pure function:

1. switching, v(P): the subsystem nearest to the measured pressure, with hysteresis
   (:mod:`softobs.model.switching`);
2. the measurement q_m from the markers, linear or nonlinear
   (:mod:`softobs.observe.measurement`);
3. the sliding-mode loop (:mod:`softobs.observe.smo_kernels`): in the default mass-scaled
   acceleration parameterization, Levant's differentiator of q_m giving (q^, qdot^, a);
   or the paper's own state (q^, p^, tau^), literal or mass-scaled, frozen Theta;
4. the torques, algebraically: tau^ = M a - Theta for the chosen model of Theta:

   - ``frozen`` (the paper): Theta = dLdq_j + Q_j = r(q_j) = 0 at an equilibrium, so a
     sustained contact on an elastic robot is invisible (MODEL.md 6);
   - ``linearized``: Theta = Theta_j - K_j (q^ - q_j) + b_j (P - P_j) - D_j qdot^;
   - ``nonlinear``: tau^ = M(q^) a + h(q^, qdot^) + dV/dq(q^) - P b(q^) + D(q^, qdot^),
     the full inverse dynamics. (MODEL.md writes Theta = dL/dq + Q - D for pdot; the
     differentiator estimates qdd, and pdot = M qdd + Mdot qdot, hence the bias h =
     Mdot qdot - dT/dq in place of dT/dq.)

5. optionally, a first-order low-pass of tau^ with time constant ``torque_filter``
   (exact for irregular sample times): the torque is a static function of the noisy
   q^ (through K), and this is where noise and delay are traded. Offline (the
   default with the structured contact estimator, ``torque_filter_phase``) it runs
   forward and backward: zero phase, no lag.
"""

from __future__ import annotations

import dataclasses
import time as _time
from dataclasses import dataclass, field

import numpy as np

from softobs.errors import ComputationError, ConfigError
from softobs.model import switching
from softobs.model.dynamics import Model
from softobs.model.switching import per_subsystem
from softobs.model.tables import OperatingTables
from softobs.observe import smo_kernels
from softobs.observe.measurement import Measurement, measure


@dataclass(frozen=True, eq=False)
class Estimate:
    """The observer's output along a log (T samples, n coordinates, SI units).

    time (T,); pressure (T,) Pa; subsystem (T,) 0-based; measured (T,) bool;
    q, qd, tau (T, n); p (T, n), or None when not stored (a long log's nonlinear model:
    ``softobs.io.results.momentum_rows`` gives any rows of it); tau_raw (T, n) before the torque
    filter (None in a pipeline run whose contact analysis does not read it); q_meas (T, n) the
    measurement (NaN where not measured; None in a pipeline run once its contacts are
    analysed); cond (T,) of the marker rows used;
    markers (T, n_markers, 3) the forward kinematics of q^, or None when not stored
    (:func:`softobs.io.results.marker_rows` computes any rows of it).
    """

    time: np.ndarray
    pressure: np.ndarray
    subsystem: np.ndarray
    measured: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    p: np.ndarray | None
    tau: np.ndarray
    tau_raw: np.ndarray
    q_meas: np.ndarray
    cond: np.ndarray
    markers: np.ndarray
    scheme: str
    timings: dict = field(default_factory=dict)


def check_settings(cfg) -> None:
    """Refuse combinations that are not well-posed (MODEL.md 6.2), naming the fix."""
    src = cfg.source
    if cfg.form == "literal" and cfg.parameterization != "torque":
        raise ConfigError(f"{src}: observer.form: the literal form is the paper's torque-state"
                          f" observer; set parameterization: torque (or form: scaled)")
    if cfg.parameterization == "torque" and cfg.model != "frozen":
        raise ConfigError(f"{src}: observer.model: with parameterization: torque only the "
                          f"frozen model is well-posed (a q-dependent Theta inside x2' makes a "
                          f"stiff loop, MODEL.md 6.2); use parameterization: acceleration")
    if cfg.parameterization == "torque" and cfg.method == "implicit":
        raise ConfigError(f"{src}: observer.discretization.method: the implicit scheme "
                          f"needs parameterization: acceleration (form: scaled); use "
                          f"method: explicit for the torque-state form")


def scheme_name(cfg) -> str:
    """Describe in one line the discretization that runs (for the summary)."""
    if cfg.method == "implicit":
        return f"implicit Euler (chattering-free), {cfg.substeps} substep(s) per sample"
    return f"explicit Euler, {cfg.substeps} substep(s) per sample"


def with_gains(cfg, L=None, torque_filter=None):
    """Return the observer settings with every subsystem's L and/or the torque filter replaced.

    Parameters
    ----------
    cfg : ObserverConfig
        The observer settings.
    L : float, optional
        The differentiator's L (rad/s^3) for every subsystem; None keeps each.
    torque_filter : float, optional
        The torque low-pass time constant (s); None keeps it.

    Returns
    -------
    ObserverConfig
        ``cfg`` itself when nothing is replaced.
    """
    kw = {}
    if L is not None:
        kw["gains"] = tuple(dataclasses.replace(g, L=float(L)) for g in cfg.gains)
    if torque_filter is not None:
        kw["torque_filter"] = float(torque_filter)
    return dataclasses.replace(cfg, **kw) if kw else cfg


def gains_array(cfg, K: int) -> np.ndarray:
    """(K, 7) rows (k1, k2, k3, k4, k5, k6, L) per subsystem."""
    if len(cfg.gains) != K:
        raise ConfigError(f"{cfg.source}: observer.gains: expected {K} gain sets (one per "
                          f"operating point), got {len(cfg.gains)}")
    return np.array([[g.k1, g.k2, g.k3, g.k4, g.k5, g.k6, g.L] for g in cfg.gains])


def initial_state(cfg, model: Model, tables: OperatingTables, j0: int, q_first=None):
    """Return the initial (q^, qdot^) from the settings, each (n,); ``q_first`` the first q_m."""
    n = tables.n
    iq = cfg.initial_q
    if iq == "measurement" and q_first is not None:
        q0 = np.array(q_first, dtype=float)
    elif iq in ("operating_point", "measurement"):
        q0 = tables.q[j0].copy()
    elif iq == "rest":
        q0 = model.rest.copy()
    else:
        q0 = np.broadcast_to(np.asarray(iq, dtype=float), (n,)).copy()
    qd0 = np.broadcast_to(np.asarray(cfg.initial_qd, dtype=float), (n,)).copy()
    return q0, qd0


def initial_from_measurement(cfg, model: Model, tables: OperatingTables, sub,
                             meas: Measurement):
    """Return the initial (q^, qdot^), each (n,), seeded by the first measured q_m.

    Parameters
    ----------
    cfg : ObserverConfig
        The observer settings (``initial_q``, ``initial_qd``).
    model : Model
        The robot.
    tables : OperatingTables
        The operating points.
    sub : ndarray of int, shape (T,)
        The active subsystem; ``sub[0]`` gives the initial operating point.
    meas : Measurement
        The measurement along the log.

    Returns
    -------
    q0, qd0 : ndarray, shape (n,)
    """
    first = np.flatnonzero(meas.measured)
    return initial_state(cfg, model, tables, int(sub[0]),
                         meas.q[first[0]] if first.size else None)


def differentiate(cfg, tables: OperatingTables, t, qm, measured, sub, q0, qd0):
    """Run Levant's second-order differentiator of q_m (the observer's loop, step 3).

    Parameters
    ----------
    cfg : ObserverConfig
        The observer settings (gains, method, substeps).
    tables : OperatingTables
        The operating points.
    t : ndarray, shape (T,)
        Sample times, s.
    qm : ndarray, shape (T, n)
        The measurement q_m (rows where not ``measured`` are never read).
    measured : ndarray of bool, shape (T,)
        Where q_m is available.
    sub : ndarray of int, shape (T,)
        The active subsystem.
    q0, qd0 : ndarray, shape (n,)
        The initial state.

    Returns
    -------
    ndarray, shape (T, 3, n)
        (q^, qdot^, a) at every sample.

    Raises
    ------
    ComputationError
        When the loop diverges.
    """
    gains = gains_array(cfg, tables.n_points)
    z0 = np.stack([q0, qd0, np.zeros(tables.n)])
    method = smo_kernels.IMPLICIT if cfg.method == "implicit" else smo_kernels.EXPLICIT
    Z, fail = smo_kernels.AOT.differentiator_loop(t, qm, measured, sub, gains, z0, method,
                                                  cfg.substeps)
    if fail >= 0:
        raise _diverged(cfg, t[fail], fail)
    return Z


def lpv_theta(tables: OperatingTables, model_name: str, sub, q, qd, P) -> np.ndarray:
    """Theta of the frozen or linearized model along a trajectory, (T, n) (step 4).

    frozen: dLdq_j + Q_j; linearized: that - K_j (q - q_j) + b_j (P - P_j) - D_j qd.
    """
    Theta = tables.Theta[sub].copy()
    if model_name == "linearized":
        Theta -= per_subsystem(tables.K, sub, q - tables.q[sub])
        Theta += tables.b[sub] * (P - tables.pressures[sub])[:, None]
        Theta -= per_subsystem(tables.D, sub, qd)
    return Theta


#: samples per call of the nonlinear model's inverse dynamics (bounded temporaries: the
#: inputs' contiguous copies; each sample's arithmetic is the same in any block)
BLOCK_SAMPLES = 65536


def model_torques(model: Model, tables: OperatingTables, model_name: str, sub, q, qd, a, P, *,
                  block: int = BLOCK_SAMPLES, momentum: bool = True):
    """Return tau = M a - Theta and p = M qd, (T, n) each, for the model of Theta (step 4).

    ``block``: samples per call of the nonlinear inverse dynamics (memory only: the
    blocks of q, qd and a that are not C-contiguous float64 are copied). With
    ``momentum`` False the nonlinear model's p is not kept (None; ``Model.momentum``
    computes any rows of it again, with the same bits).
    """
    if model_name == "nonlinear":
        T = q.shape[0]
        block = max(int(block), 1)
        tau = np.empty(q.shape)
        p = np.empty(q.shape) if momentum else np.empty((min(block, T), q.shape[1]))
        for lo in range(0, T, block):
            b = slice(lo, min(lo + block, T))
            pb = p[b] if momentum else p[:b.stop - lo]
            model.inverse_dynamics(q[b], qd[b], a[b], P[b], out=(tau[b], pb))
        return tau, (p if momentum else None)
    tau = per_subsystem(tables.M, sub, a) - lpv_theta(tables, model_name, sub, q, qd, P)
    return tau, per_subsystem(tables.M, sub, qd)


def low_pass(t, x, tau_f: float, zero_phase: bool = False, out=None):
    """First-order low-pass y' = (x - y) / tau_f, exact for a held input, (T, n).

    ``zero_phase``: run it forward, then backward over the result (offline: no lag,
    the squared magnitude response of the causal filter), in place. ``out`` (T, n): an
    array to write the result into (returned), e.g. a spent part of a larger one.
    """
    x = np.ascontiguousarray(x, dtype=float)
    if out is None:
        out = np.empty_like(x)
    if tau_f <= 0.0:
        out[...] = x
        return out
    alpha = 1.0 - np.exp(-np.diff(np.asarray(t, dtype=float)) / tau_f)
    smo_kernels.AOT.first_order_filter_into(x, alpha, out)
    if zero_phase:
        smo_kernels.AOT.first_order_filter_backward(out, alpha)
    return out


def zero_phase_filter(cfg) -> bool:
    """Tell whether the torque filter runs forward-backward (zero phase).

    It does with ``torque_filter_phase`` zero, or auto with the structured contact
    estimator (offline).
    """
    phase = getattr(cfg, "torque_filter_phase", "causal")
    if phase == "auto":
        return getattr(cfg, "contact_estimator", "none") == "structured"
    return phase == "zero"


def _diverged(cfg, t, k):
    if cfg.form == "literal":
        cause = ("the literal form's corrections are not scaled by M_j, whose eigenvalues "
                 "reach 1e-7 (MODEL.md 6.1): use form: scaled")
    elif cfg.method == "explicit":
        cause = "the explicit steps are too long for the gains: use more substeps, " \
                "method: implicit or a smaller L"
    else:
        cause = "check the gains and L (observer.gains)"
    return ComputationError(f"the observer diverged at t = {t:.6g} s (sample {k + 1}); "
                            f"likely cause: {cause}")


def run_observer(model: Model, tables: OperatingTables, cfg, time, pressure, markers, *,
                 store_markers: bool = True, store_momentum: bool = True) -> Estimate:
    """Run the switched observer over a log.

    Parameters
    ----------
    model : the robot (for the nonlinear model, the measurement and the markers)
    tables : the operating points of the switched LPV system
    cfg : :class:`softobs.config.parse.ObserverConfig` (its observer settings)
    time : (T,) s, strictly increasing (need not be uniform)
    pressure : (T,) measured pressure, Pa
    markers : (T, n_markers, 3) marker positions, m, NaN where missing
    store_markers : keep the forward kinematics of q^ in the estimate (False:
        ``Estimate.markers`` is None, :func:`softobs.io.results.marker_rows` gives them a
        block at a time)
    store_momentum : keep p^ = M(q^) qdot^ of the nonlinear model (False: ``Estimate.p``
        is None: :func:`softobs.io.results.momentum_rows` gives any rows of it; the LPV
        models' p^ is always kept)

    Returns
    -------
    Estimate
    """
    check_settings(cfg)
    t = np.ascontiguousarray(time, dtype=float)
    P = np.ascontiguousarray(pressure, dtype=float)
    Y = np.asarray(markers, dtype=float)
    timings = {}
    tic = _time.perf_counter()
    sub = switching.sequence(tables.pressures, P, cfg.hysteresis_pa)
    meas = measure(cfg.measurement, model, tables, Y, sub)
    timings["measurement_s"] = _time.perf_counter() - tic

    tic = _time.perf_counter()
    q0, qd0 = initial_from_measurement(cfg, model, tables, sub, meas)
    qm = meas.q          # NaN where not measured: the loops never read those rows
    n = tables.n
    if cfg.parameterization == "acceleration":
        Z = differentiate(cfg, tables, t, qm, meas.measured, sub, q0, qd0)
        q_hat, qd_hat, a_hat = Z[:, 0], Z[:, 1], Z[:, 2]
    else:
        gains = gains_array(cfg, tables.n_points)
        Minv = np.linalg.inv(tables.M)
        x0 = np.stack([q0, tables.M[sub[0]] @ qd0, np.zeros(n)])
        X, fail = smo_kernels.AOT.torque_form_loop(t, qm, meas.measured, sub, gains, tables.M,
                                                   Minv, tables.Theta, x0,
                                                   cfg.form == "scaled", cfg.substeps)
        if fail >= 0:
            raise _diverged(cfg, t[fail], fail)
        q_hat = X[:, 0]
        qd_hat = per_subsystem(Minv, sub, X[:, 1])
        # a = M_j^-1 (Theta_j + tau^): the same quantity as the differentiator's z3
        a_hat = per_subsystem(Minv, sub, tables.Theta[sub] + X[:, 2])
    timings["observer_loop_s"] = _time.perf_counter() - tic

    tic = _time.perf_counter()
    if cfg.parameterization == "torque":     # frozen (check_settings): tau^, p^ are states
        tau_raw, p_hat = X[:, 2].copy(), X[:, 1].copy()
    else:
        tau_raw, p_hat = model_torques(model, tables, cfg.model, sub, q_hat, qd_hat, a_hat, P,
                                       momentum=store_momentum)
    # the filtered torque takes the place of the spent a^ in the differentiator's state
    # (T, 3, n): q^, qdot^ and tau^ are its three (T, n) views, nothing is copied
    spent = a_hat if cfg.parameterization == "acceleration" else None
    tau = low_pass(t, tau_raw, cfg.torque_filter, zero_phase_filter(cfg), out=spent)
    est_markers = model.markers_batch(q_hat) if store_markers else None
    timings["torques_s"] = _time.perf_counter() - tic
    return Estimate(time=t, pressure=P, subsystem=sub, measured=meas.measured, q=q_hat,
                    qd=qd_hat, p=p_hat, tau=tau, tau_raw=tau_raw,
                    q_meas=meas.q, cond=meas.cond,
                    markers=est_markers, scheme=scheme_name(cfg), timings=timings)
