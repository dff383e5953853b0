"""Offline inverse dynamics from Savitzky-Golay derivatives (the ``inversion`` baseline).

q_m is smoothed and differentiated twice by a Savitzky-Golay filter, P smoothed by the
same filter, and tau = M qdd - dL/dq - Q + D for the observer's model of Theta.
"""

from __future__ import annotations

import time as _time

import numpy as np
from scipy.signal import savgol_filter

from softobs.errors import ComputationError, ConfigError
from softobs.model.dynamics import Model
from softobs.model.tables import OperatingTables
from softobs.observe.inputs import Inputs, assemble
from softobs.observe.measurement import fill_gaps
from softobs.observe.observer import Estimate, model_torques


def check_options(opts: dict) -> None:
    """Refuse a polynomial order below 2 (no second derivative).

    Parameters
    ----------
    opts : dict
        The method's options (``window``, ``polyorder``, ``split_at_switches``).

    Raises
    ------
    ConfigError
        When ``polyorder`` < 2.
    """
    order = int(opts["polyorder"])
    if order < 2:
        raise ConfigError(f"method inversion: polyorder must be >= 2, got {order}")


def _nearest(t, tu):
    """Return the index of the sample of t nearest to each time of tu."""
    i = np.clip(np.searchsorted(t, tu), 1, t.shape[0] - 1)
    return np.where(np.abs(tu - t[i - 1]) <= np.abs(t[i] - tu), i - 1, i)


def _window(samples, order, T) -> int:
    """Return an odd Savitzky-Golay window near ``samples``, > order, at most T."""
    w = int(round(samples)) | 1
    w = max(w, order + 2 if (order + 2) % 2 else order + 3)
    return min(w, T if T % 2 else T - 1)


def _interp_columns(t_to, t_from, A):
    """Interpolate each column of A (T_from, m) onto the times t_to, (T_to, m)."""
    return np.column_stack([np.interp(t_to, t_from, A[:, i]) for i in range(A.shape[1])])


def run_inversion(model: Model, tables: OperatingTables, cfg, inp: Inputs, opts: dict,
                  timings: dict) -> Estimate:
    """Estimate tau offline by inverse dynamics of the filtered q_m and P.

    The filter needs uniform samples: an irregular log is interpolated onto a uniform
    grid of its mean step, filtered there, and interpolated back.

    Parameters
    ----------
    model : Model
        The robot.
    tables : OperatingTables
        The operating points.
    cfg : ObserverConfig
        The observer settings (``model``).
    inp : Inputs
        The prepared log.
    opts : dict
        ``window`` (s), ``polyorder`` and ``split_at_switches``.
    timings : dict
        Receives ``filter_s``.

    Returns
    -------
    Estimate

    Raises
    ------
    ComputationError
        When the log is too short for the polynomial, or nothing is measured.
    """
    t, pressure, sub, meas = inp.time, inp.pressure, inp.subsystem, inp.meas
    tic = _time.perf_counter()
    order = int(opts["polyorder"])
    qf = fill_gaps(t, meas.q, meas.measured)
    T = t.shape[0]
    dt = (t[-1] - t[0]) / (T - 1)
    uniform = bool(np.max(np.abs(np.diff(t) - dt)) <= 1e-3 * dt)   # (rounded time stamps)
    tu = t if uniform else t[0] + dt * np.arange(T)
    if not uniform:
        qf = _interp_columns(tu, t, qf)
        Pu = np.interp(tu, t, pressure)
    else:
        Pu = pressure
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
        q, qd, qdd = _interp_columns(t, tu, q), _interp_columns(t, tu, qd), \
            _interp_columns(t, tu, qdd)
        Ps = np.interp(t, tu, Ps)
    tau, p = model_torques(model, tables, cfg.model, sub, q, qd, qdd, Ps)
    timings["filter_s"] = _time.perf_counter() - tic
    scheme = (f"inversion: Savitzky-Golay (window {w} samples = {w * dt:.3g} s, order "
              f"{order}) derivatives of q_m, {cfg.model} inverse dynamics (offline)")
    return assemble(model, inp, q, qd, p, tau, scheme, timings)
