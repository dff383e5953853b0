"""Ground truth for softobs: synthetic logs with known states and contact torques.

Two plants:

- **LPV truth** (:func:`simulate_lpv`), the paper's switched LPV system itself
  (eqs. 4-5): within subsystem j, qdot = M_j^-1 p and pdot = Theta_j + tau_c(t) +
  M_j a(t), with a prescribed acceleration a. Inputs are piecewise constant between
  events, so it is integrated exactly (no solver error). At a switch the plant is
  re-seated on the new operating point (``on_switch='reset'``, the paper's case 1:
  "the true q sits at each q_j") or keeps q and the velocity (``'continuous'``).
- **Nonlinear truth** (:func:`simulate_nonlinear`), the full disc-thread model in
  momentum form (eq. 3, MODEL.md 4), integrated by an implicit (stiff) solver with an
  approximate analytic Jacobian; its linearized modes reach about 1 kHz.

Measurement effects (:func:`measure`) are applied afterwards from a seeded generator
that the caller passes in, in a fixed order, so a seed fixes the log byte for byte.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy.integrate import solve_ivp

from softobs.errors import ComputationError
from softobs.model import switching
from softobs.model.dynamics import Model
from softobs.model.statics import solve_equilibrium
from softobs.model.tables import OperatingTables, damping_matrix
from softobs.units import PRESSURE_UNITS


@dataclass(frozen=True, eq=False)
class Truth:
    """A simulated trajectory at the sample times.

    time (T,) s; pressure (T,) Pa (true); q, qd, p, tau (T, n); subsystem (T,) 0-based
    or None for the nonlinear plant; markers (T, n_markers, 3) the plant's noise-free
    output, or None for the forward kinematics of q.
    """

    time: np.ndarray
    pressure: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    p: np.ndarray
    tau: np.ndarray
    subsystem: np.ndarray | None = None
    markers: np.ndarray | None = None


@dataclass(frozen=True)
class Effects:
    """Measurement effects, SI units.

    marker_noise, marker_bias : white noise sigma and per-marker constant bias sigma, m
    pressure_noise : sigma, Pa; jitter : sample-time sigma, s (clipped to 0.45 dt)
    dropout_rate : gaps per marker per second; dropout_mean : mean gap length, s
    """

    marker_noise: float = 0.0
    marker_bias: float = 0.0
    pressure_noise: float = 0.0
    jitter: float = 0.0
    dropout_rate: float = 0.0
    dropout_mean: float = 0.1


def sample_times(duration: float, rate: float, jitter: float, rng) -> np.ndarray:
    """Sample times k / rate on [0, duration], with clipped Gaussian jitter, (T,) s."""
    T = int(np.floor(duration * rate + 1e-9)) + 1
    t = np.arange(T) / rate
    if jitter > 0.0:
        lim = 0.45 / rate
        t = t + np.clip(jitter * rng.standard_normal(T), -lim, lim)
        t[0] = 0.0
    return t


# --------------------------------------------------------------------------- LPV
def simulate_lpv(tables: OperatingTables, time, pressure_fn, *, subsystem=None,
                 on_switch: str = "reset", acceleration=None, torque_fn=None,
                 events=(), qd0=None) -> Truth:
    """Simulate the switched LPV plant of eqs. (4)-(5), integrated exactly.

    Parameters
    ----------
    tables : the operating points
    time : (T,) sample times, s
    pressure_fn : callable t -> Pa, the true pressure (selects the subsystem)
    subsystem : int (0-based) to hold one subsystem throughout, or None (nearest, eq. 4)
    on_switch : 'reset' (q = q_j, qdot = qd0 at a switch) or 'continuous'
    acceleration : (n,) prescribed acceleration, rad/s^2 (paper case 2)
    torque_fn : callable t -> (n,) contact torque on the robot, N m, piecewise constant
    events : times at which torque_fn jumps (integration splits there)
    qd0 : (n,) initial velocity, rad/s
    """
    time = np.asarray(time, dtype=float)
    n, T = tables.n, time.shape[0]
    a_presc = np.zeros(n) if acceleration is None else np.asarray(acceleration, float)
    qd0 = np.zeros(n) if qd0 is None else np.asarray(qd0, float)
    P = np.asarray(pressure_fn(time), dtype=float)
    if subsystem is None:
        sub = switching.nearest(tables.pressures, P)
    else:
        sub = np.full(T, int(subsystem))
    Minv = np.linalg.inv(tables.M)
    Theta = tables.Theta

    def tau_at(t):
        return np.zeros(n) if torque_fn is None else np.asarray(torque_fn(t), dtype=float)

    def accel(j, t):
        return Minv[j] @ (Theta[j] + tau_at(t)) + a_presc      # M_j qdd = pdot

    q = np.empty((T, n))
    qd = np.empty((T, n))
    tau = np.empty((T, n))
    j = sub[0]
    qk, vk = tables.q[j].copy(), qd0.copy()
    ev = np.sort(np.asarray(events, dtype=float))
    for k in range(T):
        if k > 0:
            if sub[k] != sub[k - 1]:
                j = sub[k]
            # pieces between the event times inside (t_{k-1}, t_k]; constant input each
            cuts = ev[(ev > time[k - 1]) & (ev < time[k])]
            knots = np.concatenate([[time[k - 1]], cuts, [time[k]]])
            jj = sub[k - 1]
            for t0, t1 in zip(knots[:-1], knots[1:], strict=True):
                a = accel(jj, 0.5 * (t0 + t1))
                dt = t1 - t0
                qk = qk + vk * dt + 0.5 * a * dt * dt
                vk = vk + a * dt
            if sub[k] != sub[k - 1] and on_switch == "reset":
                qk, vk = tables.q[j].copy(), qd0.copy()
        q[k], qd[k], tau[k] = qk, vk, tau_at(time[k])
    p = switching.per_subsystem(tables.M, sub, qd)
    # the LPV system's own output equation, y = y_j + C1_j (q - q_j) (eq. 4, y = C x)
    y = tables.y[sub] + switching.per_subsystem(tables.C1, sub, q - tables.q[sub])
    return Truth(time, P, q, qd, p, tau, sub, y.reshape(T, -1, 3))


# --------------------------------------------------------------------------- nonlinear
def contact_torques(model: Model, q, time, forces) -> np.ndarray:
    """Sum of J_point(q)^T f(t) over the point forces, (n,) at one state."""
    tau = np.zeros(model.n)
    for f in forces:
        fv = f(time)
        if np.any(fv != 0.0):
            tau += model.contact_torque(q, f.disc, f.local, fv)
    return tau


def simulate_nonlinear(model: Model, time, pressure_fn, forces=(), *, q0=None, qd0=None,
                       breakpoints=(), method: str = "Radau", rtol: float = 1e-7,
                       atol: float = 1e-9, max_step: float = np.inf,
                       progress=None) -> Truth:
    """Simulate the full model (eq. 3) from ``q0`` (default: the equilibrium at P(0)).

    Parameters
    ----------
    model : the robot
    time : (T,) sample times, s, increasing
    pressure_fn : callable t -> Pa
    forces : sequence of :class:`softobs.sim.profiles.PointForce`
    breakpoints : times where the inputs are not smooth; the solver restarts there
    method : an implicit scipy method ('Radau' or 'BDF')
    progress : callable(t_done, t_end) or None
    """
    time = np.asarray(time, dtype=float)
    n = model.n
    P0 = float(pressure_fn(time[0]))
    if q0 is None:
        q0 = solve_equilibrium(model, P0, model.rest).q
    qd0 = np.zeros(n) if qd0 is None else np.asarray(qd0, float)
    x = np.concatenate([q0, model.mass_matrix(q0) @ qd0])

    def rhs(t, x):
        q, p = x[:n], x[n:]
        qd = np.linalg.solve(model.mass_matrix(q), p)       # qdot = M^-1 p
        terms = model.terms(q, qd)
        P = float(pressure_fn(t))
        tau = contact_torques(model, q, t, forces)
        return np.concatenate([qd, model.generalized_force(q, qd, P, tau, terms)])

    def jac(t, x):
        # approximate: d(qdot)/dq ~ 0, d(pdot)/dq ~ -K(q, P), d(pdot)/dp ~ -D M^-1
        q = x[:n]
        Minv = np.linalg.inv(model.mass_matrix(q))
        J = np.zeros((2 * n, 2 * n))
        J[:n, n:] = Minv
        J[n:, :n] = -model.stiffness(q, float(pressure_fn(t)))
        J[n:, n:] = -damping_matrix(model, q) @ Minv
        return J

    t_end = time[-1]
    cuts = sorted({b for b in breakpoints if time[0] < b < t_end})
    knots = [time[0], *cuts, t_end]
    X = np.empty((time.shape[0], 2 * n))
    X[0] = x
    for t0, t1 in zip(knots[:-1], knots[1:], strict=True):
        sel = np.nonzero((time > t0) & (time <= t1))[0]
        t_eval = time[sel]
        if not sel.size or t_eval[-1] < t1:
            t_eval = np.append(t_eval, t1)        # a breakpoint between two samples
        sol = solve_ivp(rhs, (t0, t1), x, method=method, jac=jac, rtol=rtol, atol=atol,
                        t_eval=t_eval, max_step=max_step)
        if sol.status != 0:
            raise ComputationError(f"the nonlinear simulation failed at t = {sol.t[-1]:.4g} s:"
                                   f" {sol.message}; try smaller solver tolerances")
        X[sel] = sol.y[:, :sel.size].T
        x = sol.y[:, -1]
        if progress is not None:
            progress(t1, t_end)
    q = X[:, :n]
    p = X[:, n:]
    qd = np.array([np.linalg.solve(model.mass_matrix(qk), pk) for qk, pk in zip(q, p,
                                                                               strict=True)])
    tau = np.array([contact_torques(model, qk, tk, forces) for qk, tk in zip(q, time,
                                                                            strict=True)])
    P = np.asarray(pressure_fn(time), dtype=float)
    return Truth(time, P, q, qd, p, tau, None)


# --------------------------------------------------------------------------- measurement
def measure(model: Model, truth: Truth, effects: Effects, rng):
    """Marker positions and pressure as a tracker would log them.

    Draws, in this order: per-marker bias, white marker noise, pressure noise,
    dropouts (per marker: Poisson gap starts, exponential gap lengths).

    Returns
    -------
    markers : (T, n_markers, 3) m, NaN inside dropouts (the plant's output: the LPV
        output equation for LPV truth, the forward kinematics for the nonlinear one)
    pressure : (T,) Pa
    """
    T, nm = truth.time.shape[0], model.n_markers
    y = model.markers_batch(truth.q) if truth.markers is None else truth.markers.copy()
    bias = effects.marker_bias * rng.standard_normal((nm, 3))
    noise = effects.marker_noise * rng.standard_normal((T, nm, 3))
    y = y + bias + noise
    # a gauge transducer reads >= 0
    pressure = np.maximum(truth.pressure + effects.pressure_noise * rng.standard_normal(T), 0.0)
    if effects.dropout_rate > 0.0:
        duration = truth.time[-1] - truth.time[0]
        for m in range(nm):
            k = rng.poisson(effects.dropout_rate * duration)
            starts = rng.uniform(truth.time[0], truth.time[-1], size=k)
            lengths = rng.exponential(effects.dropout_mean, size=k)
            for s, ln in zip(starts, lengths, strict=True):
                gap = (truth.time >= s) & (truth.time <= s + max(ln, 1e-9))
                if not gap.any():                   # at least one sample
                    gap[min(np.searchsorted(truth.time, s), T - 1)] = True
                y[gap, m, :] = np.nan
    return y, pressure


def to_frame(model: Model, truth: Truth, markers, pressure, pressure_unit: str = "psi"):
    """Build the log table: inputs plus every ``true_*`` column."""
    scale = PRESSURE_UNITS[pressure_unit]
    cols = {"time": truth.time, "pressure": pressure / scale}
    for i, name in enumerate(model.marker_names):
        for a, axis in enumerate("xyz"):
            cols[f"{name}_{axis}"] = markers[:, i, a]
    cols["true_pressure"] = truth.pressure / scale
    for key, arr in (("q", truth.q), ("qd", truth.qd), ("p", truth.p), ("tau", truth.tau)):
        for i, c in enumerate(model.coord_names):
            cols[f"true_{key}_{c}"] = arr[:, i]
    if truth.subsystem is not None:
        cols["true_subsystem"] = truth.subsystem + 1
    return pd.DataFrame(cols)
